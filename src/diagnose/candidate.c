/* candidate.c — one candidate effect: fitted with the current model (its theta
 * searched), predicted on every run, its held-out gain measured against the current
 * model's errors (e_cur), and its parameters in SI. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "internal.h"
#include "kb_error.h"

/* Cross-fitting. A latch rate changes the force only through how far the latch sets
 * within the hyperextension dwell, which is the same in every cycle of one cadence:
 * on the fit cadence alone it is absorbed by the swing-flexion coefficients, only
 * other cadences show it. So tau is chosen on one half of the held-out runs and its
 * gain measured on the other half, both ways; the base is always fitted on the fit
 * set only. The model's own tau is then chosen on all held-out runs; its spread
 * between halves is the uncertainty. */
static int eval_crossfit(ctx *c, spec *s, cand_eval *ce)
{
    const effect_ops *ed = kbd_effect(ce->a.e);
    double th[2], rr, cv;
    int rc;
    for (int h = 0; h < 2; h++)
        if ((rc = kbd_search(c, s, 1 + h, NULL, &th[h], &rr, &cv, NULL)))
            return rc;
    double *keep = c->xfit_e;
    for (int h = 0; h < 2; h++) {
        fitres f2;
        s->a[s->n - 1].theta = th[1 - h];
        if ((rc = kbd_fit_spec(c, s, &f2)) || (rc = kbd_predict(c, s, &f2, 0)))
            return rc;
        size_t off = 0;
        for (size_t r = 0; r < c->nruns; r++) {
            drun *d = &c->runs[r];
            if (d->role == ROLE_HELDOUT && d->half == h)
                memcpy(keep + off, d->e_new, sizeof(double) * d->nw);
            off += d->nw;
        }
    }
    search_win win = {fmax(fmin(th[0], th[1]) / 1.5, ed->lo), fmin(fmax(th[0], th[1]) * 1.5, ed->hi)};
    if ((rc = kbd_search(c, s, 3, &win, &s->a[s->n - 1].theta, &rr, &ce->curv, NULL)))
        return rc;
    ce->curv = NAN;
    ce->xfit_se = fabs(th[0] - th[1]) / 2;
    ce->a.theta = s->a[s->n - 1].theta;
    if ((rc = kbd_fit_spec(c, s, &ce->fr)) || (rc = kbd_predict(c, s, &ce->fr, 0)))
        return rc;
    ce->rss_fit = ce->fr.rss;
    size_t off = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role == ROLE_HELDOUT)
            memcpy(d->e_new, keep + off, sizeof(double) * d->nw);
        off += d->nw;
    }
    ce->xfit = 1;
    return KB_OK;
}

/* theta on the fit set (when the effect has one), then the thetas of the model's
 * effects of its family found again beside it (kbd_retune), then the linear fit. The
 * current model's thetas were chosen for it (select.c refines them whenever a cause
 * joins); held fixed here, they handicap the candidate's model, and the comparison is
 * not of two fitted models: on the MR damper a Dahl rho chosen alone is nearly twice
 * the rho beside a Coulomb level, and with it fixed the level's held-out gain was nil
 * on two tests and 6-18 % on the other eight, so which test was held out decided
 * whether a friction level was selected. The family only: its members are forms of one
 * physics and trade with each other (a Dahl level with a Coulomb level, a force lag
 * with an inertia's lead); a theta of another physics hardly moves, and searching
 * every one for every candidate doubled diagnose's time on the demo campaign. */
static int eval_plain(ctx *c, spec *s, cand_eval *ce)
{
    int rc;
    if (kbd_effect(ce->a.e)->search &&
        (rc = kbd_search(c, s, 0, NULL, &s->a[s->n - 1].theta, &ce->rss_fit, &ce->curv, &ce->at_edge)))
        return rc;
    int fam = kbd_effect(ce->a.e)->family; /* (the switch constants: of none, no retune) */
    if (s->n > 1 && fam != FAM_NONE && (rc = kbd_retune(c, s, s->n - 1, fam)))
        return rc;
    ce->a.theta = s->a[s->n - 1].theta;
    if ((rc = kbd_fit_spec(c, s, &ce->fr)))
        return rc;
    ce->rss_fit = ce->fr.rss;
    return kbd_predict(c, s, &ce->fr, 0);
}

