/* select.c — greedy selection of causes on held-out data (SPEC §8.2).
 *
 * Each round every effect not yet in the model is fitted with it (candidate.c); those
 * the base could already produce are confounded; the others, in decreasing held-out
 * gain, face the named tests of kb_diag_test, each a boolean, in a fixed order; the
 * first to pass them all is the round's cause. The verdict of one that fails names
 * the first failed test, and its `failed` mask holds every test it failed.
 *
 * Honest answers (SPEC §8; kneebench-diagnose(1), ANSWERS): the round's cause joins the
 * model, but is named only when the evidence settles it. It is undecided when another
 * candidate that passes the same cheap tests has a held-out gain the cause does not
 * clearly exceed (a paired block bootstrap of the two gains' difference), and a drift
 * is undecided when the time it grows with is correlated with the direction or phase of
 * motion (then a force that differs between directions looks like a drift: a record cut
 * into cycles, each starting with the same stroke). The significance level of a
 * candidate is fixed (alpha over the fixed number of families of effects), not divided
 * by the number of candidates: an effect added to the vocabulary does not move the
 * level at which the others are judged.
 */
#include <gsl/gsl_sort.h>
#include <gsl/gsl_statistics_double.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"
#include "kb_error.h"

static const char *const test_names[KB_DIAG_TEST_COUNT] = {
    "gain", "significant", "resolved", "physical", "base_physical", "invariant", "stable"};
static const char *const test_verdicts[KB_DIAG_TEST_COUNT] = {
    "small_gain", "not_significant", "unresolved", "unphysical", "base_unphysical", "not_invariant", "unstable"};

const char *kb_diag_test_name(kb_diag_test t)
{
    return (unsigned)t < KB_DIAG_TEST_COUNT ? test_names[t] : "unknown";
}

const char *kb_diag_test_verdict(kb_diag_test t)
{
    return (unsigned)t < KB_DIAG_TEST_COUNT ? test_verdicts[t] : "unknown";
}

/* The families of effects (friction and pre-yield: coulomb, asymmetric, Stribeck,
 * hysteresis; the velocity law: quadratic damping, viscosity drift; dynamics: inertia,
 * force lag, latch; the spring: nonlinear stiffness; the signal chain: offset drift,
 * mains hum). A candidate is significant at alpha / KBD_FAMILIES whatever the number
 * of candidates: a family's members are alternatives, told apart by the paired test
 * (rivals), so a new member of a family leaves the others' level as it was (the count,
 * KBD_FAMILIES, is in internal.h: loro.c judges at the same level). */
/* |correlation| of time with the direction or a phase of motion above which a drift
 * cannot be told from a force that differs between them (a drift over N strokes of a
 * long record correlates about 1/N; a stroke per run, 0.87) */
#define KBD_DRIFT_CORR_MAX 0.3

/* One round's candidates and the numbers their tests share. */
typedef struct round_st {
    int round, nce, neligible;
    double sigma2, infl, rss_cur, level;
    cand_eval ce[KB_EFFECT_COUNT];
    kb_diag_effect eff[KB_EFFECT_COUNT];
    double *bs_cur, *bs_new; /* per bootstrap block: the current model's held-out squared
                                error, each candidate's (nblocks each) */
} round_st;

typedef struct sel_st {
    kb_effect_mask confounded; /* found confounded: what refines them is tested (to report) */
    size_t cap_t, cap_c, cap_f, cap_u;
} sel_st;

/* Noise of the current model on the fit set: sigma² and the standard-error inflation
 * for the residual's lag-1 correlation, sqrt((1 + rho) / (1 - rho)). */
static int fit_noise(ctx *c, const spec *model, double *rss, double *sigma2, double *infl)
{
    fitres f0;
    double rho, tdec;
    int rc = kbd_refit_current(c, model, &f0);
    if (rc)
        return rc;
    kbd_residual_corr(c, ROLE_FIT, &rho, &tdec);
    if (rho > 0.995)
        rho = 0.995;
    for (size_t gi = 0; gi < c->ngroups; gi++)
        memcpy(c->beta_cur + gi * c->nb, c->g[gi].beta, sizeof(double) * c->nb);
    *rss = f0.rss;
    *infl = rho > 0 ? sqrt((1 + rho) / (1 - rho)) : 1;
    *sigma2 = f0.rss / (double)(c->nfit_total > 1 ? c->nfit_total - 1 : 1);
    return KB_OK;
}

/* The model a candidate is added to: an effect that refines another (asymmetric
 * friction, coulomb_friction) is tested once that is in (and replacing it), or to
 * report it confounded too; the refined one is not tested again once its refinement
 * is in. 0: not a candidate this round. */
static int candidate_base(const ctx *c, const sel_st *st, const spec *model, kb_effect e, spec *base)
{
    int r = kbd_refined(e);
    if (!(c->opt->effects & KB_EFFECT_BIT(e)) || kbd_spec_has(model, e) || kbd_effect(e)->world_only)
        return 0;
    if (kbd_effect(e)->needs_latch && c->kind == KB_MODEL_LINEAR)
        return 0;
    /* a level it sits on: in the model (or refined) first, or confounded, which the
     * 4-phase offsets make it whatever the numbers (confounded() below) */
    int on = kbd_effect(e)->above - 1;
    int absorbed = on >= 0 && c->kind == KB_MODEL_4PHASE && kbd_effect((kb_effect)on)->offsets_absorb;
    if (on >= 0 && !absorbed && !kbd_spec_has(model, (kb_effect)on) && !(st->confounded & KB_EFFECT_BIT(on))) {
        int refined_in = 0;
        for (int k = 0; k < model->n; k++)
            refined_in |= kbd_refined(model->a[k].e) == on;
        if (!refined_in)
            return 0;
    }
    *base = *model;
    if (r >= 0) {
        if (!kbd_spec_has(model, (kb_effect)r) && !(st->confounded & KB_EFFECT_BIT(r)))
            return 0;
        kbd_spec_remove(base, (kb_effect)r);
    }
    for (int k = 0; k < model->n; k++)
        if (kbd_refined(model->a[k].e) == (int)e)
            return 0;
    return 1;
}

/* The model without what candidate e refines (it replaces it). */
static spec base_for(const spec *model, kb_effect e)
{
    spec base = *model;
    if (kbd_refined(e) >= 0)
        kbd_spec_remove(&base, (kb_effect)kbd_refined(e));
    return base;
}

