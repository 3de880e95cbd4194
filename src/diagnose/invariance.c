/* invariance.c — is a candidate's parameter a constant of the specimen?
 *
 * A physical constant (a mass, a yield force, a pre-yield length) does not change
 * with the test's frequency or amplitude; a stand-in for missing structure does. The
 * candidate's parameter is estimated on each fit run alone (the base refitted with
 * it; theta searched again when theta is the parameter compared) and the estimates
 * compared: kneebench-diagnose(1), INVARIANCE.
 */
#include <math.h>
#include <string.h>

#include "internal.h"
#include "kb_error.h"

/* One run's estimate of parameter k of the candidate (the last effect of s). */
static int run_estimate(ctx *c, spec *s, int k, int search, double *value, double *se)
{
    cand_eval ce;
    kb_diag_effect e;
    int rc;
    memset(&ce, 0, sizeof ce);
    memset(&e, 0, sizeof e);
    ce.a = s->a[s->n - 1];
    ce.curv = NAN;
    /* within a factor 3 of the joint value (a per-run theta further out is a spread
     * the test refuses anyway; the grid over the whole range costs twice) */
    const effect_ops *op = kbd_effect(ce.a.e);
    search_win win = kbd_search_around(op, ce.a.theta, 3);
    if (search && (rc = kbd_search(c, s, 0, win.hi > win.lo ? &win : NULL, &ce.a.theta, &ce.rss_fit, &ce.curv,
                                   NULL)))
        return rc;
    s->a[s->n - 1].theta = ce.a.theta;
    if ((rc = kbd_fit_spec(c, s, &ce.fr)))
        return rc;
    ce.col0 = kbd_spec_kz(c, s) - kbd_ncols(c, ce.a.e);
    ce.ncol = kbd_ncols(c, ce.a.e);
    size_t n = 0;
    for (size_t i = 0; i < c->runs[c->only_run].nw; i++)
        n += c->runs[c->only_run].sel[i];
    e.effect = ce.a.e;
    kbd_effect_params(c, &ce, ce.fr.rss / (double)(n > 1 ? n - 1 : 1), 1.0, &e);
    *value = e.param[k].value;
    *se = e.param[k].se;
    return KB_OK;
}

int kbd_invariance(ctx *c, const spec *base, const cand_eval *ce, const kb_diag_effect *joint, int k,
                   kbd_spread *sp)
{
    const effect_ops *op = kbd_effect(ce->a.e);
    int search = op->search && op->theta_name && !strcmp(joint->param[k].name, op->theta_name);
    spec s = *base;
    int rc = KB_OK;
    double sum = 0, sum2 = 0, se2 = 0;
    memset(sp, 0, sizeof *sp);
    s.a[s.n++] = ce->a;
    for (size_t r = 0; r < c->nruns && !rc; r++) {
        double v, se;
        if (c->runs[r].role != ROLE_FIT)
            continue;
        c->only_run = (long)r;
        c->cache_valid = 0;
        s.a[s.n - 1].theta = ce->a.theta;
        rc = run_estimate(c, &s, k, search, &v, &se);
        if (rc || !isfinite(v))
            continue;
        if (sp->n < KB_DIAG_MAX_RUNS_SHOWN)
            sp->value[sp->n] = v;
        sp->n++;
        sum += v, sum2 += v * v;
        se2 += isfinite(se) ? se * se : 0;
        sp->sign_flips += (v > 0) != (joint->param[k].value > 0);
    }
    c->only_run = -1;
    c->cache_valid = 0;
    if (rc || sp->n < 2)
        return rc;
    sp->mean = sum / sp->n;
    sp->sd = sqrt(fmax(0, (sum2 - sum * sum / sp->n) / (sp->n - 1)));
    sp->se_rms = sqrt(se2 / sp->n);
    return KB_OK;
}
