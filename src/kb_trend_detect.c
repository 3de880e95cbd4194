/* kb_trend_detect.c — the change detector of kneebench-trend(1): a self-starting
 * two-sided CUSUM per coefficient on standardized block estimates, steps told from
 * drift by BIC at the end, and its Monte Carlo false-alarm rate (the model, the
 * choices and their reasons: kb_trend.h).
 *
 * State is O(1) per coefficient while the record streams: the sums of the current
 * segment (weights w = 1/s², estimates b relative to the series' first one so the
 * sums do not cancel, block indices relative to the segment's start), the same sums
 * as they were where each CUSUM side was last 0, and per alarm the sums of the segment
 * it closed. */
#include "kb_trend.h"

#include <gsl/gsl_randist.h>
#include <gsl/gsl_rng.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"

/* degrees of freedom of a series' κ² before its first test */
#define KB_TREND_WARM 10

typedef struct sums {
    double w, wb, wb2, wu, wu2, wub; /* u: block index - the segment's start */
    long n;
    long start;                       /* block index the u are relative to */
} sums;

/* The sums of s re-based to block index `start` (u -> u + s.start - start). */
static sums rebase(sums s, long start)
{
    double d = (double)(s.start - start);
    s.wu2 += 2 * d * s.wu + d * d * s.w;
    s.wub += d * s.wb;
    s.wu += d * s.w;
    s.start = start;
    return s;
}

static void sums_add(sums *s, long i, double b, double w)
{
    double u = (double)(i - s->start);
    s->w += w, s->wb += w * b, s->wb2 += w * b * b;
    s->wu += w * u, s->wu2 += w * u * u, s->wub += w * u * b;
    s->n++;
}

/* a - b, both over the same start */
static sums sums_sub(sums a, sums b)
{
    b = rebase(b, a.start);
    a.w -= b.w, a.wb -= b.wb, a.wb2 -= b.wb2, a.wu -= b.wu, a.wu2 -= b.wu2, a.wub -= b.wub;
    a.n -= b.n;
    return a;
}

static double sums_mean(const sums *s) { return s->w > 0 ? s->wb / s->w : NAN; }
static double sums_chi2(const sums *s) { return s->w > 0 ? fmax(0.0, s->wb2 - s->wb * s->wb / s->w) : 0.0; }

/* the last blocks of a series, kept so that a drift's start can be placed better than
 * where the CUSUM last left 0 (a slow drift leaves it several blocks late) */
#define KB_TREND_RING 64
typedef struct ring {
    long i[KB_TREND_RING], c[KB_TREND_RING]; /* block index, its first cycle */
    double b[KB_TREND_RING], w[KB_TREND_RING];
    int n, pos; /* entries, next slot */
} ring;

static void ring_add(ring *r, long i, long c, double b, double w)
{
    r->i[r->pos] = i, r->c[r->pos] = c, r->b[r->pos] = b, r->w[r->pos] = w;
    r->pos = (r->pos + 1) % KB_TREND_RING;
    if (r->n < KB_TREND_RING)
        r->n++;
}

typedef struct alarm {
    int series, dir;     /* dir +1: up, -1: down */
    long block, cycle, detected_cycle;
    sums before;         /* the segment it closed: its start to the change point */
    ring last;           /* the series' last blocks when it was raised */
} alarm;

typedef struct series {
    int started;
    double ref;          /* first estimate: b is stored relative to it */
    sums cur;
    double Sp, Sn;
    sums snap_p, snap_n; /* cur where S+ (S-) was last 0 */
    long cp_p, cp_n, cpc_p, cpc_n; /* block and first cycle after it */
    long last_block, last_cycle;
    double chi2_closed;  /* its closed segments' scatter, pooled */
    long dof_closed;
    ring last;
} series;

struct kb_trend_detector {
    int ns, every;
    double h, k;
    long blocks_seen;
    series *s;
    alarm *a;
    size_t na, cap;
};

double kb_trend_cusum_h(double arl_blocks, double k)
{
    double lo = 0, hi = 200, arl1 = 2 * arl_blocks;
    for (int it = 0; it < 200; it++) {
        double h = 0.5 * (lo + hi), b = h + 1.166, x = 2 * k * b;
        double arl = (exp(x) - x - 1) / (2 * k * k);
        if (arl < arl1)
            lo = h;
        else
            hi = h;
    }
    return 0.5 * (lo + hi);
}