/* Fit every candidate of the round; the R² of its force on the base (confounding). */
static int test_candidates(ctx *c, const sel_st *st, const spec *model, round_st *rs)
{
    int rc;
    rs->nce = 0;
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        spec base;
        if (!candidate_base(c, st, model, (kb_effect)e, &base))
            continue;
        kbd_progress(c, "round %d: testing %s", rs->round + 1, kb_effect_name((kb_effect)e));
        cand_eval *x = &rs->ce[rs->nce];
        if ((rc = kbd_eval_candidate(c, &base, (kb_effect)e, x)))
            return rc;
        /* its held-out errors per block, for the paired test against the round's cause */
        memcpy(rs->bs_cur, c->bs_cur, sizeof(double) * (size_t)c->nblocks);
        memcpy(rs->bs_new + (size_t)rs->nce * (size_t)c->nblocks, c->bs_new, sizeof(double) * (size_t)c->nblocks);
        /* a refinement: the direction that separates it from what it refines, each
         * column on the rest (kbd_eval_candidate's r2max); others: their whole force on
         * the base */
        if (kbd_refined((kb_effect)e) < 0)
            x->r2max = x->ncol > 0 ? kbd_contrib_r2(c, &x->fr, x->col0, x->ncol) : NAN;
        x->rss_fit = x->fr.rss;
        rs->nce++;
    }
    return KB_OK;
}

/* With the 4-phase model, sum of the flexion phases' weights minus the extension
 * weight is exactly tanh(v/v0)·S8: friction of any level per direction is spanned by
 * the offsets f_p up to the shape of the switch, and that shape is where velocity-
 * estimation error lives. Structural confounding (SPEC §7), whatever the numbers say. */
static int confounded(ctx *c, sel_st *st, const cand_eval *ce, kb_diag_effect *eff)
{
    int friction = kbd_effect(ce->a.e)->offsets_absorb;
    int structural = c->kind == KB_MODEL_4PHASE && friction;
    if (!structural && !(ce->r2max > c->opt->confound_r2))
        return 0;
    snprintf(eff->verdict, sizeof eff->verdict, "confounded");
    if (friction) {
        st->confounded |= KB_EFFECT_BIT(ce->a.e);
        snprintf(eff->detail, sizeof eff->detail, "%s",
                 c->kind == KB_MODEL_4PHASE ? "absorbed by the per-phase offsets f_p (tanh(v/vc) ~ 2 S1 - 1)"
                                            : "not separable from the offsets f");
    } else
        snprintf(eff->detail, sizeof eff->detail, "%.2f %% of its force is reproduced by the base model",
                 100 * ce->r2max);
    return 1;
}

/* The parameter compared in the stability test: the best determined one (largest
 * |value| / se), so a phase without the effect (q ~ 0) does not decide. */
static int main_param(const kb_diag_effect *e)
{
    int b = 0;
    double bt = -1;
    for (int k = 0; k < e->nparam; k++) {
        double t = e->param[k].se > 0 ? fabs(e->param[k].value) / e->param[k].se : 0;
        if (t > bt)
            bt = t, b = k;
    }
    return b;
}

static void add_detail(kb_diag_effect *e, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void add_detail(kb_diag_effect *e, const char *fmt, ...)
{
    va_list ap;
    size_t used = strlen(e->detail);
    if (used + 2 >= sizeof e->detail)
        return;
    if (used)
        used += (size_t)snprintf(e->detail + used, sizeof e->detail - used, "; ");
    va_start(ap, fmt);
    vsnprintf(e->detail + used, sizeof e->detail - used, fmt, ap);
    va_end(ap);
}

/* theta's standard error among an effect's parameters (NaN: none) */
static double theta_se(const kb_diag_effect *e, const effect_ops *op)
{
    for (int q = 0; op->theta_name && q < e->nparam; q++)
        if (!strcmp(e->param[q].name, op->theta_name))
            return e->param[q].se;
    return NAN;
}

/* The stability test's two constants (the comment before stability() says why):
 * an effect whose own force changes by less than OWN_CHANGE between the estimates
 * is judged on p1; a real effect's movement is credited up to OWN_CREDIT times its
 * own force's change. Measured on the emulator: hidden Stribeck peaks moved 1.4-2.3 R,
 * a Dahl hysteresis standing in for a friction the 4-phase offsets absorb 6 R. */
#define OWN_CHANGE 0.05
#define OWN_CREDIT 3.0

/* The stability test: does the cause survive a second velocity estimate (1.6 x the
 * window)? Judged against what that estimate does to this very effect if it is real,
 * not against its first-estimate parameter.
 *
 * The second estimate changes every regressor the velocity feeds: the base's damping
 * and switch columns and the effect's own. A real effect, fitted on those other
 * regressors, moves too (errors in variables), and the more of its information sits
 * where the estimates differ, the more: a Stribeck peak lives at |v| < vs, around
 * every reversal, where the acceleration is largest and the estimates differ most (its
 * Fs came out 25 % low with the second estimate on a world that hid it, and was
 * refused). So the movement a real effect makes is measured: the first-estimate model
 * with the candidate (base, causes, candidate: its prediction, noise-free) is fitted
 * again with the second estimate, giving p2_real, the parameter a real effect of
 * this size shows with that estimate; the data's own refit gives p2. Unstable: p2
 * differs both from p1 and from p2_real by more than 25 % of p1 and more than three
 * standard errors (the parameter neither held nor moved as a real effect's would), or
 * the gain with the second estimate is below half the minimum gain or not significant.
 * (Held is enough: an inertia beside a force lag holds its m while the prediction's
 * refit, the lag searched again, trades part of it into tau.) An artefact
 * (SPEC §9) is the fit soaking up the first estimate's own error: its prediction
 * carries that error, the real record does not, and the two refits part.
 *
 * But the base's own velocity error soaks into a candidate too, real or not, and the
 * prediction's refit moves with it as much as the record's (a Dahl hysteresis with a
 * pre-yield of a few um standing in for a friction the 4-phase offsets absorb: Fh
 * 8 -> 13 N with the second estimate, 14 N in the prediction's refit). What sets a real
 * effect's movement apart is its cause, its own regressor: so the movement of p2_real
 * is credited only up to OWN_CREDIT times R, the relative change of the candidate's
 * own force (its columns at the first-estimate coefficients) between the two
 * estimates' inputs, and beyond that p2 is compared with p1 itself, as it is when R is
 * below OWN_CHANGE (its force does not depend on the estimate: any movement is the
 * base's). Effects without columns of their own (a force lag, a latch rate, a drift
 * of the damping) change the base design itself; a velocity error in that design is
 * exactly what their artefacts are (the 1 ms lag of SPEC §9): they keep the plain rule,
 * p2 against p1. The thetas of the causes already named are searched again with the
 * second estimate (a Coulomb vc is partly the first estimate's sharpness at the
 * reversals; held fixed, it leaves the candidate to correct it).
 * Restores the forces, the estimate and the current model's errors after. */

/* The candidate refitted with the second estimate (the current model first). memo
 * off when the forces are not the record's. */
static int refit_alt(ctx *c, const spec *model, kb_effect e, int use_memo, cand_eval *ca)
{
    fitres f1;
    kbd_memo *memo = c->memo;
    if (!use_memo)
        c->memo = NULL;
    spec m2 = *model, b2;
    int rc = KB_OK;
    c->alt = 1;
    c->cache_valid = 0;
    c->cur_ok = 0;
    /* the model's own thetas found again with this estimate: a Coulomb vc is partly the
     * first estimate's sharpness at the reversals, and held fixed it leaves the
     * candidate to correct it */
    for (int i = 0; i < m2.n && !rc; i++)
        if (kbd_effect(m2.a[i].e)->search && !kbd_effect(m2.a[i].e)->xfit && m2.a[i].e != e)
            rc = kbd_research_theta(c, &m2, i, 0);
    b2 = m2;
    if (kbd_refined(e) >= 0)
        kbd_spec_remove(&b2, (kb_effect)kbd_refined(e));
    if (!rc)
        rc = kbd_refit_current(c, &m2, &f1);
    if (!rc)
        rc = kbd_eval_candidate(c, &b2, e, ca);
    c->alt = 0;
    c->cache_valid = 0;
    c->cur_ok = 0;
    c->memo = memo;
    return rc;
}

/* p2_real: the first-estimate model with candidate ce predicted on every run, that
 * prediction put in the place of the measured force (the window's samples, restored
 * after), and the candidate refitted with the second estimate. */
static int refit_own_prediction(ctx *c, const spec *model, const spec *base, const cand_eval *ce, cand_eval *cs)
{
    spec s1 = *base;
    fitres fr;
    size_t tot = 0;
    s1.a[s1.n++] = ce->a;
    for (size_t r = 0; r < c->nruns; r++)
        tot += c->runs[r].role != ROLE_UNUSED ? c->runs[r].nw : 0;
    double *keep = malloc(sizeof(double) * (tot ? tot : 1));
    if (!keep)
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    c->cache_valid = 0;
    int rc = kbd_fit_spec(c, &s1, &fr);
    if (!rc)
        rc = kbd_predict(c, &s1, &fr, 0);
    int swapped = !rc;
    for (size_t r = 0, off = 0; swapped && r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role == ROLE_UNUSED)
            continue;
        memcpy(keep + off, d->r->force + d->w0, sizeof(double) * d->nw);
        memcpy(d->r->force + d->w0, d->p_ext, sizeof(double) * d->nw);
        off += d->nw;
    }
    if (!rc)
        rc = refit_alt(c, model, ce->a.e, 0, cs);
    for (size_t r = 0, off = 0; swapped && r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role == ROLE_UNUSED)
            continue;
        memcpy(d->r->force + d->w0, keep + off, sizeof(double) * d->nw);
        off += d->nw;
    }
    free(keep);
    c->cache_valid = 0;
    return rc;
}

