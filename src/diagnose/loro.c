/* loro.c — does a cause named with one held-out test show whichever test is held out?
 * (kneebench-diagnose(1), ANSWERS; issue 21, "the same named set for every held-out
 * test").
 *
 * A single split (--validate TEST) selects its causes on one test. A cause of the
 * specimen is there in every test; a cause that only that one test wants (a friction
 * asymmetry the other tests do not show, a level one test's amplitude happens to
 * reach) is the split's, not the specimen's, and one split cannot see it. So, after
 * the selection, the model is held fixed (its effects: no selection again) and every
 * test is left out in turn: the held-out one (fitted on the fit runs, as the selection
 * did) and each fit run (its samples out of the fit, fitted on the others); with fewer
 * than three runs, each run's thirds are the tests. The linear coefficients are
 * refitted (the FWL machinery of fit.c) for the two models the selection compared for
 * each cause: the causes entered before it, without and with it (a refinement also
 * against neither it nor what it refines: asymmetric friction claims a Coulomb level
 * too), each with its searched thetas found again for that model, once on the whole fit
 * set and again with the test out of the fit (a model without the cause keeps no theta
 * chosen beside it, and no theta knows the test it is judged on). The cause's gain
 * on the test left out is measured, its significance by the block bootstrap of
 * bootstrap.c over that test's blocks. It shows on a test when it passes there what the
 * selection asks on its held-out test (one_test), and is named when it shows on every
 * test left out (LORO_SHARE: the folds' rule, every fold selecting it, so that one
 * split and the folds answer alike); otherwise it is undecided, its why naming the
 * tests it shows on (or not on).
 *
 * Cost: per test and cause, one theta search per searched effect of the two models and
 * four linear refits (eight for a refinement), twice when the first estimate shows it
 * (the second estimate): a whole single-split diagnosis of the MR damper (ten tests, one
 * to three causes) takes 0.8 to 4.4 s of CPU (1.35 to 1.4 s with the thetas searched
 * once, on the whole fit set, and no second estimate).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"
#include "kb_error.h"

/* A test: run r's selected samples [a, b) of its window (a whole run, or a piece of a
 * run when there are fewer than three). */
typedef struct ltest {
    size_t r, a, b;
} ltest;

/* Per block of length block_s over test T's samples (selected in keep): the squared
 * errors e_new (as kbd_predict left them) into ss[] (nb of them; returns nb). */
static int block_sums(const drun *d, const ltest *T, const unsigned char *keep, double block_s, double *ss,
                      int nmax)
{
    int nb = 0;
    double t0 = NAN;
    memset(ss, 0, sizeof(double) * (size_t)nmax);
    for (size_t i = T->a; i < T->b; i++) {
        if (!keep[i])
            continue;
        double t = d->r->time[d->w0 + i];
        if (!isfinite(t0))
            t0 = t;
        int b = (int)((t - t0) / block_s);
        b = b < nmax - 1 ? b : nmax - 1;
        ss[b] += d->e_new[i] * d->e_new[i];
        nb = b + 1 > nb ? b + 1 : nb;
    }
    return nb;
}

/* Model m fitted without test T (its samples out of the fit), predicted on every run:
 * T's block sums into ss. */
static int left_out_sums(ctx *c, const spec *m, const ltest *T, const unsigned char *keep, double *ss,
                         int nmax, int *nb)
{
    fitres fr;
    int rc = kbd_fit_spec(c, m, &fr);
    if (!rc)
        rc = kbd_predict(c, m, &fr, 0);
    if (!rc)
        *nb = block_sums(&c->runs[T->r], T, keep, c->block_s > 0 ? c->block_s : 1.0, ss, nmax);
    return rc;
}

/* The models cause e is judged between, as the selection judged it: the model's
 * effects entered before it (prefix: the spec's order is the order of entry), without
 * it and with it. A refinement (asymmetric friction) is judged twice: against what it
 * refines in its place (same theta) and against neither (whole): it claims both. */