int kb_trend_detector_new(int nseries, int every, double false_alarms, double k, kb_trend_detector **out)
{
    kb_trend_detector *d;
    *out = NULL;
    if (nseries < 1 || nseries > KB_TREND_MAX_COEF || every < 1 || !(false_alarms > 0) || !(k > 0))
        return kb_error(KB_EINVAL, "trend detector: %d series, %d cycles per block, %g false alarms, k %g",
                        nseries, every, false_alarms, k);
    if (!(d = calloc(1, sizeof *d)) || !(d->s = calloc((size_t)nseries, sizeof *d->s))) {
        free(d);
        return kb_error(KB_ENOMEM, "trend detector: out of memory");
    }
    d->ns = nseries, d->every = every, d->k = k;
    d->h = kb_trend_cusum_h((double)nseries * 1e6 / ((double)every * false_alarms), k);
    *out = d;
    return KB_OK;
}

void kb_trend_detector_free(kb_trend_detector *d)
{
    if (!d)
        return;
    free(d->s);
    free(d->a);
    free(d);
}

double kb_trend_detector_h(const kb_trend_detector *d) { return d->h; }
long kb_trend_detector_alarms(const kb_trend_detector *d) { return (long)d->na; }

/* κ² of series j: its blocks' scatter about their segment means in units of their
 * standard errors, pooled over its segments so far; never below 1 (a detector made
 * more sensitive by a lucky stretch would raise false alarms). Per coefficient: the
 * standard errors assume white residuals, and the block-to-block scatter of some
 * coefficients of the emulated records is up to 3.4 times theirs (stance_flexion k),
 * of others 0.8 times. */
static double kappa2(const kb_trend_detector *d, int j)
{
    const series *s = &d->s[j];
    double chi2 = s->chi2_closed + (s->cur.n > 1 ? sums_chi2(&s->cur) : 0);
    long dof = s->dof_closed + (s->cur.n > 1 ? s->cur.n - 1 : 0);
    return dof > 0 ? fmax(1.0, chi2 / (double)dof) : 1.0;
}

/* degrees of freedom of series j's κ² */
static long kappa_dof(const series *s) { return s->dof_closed + (s->cur.n > 1 ? s->cur.n - 1 : 0); }

int kb_trend_detector_level(const kb_trend_detector *d, int j, double *m, double *V, double *k2)
{
    const series *s;
    *m = *V = NAN, *k2 = 1.0;
    if (j < 0 || j >= d->ns || !d->s[j].started || d->s[j].cur.n == 0)
        return 0;
    s = &d->s[j];
    *m = s->ref + sums_mean(&s->cur), *V = 1.0 / s->cur.w, *k2 = kappa2(d, j);
    return kappa_dof(s) >= KB_TREND_WARM;
}

/* The change point of an alarm: the CUSUM's (where its sum last left 0) moved later,
 * to the block after which one step fits the current segment best (least chi2 of its
 * two parts: the step's maximum-likelihood place), among the blocks the ring holds.
 * Noise can lift the sum off 0 some blocks ahead of a step, and those blocks would
 * then be a segment of their own, the step reported as two (test_trend.c
 * test_step_seeds: 1 seed in 190; CI, trend_report.sh: a step at cycle 743 with change
 * points at 680 and 750). Never earlier: a drift leaves the CUSUM's late already, and
 * its start is placed by the hinge, searching back from here (hinge_best). */
static void refine_change_point(const series *s, sums *before, long *cp, long *cpc)
{
    const ring *r = &s->last;
    int oldest = (r->pos - r->n + KB_TREND_RING) % KB_TREND_RING;
    if (r->n < 2 || r->i[oldest] > *cp)
        return; /* blocks between the change point and the ring's first are gone */
    sums b = *before, after = sums_sub(s->cur, b);
    double best = sums_chi2(&b) + sums_chi2(&after);
    for (int q = 0; q < r->n - 1; q++) {
        int e = (oldest + q) % KB_TREND_RING, next = (e + 1) % KB_TREND_RING;
        if (r->i[e] < *cp)
            continue;
        sums_add(&b, r->i[e], r->b[e], r->w[e]);
        after = sums_sub(s->cur, b);
        double chi = sums_chi2(&b) + sums_chi2(&after);
        if (chi < best)
            best = chi, *before = b, *cp = r->i[next], *cpc = r->c[next];
    }
}

/* An alarm on side dir of series j at block i: the segment up to the change point is
 * closed, the detector restarts with the blocks since as its new segment. */