/* How much the effect's own force (its columns at its theta, coefficients gm) changes
 * between the two estimates' inputs, relative to its size: RMS of the change over the
 * RMS of the force, over the fit samples. The Dahl state is a function of the smoothed
 * position's history, which the estimates barely change: taken over each run. */
static double own_change(ctx *c, const act *a, const double *gm)
{
    const effect_ops *op = kbd_effect(a->e);
    int nc = kbd_ncols(c, a->e);
    double num = 0, den = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != ROLE_FIT)
            continue;
        double *z[2] = {malloc(sizeof(double) * d->nw * (size_t)nc), malloc(sizeof(double) * d->nw * (size_t)nc)};
        for (int e = 0; e < 2 && z[0] && z[1]; e++) {
            colin in = {d->nw, d->w0, d->r->time + d->w0, d->xs[e] + d->w0, d->v[e] + d->w0, d->af[e] + d->w0,
                        d->Wdef[0], c->np, d->t0};
            op->columns(c, &in, a->theta, z[e], nc);
        }
        for (size_t i = 0; i < d->nw && z[0] && z[1]; i++) {
            double f0 = 0, f1 = 0;
            if (!d->sel[i])
                continue;
            for (int j = 0; j < nc; j++)
                f0 += z[0][i * nc + j] * gm[j], f1 += z[1][i * nc + j] * gm[j];
            num += (f1 - f0) * (f1 - f0), den += f0 * f0;
        }
        free(z[0]), free(z[1]);
    }
    return den > 0 ? sqrt(num / den) : 0;
}

static int stability(ctx *c, const spec *model, const round_st *rs, const cand_eval *ce, kb_diag_effect *be,
                     int *stable)
{
    cand_eval ca, cs;
    spec base = base_for(model, ce->a.e);
    fitres f1;
    kb_diag_effect ea, es;
    double R = kbd_ncols(c, ce->a.e) > 0 ? own_change(c, &ce->a, ce->fr.gamma + ce->col0) : 0;
    int own = R > OWN_CHANGE;
    kbd_progress(c, "  own force of %s changes by %.1f %% with the second estimate", kb_effect_name(ce->a.e), 100 * R);
    int rc = own ? refit_own_prediction(c, model, &base, ce, &cs) : KB_OK;
    if (!rc)
        rc = refit_alt(c, model, ce->a.e, 1, &ca);
    if (rc)
        return rc;
    kbd_fill_effect(c, &ca, rs->round, rs->sigma2, rs->infl, &ea);
    int mp = main_param(be);
    double p1 = be->param[mp].value, p2 = ea.param[mp].value, p2r = p1;
    if (own) {
        kbd_fill_effect(c, &cs, rs->round, rs->sigma2, rs->infl, &es);
        p2r = es.param[mp].value;
    }
    /* the real effect's movement is credited only as far as its own force changed:
     * beyond OWN_CREDIT R it is the base's velocity error soaking into the candidate */
    double sc = fabs(p1) > 0 ? fabs(p1) : 1;
    kbd_progress(c, "  %s of a real %s with the second estimate: %.4g (moves %.2f R)", be->param[mp].name,
                 kb_effect_name(ce->a.e), p2r, R > 0 ? fabs(p2r - p1) / (R * sc) : 0.0);
    if (!(fabs(p2r - p1) <= OWN_CREDIT * R * sc))
        p2r = p1;
    /* held (p2 near p1), or moved as the same effect, real, moves (p2 near p2_real) */
    double d1 = fabs(p2 - p1), dr = fabs(p2 - p2r), d = fmin(d1, dr);
    be->stability = d / sc;
    int moved = be->stability > 0.25 && !(d <= 3 * be->param[mp].se);
    int lost = ca.gain < 0.5 * c->opt->min_gain || ca.p > rs->level;
    *stable = !moved && !lost;
    kbd_progress(c, "  stability of %s: %s %.4g, second estimate %.4g (a real effect: %.4g), gain %.2f %% -> %s",
                 kb_effect_name(ce->a.e), be->param[mp].name, p1, p2, p2r, 100 * ca.gain,
                 *stable ? "stable" : "unstable");
    if (!*stable)
        add_detail(be, "with the second velocity estimate %s = %.4g (a real effect: %.4g; gain %.2f %%)",
                   ea.param[mp].name, p2, p2r, 100 * ca.gain);
    return kbd_refit_current(c, model, &f1);
}

/* Invariance (invariance.c): made with three or more fit runs, on the parameter that
 * defines the effect (theta when theta_defines, else the best determined one); not
 * for cross-fitted thetas (chosen on held-out runs, not per fit run). The estimates
 * agree when none has the other sign and their spread is within 30 % of their mean
 * or within three of their typical standard errors. */