static void nested(const spec *model, kb_effect e, int whole, spec *lo, spec *hi)
{
    memset(lo, 0, sizeof *lo);
    for (int i = 0; i < model->n && model->a[i].e != e; i++)
        lo->a[lo->n++] = model->a[i];
    *hi = *lo;
    for (int i = 0; i < model->n; i++)
        if (model->a[i].e == e) {
            hi->a[hi->n++] = model->a[i];
            if (kbd_refined(e) >= 0 && !whole && !kbd_spec_has(lo, (kb_effect)kbd_refined(e)))
                lo->a[lo->n++] = (act){(kb_effect)kbd_refined(e), model->a[i].theta};
        }
}

/* The searched thetas of s found again for s itself (each in turn, the others in
 * place; fit-set RSS, kbd_search_follow), once, before any test is left out: a model
 * without a cause keeps thetas chosen with it in (a Dahl rho chosen beside a Coulomb
 * level), which handicaps it and credits the cause with what its own thetas would do. */
static int retune(ctx *c, spec *s) { return kbd_retune(c, s, s->n, FAM_NONE); }

/* The same with a test out of the fit: the memo's fit-set values (memo.c) are of the
 * whole fit set, so it is off meanwhile. */
static int retune_without(ctx *c, spec *s)
{
    kbd_memo *memo = c->memo;
    c->memo = NULL;
    int rc = retune(c, s);
    c->memo = memo;
    return rc;
}

/* The share of the tests left out on which a named cause must show (see the opening
 * block) */
#ifndef LORO_SHARE
#define LORO_SHARE 1.0
#endif

typedef struct loro_st {
    int ncause, ntest;
    kb_effect cause[KB_EFFECT_COUNT];
    int shows[KB_EFFECT_COUNT], tested[KB_EFFECT_COUNT];
    spec lo[KB_EFFECT_COUNT][2], hi[KB_EFFECT_COUNT][2]; /* nested(), retuned */
    char with[KB_EFFECT_COUNT][200], without_[KB_EFFECT_COUNT][200];
} loro_st;

static void add_name(char *buf, size_t len, const char *id)
{
    size_t u = strlen(buf);
    if (u + strlen(id) + 2 < len)
        snprintf(buf + u, len - u, "%s%s", u ? " " : "", id);
}

/* The gain of model hi over model lo on test T (left out of the fit), both with their
 * thetas found again without T (memo off: its fit-set values are of the whole fit set),
 * with velocity estimate alt (1: the stability test's second one). cur, nw: the two
 * models' block sums (nmax each). */
typedef struct tgain {
    double gain, p, lo, hi;
} tgain;

static int test_gain(ctx *c, const ltest *T, const unsigned char *keep, spec shi, spec slo, int alt, double *cur,
                     double *nw, int nmax, tgain *g)
{
    int nb0 = 0, nb1 = 0, rc;
    c->alt = alt;
    c->cache_valid = 0;
    c->cur_ok = 0;
    if (!(rc = retune_without(c, &shi)) && !(rc = retune_without(c, &slo)) &&
        !(rc = left_out_sums(c, &shi, T, keep, nw, nmax, &nb1)) &&
        !(rc = left_out_sums(c, &slo, T, keep, cur, nmax, &nb0)))
        kbd_block_bootstrap(c->rng, c->opt->seed, c->opt->n_boot > 0 ? c->opt->n_boot : 2000,
                            nb0 > nb1 ? nb0 : nb1, cur, nw, &g->gain, &g->p, &g->lo, &g->hi);
    c->alt = 0;
    c->cache_valid = 0;
    c->cur_ok = 0;
    return rc;
}

/* Test T left out: each cause's gain there (nested(): against the model before it and,
 * for a refinement, without what it refines too), its models' thetas found again
 * without T (found with it in the fit, they knew the test they are judged on). It shows
 * on T when it passes there what the selection asks of a cause on its held-out test:
 * each gain at least the minimum gain and significant at alpha (one test: the level of
 * the selection's families is spent there; here the question is whether this test
 * shows it too), and, with the stability test on, the gain with the second velocity
 * estimate at least half the minimum gain and significant (the stability test's gain
 * rule, select.c): a Coulomb level beside the MR damper's Dahl hysteresis gained 4 %
 * on v0_e1_1 left out of the e9 and e10 splits, and nothing with the second estimate,
 * as the selection with v0_e1_1 held out found. */