static int raise_alarm(kb_trend_detector *d, int j, int dir, long last_cycle)
{
    series *s = &d->s[j];
    sums before = dir > 0 ? s->snap_p : s->snap_n;
    long cp = dir > 0 ? s->cp_p : s->cp_n, cpc = dir > 0 ? s->cpc_p : s->cpc_n;
    refine_change_point(s, &before, &cp, &cpc);
    if (d->na == d->cap) {
        size_t nc = d->cap ? 2 * d->cap : 16;
        alarm *na = realloc(d->a, nc * sizeof *na);
        if (!na)
            return KB_ENOMEM;
        d->a = na, d->cap = nc;
    }
    d->a[d->na] = (alarm){j, dir, cp, cpc, last_cycle, before, s->last};
    d->na++;
    s->chi2_closed += sums_chi2(&before);
    s->dof_closed += before.n > 1 ? before.n - 1 : 0;
    s->cur = rebase(sums_sub(s->cur, before), cp);
    s->Sp = s->Sn = 0;
    s->snap_p = s->snap_n = s->cur;
    s->cp_p = s->cp_n = -1;
    return KB_OK;
}

void kb_trend_detector_push1(kb_trend_detector *d, int j, long block, long first_cycle, long last_cycle, double est,
                             double se)
{
    series *s;
    double w, b;
    if (j < 0 || j >= d->ns || !isfinite(est) || !(se > 0) || !isfinite(se))
        return;
    s = &d->s[j];
    if (!s->started) {
        s->started = 1, s->ref = est;
        s->cur.start = block;
        s->snap_p = s->snap_n = s->cur;
        s->cp_p = s->cp_n = -1;
    }
    b = est - s->ref, w = 1.0 / (se * se);
    if (s->cur.n > 0 && kappa_dof(s) >= KB_TREND_WARM) {
        double k2 = kappa2(d, j), m = sums_mean(&s->cur), z = (b - m) / sqrt(k2 * (se * se + 1.0 / s->cur.w));
        int was_p = s->Sp == 0, was_n = s->Sn == 0;
        s->Sp = fmax(0.0, s->Sp + z - d->k);
        s->Sn = fmax(0.0, s->Sn - z - d->k);
        /* the first block with the sum above 0 after a 0: the change point candidate */
        if (was_p && s->Sp > 0)
            s->snap_p = s->cur, s->cp_p = block, s->cpc_p = first_cycle;
        if (was_n && s->Sn > 0)
            s->snap_n = s->cur, s->cp_n = block, s->cpc_n = first_cycle;
    }
    sums_add(&s->cur, block, b, w);
    ring_add(&s->last, block, first_cycle, b, w);
    if (s->Sp == 0)
        s->snap_p = s->cur;
    if (s->Sn == 0)
        s->snap_n = s->cur;
    s->last_block = block, s->last_cycle = last_cycle;
    if (s->Sp > d->h)
        raise_alarm(d, j, +1, last_cycle);
    else if (s->Sn > d->h)
        raise_alarm(d, j, -1, last_cycle);
}

long kb_trend_detector_push(kb_trend_detector *d, const kb_trend_block *b)
{
    if (!b->ok)
        return (long)d->na;
    for (int j = 0; j < d->ns; j++)
        kb_trend_detector_push1(d, j, b->index, b->first_cycle, b->last_cycle, b->coef[j], b->se[j]);
    d->blocks_seen++;
    return (long)d->na;
}

/* ------------------------------------------------------------------ steps or drift */

/* The hinge fit: level a on `level` (u = 0), then a + beta (i - tau) over the
 * segments seg[0..n-1] (each after tau); its chi2, a, beta and their covariance. */
static double hinge(const sums *level, const sums *seg, int n, long tau, double *a, double *beta, double cov[3])
{
    double S0 = level->w, S1 = 0, S2 = 0, Y = level->wb, UY = 0, YY = level->wb2;
    for (int q = 0; q < n; q++) {
        sums s = rebase(seg[q], tau);
        S0 += s.w, Y += s.wb, YY += s.wb2;
        S1 += s.wu, S2 += s.wu2, UY += s.wub;
    }
    double det = S0 * S2 - S1 * S1;
    if (!(det > 0))
        return INFINITY;
    *a = (S2 * Y - S1 * UY) / det;
    *beta = (S0 * UY - S1 * Y) / det;
    cov[0] = S2 / det, cov[1] = -S1 / det, cov[2] = S0 / det;
    return fmax(0.0, YY - 2 * (*a * Y + *beta * UY) + *a * *a * S0 + 2 * *a * *beta * S1 + *beta * *beta * S2);
}