static int invariant(ctx *c, const spec *model, const cand_eval *ce, kb_diag_effect *be, int *ok)
{
    const effect_ops *op = kbd_effect(ce->a.e);
    spec base = base_for(model, ce->a.e);
    kbd_spread sp;
    int nfit = 0, k = main_param(be);
    *ok = 1;
    for (size_t r = 0; r < c->nruns; r++)
        nfit += c->runs[r].role == ROLE_FIT;
    if (nfit < 3 || op->xfit || be->nparam == 0)
        return KB_OK;
    if (op->theta_defines)
        for (int q = 0; q < be->nparam; q++)
            if (!strcmp(be->param[q].name, op->theta_name))
                k = q;
    int rc = kbd_invariance(c, &base, ce, be, k, &sp);
    if (rc || sp.n < 3)
        return rc;
    be->tested |= 1u << KB_DIAG_TEST_INVARIANT;
    memcpy(be->spread_param, be->param[k].name, sizeof be->spread_param);
    be->spread_n = sp.n;
    be->spread_mean = sp.mean;
    be->spread_sd = sp.sd;
    *ok = sp.sign_flips == 0 && (sp.sd <= 0.3 * fabs(sp.mean) || sp.sd <= 3 * sp.se_rms);
    kbd_progress(c, "  invariance of %s %s: %d runs, mean %.4g sd %.3g (se %.3g), %d of the other sign -> %s",
                 kb_effect_name(ce->a.e), be->param[k].name, sp.n, sp.mean, sp.sd, sp.se_rms, sp.sign_flips,
                 *ok ? "invariant" : "not invariant");
    if (!*ok)
        add_detail(be, "%s per run %.3g +- %.2g (sd over %d runs)", be->param[k].name, sp.mean, sp.sd, sp.n);
    return KB_OK;
}

/* The cheap named tests (gain, significant, resolved, physical, base_physical) of one
 * candidate into ok[], their reasons into be->detail. */
static void cheap_tests(const ctx *c, const round_st *rs, const cand_eval *ce, kb_diag_effect *be, int *ok)
{
    const effect_ops *op = kbd_effect(ce->a.e);
    ok[KB_DIAG_TEST_GAIN] = ce->gain >= c->opt->min_gain && be->explained >= c->opt->min_explained;
    /* (a cross-fitted parameter need not improve the fit cadence: that is why it is
     * cross-fitted) */
    ok[KB_DIAG_TEST_SIGNIFICANT] = ce->p <= rs->level && (be->fit_gain > 0 || ce->xfit);
    /* a lag of a fraction of a sample cannot be told from timing and velocity error at
     * the sharp switch transitions (SPEC §9) */
    int sub_sample = op->min_theta_samples > 0 && ce->a.theta < op->min_theta_samples * c->dt_med;
    /* a theta at an end of its admissible range is what the data want outside it: a
     * stand-in, not a measurement */
    int at_edge = ce->at_edge > 0 || (ce->at_edge < 0 && !op->lo_is_limit);
    if (ce->at_edge < 0 && op->lo_is_limit)
        add_detail(be, "%s at most %.3g %s (the resolution limit)", op->theta_name, op->lo, op->theta_unit);
    /* an effect told from a simpler one only by theta (Dahl's rho: at rho -> inf it is
     * Coulomb friction) is named only when theta is determined */
    double th_se = theta_se(be, op);
    int vague = op->theta_defines && !(2 * th_se < fabs(ce->a.theta));
    ok[KB_DIAG_TEST_RESOLVED] = !sub_sample && !at_edge && !vague;
    char why[96] = "";
    ok[KB_DIAG_TEST_PHYSICAL] = !op->admissible || op->admissible(c, be, why, sizeof why);
    if (!ok[KB_DIAG_TEST_PHYSICAL])
        add_detail(be, "%s", why);
    ok[KB_DIAG_TEST_BASE] = ce->base_ok;
    if (!ce->base_ok)
        add_detail(be, "a damping coefficient c_p of the base goes <= 0 with it");
    ok[KB_DIAG_TEST_INVARIANT] = 1;
    ok[KB_DIAG_TEST_STABLE] = 1;
    be->tested = (1u << KB_DIAG_TEST_INVARIANT) - 1;
    if (sub_sample)
        snprintf(be->detail, sizeof be->detail, "tau below a quarter of the sample period (%.2f ms)",
                 0.25e3 * c->dt_med);
    if (at_edge)
        add_detail(be, "%s = %.3g at an end of its range [%.3g, %.3g] %s", op->theta_name, ce->a.theta, op->lo,
                   op->hi, op->theta_unit);
    if (vague)
        add_detail(be, "%s = %.3g +- %.2g not determined", op->theta_name, ce->a.theta, th_se);
}

/* The named tests of one candidate, chrony style: every cheap test computed as a
 * boolean, the costly stability test only when the others pass (it refits every
 * candidate with a second velocity estimate). Sets be->tested, be->failed and the
 * verdict; returns 1 for a cause. */
static int verdict(ctx *c, const spec *model, const round_st *rs, const cand_eval *ce, kb_diag_effect *be,
                   int *rc)
{
    int ok[KB_DIAG_TEST_COUNT];
    cheap_tests(c, rs, ce, be, ok);
    int pass = 1;
    for (int t = 0; t < KB_DIAG_TEST_INVARIANT; t++)
        pass = pass && ok[t];
    if (pass && (*rc = invariant(c, model, ce, be, &ok[KB_DIAG_TEST_INVARIANT])))
        return 0;
    pass = pass && ok[KB_DIAG_TEST_INVARIANT];
    if (pass && c->opt->check_stability) {
        be->tested |= 1u << KB_DIAG_TEST_STABLE;
        if ((*rc = stability(c, model, rs, ce, be, &ok[KB_DIAG_TEST_STABLE])))
            return 0;
    }
    be->failed = 0;
    for (int t = KB_DIAG_TEST_COUNT - 1; t >= 0; t--)
        if ((be->tested & (1u << t)) && !ok[t]) {
            be->failed |= 1u << t;
            snprintf(be->verdict, sizeof be->verdict, "%s", test_verdicts[t]);
        }
    if (!be->failed)
        snprintf(be->verdict, sizeof be->verdict, "cause");
    return !be->failed;
}

/* Candidates of a round in decreasing held-out gain: the first that passes every test
 * is kept (an artefact rejected by a test does not hide a real effect with a smaller
 * gain). Returns its index, -1 for none. */
static int pick(ctx *c, const spec *model, round_st *rs, int *rc)
{
    int order[KB_EFFECT_COUNT], no = 0;
    for (int k = 0; k < rs->nce; k++)
        if (!rs->eff[k].verdict[0])
            order[no++] = k;
    for (int a = 0; a < no; a++)
        for (int b = a + 1; b < no; b++)
            if (rs->ce[order[b]].gain > rs->ce[order[a]].gain) {
                int t = order[a];
                order[a] = order[b];
                order[b] = t;
            }
    rs->level = c->opt->alpha / KBD_FAMILIES;
    for (int oi = 0; oi < no; oi++) {
        int k = order[oi];
        if (verdict(c, model, rs, &rs->ce[k], &rs->eff[k], rc))
            return k;
        if (*rc)
            return -1;
    }
    return -1;
}