static int one_test(ctx *c, const ltest *T, const unsigned char *keep, loro_st *st,
                    double *ss)
{
    int nmax = 4096, rc = KB_OK;
    double *cur = ss, *nw = ss + nmax;
    char id[KB_RUN_ID_MAX + 16];
    snprintf(id, sizeof id, "%s", c->runs[T->r].r->info.id);
    if (T->a > 0 || T->b < c->runs[T->r].nw)
        snprintf(id + strlen(id), sizeof id - strlen(id), "@%.0fs",
                 c->runs[T->r].r->time[c->runs[T->r].w0 + T->a]);
    for (int k = 0; k < st->ncause && !rc; k++) {
        int shows = 1;
        for (int whole = 0; whole < 1 + (kbd_refined(st->cause[k]) >= 0) && !rc && shows; whole++) {
            tgain g1, g2 = {0};
            if ((rc = test_gain(c, T, keep, st->hi[k][whole], st->lo[k][whole], 0, cur, nw, nmax, &g1)))
                break;
            int first = g1.gain >= c->opt->min_gain && g1.p <= c->opt->alpha;
            int second = !first || !c->opt->check_stability;
            if (!second && !(rc = test_gain(c, T, keep, st->hi[k][whole], st->lo[k][whole], 1, cur, nw, nmax, &g2)))
                second = g2.gain >= 0.5 * c->opt->min_gain && g2.p <= c->opt->alpha;
            shows = first && second;
            char alt[64] = "";
            if (first && c->opt->check_stability)
                snprintf(alt, sizeof alt, "; second estimate %.2f %%, p %.4f", 100 * g2.gain, g2.p);
            kbd_progress(c, "  %s%s with %s left out: gain %.2f %% (95 %% %.2f .. %.2f), p %.4f%s",
                         kb_effect_name(st->cause[k]), whole ? " (against neither)" : "", id, 100 * g1.gain,
                         100 * g1.lo, 100 * g1.hi, g1.p, alt);
        }
        st->tested[k]++;
        st->shows[k] += shows;
        add_name(shows ? st->with[k] : st->without_[k], sizeof st->with[k], id);
    }
    return rc;
}

/* The tests: every fit or held-out run of a fitted dial setting, each cut in
 * LORO_PIECES pieces of equal count of selected samples when there are fewer than three
 * runs (one long record: its pieces are its tests). */
#define LORO_PIECES 3
static size_t make_tests(const ctx *c, ltest *t, size_t cap)
{
    size_t n = 0, nrun = 0;
    for (size_t r = 0; r < c->nruns; r++)
        nrun += c->runs[r].role == ROLE_FIT || c->runs[r].role == ROLE_HELDOUT;
    int pieces = nrun < 3 ? LORO_PIECES : 1;
    for (size_t r = 0; r < c->nruns; r++) {
        const drun *d = &c->runs[r];
        size_t ns = 0, k = 0, a = 0;
        int alone = d->role == ROLE_FIT;
        for (size_t q = 0; q < c->nruns && alone; q++)
            alone = !(q != r && c->runs[q].role == ROLE_FIT && c->runs[q].group == d->group);
        /* (a fit run alone in its dial setting, whole, cannot leave the fit) */
        if ((d->role != ROLE_FIT && d->role != ROLE_HELDOUT) || (alone && pieces == 1))
            continue;
        for (size_t i = 0; i < d->nw; i++)
            ns += d->sel[i];
        for (size_t i = 0, seen = 0; i < d->nw && n < cap; i++) {
            seen += d->sel[i];
            if (i + 1 == d->nw || (k + 1 < (size_t)pieces && seen * (size_t)pieces >= (k + 1) * ns)) {
                t[n++] = (ltest){r, a, i + 1};
                a = i + 1, k++;
            }
        }
    }
    return n;
}

/* Named cause k moved to undecided: its why, its rivals (the model's other causes, and
 * what it refines: the model without it). */
static void undecided_of(const ctx *c, const loro_st *st, int k, const kb_diag_report *rep,
                         kb_diag_undecided *u)
{
    memset(u, 0, sizeof *u);
    u->effect = st->cause[k];
    u->time_corr = NAN;
    for (size_t i = 0; i < rep->ncauses; i++)
        if (rep->causes[i].effect != u->effect)
            u->rivals |= KB_EFFECT_BIT(rep->causes[i].effect);
    if (kbd_refined(u->effect) >= 0)
        u->rivals |= KB_EFFECT_BIT(kbd_refined(u->effect));
    int few = 2 * st->shows[k] < st->tested[k];
    snprintf(u->why, sizeof u->why,
             "its held-out gain (the model fixed, refitted without each test in turn) is significant in %d of %d "
             "tests, %s %s: named only when %s is held out; tests like those, or more of them, would decide",
             st->shows[k], st->tested[k], few ? "only on" : "not on", few ? st->with[k] : st->without_[k],
             c->opt->validate_run);
}