/* The hinge over seg[0..m] with its knee moved back from the CUSUM's change point
 * (seg[1].start) into seg[0], block by block as far as the first alarm's ring reaches,
 * to where the chi2 is least (the drift's start by profile likelihood). */
static double hinge_best(const sums *seg, int m, const ring *rg, long *tau, double *a, double *beta, double cov[3])
{
    long tau0 = seg[1].start;
    double best = hinge(&seg[0], seg + 1, m, tau0, a, beta, cov);
    *tau = tau0;
    sums moved = {0, 0, 0, 0, 0, 0, 0, tau0}; /* blocks [t, tau0) of seg[0], u from t */
    for (long t = tau0 - 1; t > seg[0].start; t--) {
        int k = -1;
        for (int e = 0; e < rg->n; e++)
            if (rg->i[e] == t)
                k = e;
        if (k < 0)
            break;
        moved = rebase(moved, t);
        sums_add(&moved, t, rg->b[k], rg->w[k]);
        sums one = {0, 0, 0, 0, 0, 0, 0, seg[0].start};
        sums_add(&one, t, rg->b[k], rg->w[k]);
        sums level = sums_sub(seg[0], moved.n ? rebase(moved, seg[0].start) : one);
        sums parts[KB_TREND_RING + 1];
        int np = 0;
        parts[np++] = moved;
        for (int q = 1; q <= m && np < KB_TREND_RING + 1; q++)
            parts[np++] = seg[q];
        double a2, b2, c2[3], chi = hinge(&level, parts, np, t, &a2, &b2, c2);
        if (chi < best)
            best = chi, *tau = t, *a = a2, *beta = b2, memcpy(cov, c2, sizeof c2);
    }
    return best;
}

/* Changes c[0..m-1] of one series, in the same direction, with the segments seg[0..m]
 * around them: one drift when the hinge's BIC is no worse than the steps'. */
static int is_drift(const sums *seg, int m, const ring *rg, double k2, long *tau, double *a, double *beta,
                    double cov[3])
{
    double chi_steps = 0, nb = 0;
    for (int q = 0; q <= m; q++)
        chi_steps += sums_chi2(&seg[q]), nb += (double)seg[q].n;
    double chi_h = hinge_best(seg, m, rg, tau, a, beta, cov);
    double bic_steps = chi_steps / k2 + (2.0 * m + 1) * log(nb), bic_h = chi_h / k2 + 3.0 * log(nb);
    return bic_h <= bic_steps;
}

static kb_trend_change step_change(const kb_trend_detector *d, const alarm *al, const sums *bef, const sums *aft,
                                   double k2, double ref)
{
    kb_trend_change c;
    memset(&c, 0, sizeof c);
    c.series = al->series, c.kind = KB_TREND_STEP, c.block = al->block, c.cycle = al->cycle;
    c.detected_cycle = al->detected_cycle;
    c.before = ref + sums_mean(bef), c.se_before = sqrt(k2 / bef->w);
    c.after = ref + sums_mean(aft), c.se_after = sqrt(k2 / aft->w);
    c.end_cycle = al->cycle;
    (void)d;
    return c;
}