/* The speeds of the fit set, per direction: the 10th and 90th percentiles of |v| over
 * the moving rows (above 5 % of the largest), and whether a direction spans a factor
 * SPEED_SPAN or more (several speeds; one speed per direction, as the pneumatic seal's
 * two, tells a speed law no better than two points). Rows, not strokes: the sine tests
 * of a real damper span their speeds within each stroke. */
#define SPEED_SPAN 1.5
typedef struct speeds {
    int several;
    double lo, hi; /* m/s over both directions */
} speeds;

static speeds fit_speeds(const ctx *c)
{
    speeds sp = {0, INFINITY, 0};
    double *buf = malloc(sizeof(double) * (c->nfit_total ? c->nfit_total : 1)), vmax = 0;
    for (size_t r = 0; r < c->nruns && buf; r++)
        for (size_t i = 0; c->runs[r].role == ROLE_FIT && i < c->runs[r].nw; i++)
            vmax = fmax(vmax, c->runs[r].sel[i] ? fabs(c->runs[r].v[0][c->runs[r].w0 + i]) : 0);
    for (int s = -1; s <= 1 && buf; s += 2) {
        size_t n = 0;
        for (size_t r = 0; r < c->nruns; r++)
            for (size_t i = 0; c->runs[r].role == ROLE_FIT && i < c->runs[r].nw && n < c->nfit_total; i++) {
                double v = s * c->runs[r].v[0][c->runs[r].w0 + i];
                if (c->runs[r].sel[i] && v > 0.05 * vmax)
                    buf[n++] = v;
            }
        if (n < 10)
            continue;
        gsl_sort(buf, 1, n);
        double lo = gsl_stats_quantile_from_sorted_data(buf, 1, n, 0.1);
        double hi = gsl_stats_quantile_from_sorted_data(buf, 1, n, 0.9);
        sp.several |= hi >= SPEED_SPAN * lo;
        sp.lo = fmin(sp.lo, lo), sp.hi = fmax(sp.hi, hi);
    }
    free(buf);
    return sp;
}

/* "a test at another speed or frequency would" for effects a and b (their axes, the
 * effect table's): for two speed laws, what this record's speeds leave open */
static void experiment(const ctx *c, kb_effect a, kb_effect b, char *out, size_t len)
{
    const char *x = kbd_effect(a)->axis, *y = kbd_effect(b)->axis;
    if (!strcmp(x, "time") || !strcmp(y, "time"))
        snprintf(out, len, "a longer record, or the same test repeated later, would");
    else if (!strcmp(x, y) && !strcmp(x, "speed")) {
        speeds sp = fit_speeds(c);
        if (sp.several)
            snprintf(out, len, "tests beyond this record's speeds (%.3g to %.3g mm/s) would (%s and %s part with it)",
                     1e3 * sp.lo, 1e3 * sp.hi, kb_effect_name(a), kb_effect_name(b));
        else
            snprintf(out, len, "tests at more than one speed each way would (%s and %s grow differently with it)",
                     kb_effect_name(a), kb_effect_name(b));
    } else if (!strcmp(x, y))
        snprintf(out, len, "tests at more than two %ss would (%s and %s grow differently with it)", x,
                 kb_effect_name(a), kb_effect_name(b));
    else
        snprintf(out, len, "a test at another %s or %s would", x, y);
}

static int push_undecided(kb_diag_report *rep, sel_st *st, const kb_diag_undecided *u)
{
    if (rep->nundecided == st->cap_u) {
        size_t nc = st->cap_u ? 2 * st->cap_u : 8;
        kb_diag_undecided *na = realloc(rep->undecided, nc * sizeof *na);
        if (!na)
            return kb_error(KB_ENOMEM, "diagnose: out of memory");
        rep->undecided = na;
        st->cap_u = nc;
    }
    rep->undecided[rep->nundecided++] = *u;
    return KB_OK;
}

/* Candidate j a rival of the round's cause k: it passes the cheap tests too, and the
 * cause's held-out gain does not clearly exceed its gain. The two gains come from the
 * same held-out blocks, so their difference is bootstrapped paired (the same blocks
 * drawn for both: what the blocks share, their hard parts and their noise, cancels;
 * each gain's own interval, gain_ci95, holds that shared part and is far wider). A
 * rival when that difference's 95 % interval reaches zero, or when the difference is
 * smaller than the gain any cause must bring (min_gain): the paired interval is that of
 * these blocks of this one test, and a fraction of a percent it calls real on them (two
 * forms of one pre-sliding at one speed differ only at the reversals' ramps) is no
 * evidence another test would repeat; telling two explanations apart takes as much
 * held-out error as naming one. */
static int rival(ctx *c, const round_st *rs, int k, int j, double *d, double *lo, double *hi)
{
    kb_diag_effect tmp = rs->eff[j];
    int ok[KB_DIAG_TEST_COUNT], nb = c->nblocks, pass = 1;
    if (j == k || !strcmp(rs->eff[j].verdict, "confounded") || nb < 1)
        return 0;
    cheap_tests(c, rs, &rs->ce[j], &tmp, ok);
    for (int t = 0; t < KB_DIAG_TEST_INVARIANT; t++)
        pass = pass && ok[t];
    if (!pass)
        kbd_progress(c, "  %s: no rival of %s (%s)", kb_effect_name(rs->ce[j].a.e), kb_effect_name(rs->ce[k].a.e),
                     tmp.detail[0] ? tmp.detail : "fails a cheap test");
    double *nw = pass ? malloc(sizeof(double) * (size_t)nb) : NULL, p;
    if (!nw)
        return 0;
    const double *ek = rs->bs_new + (size_t)k * (size_t)nb, *ej = rs->bs_new + (size_t)j * (size_t)nb;
    for (int b = 0; b < nb; b++) /* 1 - sum(nw)/sum(cur) is then gain_k - gain_j */
        nw[b] = rs->bs_cur[b] + ek[b] - ej[b];
    kbd_block_bootstrap(c->rng, c->opt->seed, c->opt->n_boot > 0 ? c->opt->n_boot : 2000, nb, rs->bs_cur, nw, d,
                        &p, lo, hi);
    free(nw);
    int significant = *lo > 0, large = *d >= c->opt->min_gain, clearly = significant && large;
    kbd_progress(c, "  %s against %s: held-out gain %.2f %% better (95 %% %.2f .. %.2f, at least %.1f %% to count): %s",
                 kb_effect_name(rs->ce[k].a.e), kb_effect_name(rs->ce[j].a.e), 100 * *d, 100 * *lo, 100 * *hi,
                 100 * c->opt->min_gain, clearly ? "clearly" : "a rival");
    return !clearly;
}

/* The rivals of a round's cause, kept until the next round shows which of them are
 * substitutes (their gain gone with the cause in) and which are not (rivals). */