/* Undecided: tested on three or more tests and showing on fewer than LORO_SHARE of them. */
static int undecided_by(const loro_st *st, int k)
{
    return st->tested[k] >= 3 && st->shows[k] < LORO_SHARE * st->tested[k];
}

static int move_undecided(const ctx *c, const loro_st *st, kb_diag_report *rep)
{
    int nmove = 0;
    for (int k = 0; k < st->ncause; k++)
        nmove += undecided_by(st, k);
    if (!nmove)
        return KB_OK;
    kb_diag_undecided *nu = realloc(rep->undecided, sizeof *nu * (rep->nundecided + (size_t)nmove));
    if (!nu)
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    rep->undecided = nu;
    if (!rep->model_causes) { /* the model's causes, all of them, stay its own */
        rep->model_causes = malloc(sizeof *rep->model_causes * (rep->ncauses ? rep->ncauses : 1));
        if (!rep->model_causes)
            return kb_error(KB_ENOMEM, "diagnose: out of memory");
        memcpy(rep->model_causes, rep->causes, sizeof *rep->causes * rep->ncauses);
        rep->nmodel_causes = rep->ncauses;
    }
    for (int k = 0; k < st->ncause; k++)
        if (undecided_by(st, k))
            undecided_of(c, st, k, rep, &rep->undecided[rep->nundecided++]);
    size_t n = 0;
    for (size_t i = 0; i < rep->ncauses; i++) {
        int und = 0;
        for (size_t q = 0; q < rep->nundecided; q++)
            und |= rep->undecided[q].effect == rep->causes[i].effect;
        if (!und)
            rep->causes[n++] = rep->causes[i];
    }
    rep->ncauses = n;
    return KB_OK;
}

int kbd_loro_check(ctx *c, kb_diag_report *rep, const spec *model)
{
    loro_st st;
    size_t cap = c->nruns * LORO_PIECES, nt;
    ltest *t = malloc(sizeof *t * cap);
    double *ss = malloc(sizeof(double) * 2 * 4096);
    int rc = KB_OK;
    memset(&st, 0, sizeof st);
    if (!t || !ss) {
        free(t), free(ss);
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    }
    for (size_t i = 0; i < rep->ncauses; i++)
        if (kbd_spec_has(model, rep->causes[i].effect))
            st.cause[st.ncause++] = rep->causes[i].effect;
    for (int k = 0; k < st.ncause && !rc; k++)
        for (int whole = 0; whole < 1 + (kbd_refined(st.cause[k]) >= 0) && !rc; whole++) {
            nested(model, st.cause[k], whole, &st.lo[k][whole], &st.hi[k][whole]);
            /* (the model itself is as the selection left it) */
            if (!(rc = retune(c, &st.lo[k][whole])) && st.hi[k][whole].n < model->n)
                rc = retune(c, &st.hi[k][whole]);
        }
    nt = st.ncause && !rc ? make_tests(c, t, cap) : 0;
    for (size_t j = 0; j < nt && !rc; j++) {
        drun *d = &c->runs[t[j].r];
        unsigned char *keep = malloc(d->nw);
        if (!keep) {
            rc = kb_error(KB_ENOMEM, "diagnose: out of memory");
            break;
        }
        memcpy(keep, d->sel, d->nw);
        /* a fit run's test out of the fit (a held-out run's is not in it) */
        if (d->role == ROLE_FIT)
            memset(d->sel + t[j].a, 0, t[j].b - t[j].a);
        c->cache_valid = 0;
        c->cur_ok = 0;
        rc = one_test(c, &t[j], keep, &st, ss);
        memcpy(d->sel, keep, d->nw);
        free(keep);
    }
    c->cache_valid = 0;
    c->cur_ok = 0;
    free(t), free(ss);
    return rc ? rc : move_undecided(c, &st, rep);
}
