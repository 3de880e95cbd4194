/* memo.c — values of the searches' objective remembered by spec.
 *
 * A search's objective at theta is a fit of the spec with that theta (and, for the
 * cross-fitted searches, its held-out error): a pure function of the spec, the
 * velocity estimate and the rows it is fitted on. The same spec comes back: the two
 * halves of a cross-fit search the same grid, and the folds of a campaign whose
 * held-out run is not a fit run fit on the same runs, so every fold repeats the
 * fit-set searches of the others while its model is theirs. Each value is kept once,
 * keyed by the spec's exact bits; a fit-set value stays valid while the fit runs are
 * the same (kbd_memo_bind), a held-out value only within one diagnosis. The values
 * are what the computation would give again, bit for bit: the answers do not change.
 *
 * Why a hand-written table: none of the libraries we use (GSL, glib is not one of
 * them) has a hash map, and an open-addressing table of fixed capacity keyed by the
 * spec's bytes is thirty lines; a full table keeps nothing more (correct, only slower).
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

#define MEMO_CAP 2048 /* a campaign's diagnosis searches ~800 specs; 3/4 full: no more kept */

typedef struct memo_key {
    int n, alt, kind; /* kind 0: a fit (rss, held-out sums); 1: the hum's periodogram peak */
    long only;
    unsigned char e[KB_EFFECT_COUNT];
    double th[KB_EFFECT_COUNT];
} memo_key;

typedef struct memo_entry {
    uint64_t h;           /* 0: empty */
    memo_key k;
    double rss;           /* fit set (kind 0), or the peak frequency (kind 1) */
    double ho[3];         /* held-out sums of squares: half 0, half 1, both */
    unsigned ho_gen;      /* diagnosis whose held-out sums these are (0: none) */
} memo_entry;

struct kbd_memo {
    memo_entry *t;
    size_t used;
    unsigned gen;
    size_t nfit;
    unsigned char *fitset; /* nruns: 1 where the run is fitted (its rows, all of them) */
    size_t nruns;
};

kbd_memo *kbd_memo_new(void)
{
    kbd_memo *m = calloc(1, sizeof *m);
    if (m && !(m->t = calloc(MEMO_CAP, sizeof *m->t))) {
        free(m);
        return NULL;
    }
    return m;
}

void kbd_memo_free(kbd_memo *m)
{
    if (!m)
        return;
    free(m->t);
    free(m->fitset);
    free(m);
}

/* A new diagnosis: its held-out values are its own; fit-set values are kept when it
 * fits on the same runs as the last one (same options otherwise: the folds). */
int kbd_memo_bind(kbd_memo *m, const ctx *c)
{
    int same = m->fitset && m->nruns == c->nruns;
    for (size_t r = 0; same && r < c->nruns; r++)
        same = m->fitset[r] == (c->runs[r].role == ROLE_FIT);
    if (!same) {
        unsigned char *f = realloc(m->fitset, c->nruns ? c->nruns : 1);
        if (!f)
            return -1;
        m->fitset = f;
        m->nruns = c->nruns;
        for (size_t r = 0; r < c->nruns; r++)
            f[r] = c->runs[r].role == ROLE_FIT;
        memset(m->t, 0, MEMO_CAP * sizeof *m->t);
        m->used = 0;
    }
    m->gen++;
    if (m->gen == 0)
        m->gen = 1;
    return 0;
}

static memo_key make_key(const ctx *c, const spec *s, int kind)
{
    memo_key k;
    memset(&k, 0, sizeof k); /* padding too: keys are compared bytewise */
    k.n = s->n;
    k.alt = c->alt;
    k.kind = kind;
    k.only = kind ? -1 : c->only_run;
    for (int i = 0; i < s->n; i++) {
        k.e[i] = (unsigned char)s->a[i].e;
        k.th[i] = s->a[i].theta;
    }
    return k;
}

static uint64_t hash_key(const memo_key *k)
{
    const unsigned char *p = (const unsigned char *)k;
    uint64_t h = 1469598103934665603ULL; /* FNV-1a */
    for (size_t i = 0; i < sizeof *k; i++)
        h = (h ^ p[i]) * 1099511628211ULL;
    return h ? h : 1;
}

/* the key's slot: its entry, or the empty slot where it goes (NULL: full, not there) */
static memo_entry *slot(kbd_memo *m, const memo_key *k, uint64_t h)
{
    for (size_t i = 0, j = h % MEMO_CAP; i < MEMO_CAP; i++, j = (j + 1) % MEMO_CAP) {
        memo_entry *e = &m->t[j];
        if (e->h == 0 || (e->h == h && !memcmp(&e->k, k, sizeof *k)))
            return e;
    }
    return NULL;
}

static memo_entry *find(kbd_memo *m, const ctx *c, const spec *s, int kind, int insert)
{
    if (!m)
        return NULL;
    memo_key k = make_key(c, s, kind);
    uint64_t h = hash_key(&k);
    memo_entry *e = slot(m, &k, h);
    if (!e || (e->h == 0 && (!insert || m->used >= MEMO_CAP * 3 / 4)))
        return e && e->h ? e : NULL;
    if (e->h == 0) {
        e->h = h;
        e->k = k;
        e->ho_gen = 0;
        m->used++;
    }
    return e;
}

int kbd_memo_get(kbd_memo *m, const ctx *c, const spec *s, int mode, double *val)
{
    memo_entry *e = find(m, c, s, 0, 0);
    if (!e || (mode != 0 && e->ho_gen != m->gen))
        return 0;
    *val = mode == 0 ? e->rss : e->ho[mode - 1];
    return 1;
}

void kbd_memo_put(kbd_memo *m, const ctx *c, const spec *s, double rss, const double *ho)
{
    memo_entry *e = find(m, c, s, 0, 1);
    if (!e)
        return;
    e->rss = rss;
    if (ho) {
        memcpy(e->ho, ho, sizeof e->ho);
        e->ho_gen = m->gen;
    }
}

int kbd_memo_get_hum(kbd_memo *m, const ctx *c, const spec *cur, double *f0)
{
    memo_entry *e = find(m, c, cur, 1, 0);
    if (!e)
        return 0;
    *f0 = e->rss;
    return 1;
}

void kbd_memo_put_hum(kbd_memo *m, const ctx *c, const spec *cur, double f0)
{
    memo_entry *e = find(m, c, cur, 1, 1);
    if (e)
        e->rss = f0;
}