/* The changes of series j: alarms a[0..m-1] (its, in order), segments around them. */
static int classify_series(kb_trend_detector *d, int j, const alarm *a, int m, kb_trend_change *out, size_t *no)
{
    const series *s = &d->s[j];
    double k2 = kappa2(d, j);
    sums *seg = malloc(sizeof(sums) * (size_t)(m + 1));
    if (!seg)
        return kb_error(KB_ENOMEM, "trend detector: out of memory");
    for (int q = 0; q < m; q++)
        seg[q] = a[q].before;
    seg[m] = s->cur;
    for (int q = 0; q < m;) {
        int r = q + 1; /* a[q..r-1]: one direction */
        while (r < m && a[r].dir == a[q].dir)
            r++;
        double al = 0, be = 0, cov[3] = {0, 0, 0};
        long tau = a[q].block;
        if (is_drift(seg + q, r - q, &a[q].last, k2, &tau, &al, &be, cov)) {
            kb_trend_change c = step_change(d, &a[q], &seg[q], &seg[q + 1], k2, s->ref);
            c.kind = KB_TREND_DRIFT;
            c.cycle = a[q].cycle - (a[q].block - tau) * d->every, c.block = tau;
            c.before = s->ref + al, c.se_before = sqrt(k2 * cov[0]);
            c.slope = be / d->every, c.se_slope = sqrt(k2 * cov[2]) / d->every;
            double span = (double)(r < m ? a[r].block - 1 - tau : s->last_block - tau);
            c.after = c.before + be * span;
            c.se_after = sqrt(k2 * (cov[0] + 2 * span * cov[1] + span * span * cov[2]));
            c.end_cycle = r < m ? a[r].cycle - 1 : s->last_cycle;
            out[(*no)++] = c;
        } else
            for (int t = q; t < r; t++) {
                /* a step inside a block shows as two: into the block it straddles and out
                 * of it, the segment between that one block (its change point placed by
                 * refine_change_point; the CUSUM's own came up to 7 blocks early, CI's
                 * trend_report.sh, a step at 743 with change points at 680 and 750):
                 * one step, its cycle from that block's share of the new level. Two
                 * real steps in one direction one block apart are one change at this
                 * detector's resolution. */
                enum { MERGE = 1 };
                int u = t;
                while (u + 1 < r && seg[u + 1].n <= MERGE)
                    u++;
                kb_trend_change c = step_change(d, &a[t], &seg[t], &seg[u + 1], k2, s->ref);
                if (u > t) {
                    sums mid = seg[t + 1];
                    for (int v = t + 2; v <= u; v++)
                        mid.w += seg[v].w, mid.wb += seg[v].wb, mid.n += seg[v].n;
                    double frac = (sums_mean(&mid) + s->ref - c.before) / (c.after - c.before);
                    frac = isfinite(frac) ? fmin(1.0, fmax(0.0, frac)) : 0.5;
                    c.cycle = a[t].cycle + lround((1.0 - frac) * (double)(mid.n * d->every));
                    c.detected_cycle = a[u].detected_cycle;
                }
                out[(*no)++] = c;
                t = u;
            }
        q = r;
    }
    free(seg);
    return KB_OK;
}

int kb_trend_detector_finish(kb_trend_detector *d, kb_trend_change **out, size_t *n)
{
    kb_trend_change *c = NULL;
    alarm *mine = NULL;
    int rc = KB_OK;
    *out = NULL, *n = 0;
    if (d->na == 0)
        return KB_OK;
    if (!(c = calloc(d->na, sizeof *c)) || !(mine = calloc(d->na, sizeof *mine))) {
        free(c);
        return kb_error(KB_ENOMEM, "trend detector: out of memory");
    }
    for (int j = 0; j < d->ns && rc == KB_OK; j++) {
        int m = 0;
        for (size_t q = 0; q < d->na; q++)
            if (d->a[q].series == j)
                mine[m++] = d->a[q];
        if (m)
            rc = classify_series(d, j, mine, m, c, n);
    }
    free(mine);
    if (rc) {
        free(c);
        *n = 0;
        return rc;
    }
    *out = c;
    return KB_OK;
}

/* ------------------------------------------------------------------ Monte Carlo */

int kb_trend_false_alarm_mc(const double *se, size_t nse, size_t nblocks, int nseries, int every,
                            double false_alarms, double k, unsigned long seed, size_t reps, double *rate,
                            double *cycles)
{
    gsl_rng *g = gsl_rng_alloc(gsl_rng_mt19937);
    long alarms = 0;
    int rc = KB_OK;
    if (!g)
        return kb_error(KB_ENOMEM, "trend Monte Carlo: out of memory");
    if (!se || nse == 0 || nblocks == 0 || reps == 0) {
        gsl_rng_free(g);
        return kb_error(KB_EINVAL, "trend Monte Carlo: no standard errors, blocks or repetitions");
    }
    gsl_rng_set(g, seed);
    for (size_t r = 0; r < reps && rc == KB_OK; r++) {
        kb_trend_detector *d = NULL;
        if ((rc = kb_trend_detector_new(nseries, every, false_alarms, k, &d)))
            break;
        for (size_t i = 0; i < nblocks; i++) {
            kb_trend_block b;
            memset(&b, 0, sizeof b);
            b.ok = 1, b.index = (long)i, b.first_cycle = (long)i * every, b.last_cycle = b.first_cycle + every - 1;
            for (int j = 0; j < nseries; j++) {
                b.se[j] = se[(i * (size_t)nseries + (size_t)j) % nse];
                b.coef[j] = gsl_ran_gaussian_ziggurat(g, b.se[j]);
            }
            kb_trend_detector_push(d, &b);
        }
        alarms += kb_trend_detector_alarms(d);
        kb_trend_detector_free(d);
    }
    gsl_rng_free(g);
    *cycles = (double)reps * (double)nblocks * every;
    *rate = (double)alarms / *cycles * 1e6;
    return rc;
}