typedef struct pending {
    int on, n;
    kb_effect cause;
    double gain;
    struct {
        kb_effect e;
        double gain, d, lo, hi;
    } r[KB_EFFECT_COUNT];
} pending;

/* The round's cause k against every other candidate: its rivals into *pd (returns 1
 * when there is one). */
static int rivals_of(ctx *c, const round_st *rs, int k, pending *pd)
{
    double d, lo, hi;
    memset(pd, 0, sizeof *pd);
    pd->cause = rs->ce[k].a.e;
    pd->gain = rs->ce[k].gain;
    for (int j = 0; j < rs->nce; j++)
        if (rival(c, rs, k, j, &d, &lo, &hi)) {
            pd->r[pd->n].e = rs->ce[j].a.e, pd->r[pd->n].gain = rs->ce[j].gain;
            pd->r[pd->n].d = d, pd->r[pd->n].lo = lo, pd->r[pd->n].hi = hi;
            pd->n++;
        }
    return pd->on = pd->n > 0;
}

/* The next round's candidates, the cause in the model: a rival that still passes the
 * cheap tests explains something the cause does not (the data want both, it will be
 * named or refused on its own); it is no alternative, and dropped. */
static void prune_rivals(const ctx *c, const round_st *rs, pending *pd)
{
    int ok[KB_DIAG_TEST_COUNT];
    for (int j = 0; j < rs->nce && pd->on; j++) {
        kb_diag_effect tmp = rs->eff[j];
        int pass = strcmp(tmp.verdict, "confounded") != 0;
        cheap_tests(c, rs, &rs->ce[j], &tmp, ok);
        for (int t = 0; t < KB_DIAG_TEST_INVARIANT; t++)
            pass = pass && ok[t];
        for (int i = 0; pass && i < pd->n; i++)
            if (pd->r[i].e == rs->ce[j].a.e) {
                pd->r[i] = pd->r[--pd->n];
                break;
            }
    }
}

/* The rivals that are left as an undecided entry (into *u, returns 1 when any). */
static int rivals_answer(const ctx *c, pending *pd, kb_diag_undecided *u)
{
    size_t used = 0;
    int any = pd->on && pd->n > 0;
    pd->on = 0;
    if (!any)
        return 0;
    memset(u, 0, sizeof *u);
    u->effect = pd->cause;
    u->time_corr = NAN;
    for (int i = 0; i < pd->n; i++) {
        char ex[160];
        kb_effect b = pd->r[i].e;
        experiment(c, pd->cause, b, ex, sizeof ex);
        if (i == 0)
            used += (size_t)snprintf(u->why, sizeof u->why,
                                     "%s or %s: held-out gain %.1f %% against %.1f %% (difference %.1f %%, 95 %% %.1f .. "
                                     "%.1f%s): this record does not tell them apart; %s",
                                     kb_effect_name(pd->cause), kb_effect_name(b), 100 * pd->gain, 100 * pd->r[i].gain,
                                     100 * pd->r[i].d, 100 * pd->r[i].lo, 100 * pd->r[i].hi,
                                     pd->r[i].lo > 0 ? ", less than a cause must gain" : "", ex);
        else if (used + 2 < sizeof u->why)
            used += (size_t)snprintf(u->why + used, sizeof u->why - used, "; nor from %s (%.1f %%)", kb_effect_name(b),
                                     100 * pd->r[i].gain);
        if (used >= sizeof u->why)
            used = sizeof u->why - 1;
        u->rivals |= KB_EFFECT_BIT(b);
    }
    return 1;
}

/* |correlation| of time with the direction of motion (*what = -1) or with a phase's
 * weight (*what = p), over the fit samples, each dial setting about its own means (its
 * own offsets absorb a constant): what a drift regressor can take from a force that
 * differs between directions or phases. The largest of them. */
static double time_motion_corr(const ctx *c, int *what)
{
    double best = 0;
    *what = -1;
    for (int q = -1; q < (c->np > 1 ? c->np : 0); q++) {
        double stt = 0, sss = 0, sts = 0;
        for (size_t g = 0; g < c->ngroups; g++) {
            double n = 0, st = 0, ss = 0, tt = 0, qq = 0, tq = 0;
            for (size_t r = 0; r < c->nruns; r++) {
                const drun *dr = &c->runs[r];
                if (dr->group != (int)g || !kbd_fits(c, r))
                    continue;
                for (size_t i = 0; i < dr->nw; i++) {
                    if (!dr->sel[i])
                        continue;
                    double t = dr->t0 + dr->r->time[dr->w0 + i], v = dr->v[0][dr->w0 + i];
                    double x = q < 0 ? (v > 0) - (v < 0) : dr->Wdef[0][i * (size_t)c->np + (size_t)q];
                    n++, st += t, ss += x, tt += t * t, qq += x * x, tq += t * x;
                }
            }
            if (n > 1)
                stt += tt - st * st / n, sss += qq - ss * ss / n, sts += tq - st * ss / n;
        }
        double r = stt > 0 && sss > 0 ? fabs(sts) / sqrt(stt * sss) : 0;
        if (r > best)
            best = r, *what = q;
    }
    return best;
}

/* A drift (offset or viscosity) whose time is the direction's or a phase's: undecided. */
static int drift_confounded(const ctx *c, kb_effect e, kb_diag_undecided *u)
{
    int what;
    if (e != KB_EFFECT_OFFSET_DRIFT && e != KB_EFFECT_VISCOSITY)
        return 0;
    double r = time_motion_corr(c, &what);
    kbd_progress((ctx *)c, "  %s: time against the %s, |r| = %.2f", kb_effect_name(e),
                 what < 0 ? "direction of motion" : "phase weights", r);
    if (!(r > KBD_DRIFT_CORR_MAX))
        return 0;
    memset(u, 0, sizeof *u);
    u->effect = e;
    u->time_corr = r;
    if (what < 0)
        u->rivals = KB_EFFECT_BIT(KB_EFFECT_ASYMMETRIC) | KB_EFFECT_BIT(KB_EFFECT_COULOMB);
    snprintf(u->why, sizeof u->why,
             "time is correlated with the %s%s (|r| = %.2f > %.1f): a drift cannot be told from a force that "
             "differs between them; a record with many strokes over its length, or the same test repeated later, "
             "would",
             what < 0 ? "direction of motion" : "weight of phase ", what < 0 ? "" : kb_model_phase_name(c->kind, what),
             r, KBD_DRIFT_CORR_MAX);
    return 1;
}

/* The round's evidence into the report: every candidate, the confounded once each. */
static int record_round(kb_diag_report *rep, sel_st *st, round_st *rs)
{
    int rc;
    for (int k = 0; k < rs->nce; k++) {
        kb_diag_effect *e = &rs->eff[k];
        if (!e->verdict[0])
            snprintf(e->verdict, sizeof e->verdict, "not_best");
        if ((rc = kbd_push_effect(&rep->tested, &rep->ntested, &st->cap_t, e)))
            return rc;
        if (strcmp(e->verdict, "confounded"))
            continue;
        int seen = 0;
        for (size_t j = 0; j < rep->nconfounded; j++)
            seen |= rep->confounded[j].effect == e->effect;
        if (!seen && (rc = kbd_push_effect(&rep->confounded, &rep->nconfounded, &st->cap_f, e)))
            return rc;
    }
    return KB_OK;
}