/* After a candidate's fit (g->beta are its base coefficients): every damping c_p that
 * is > 0 in the current model (c->beta_cur) stays > 0. An extension that needs a
 * negative damping (a pump) to fit stands in for something else. */
static int base_physical(const ctx *c)
{
    for (size_t gi = 0; gi < c->ngroups; gi++)
        for (int p = 0; p < c->np; p++) {
            int j = KB_COEF_PER_PHASE * p + KB_COEF_C;
            if (c->beta_cur[gi * c->nb + j] > 0 && !(c->g[gi].beta[j] > 0))
                return 0;
        }
    return 1;
}

int kbd_eval_candidate(ctx *c, const spec *model, kb_effect e, cand_eval *ce)
{
    spec s = *model;
    int rc;
    memset(ce, 0, sizeof *ce);
    ce->a.e = e;
    s.a[s.n].e = e;
    s.a[s.n].theta = 0;
    s.n++;
    ce->col0 = kbd_spec_kz(c, model);
    ce->ncol = kbd_ncols(c, e);
    rc = kbd_effect(e)->xfit && c->halves ? eval_crossfit(c, &s, ce) : eval_plain(c, &s, ce);
    if (rc)
        return rc;
    ce->base_ok = base_physical(c);
    ce->r2max = NAN;
    for (int j = 0; j < ce->ncol; j++)
        if (!(ce->r2max >= ce->fr.r2col[ce->col0 + j]))
            ce->r2max = ce->fr.r2col[ce->col0 + j];
    kbd_bootstrap(c, &ce->gain, &ce->p, &ce->lo, &ce->hi);
    ce->rmse_before = kbd_heldout_rmse(c, 0);
    ce->rmse_after = kbd_heldout_rmse(c, 1);
    ce->ok = 1;
    return KB_OK;
}

/* Parameters of an effect in SI from its fitted columns and inner parameter: the
 * coefficients' standard errors inflated for the residual's serial correlation,
 * theta's from the curvature of the fit RSS, sigma² (RSS'' / 2)^-1 (or the spread of
 * the cross-fitted halves). */
void kbd_effect_params(ctx *c, const cand_eval *ce, double sigma2_fit, double infl, kb_diag_effect *out)
{
    const effect_ops *op = kbd_effect(ce->a.e);
    double se[KZ_MAX];
    double th_se = ce->xfit ? ce->xfit_se : ce->curv > 0 ? sqrt(2 * sigma2_fit / ce->curv) * infl : NAN;
    for (int j = 0; j < ce->ncol; j++)
        se[j] = ce->fr.se[ce->col0 + j] * infl;
    out->nparam = 0;
    op->params(c, ce->fr.gamma + ce->col0, se, ce->ncol, ce->a.theta, th_se, out);
}

void kbd_fill_effect(ctx *c, const cand_eval *ce, int round, double sigma2, double infl, kb_diag_effect *o)
{
    memset(o, 0, sizeof *o);
    o->effect = ce->a.e;
    o->gain = ce->gain;
    o->gain_lo = ce->lo;
    o->gain_hi = ce->hi;
    o->p_value = ce->p;
    o->rmse_before = ce->rmse_before;
    o->rmse_after = ce->rmse_after;
    o->collinearity_r2 = ce->r2max;
    o->explained = c->ho_var > 0 ? (ce->rmse_before * ce->rmse_before - ce->rmse_after * ce->rmse_after) / c->ho_var
                                 : NAN;
    o->stability = NAN;
    o->round = round;
    kbd_effect_params(c, ce, sigma2, infl, o);
}