/* Every searched theta of the model again, with the effects named after it in place
 * (each earlier theta in turn, within a factor 1.5 of its value, the window following
 * the minimum when it lies at an end (refine.c), the others fixed;
 * the new cause's own theta was just searched with them in). Effects
 * that lead or lag the force trade against each other (inertia m a and a force lag,
 * lag(F) ~ F - tau dF/dt, with F mostly c v): a lag chosen before the inertia was in
 * holds the part of the lead the inertia explains, and kept fixed it biased m by a
 * quarter and tau by a tenth in our emulator trials. Cross-fitted thetas are left to
 * kbd_backfit. */
static int refine_thetas(ctx *c, spec *model) { return kbd_retune(c, model, model->n - 1, FAM_NONE); }

/* The cause joins the model (asymmetric friction replacing coulomb friction). */
static int take_cause(ctx *c, kb_diag_report *rep, sel_st *st, spec *model, const cand_eval *best,
                      kb_diag_effect cause)
{
    fitres fr;
    cause.selected = 1;
    int r = kbd_refined(best->a.e);
    if (r >= 0) {
        kbd_spec_remove(model, (kb_effect)r);
        for (size_t j = 0; j < rep->ncauses; j++)
            if ((int)rep->causes[j].effect == r) {
                memmove(&rep->causes[j], &rep->causes[j + 1], sizeof rep->causes[0] * (rep->ncauses - j - 1));
                rep->ncauses--;
                break;
            }
        snprintf(cause.detail, sizeof cause.detail, "replaces %s", kb_effect_name((kb_effect)r));
    }
    model->a[model->n++] = best->a;
    int rc = kbd_push_effect(&rep->causes, &rep->ncauses, &st->cap_c, &cause);
    if (rc)
        return rc;
    kbd_progress(c, "cause %zu: %s (held-out gain %.1f %%)", rep->ncauses, kb_effect_name(best->a.e),
                 100 * best->gain);
    if (model->n > 1 && (rc = refine_thetas(c, model)))
        return rc;
    return kbd_refit_current(c, model, &fr);
}

static int select_rounds(ctx *c, kb_diag_report *rep, spec *model, double *bs_cur, double *bs_new)
{
    sel_st st = {0};
    round_st rs;
    pending pd = {0};
    kb_diag_undecided u;
    int rc = KB_OK, nrounds = c->opt->max_causes > 0 ? c->opt->max_causes : 6;
    for (int round = 0; round < nrounds; round++) {
        memset(&rs, 0, sizeof rs);
        rs.round = round;
        rs.bs_cur = bs_cur, rs.bs_new = bs_new;
        rs.level = c->opt->alpha / KBD_FAMILIES;
        if ((rc = fit_noise(c, model, &rs.rss_cur, &rs.sigma2, &rs.infl)) ||
            (rc = test_candidates(c, &st, model, &rs)))
            return rc;
        for (int k = 0; k < rs.nce; k++) {
            kbd_fill_effect(c, &rs.ce[k], round, rs.sigma2, rs.infl, &rs.eff[k]);
            rs.eff[k].fit_gain = rs.rss_cur > 0 ? 1 - rs.ce[k].rss_fit / rs.rss_cur : 0;
            confounded(c, &st, &rs.ce[k], &rs.eff[k]);
        }
        prune_rivals(c, &rs, &pd); /* last round's cause's rivals, that cause now in */
        if (rivals_answer(c, &pd, &u) && (rc = push_undecided(rep, &st, &u)))
            return rc;
        int k = pick(c, model, &rs, &rc);
        if (rc || (rc = record_round(rep, &st, &rs)))
            return rc;
        if (k < 0)
            break;
        if (!drift_confounded(c, rs.ce[k].a.e, &u))
            rivals_of(c, &rs, k, &pd);
        else if ((rc = push_undecided(rep, &st, &u)))
            return rc;
        if ((rc = take_cause(c, rep, &st, model, &rs.ce[k], rs.eff[k])))
            return rc;
    }
    /* the rounds ran out before the rivals of the last cause were seen with it in */
    return rivals_answer(c, &pd, &u) ? push_undecided(rep, &st, &u) : KB_OK;
}

/* The loop of kbd_select_causes with the round's per-block buffers. */
int kbd_select_causes(ctx *c, kb_diag_report *rep, spec *model)
{
    size_t nb = c->nblocks > 0 ? (size_t)c->nblocks : 1;
    double *bs = malloc(sizeof(double) * nb * (KB_EFFECT_COUNT + 1));
    if (!bs)
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    int rc = select_rounds(c, rep, model, bs, bs + nb);
    free(bs);
    return rc;
}

/* Named and undecided apart (SPEC §8, Honest answers): the model's causes stay the
 * model's (model_causes: its coefficients, its saved extended model); causes keeps
 * those the evidence settles. An undecided effect replaced later by its refinement
 * (coulomb_friction by asymmetric_friction) is gone from the model: its entry too. */
int kbd_split_answers(kb_diag_report *rep)
{
    size_t nu = 0, n = 0;
    kb_effect_mask model = 0;
    for (size_t j = 0; j < rep->ncauses; j++) { /* a refinement in the model: what it refines too */
        model |= KB_EFFECT_BIT(rep->causes[j].effect);
        if (kbd_refined(rep->causes[j].effect) >= 0)
            model |= KB_EFFECT_BIT(kbd_refined(rep->causes[j].effect));
    }
    for (size_t i = 0; i < rep->nundecided; i++) {
        kb_diag_undecided *u = &rep->undecided[i];
        if (!(model & KB_EFFECT_BIT(u->effect)))
            continue;
        /* a rival that joined the model in a later round is no alternative: the data
         * wanted both (they explain different parts of the error) */
        if (!isfinite(u->time_corr) && u->rivals && !(u->rivals & ~model))
            continue;
        rep->undecided[nu++] = *u;
    }
    rep->nundecided = nu;
    if (nu == 0 || rep->model_causes)
        return KB_OK;
    kb_diag_effect *all = malloc(sizeof *all * rep->ncauses);
    if (!all)
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    memcpy(all, rep->causes, sizeof *all * rep->ncauses);
    for (size_t j = 0; j < rep->ncauses; j++) {
        int und = 0;
        for (size_t i = 0; i < nu; i++)
            und |= rep->undecided[i].effect == rep->causes[j].effect;
        if (!und)
            rep->causes[n++] = rep->causes[j];
    }
    rep->model_causes = all;
    rep->nmodel_causes = rep->ncauses;
    rep->ncauses = n;
    return KB_OK;
}

/* Back-fitting of the cross-fitted parameters. A latch rate is chosen by how the
 * held-out cadences' error changes with it, and an effect named in a later round was
 * still in that error then: a viscosity drift, for one, differs between the cadences
 * because their runs differ in length, and a latch chosen before the drift was in
 * came out 7 % short in our trials. So each cross-fitted parameter that another
 * effect followed is searched again, once, around its value, with every other effect
 * of the final model in place. */
int kbd_backfit(ctx *c, spec *model)
{
    for (int i = 0; i + 1 < model->n; i++) {
        const effect_ops *ed = kbd_effect(model->a[i].e);
        if (!ed->xfit || !c->halves)
            continue;
        kbd_progress(c, "back-fitting %s with the effects named after it", kb_effect_name(ed->id));
        int rc = kbd_research_theta(c, model, i, 3);
        if (rc)
            return rc;
    }
    return KB_OK;
}

/* The held-out sum of squares of model s (fitted on the fit set, every group). */
static int heldout_sum(ctx *c, const spec *s, double *ss)
{
    fitres fr;
    int rc = kbd_fit_spec(c, s, &fr);
    if (rc || (rc = kbd_predict(c, s, &fr, 1)))
        return rc;
    *ss = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        const drun *d = &c->runs[r];
        if (d->role == ROLE_HELDOUT)
            for (size_t i = 0; i < d->nw; i++)
                if (d->sel[i])
                    *ss += d->e_new[i] * d->e_new[i];
    }
    return KB_OK;
}

/* Named cause j to undecided (u), the model's causes kept as its own (model_causes). */
static int undecide(kb_diag_report *rep, size_t j, const kb_diag_undecided *u)
{
    kb_diag_undecided *nu = realloc(rep->undecided, sizeof *nu * (rep->nundecided + 1));
    if (!nu)
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    rep->undecided = nu;
    rep->undecided[rep->nundecided++] = *u;
    if (!rep->model_causes) {
        rep->model_causes = malloc(sizeof *rep->model_causes * rep->ncauses);
        if (!rep->model_causes)
            return kb_error(KB_ENOMEM, "diagnose: out of memory");
        memcpy(rep->model_causes, rep->causes, sizeof *rep->causes * rep->ncauses);
        rep->nmodel_causes = rep->ncauses;
    }
    memmove(&rep->causes[j], &rep->causes[j + 1], sizeof rep->causes[0] * (rep->ncauses - j - 1));
    rep->ncauses--;
    return KB_OK;
}

/* A rival in place of named cause e (selected in round `round`): a member of e's family
 * (another form of the same physics; an effect of another family in e's place is
 * another physics, which its own rounds judged) that was no candidate of e's round (one
 * that was, the round's paired test judged: a Dahl friction whose rho the data did not
 * determine beside a Coulomb level, EMPS), not a refinement of e nor what e refines
 * (that pair the refinement's own test judged), a candidate of the last round whose own
 * tests of form (resolved, physical, base physical) it passed there, its theta as found
 * there. Returns 0 when f is no such rival. */
static int in_place(const kb_diag_report *rep, kb_effect e, int round, kb_effect f, double *theta)
{
    const unsigned form = 1u << KB_DIAG_TEST_RESOLVED | 1u << KB_DIAG_TEST_PHYSICAL | 1u << KB_DIAG_TEST_BASE;
    const effect_ops *op = kbd_effect(f);
    int last = -1;
    int fam = kbd_effect(e)->family; /* (the comment before KBD_FAMILIES above) */
    if (fam == FAM_NONE || op->family != fam || kbd_refined(f) == (int)e || kbd_refined(e) == (int)f)
        return 0;
    for (size_t i = 0; i < rep->ntested; i++) {
        last = rep->tested[i].round > last ? rep->tested[i].round : last;
        if (rep->tested[i].round == round && rep->tested[i].effect == f)
            return 0;
    }
    for (size_t i = 0; i < rep->ntested; i++) {
        const kb_diag_effect *t = &rep->tested[i];
        if (t->round != last || t->effect != f || !strcmp(t->verdict, "confounded") ||
            (t->failed & form) || !(t->tested & form))
            continue;
        *theta = 0;
        for (int q = 0; op->search && q < t->nparam; q++)
            if (!strcmp(t->param[q].name, op->theta_name))
                *theta = t->param[q].value;
        return !op->search || *theta > 0;
    }
    return 0;
}

/* One held-out test (--validate): a named cause that another explanation replaces as
 * well is not settled by it. The final model with the cause swapped for a candidate of
 * the last round that passed its own tests of form (in_place), refitted: when its
 * held-out error is within min_gain of the final model's, the two are undecided ("a
 * friction flat in speed or a peak at low speed: a test at other speeds would").
 * The rounds compare candidates of the same round only, and an effect that sits on
 * another (.above: a Stribeck peak on a Coulomb level) is never one of its round: so
 * hysteresis beside a Coulomb level was named on one MR damper test (v0_e9_1) where
 * a Stribeck peak in the level's place predicted as well, and the other tests held
 * out, and the folds, named hysteresis alone. */
int kbd_rival_answers(ctx *c, kb_diag_report *rep, const spec *model)
{
    double ho, ss, th;
    int rc = heldout_sum(c, model, &ho);
    kb_diag_undecided u;
    for (size_t j = 0; j < rep->ncauses && !rc; j++) {
        kb_effect e = rep->causes[j].effect;
        int i = -1;
        for (int k = 0; k < model->n; k++)
            i = model->a[k].e == e ? k : i;
        memset(&u, 0, sizeof u);
        u.effect = e;
        u.time_corr = NAN;
        for (int f = 0; i >= 0 && f < KB_EFFECT_COUNT && !rc; f++) {
            spec sw = *model;
            if (kbd_spec_has(model, (kb_effect)f) || !in_place(rep, e, rep->causes[j].round, (kb_effect)f, &th))
                continue;
            sw.a[i].e = (kb_effect)f, sw.a[i].theta = th;
            if (kbd_refined((kb_effect)f) >= 0)
                kbd_spec_remove(&sw, (kb_effect)kbd_refined((kb_effect)f));
            if (kbd_spec_kz(c, &sw) > KZ_MAX || (rc = heldout_sum(c, &sw, &ss)) || !(ss / ho - 1 <= c->opt->min_gain))
                continue;
            char ex[160];
            experiment(c, e, (kb_effect)f, ex, sizeof ex);
            kbd_progress(c, "  %s in place of %s predicts the held-out data as well (%+.2f %%): undecided",
                         kb_effect_name((kb_effect)f), kb_effect_name(e), 100 * (ss / ho - 1));
            if (!u.rivals)
                snprintf(u.why, sizeof u.why,
                         "%s or %s: the model with %s in place of %s predicts the held-out data as well (held-out "
                         "error %+.1f %%): this record does not tell them apart; %s",
                         kb_effect_name(e), kb_effect_name((kb_effect)f), kb_effect_name((kb_effect)f),
                         kb_effect_name(e), 100 * (ss / ho - 1), ex);
            u.rivals |= KB_EFFECT_BIT(f);
        }
        if (u.rivals && (rc = undecide(rep, j--, &u)))
            break;
    }
    c->cache_valid = 0;
    c->cur_ok = 0;
    return rc;
}
