/* kb_diagnose.c — the diagnosis engine (SPEC §7–§9; kneebench-diagnose(1)).
 *
 * Structure of every fit. Runs are grouped by dial setting g. The model force is
 *     F = A_g(theta) beta_g + Z(theta) gamma
 * with A_g the base design (kb_model_design on the phase weights), beta_g the base
 * coefficients of group g, Z the regressors of the effects in the model (shared by all
 * groups: one friction level, one mass, one lag for the whole campaign) and theta the
 * parameters inside the effects (time constants, friction velocity, hum frequency,
 * switch constants). For fixed theta this is linear; gamma is found after projecting
 * Z and F on the orthogonal complement of each group's base design (Frisch–Waugh–
 * Lovell), which is exact and keeps every problem small (a few hundred rows by 12
 * columns per group instead of the whole block-diagonal system). theta is found by a
 * 1-D search of the fit-set residual sum of squares (grid, then Brent via GSL).
 *
 * force_lag is applied to the whole design (the lag is linear: lag(A b + Z g) =
 * lag(A) b + lag(Z) g); latch_delay and the switch constants change the weights;
 * viscosity_drift scales the damping columns of the base design by (1 + beta t), so the
 * drift multiplies whatever c_p the fit finds (SPEC §7) instead of c_p fixed from an
 * earlier fit.
 */
#include "kb_diagnose.h"

#include <dlfcn.h>
#include <gsl/gsl_errno.h>
#include <gsl/gsl_fft_real.h>
#include <gsl/gsl_min.h>
#include <gsl/gsl_rng.h>
#include <gsl/gsl_sort.h>
#include <hdf5.h>
#include <hdf5_hl.h>
#include <lapacke.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_h5.h"
#include "kb_signal.h"

#define KZ_MAX 16
#define ROLE_UNUSED 0
#define ROLE_FIT 1
#define ROLE_HELDOUT 2
#define ROLE_OTHER 3

/* ---------------------------------------------------------------- effects table */

typedef struct effect_def {
    const char *name;
    int search;          /* 0: linear only; 1: log-scale search; 2: linear-scale search */
    double lo, hi;       /* search range of theta */
    const char *theta_name, *theta_unit;
    int needs_latch;     /* only for models with a latch (2- and 4-phase) */
    int xfit;            /* theta by cross-fitting on the held-out halves (see below) */
} effect_def;

static const effect_def effect_defs[KB_EFFECT_COUNT] = {
    [KB_EFFECT_COULOMB] = {"coulomb_friction", 1, 1e-4, 3e-2, "vc", "m/s", 0},
    [KB_EFFECT_ASYMMETRIC] = {"asymmetric_friction", 1, 1e-4, 3e-2, "vc", "m/s", 0},
    [KB_EFFECT_QUADRATIC] = {"quadratic_damping", 0, 0, 0, NULL, NULL, 0},
    [KB_EFFECT_LATCH_DELAY] = {"latch_delay", 1, 1e-4, 0.5, "tau", "s", 1, 1},
    [KB_EFFECT_FORCE_LAG] = {"force_lag", 1, 1e-5, 0.1, "tau", "s", 0},
    [KB_EFFECT_INERTIA] = {"inertia", 0, 0, 0, NULL, NULL, 0},
    /* range: +-1.5 / (longest run) at search time (search_theta_win) */
    [KB_EFFECT_VISCOSITY] = {"viscosity_drift", 2, -0.2, 0.2, "beta", "1/s", 0},
    [KB_EFFECT_OFFSET_DRIFT] = {"offset_drift", 0, 0, 0, NULL, NULL, 0},
    [KB_EFFECT_MAINS_HUM] = {"mains_hum", 2, 49.0, 61.0, "f", "Hz", 0},
    [KB_EFFECT_STIFFNESS2] = {"stiffness_nonlinear", 0, 0, 0, NULL, NULL, 0},
    [KB_EFFECT_SWITCH_XHY] = {"switch_x_hy", 2, 0.0, 3e-4, "x_hy", "m", 1},
    [KB_EFFECT_SWITCH_X0] = {"switch_x0", 1, 2e-6, 2e-4, "x0", "m", 1},
    [KB_EFFECT_SWITCH_V0] = {"switch_v0", 1, 2e-4, 2e-2, "v0", "m/s", 1},
    [KB_EFFECT_LATCH_RESET] = {"latch_reset", 1, 1e-4, 0.5, "tau", "s", 1, 1},
};

const char *kb_effect_name(kb_effect e)
{
    return (unsigned)e < KB_EFFECT_COUNT ? effect_defs[e].name : "unknown";
}

int kb_effect_parse(const char *name, kb_effect *out)
{
    for (int e = 0; e < KB_EFFECT_COUNT; e++)
        if (!strcmp(name, effect_defs[e].name)) {
            *out = (kb_effect)e;
            return KB_OK;
        }
    return kb_error(KB_EINVAL, "unknown effect '%s'", name);
}

void kb_diag_options_default(kb_diag_options *o)
{
    memset(o, 0, sizeof *o);
    o->model = KB_MODEL_4PHASE;
    o->sw = kb_switch_default();
    o->max_causes = 6;
    o->alpha = 0.01;
    o->min_gain = 0.02;
    o->min_explained = 1e-5;
    o->confound_r2 = 0.995;
    o->n_boot = 2000;
    o->seed = 20261213UL;
    o->check_stability = 1;
    o->all_cycles = 1;
    /* The switch constants are tested only on request: see kneebench-diagnose(1). */
    o->effects = ((1u << KB_EFFECT_COUNT) - 1) & ~((1u << KB_EFFECT_SWITCH_XHY) | (1u << KB_EFFECT_SWITCH_X0) |
                                                   (1u << KB_EFFECT_SWITCH_V0) | (1u << KB_EFFECT_LATCH_RESET));
}

/* ---------------------------------------------------------------- working state */

typedef struct act {
    kb_effect e;
    double theta;
} act;

typedef struct spec {
    int n;
    act a[KB_EFFECT_COUNT];
} spec;

typedef struct drun {
    const kb_run *r;
    int group, role;
    int gait;             /* 1: gait cycles; 0: one record (imported) */
    size_t n;             /* whole run */
    double *xs[2], *v[2], *acc[2]; /* smoothed position, velocity, acceleration per estimate */
    size_t w0, nw;        /* work window [w0, w0 + nw) */
    unsigned char *sel;   /* nw: sample is in the fit or evaluation selection */
    double *Wdef[2];      /* nw x np: weights with the default switch constants */
    double *W, *A, *Z;    /* scratch shared by all runs (ctx), used right after building:
                             weights of the spec, base design, effect columns */
    double *e_base, *e_cur, *e_new, *p_base, *p_ext;
    int *block;           /* nw: bootstrap block of held-out samples (-1 otherwise) */
    int half;             /* held-out half for cross-fitting (0 or 1) */
} drun;

typedef struct dgroup {
    int df, de;
    size_t nfit;          /* fit rows */
    double *A, *y, *Z, *U; /* nfit x nb, nfit, nfit x KZ_MAX, nfit x nb */
    int rank;
    double *yt;           /* y projected off the base (nfit) */
    double beta[3 * KB_MODEL_MAX_PHASES], se[3 * KB_MODEL_MAX_PHASES];
} dgroup;

typedef struct ctx {
    const kb_diag_options *opt;
    kb_model_kind kind;
    int np, nb;
    size_t nruns;
    drun *runs;
    size_t ngroups;
    dgroup *g;
    int alt;              /* which velocity estimate is in use */
    kb_lsq *lsq;
    size_t nfit_total, nmax_run;
    double *Zt, *yt, *scratchW, *svd_a, *svd_s, *svd_vt, *tmp;
    double *sW, *sA, *sZ; /* per-run scratch, one window long */
    /* cache of the base projection */
    int cache_valid;
    kb_switch_params cache_sw;
    double cache_lag, cache_visc;
    int cache_alt;
    /* bootstrap */
    int nblocks;
    double block_s;
    double *bs_cur, *bs_new; /* per block sums of squared errors */
    gsl_rng *rng;
    double ho_var;
    int halves;           /* held-out runs fall into two halves (cross-fitting) */
    double *xfit_e;       /* sum of nw over runs: scratch for cross-fitted errors */
    double dt_med;        /* typical sample period of the fit runs [s] */
    double t_max;         /* longest run time of the evaluated runs [s] */
    char msg[256];
    char vdesc[96];
} ctx;

typedef struct fitres {
    int kz;
    double gamma[KZ_MAX], se[KZ_MAX];
    double rss;           /* fit set */
    double r2col[KZ_MAX]; /* R² of each effect column on everything else */
    int rank_ok;
} fitres;

static void progress(ctx *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void progress(ctx *c, const char *fmt, ...)
{
    va_list ap;
    if (!c->opt->progress)
        return;
    va_start(ap, fmt);
    vsnprintf(c->msg, sizeof c->msg, fmt, ap);
    va_end(ap);
    c->opt->progress(c->opt->progress_ctx, c->msg);
}

static int ncols_of(const ctx *c, kb_effect e)
{
    switch (e) {
    case KB_EFFECT_COULOMB:
    case KB_EFFECT_INERTIA:
    case KB_EFFECT_OFFSET_DRIFT:
    case KB_EFFECT_STIFFNESS2: return 1;
    case KB_EFFECT_ASYMMETRIC:
    case KB_EFFECT_MAINS_HUM: return 2;
    case KB_EFFECT_QUADRATIC:
        /* not in hyperextension: the piston is (nearly) still there, v|v| ~ 0, and the
         * column only soaks up switch-transition error */
        return c->kind == KB_MODEL_4PHASE ? 3 : c->np;
    default: return 0;
    }
}

static int spec_kz(const ctx *c, const spec *s)
{
    int k = 0;
    for (int i = 0; i < s->n; i++)
        k += ncols_of(c, s->a[i].e);
    return k;
}

/* Switch constants, lag and viscosity drift implied by a spec. */
static void spec_derive(const ctx *c, const spec *s, kb_switch_params *sw, double *lag, double *visc)
{
    *sw = c->opt->sw;
    *lag = 0;
    *visc = 0;
    for (int i = 0; i < s->n; i++) {
        double th = s->a[i].theta;
        switch (s->a[i].e) {
        case KB_EFFECT_LATCH_DELAY: sw->k_set = 1.0 / th; break;
        case KB_EFFECT_LATCH_RESET: sw->k_reset = 1.0 / th; break;
        case KB_EFFECT_SWITCH_XHY: sw->x_hy = th; break;
        case KB_EFFECT_SWITCH_X0: sw->x0 = th; break;
        case KB_EFFECT_SWITCH_V0: sw->v0 = th; break;
        case KB_EFFECT_FORCE_LAG: *lag = th; break;
        case KB_EFFECT_VISCOSITY: *visc = th; break;
        default: break;
        }
    }
}

static int sw_equal(const kb_switch_params *a, const kb_switch_params *b)
{
    return a->v0 == b->v0 && a->x0 == b->x0 && a->x_hy == b->x_hy && a->k_set == b->k_set &&
           a->k_reset == b->k_reset;
}

/* First-order lag of a column sampled at times t, the input taken linear between
 * samples (exact for ramps: a ramp comes out delayed by exactly tau), started
 * settled on its first value. stride: distance between consecutive samples. */
static void lag_filter(size_t n, const double *t, double tau, double *col, size_t stride)
{
    if (n == 0 || !(tau > 0))
        return;
    double y = col[0], uprev = col[0], dtp = -1, al = 0;
    for (size_t i = 1; i < n; i++) {
        double dt = t[i] - t[i - 1];
        if (dt != dtp) /* uniform sampling: one exp per column */
            al = exp(-dt / tau), dtp = dt;
        double u = col[i * stride];
        y = al * y + u - al * uprev - (u - uprev) * (tau / dt) * (1.0 - al);
        uprev = u;
        col[i * stride] = y;
    }
}

/* Weights over the window for switch constants sw (the latch integrated over the whole
 * run from its start, SPEC §4). */
static int weights_for(ctx *c, drun *d, const kb_switch_params *sw, const double **Wout)
{
    if (sw_equal(sw, &c->opt->sw) && c->alt == 0) {
        *Wout = d->Wdef[0];
        return KB_OK;
    }
    int rc = kb_model_weights(c->kind, sw, d->n, d->r->time, d->xs[c->alt], d->v[c->alt], c->scratchW, NULL);
    if (rc)
        return rc;
    memcpy(d->W, c->scratchW + d->w0 * (size_t)c->np, sizeof(double) * d->nw * (size_t)c->np);
    *Wout = d->W;
    return KB_OK;
}

/* Base design A and effect columns Z of one run window for a spec. */
static int build_run(ctx *c, drun *d, const spec *s, int want_A, int kz)
{
    kb_switch_params sw;
    double lag, visc;
    const double *W;
    int rc;
    size_t nw = d->nw, w0 = d->w0;
    const double *t = d->r->time + w0, *x = d->xs[c->alt] + w0, *v = d->v[c->alt] + w0,
                 *a = d->acc[c->alt] + w0;
    int np = c->np;

    spec_derive(c, s, &sw, &lag, &visc);
    if ((rc = weights_for(c, d, &sw, &W)))
        return rc;
    if (want_A) {
        kb_model_design(c->kind, nw, W, x, v, d->A);
        /* viscosity_drift: c_p (1 + beta t), every phase, t from run start */
        if (visc != 0)
            for (size_t i = 0; i < nw; i++)
                for (int p = 0; p < np; p++)
                    d->A[i * c->nb + KB_COEF_PER_PHASE * p + KB_COEF_C] *= 1.0 + visc * t[i];
        if (lag > 0)
            for (int j = 0; j < c->nb; j++)
                lag_filter(nw, t, lag, d->A + j, (size_t)c->nb);
    }
    if (kz == 0)
        return KB_OK;
    int col = 0;
    for (int k = 0; k < s->n; k++) {
        double th = s->a[k].theta;
        double *Z = d->Z;
        switch (s->a[k].e) {
        case KB_EFFECT_COULOMB:
            for (size_t i = 0; i < nw; i++)
                Z[i * kz + col] = tanh(v[i] / th);
            break;
        case KB_EFFECT_ASYMMETRIC:
            for (size_t i = 0; i < nw; i++) {
                double T = tanh(v[i] / th);
                Z[i * kz + col] = T > 0 ? T : 0;
                Z[i * kz + col + 1] = T < 0 ? T : 0;
            }
            break;
        case KB_EFFECT_QUADRATIC:
            for (size_t i = 0; i < nw; i++)
                for (int p = 0; p < ncols_of(c, KB_EFFECT_QUADRATIC); p++)
                    Z[i * kz + col + p] = W[i * np + p] * v[i] * fabs(v[i]);
            break;
        case KB_EFFECT_INERTIA:
            for (size_t i = 0; i < nw; i++)
                Z[i * kz + col] = a[i];
            break;
        case KB_EFFECT_OFFSET_DRIFT:
            for (size_t i = 0; i < nw; i++)
                Z[i * kz + col] = t[i];
            break;
        case KB_EFFECT_MAINS_HUM:
            for (size_t i = 0; i < nw; i++) {
                double ph = 2 * M_PI * th * t[i];
                Z[i * kz + col] = sin(ph);
                Z[i * kz + col + 1] = cos(ph);
            }
            break;
        case KB_EFFECT_STIFFNESS2:
            for (size_t i = 0; i < nw; i++)
                Z[i * kz + col] = x[i] * x[i];
            break;
        default: break;
        }
        col += ncols_of(c, s->a[k].e);
    }
    /* The lag belongs to the cylinder and the load path (compliance, entrained air):
     * the cylinder's force effects go through it; mains hum and load-cell drift enter
     * the signal chain after it, so they do not. */
    if (lag > 0) {
        col = 0;
        for (int k = 0; k < s->n; k++) {
            int nc = ncols_of(c, s->a[k].e);
            if (s->a[k].e != KB_EFFECT_MAINS_HUM && s->a[k].e != KB_EFFECT_OFFSET_DRIFT)
                for (int j = col; j < col + nc; j++)
                    lag_filter(nw, t, lag, d->Z + j, (size_t)kz);
            col += nc;
        }
    }
    return KB_OK;
}

/* Orthonormal basis U of each group's base design (thin SVD of the column-scaled fit
 * rows, LAPACK dgesdd; directions below 1e-10 s_max dropped, so a phase absent from a
 * group's fit data costs rank, not accuracy) and the force projected off it. */
static int base_projection(ctx *c, const spec *s)
{
    kb_switch_params sw;
    double lag, visc;
    int nb = c->nb, rc;

    spec_derive(c, s, &sw, &lag, &visc);
    if (c->cache_valid && sw_equal(&sw, &c->cache_sw) && lag == c->cache_lag && visc == c->cache_visc &&
        c->alt == c->cache_alt)
        return KB_OK;
    for (size_t gi = 0; gi < c->ngroups; gi++)
        c->g[gi].nfit = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != ROLE_FIT)
            continue;
        if ((rc = build_run(c, d, s, 1, 0)))
            return rc;
        dgroup *g = &c->g[d->group];
        for (size_t i = 0; i < d->nw; i++) {
            if (!d->sel[i])
                continue;
            memcpy(g->A + g->nfit * nb, d->A + i * nb, sizeof(double) * nb);
            g->y[g->nfit] = d->r->force[d->w0 + i];
            g->nfit++;
        }
    }
    for (size_t gi = 0; gi < c->ngroups; gi++) {
        dgroup *g = &c->g[gi];
        size_t m = g->nfit;
        double scale[3 * KB_MODEL_MAX_PHASES];
        if (m < (size_t)nb)
            return kb_error(KB_EINVAL, "dial setting F%03dE%03d: %zu fit samples for %d coefficients",
                            g->df, g->de, m, nb);
        for (int j = 0; j < nb; j++) {
            double ss = 0;
            for (size_t i = 0; i < m; i++)
                ss += g->A[i * nb + j] * g->A[i * nb + j];
            scale[j] = ss > 0 ? sqrt(ss) : 1.0;
        }
        for (size_t i = 0; i < m; i++)
            for (int j = 0; j < nb; j++)
                c->svd_a[i * nb + j] = g->A[i * nb + j] / scale[j];
        lapack_int info = LAPACKE_dgesdd(LAPACK_ROW_MAJOR, 'S', (lapack_int)m, nb, c->svd_a, nb, c->svd_s,
                                         g->U, nb, c->svd_vt, nb);
        if (info != 0)
            return kb_error(KB_ENUMERIC, "dial setting F%03dE%03d: SVD of the base design failed (%d)",
                            g->df, g->de, (int)info);
        g->rank = 0;
        for (int j = 0; j < nb; j++)
            if (c->svd_s[j] > 1e-10 * c->svd_s[0])
                g->rank++;
        /* yt = y - U_r U_r^T y */
        for (size_t i = 0; i < m; i++)
            g->yt[i] = g->y[i];
        for (int k = 0; k < g->rank; k++) {
            double dot = 0;
            for (size_t i = 0; i < m; i++)
                dot += g->U[i * nb + k] * g->y[i];
            for (size_t i = 0; i < m; i++)
                g->yt[i] -= dot * g->U[i * nb + k];
        }
    }
    c->cache_valid = 1;
    c->cache_sw = sw;
    c->cache_lag = lag;
    c->cache_visc = visc;
    c->cache_alt = c->alt;
    return KB_OK;
}

/* Fit a spec on the fit set: shared effect coefficients gamma (with standard errors
 * and each column's R² on the base design and the other columns), fit RSS. */
static int fit_spec(ctx *c, const spec *s, fitres *fr)
{
    int rc, kz = spec_kz(c, s), nb = c->nb;
    memset(fr, 0, sizeof *fr);
    fr->kz = kz;
    if (kz > KZ_MAX)
        return kb_error(KB_EINVAL, "too many effect columns (%d)", kz);
    if ((rc = base_projection(c, s)))
        return rc;
    if (kz == 0) {
        double rss = 0;
        for (size_t gi = 0; gi < c->ngroups; gi++)
            for (size_t i = 0; i < c->g[gi].nfit; i++)
                rss += c->g[gi].yt[i] * c->g[gi].yt[i];
        fr->rss = rss;
        fr->rank_ok = 1;
        return KB_OK;
    }
    /* effect columns on the fit rows, group by group */
    for (size_t gi = 0; gi < c->ngroups; gi++)
        c->g[gi].nfit = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != ROLE_FIT)
            continue;
        if ((rc = build_run(c, d, s, 0, kz)))
            return rc;
        dgroup *g = &c->g[d->group];
        for (size_t i = 0; i < d->nw; i++) {
            if (!d->sel[i])
                continue;
            memcpy(g->Z + g->nfit * kz, d->Z + i * kz, sizeof(double) * kz);
            g->nfit++;
        }
    }
    double sstot[KZ_MAX] = {0};
    size_t N = 0;
    for (size_t gi = 0; gi < c->ngroups; gi++) {
        dgroup *g = &c->g[gi];
        size_t m = g->nfit;
        for (int j = 0; j < kz; j++) {
            double mean = 0, ss = 0;
            for (size_t i = 0; i < m; i++)
                mean += g->Z[i * kz + j];
            mean /= (double)m;
            for (size_t i = 0; i < m; i++) {
                double dz = g->Z[i * kz + j] - mean;
                ss += dz * dz;
            }
            sstot[j] += ss;
        }
        for (size_t i = 0; i < m; i++) {
            memcpy(c->Zt + (N + i) * kz, g->Z + i * kz, sizeof(double) * kz);
            c->yt[N + i] = g->yt[i];
        }
        for (int k = 0; k < g->rank; k++)
            for (int j = 0; j < kz; j++) {
                double dot = 0;
                for (size_t i = 0; i < m; i++)
                    dot += g->U[i * nb + k] * g->Z[i * kz + j];
                for (size_t i = 0; i < m; i++)
                    c->Zt[(N + i) * kz + j] -= dot * g->U[i * nb + k];
            }
        N += m;
    }
    kb_lsq_info info;
    rc = kb_lsq_solve(c->lsq, N, (size_t)kz, c->Zt, c->yt, 0, fr->gamma, fr->se, &info);
    if (rc && rc != KB_ERANK)
        return rc;
    fr->rank_ok = rc == KB_OK;
    kb_error_clear();
    fr->rss = info.rss;
    /* Standard errors: degrees of freedom of the whole problem, not just gamma's. */
    size_t pt = (size_t)kz;
    for (size_t gi = 0; gi < c->ngroups; gi++)
        pt += (size_t)c->g[gi].rank;
    double dof_fix = N > pt ? sqrt((double)(N - kz) / (double)(N - pt)) : NAN;
    for (int j = 0; j < kz; j++)
        fr->se[j] *= dof_fix;
    /* R² of each column on the base and the other columns: from the inverse Gram
     * matrix of the projected columns, 1/(G^-1)_jj is the residual sum of squares of
     * column j regressed on the others (ratio to its centred sum of squares). */
    double G[KZ_MAX * KZ_MAX];
    for (int j = 0; j < kz; j++)
        for (int k = 0; k <= j; k++) {
            double sum = 0;
            for (size_t i = 0; i < N; i++)
                sum += c->Zt[i * kz + j] * c->Zt[i * kz + k];
            G[j * kz + k] = G[k * kz + j] = sum;
        }
    double Gs[KZ_MAX * KZ_MAX], dsc[KZ_MAX];
    for (int j = 0; j < kz; j++)
        dsc[j] = G[j * kz + j] > 0 ? sqrt(G[j * kz + j]) : 1;
    for (int j = 0; j < kz; j++)
        for (int k = 0; k < kz; k++)
            Gs[j * kz + k] = G[j * kz + k] / (dsc[j] * dsc[k]);
    int ok = LAPACKE_dpotrf(LAPACK_ROW_MAJOR, 'L', kz, Gs, kz) == 0 &&
             LAPACKE_dpotri(LAPACK_ROW_MAJOR, 'L', kz, Gs, kz) == 0;
    for (int j = 0; j < kz; j++) {
        double resid = ok ? 1.0 / (Gs[j * kz + j] / (dsc[j] * dsc[j])) : 0;
        if (ok && !(Gs[j * kz + j] > 0))
            resid = 0;
        fr->r2col[j] = sstot[j] > 0 ? 1.0 - resid / sstot[j] : 1.0;
        if (fr->r2col[j] < 0)
            fr->r2col[j] = 0;
    }
    return KB_OK;
}

/* After fit_spec: base coefficients per group given gamma, and predictions with their
 * errors on every run window (into d->e_new, and force into d->p_ext). */
static int predict_spec_roles(ctx *c, const spec *s, const fitres *fr, int heldout_only);
static int predict_spec(ctx *c, const spec *s, const fitres *fr) { return predict_spec_roles(c, s, fr, 0); }

static int predict_spec_roles(ctx *c, const spec *s, const fitres *fr, int heldout_only)
{
    int rc, kz = fr->kz, nb = c->nb;
    kb_lsq_info info;
    /* base_projection left the fit rows of A_g, y_g (and fit_spec Z_g) in place */
    for (size_t gi = 0; gi < c->ngroups; gi++) {
        dgroup *g = &c->g[gi];
        for (size_t i = 0; i < g->nfit; i++) {
            double r = g->y[i];
            for (int j = 0; j < kz; j++)
                r -= g->Z[i * kz + j] * fr->gamma[j];
            c->tmp[i] = r;
        }
        rc = kb_lsq_solve(c->lsq, g->nfit, (size_t)nb, g->A, c->tmp, 0, g->beta, g->se, &info);
        if (rc && rc != KB_ERANK)
            return rc;
        kb_error_clear();
    }
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role == ROLE_UNUSED || (heldout_only && d->role != ROLE_HELDOUT))
            continue;
        if ((rc = build_run(c, d, s, 1, kz)))
            return rc;
        const dgroup *g = &c->g[d->group];
        for (size_t i = 0; i < d->nw; i++) {
            double f = 0;
            for (int j = 0; j < nb; j++)
                f += d->A[i * nb + j] * g->beta[j];
            for (int j = 0; j < kz; j++)
                f += d->Z[i * kz + j] * fr->gamma[j];
            d->p_ext[i] = f;
            d->e_new[i] = d->r->force[d->w0 + i] - f;
        }
    }
    return KB_OK;
}

/* ---------------------------------------------------------------- 1-D search */

typedef struct sctx {
    ctx *c;
    spec s;   /* the trial spec; the candidate is its last entry */
    int bad;
    int mode; /* 0: fit-set RSS; 1, 2: held-out squared error of half 0, 1; 3: both */
} sctx;

static double search_obj(double th, void *p)
{
    sctx *sc = p;
    fitres fr;
    sc->s.a[sc->s.n - 1].theta = th;
    if (fit_spec(sc->c, &sc->s, &fr)) {
        sc->bad = 1;
        return HUGE_VAL;
    }
    if (sc->mode == 0)
        return fr.rss;
    if (predict_spec_roles(sc->c, &sc->s, &fr, 1)) {
        sc->bad = 1;
        return HUGE_VAL;
    }
    double ss = 0;
    for (size_t r = 0; r < sc->c->nruns; r++) {
        drun *d = &sc->c->runs[r];
        if (d->role != ROLE_HELDOUT || (sc->mode != 3 && d->half != sc->mode - 1))
            continue;
        for (size_t i = 0; i < d->nw; i++)
            if (d->block[i] >= 0)
                ss += d->e_new[i] * d->e_new[i];
    }
    return ss;
}

static double to_u(const effect_def *ed, double th) { return ed->search == 1 ? log(th) : th; }
static double from_u(const effect_def *ed, double u) { return ed->search == 1 ? exp(u) : u; }

static double search_obj_u(double u, void *p)
{
    sctx *sc = p;
    const effect_def *ed = &effect_defs[sc->s.a[sc->s.n - 1].e];
    return search_obj(from_u(ed, u), p);
}

/* Grid over [lo, hi] (log or linear), then Brent on the bracket around the best grid
 * point (GSL). Also returns the curvature of the RSS in theta at the minimum (for the
 * parameter's standard error), by a central second difference. */
static int search_theta_win(ctx *c, spec *s, int mode, double wl, double wh, double *theta, double *rss_out,
                            double *curv);
static int search_theta(ctx *c, spec *s, double *theta, double *rss_out, double *curv)
{
    return search_theta_win(c, s, 0, 0, 0, theta, rss_out, curv);
}
static int search_theta_mode(ctx *c, spec *s, int mode, double *theta, double *rss_out, double *curv)
{
    return search_theta_win(c, s, mode, 0, 0, theta, rss_out, curv);
}

/* wl < wh > 0: search only theta in [wl, wh] (with fewer grid points). */
static int search_theta_win(ctx *c, spec *s, int mode, double wl, double wh, double *theta, double *rss_out,
                            double *curv)
{
    sctx sc = {c, *s, 0, mode};
    act *ca = &sc.s.a[sc.s.n - 1];
    const effect_def *ed = &effect_defs[ca->e];
    double lo = to_u(ed, ed->lo), hi = to_u(ed, ed->hi);
    int ng = 14;
    double gu[256], gf[256];
    int nwin = 1;
    double wlo[2] = {lo}, whi[2] = {hi};

    if (ca->e == KB_EFFECT_MAINS_HUM) {
        /* mains at 50 or 60 Hz, +-1 Hz. The fit RSS ripples in f with period ~1/record,
         * so first a periodogram of the current fit residual on a 0.005 Hz grid (cheap:
         * no refit), then full fits around its peak. */
        enum { NF = 401 };
        double bestP = -1, f0 = 50;
        static double P[2][NF];
        memset(P, 0, sizeof P);
        for (size_t r = 0; r < c->nruns; r++) {
            drun *d = &c->runs[r];
            if (d->role != ROLE_FIT)
                continue;
            double a[2][NF], b[2][NF];
            memset(a, 0, sizeof a);
            memset(b, 0, sizeof b);
            for (size_t k = 0; k < d->nw; k++) {
                if (!d->sel[k])
                    continue;
                double tk = d->r->time[d->w0 + k], e = d->e_cur[k];
                /* exp(i 2 pi f t) stepped in f by a rotor: two sincos per sample
                 * instead of one per sample and frequency */
                double sd = sin(2 * M_PI * 0.005 * tk), cd = cos(2 * M_PI * 0.005 * tk);
                for (int w = 0; w < 2; w++) {
                    double f = w ? 59.0 : 49.0, sn = sin(2 * M_PI * f * tk), cs = cos(2 * M_PI * f * tk);
                    for (int i = 0; i < NF; i++) {
                        a[w][i] += e * sn;
                        b[w][i] += e * cs;
                        double s2 = sn * cd + cs * sd;
                        cs = cs * cd - sn * sd;
                        sn = s2;
                    }
                }
            }
            for (int w = 0; w < 2; w++)
                for (int i = 0; i < NF; i++)
                    P[w][i] += a[w][i] * a[w][i] + b[w][i] * b[w][i];
        }
        for (int w = 0; w < 2; w++)
            for (int i = 0; i < NF; i++)
                if (P[w][i] > bestP)
                    bestP = P[w][i], f0 = (w ? 59.0 : 49.0) + 0.005 * i;
        wlo[0] = f0 - 0.02;
        whi[0] = f0 + 0.02;
        ng = 9;
    }
    if (ca->e == KB_EFFECT_SWITCH_XHY)
        wlo[0] = 0.2 * c->opt->sw.x_hy, whi[0] = 5 * c->opt->sw.x_hy;
    if (ca->e != KB_EFFECT_MAINS_HUM && ca->e != KB_EFFECT_SWITCH_XHY)
        wlo[0] = lo, whi[0] = hi;
    if (ca->e == KB_EFFECT_VISCOSITY && c->t_max > 0) {
        /* damping from 1/2.5 to 2.5 times its start value over the longest run; an odd
         * grid has beta = 0 (no drift) on it */
        wlo[0] = -1.5 / c->t_max;
        whi[0] = 1.5 / c->t_max;
        ng = 15;
    }
    if (wh > wl && wl > 0) {
        wlo[0] = to_u(ed, wl);
        whi[0] = to_u(ed, wh);
        ng = 7;
    }
    double best = HUGE_VAL, bu = wlo[0];
    int bi = 0, bw = 0;
    for (int w = 0; w < nwin; w++)
        for (int i = 0; i < ng; i++) {
            int k = w * ng + i;
            gu[k] = wlo[w] + (whi[w] - wlo[w]) * i / (ng - 1);
            gf[k] = search_obj_u(gu[k], &sc);
            if (gf[k] < best) {
                best = gf[k];
                bu = gu[k];
                bi = i;
                bw = w;
            }
        }
    if (sc.bad && !isfinite(best))
        return kb_error(KB_ENUMERIC, "%s: no valid fit over the search range", ed->name);
    double h = (whi[bw] - wlo[bw]) / (ng - 1);
    /* beta's grid spans both signs, so a step is large against a small drift (1e-2 h
     * would be 5 % of a 0.005 1/s drift); its RSS is smooth and Brent converges fast */
    double tol = (ca->e == KB_EFFECT_VISCOSITY ? 1e-3 : 1e-2) * h;
    if (bi > 0 && bi < ng - 1) {
        int k = bw * ng + bi;
        double a = gu[k - 1], b = gu[k + 1];
        if (gf[k] < gf[k - 1] && gf[k] < gf[k + 1]) {
            gsl_min_fminimizer *m = gsl_min_fminimizer_alloc(gsl_min_fminimizer_brent);
            gsl_function F = {search_obj_u, &sc};
            if (m && gsl_min_fminimizer_set_with_values(m, &F, bu, gf[k], a, gf[k - 1], b, gf[k + 1]) ==
                         GSL_SUCCESS) {
                for (int it = 0; it < 40; it++) {
                    if (gsl_min_fminimizer_iterate(m) != GSL_SUCCESS)
                        break;
                    double l = gsl_min_fminimizer_x_lower(m), u = gsl_min_fminimizer_x_upper(m);
                    if (gsl_min_test_interval(l, u, tol, 0) == GSL_SUCCESS)
                        break;
                }
                bu = gsl_min_fminimizer_x_minimum(m);
                best = gsl_min_fminimizer_f_minimum(m);
            }
            gsl_min_fminimizer_free(m);
        }
    }
    /* curvature in theta (not u) for the standard error (fit-set searches only) */
    double th = from_u(ed, bu);
    if (mode != 0) {
        *curv = NAN;
        *theta = th;
        *rss_out = best;
        return KB_OK;
    }
    double dh = ed->search == 1 ? 0.02 * th : 0.01 * h;
    if (ed->search == 2 && ca->e != KB_EFFECT_MAINS_HUM && dh <= 0)
        dh = 1e-9;
    double fp = search_obj(th + dh, &sc), fm = search_obj(th - dh > 0 || ed->search == 2 ? th - dh : th * 0.98, &sc);
    *curv = (fp - 2 * best + fm) / (dh * dh);
    *theta = th;
    *rss_out = best;
    return KB_OK;
}

/* ---------------------------------------------------------------- bootstrap */

/* Block sums of squared held-out errors for the current (e_cur) and new (e_new)
 * model; gain = 1 - sum new / sum cur. */
static void block_sums(ctx *c)
{
    for (int b = 0; b < c->nblocks; b++)
        c->bs_cur[b] = c->bs_new[b] = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != ROLE_HELDOUT)
            continue;
        for (size_t i = 0; i < d->nw; i++)
            if (d->block[i] >= 0) {
                c->bs_cur[d->block[i]] += d->e_cur[i] * d->e_cur[i];
                c->bs_new[d->block[i]] += d->e_new[i] * d->e_new[i];
            }
    }
}

/* Block bootstrap of the held-out gain: blocks (gait cycles, or time blocks longer
 * than the residual correlation) resampled with replacement, so the serial
 * correlation inside a block is kept. p = share of replicates with gain <= 0. */
static void bootstrap(ctx *c, double *gain, double *p, double *lo, double *hi)
{
    double sc = 0, sn = 0;
    int B = c->opt->n_boot > 0 ? c->opt->n_boot : 2000, nb = c->nblocks, le = 0;
    block_sums(c);
    for (int b = 0; b < nb; b++)
        sc += c->bs_cur[b], sn += c->bs_new[b];
    *gain = sc > 0 ? 1 - sn / sc : 0;
    double *g = malloc(sizeof(double) * (size_t)B);
    if (!g) {
        *p = 1;
        *lo = *hi = NAN;
        return;
    }
    gsl_rng_set(c->rng, c->opt->seed);
    for (int k = 0; k < B; k++) {
        double a = 0, n = 0;
        for (int j = 0; j < nb; j++) {
            int b = (int)gsl_rng_uniform_int(c->rng, (unsigned long)nb);
            a += c->bs_cur[b];
            n += c->bs_new[b];
        }
        g[k] = a > 0 ? 1 - n / a : 0;
        if (g[k] <= 0)
            le++;
    }
    gsl_sort(g, 1, (size_t)B);
    *p = (le + 1.0) / (B + 1.0);
    *lo = g[(int)(0.025 * (B - 1))];
    *hi = g[(int)(0.975 * (B - 1))];
    free(g);
}

/* ---------------------------------------------------------------- candidates */

typedef struct cand_eval {
    int ok;
    act a;
    fitres fr;
    double rss_fit, curv;
    double gain, p, lo, hi, rmse_before, rmse_after;
    double r2max;
    int col0, ncol;
    int xfit;
    double xfit_se;
} cand_eval;

static double heldout_rmse(ctx *c, int which_new)
{
    double ss = 0;
    size_t n = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != ROLE_HELDOUT)
            continue;
        for (size_t i = 0; i < d->nw; i++)
            if (d->block[i] >= 0) {
                double e = which_new ? d->e_new[i] : d->e_cur[i];
                ss += e * e;
                n++;
            }
    }
    return n ? sqrt(ss / (double)n) : NAN;
}

/* Fit the model plus one candidate (searching its inner parameter), predict, and
 * measure the held-out gain against the current model (d->e_cur). */
static int eval_candidate(ctx *c, const spec *model, kb_effect e, cand_eval *ce)
{
    spec s = *model;
    int rc;
    memset(ce, 0, sizeof *ce);
    ce->a.e = e;
    s.a[s.n].e = e;
    s.a[s.n].theta = 0;
    s.n++;
    ce->col0 = spec_kz(c, model);
    ce->ncol = ncols_of(c, e);
    if (effect_defs[e].xfit && c->halves) {
        /* Cross-fitting. A latch rate changes the force only through how far the latch
         * sets within the hyperextension dwell, which is the same in every cycle of
         * one cadence: on the fit cadence alone it is absorbed by the swing-flexion
         * coefficients, only other cadences show it. So tau is chosen on one half of
         * the held-out runs and its gain measured on the other half, both ways; the
         * base is always fitted on the fit set only. */
        double th[2], rr, cv;
        for (int h = 0; h < 2; h++)
            if ((rc = search_theta_mode(c, &s, 1 + h, &th[h], &rr, &cv)))
                return rc;
        double *keep = c->xfit_e;
        for (int h = 0; h < 2; h++) {
            fitres f2;
            s.a[s.n - 1].theta = th[1 - h];
            if ((rc = fit_spec(c, &s, &f2)) || (rc = predict_spec(c, &s, &f2)))
                return rc;
            size_t off = 0;
            for (size_t r = 0; r < c->nruns; r++) {
                drun *d = &c->runs[r];
                if (d->role != ROLE_UNUSED && d->role == ROLE_HELDOUT && d->half == h)
                    memcpy(keep + off, d->e_new, sizeof(double) * d->nw);
                off += d->nw;
            }
        }
        /* the model's own tau: chosen on all held-out runs; its spread between halves
         * is the uncertainty */
        double tl = fmin(th[0], th[1]) / 1.5, th2 = fmax(th[0], th[1]) * 1.5;
        if ((rc = search_theta_win(c, &s, 3, fmax(tl, effect_defs[e].lo), fmin(th2, effect_defs[e].hi),
                                   &s.a[s.n - 1].theta, &rr, &ce->curv)))
            return rc;
        ce->curv = NAN;
        ce->xfit_se = fabs(th[0] - th[1]) / 2;
        ce->a.theta = s.a[s.n - 1].theta;
        if ((rc = fit_spec(c, &s, &ce->fr)) || (rc = predict_spec(c, &s, &ce->fr)))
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
    } else {
        if (effect_defs[e].search) {
            if ((rc = search_theta(c, &s, &s.a[s.n - 1].theta, &ce->rss_fit, &ce->curv)))
                return rc;
        }
        ce->a.theta = s.a[s.n - 1].theta;
        if ((rc = fit_spec(c, &s, &ce->fr)))
            return rc;
        ce->rss_fit = ce->fr.rss;
        if ((rc = predict_spec(c, &s, &ce->fr)))
            return rc;
    }
    ce->r2max = NAN;
    for (int j = 0; j < ce->ncol; j++)
        if (!(ce->r2max >= ce->fr.r2col[ce->col0 + j]))
            ce->r2max = ce->fr.r2col[ce->col0 + j];
    bootstrap(c, &ce->gain, &ce->p, &ce->lo, &ce->hi);
    ce->rmse_before = heldout_rmse(c, 0);
    ce->rmse_after = heldout_rmse(c, 1);
    ce->ok = 1;
    return KB_OK;
}

/* Parameters of an effect in SI from its fitted columns and inner parameter. */
static void effect_params(ctx *c, const cand_eval *ce, double sigma2_fit, double infl, kb_diag_effect *out)
{
    const fitres *fr = &ce->fr;
    const double *gm = fr->gamma + ce->col0, *se = fr->se + ce->col0;
    int k = 0;
    kb_diag_param *P = out->param;
#define ADD(nm, un, val, s)                                                                                  \
    do {                                                                                                     \
        if (k < KB_DIAG_MAX_PARAMS) {                                                                        \
            snprintf(P[k].name, sizeof P[k].name, "%s", nm);                                                 \
            snprintf(P[k].unit, sizeof P[k].unit, "%s", un);                                                 \
            P[k].value = (val);                                                                              \
            P[k].se = (s);                                                                                   \
            k++;                                                                                             \
        }                                                                                                    \
    } while (0)
    /* inner parameter: SE from the curvature of the fit RSS, sigma² (RSS'' / 2)^-1 */
    double th_se = ce->xfit ? ce->xfit_se : ce->curv > 0 ? sqrt(2 * sigma2_fit / ce->curv) * infl : NAN;
    switch (ce->a.e) {
    case KB_EFFECT_COULOMB:
        ADD("Fc", "N", gm[0], se[0] * infl);
        ADD("vc", "m/s", ce->a.theta, th_se);
        break;
    case KB_EFFECT_ASYMMETRIC:
        ADD("Fc_plus", "N", gm[0], se[0] * infl);
        ADD("Fc_minus", "N", gm[1], se[1] * infl);
        ADD("vc", "m/s", ce->a.theta, th_se);
        break;
    case KB_EFFECT_QUADRATIC: {
        char nm[24], det[96] = "phases:";
        for (int p = 0; p < ce->ncol; p++) {
            if (c->np == 1)
                snprintf(nm, sizeof nm, "q");
            else
                snprintf(nm, sizeof nm, "q_%s", kb_model_phase_name(c->kind, p));
            ADD(nm, "N*s^2/m^2", gm[p], se[p] * infl);
            double qmax = 0;
            for (int j = 0; j < ce->ncol; j++)
                qmax = fmax(qmax, fabs(gm[j]));
            if (fabs(gm[p]) > 3 * se[p] * infl && fabs(gm[p]) >= 0.1 * qmax && strlen(det) + 24 < sizeof det) {
                strcat(det, " ");
                strcat(det, kb_model_phase_name(c->kind, p));
            }
        }
        if (c->np > 1)
            snprintf(out->detail, sizeof out->detail, "%s", det);
        break;
    }
    case KB_EFFECT_LATCH_DELAY:
    case KB_EFFECT_FORCE_LAG:
    case KB_EFFECT_LATCH_RESET: ADD("tau", "s", ce->a.theta, th_se); break;
    case KB_EFFECT_INERTIA: ADD("m", "kg", gm[0], se[0] * infl); break;
    case KB_EFFECT_VISCOSITY: ADD("beta", "1/s", ce->a.theta, th_se); break;
    case KB_EFFECT_OFFSET_DRIFT: ADD("d", "N/s", gm[0], se[0] * infl); break;
    case KB_EFFECT_MAINS_HUM: {
        double a = gm[0], b = gm[1], A = hypot(a, b);
        /* a sin + b cos = A sin(2 pi f t + phi) */
        double sA = A > 0 ? sqrt(a * a * se[0] * se[0] + b * b * se[1] * se[1]) / A * infl : NAN;
        ADD("A", "N", A, sA);
        ADD("f", "Hz", ce->a.theta, th_se);
        ADD("phi", "rad", atan2(b, a), A > 0 ? sA / A : NAN);
        break;
    }
    case KB_EFFECT_STIFFNESS2: ADD("k2", "N/m^2", gm[0], se[0] * infl); break;
    case KB_EFFECT_SWITCH_XHY: ADD("x_hy", "m", ce->a.theta, th_se); break;
    case KB_EFFECT_SWITCH_X0: ADD("x0", "m", ce->a.theta, th_se); break;
    case KB_EFFECT_SWITCH_V0: ADD("v0", "m/s", ce->a.theta, th_se); break;
    default: break;
    }
#undef ADD
    out->nparam = k;
}

/* R² of an effect's fitted contribution Z_e gamma_e on the base design and the other
 * effects in the model: near 1 means the model could already produce (almost) the
 * same force, so the data cannot tell the effect from the base (confounding). */
static double contrib_r2(ctx *c, const fitres *fr, int col0, int ncol)
{
    int kz = fr->kz, ko = kz - ncol;
    size_t N = 0;
    double sstot = 0, resid = 0;
    for (size_t gi = 0; gi < c->ngroups; gi++) {
        dgroup *g = &c->g[gi];
        double mean = 0;
        for (size_t i = 0; i < g->nfit; i++) {
            double v = 0;
            for (int j = 0; j < ncol; j++)
                v += g->Z[i * kz + col0 + j] * fr->gamma[col0 + j];
            mean += v;
        }
        mean /= (double)(g->nfit ? g->nfit : 1);
        for (size_t i = 0; i < g->nfit; i++) {
            double v = 0;
            for (int j = 0; j < ncol; j++)
                v += g->Z[i * kz + col0 + j] * fr->gamma[col0 + j];
            sstot += (v - mean) * (v - mean);
        }
        N += g->nfit;
    }
    if (!(sstot > 0))
        return NAN;
    /* contribution projected off the base: Zt_e gamma_e */
    double *cv = c->tmp, *Zo = c->svd_a;
    for (size_t i = 0; i < N; i++) {
        double v = 0;
        for (int j = 0; j < ncol; j++)
            v += c->Zt[i * kz + col0 + j] * fr->gamma[col0 + j];
        cv[i] = v;
    }
    if (ko > 0) {
        double gam[KZ_MAX], se[KZ_MAX];
        kb_lsq_info info;
        for (size_t i = 0; i < N; i++) {
            int q = 0;
            for (int j = 0; j < kz; j++)
                if (j < col0 || j >= col0 + ncol)
                    Zo[i * ko + q++] = c->Zt[i * kz + j];
        }
        int rc = kb_lsq_solve(c->lsq, N, (size_t)ko, Zo, cv, 0, gam, se, &info);
        kb_error_clear();
        if (rc && rc != KB_ERANK)
            return NAN;
        resid = info.rss;
    } else {
        for (size_t i = 0; i < N; i++)
            resid += cv[i] * cv[i];
    }
    double r2 = 1 - resid / sstot;
    return r2 < 0 ? 0 : r2;
}

/* ---------------------------------------------------------------- setup */

static void drun_free(drun *d)
{
    for (int k = 0; k < 2; k++) {
        free(d->xs[k]);
        free(d->v[k]);
        free(d->acc[k]);
        free(d->Wdef[k]);
    }
    free(d->sel);
    free(d->e_base);
    free(d->e_cur);
    free(d->e_new);
    free(d->p_base);
    free(d->p_ext);
    free(d->block);
}

static void ctx_free(ctx *c)
{
    if (c->runs)
        for (size_t r = 0; r < c->nruns; r++)
            drun_free(&c->runs[r]);
    free(c->runs);
    if (c->g)
        for (size_t gi = 0; gi < c->ngroups; gi++) {
            free(c->g[gi].A);
            free(c->g[gi].y);
            free(c->g[gi].Z);
            free(c->g[gi].U);
            free(c->g[gi].yt);
        }
    free(c->g);
    kb_lsq_free(c->lsq);
    free(c->Zt);
    free(c->yt);
    free(c->scratchW);
    free(c->sW);
    free(c->sA);
    free(c->sZ);
    free(c->svd_a);
    free(c->svd_s);
    free(c->svd_vt);
    free(c->tmp);
    free(c->bs_cur);
    free(c->bs_new);
    free(c->xfit_e);
    if (c->rng)
        gsl_rng_free(c->rng);
}

static int max_cycle(const kb_run *r)
{
    int m = -1;
    for (size_t i = 0; i < r->n; i++)
        if (r->cycle[i] > m)
            m = r->cycle[i];
    return m;
}

static int is_selected(const drun *d, size_t i, int fit, int all_cycles, size_t edge)
{
    const kb_run *r = d->r;
    if (r->flags[i] & (KB_FLAG_GAP | KB_FLAG_INTERLOCK))
        return 0;
    if (!d->gait)
        return i >= edge && i + edge < r->n;
    if (r->cycle[i] < 0)
        return 0;
    if (fit && !all_cycles && max_cycle(r) >= 2)
        return r->cycle[i] == 2;
    return 1;
}

static int setup(ctx *c, kb_run *const *runs, size_t nruns, const kb_diag_options *opt)
{
    int rc;
    c->opt = opt;
    c->kind = opt->model;
    c->np = kb_model_nphases(opt->model);
    c->nb = kb_model_ncoef(opt->model);
    if (c->np < 1 || c->np > KB_MODEL_MAX_PHASES)
        return kb_error(KB_EINVAL, "diagnose: unknown model kind %d", (int)opt->model);
    if ((rc = kb_switch_check(&opt->sw)))
        return rc;
    if (nruns == 0)
        return kb_error(KB_EINVAL, "diagnose: no runs");
    c->nruns = nruns;
    c->runs = calloc(nruns, sizeof *c->runs);
    c->g = calloc(nruns, sizeof *c->g);
    if (!c->runs || !c->g)
        return kb_error(KB_ENOMEM, "diagnose: out of memory");

    /* roles */
    long vidx = -1;
    if (opt->validate_run) {
        for (size_t r = 0; r < nruns; r++)
            if (!strcmp(runs[r]->info.id, opt->validate_run))
                vidx = (long)r;
        if (vidx < 0)
            return kb_error(KB_ENOENT, "diagnose: no run '%s' to validate on", opt->validate_run);
    }
    size_t nfitruns = 0;
    for (size_t r = 0; r < nruns; r++) {
        drun *d = &c->runs[r];
        d->r = runs[r];
        d->n = runs[r]->n;
        d->gait = max_cycle(runs[r]) >= 1;
        if ((long)r == vidx)
            d->role = ROLE_HELDOUT;
        else if (!strcmp(runs[r]->info.cadence, "normal"))
            d->role = ROLE_FIT, nfitruns++;
        else
            d->role = vidx >= 0 ? ROLE_OTHER : ROLE_HELDOUT;
    }
    if (nfitruns == 0) {
        if (vidx < 0)
            return kb_error(KB_EINVAL, "diagnose: no normal-cadence run to fit on (name a held-out run "
                                       "with --validate RUN and the others are fitted)");
        for (size_t r = 0; r < nruns; r++)
            if ((long)r != vidx)
                c->runs[r].role = ROLE_FIT, nfitruns++;
    }
    if (nfitruns == 0)
        return kb_error(KB_EINVAL, "diagnose: nothing left to fit on besides the held-out run");
    /* groups by dial setting of the fit runs */
    for (size_t r = 0; r < nruns; r++) {
        drun *d = &c->runs[r];
        int df = d->r->info.dial_flexion, de = d->r->info.dial_extension;
        size_t gi;
        for (gi = 0; gi < c->ngroups; gi++)
            if (c->g[gi].df == df && c->g[gi].de == de)
                break;
        if (gi == c->ngroups) {
            if (d->role != ROLE_FIT) {
                d->group = -1;
                continue;
            }
            c->g[gi].df = df;
            c->g[gi].de = de;
            c->ngroups++;
        }
        d->group = (int)gi;
    }
    size_t nheld = 0;
    for (size_t r = 0; r < nruns; r++) {
        drun *d = &c->runs[r];
        if (d->group < 0) {
            /* later fit runs may have created the group */
            for (size_t gi = 0; gi < c->ngroups; gi++)
                if (c->g[gi].df == d->r->info.dial_flexion && c->g[gi].de == d->r->info.dial_extension)
                    d->group = (int)gi;
            if (d->group < 0)
                d->role = ROLE_UNUSED;
        }
        if (d->role == ROLE_HELDOUT)
            nheld++;
    }
    if (nheld == 0)
        return kb_error(KB_EINVAL, "diagnose: no held-out run (no other cadence of a fitted dial setting; "
                                   "use --validate RUN)");

    /* velocity and acceleration: Savitzky-Golay (kb_signal), window scaled with rate */
    size_t maxn = 0;
    for (size_t r = 0; r < nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role == ROLE_UNUSED)
            continue;
        if (d->n < 32)
            return kb_error(KB_EINVAL, "run %s: only %zu samples", d->r->info.id, d->n);
        if (d->n > maxn)
            maxn = d->n;
        double rate = d->r->info.rate_hz > 0 ? d->r->info.rate_hz
                                              : (d->n - 1) / (d->r->time[d->n - 1] - d->r->time[0]);
        kb_sg_params sg = kb_sg_default();
        sg.order = opt->sg_order > 0 ? opt->sg_order : 6;
        sg.half_window = opt->sg_half_window > 0 ? opt->sg_half_window
                                                 : (int)lround(KB_SG_HALF_WINDOW_DEFAULT * rate / 361.4);
        if (sg.half_window < (sg.order + 2) / 2)
            sg.half_window = (sg.order + 2) / 2;
        for (int k = 0; k < 2; k++) {
            kb_sg_params p = sg;
            if (k == 1)
                p.half_window = (int)lround(1.6 * sg.half_window);
            d->xs[k] = malloc(sizeof(double) * d->n);
            d->v[k] = malloc(sizeof(double) * d->n);
            d->acc[k] = malloc(sizeof(double) * d->n);
            if (!d->xs[k] || !d->v[k] || !d->acc[k])
                return kb_error(KB_ENOMEM, "diagnose: out of memory");
            if ((rc = kb_signal_sg(d->n, d->r->time, 0, d->r->position, &p, d->xs[k], d->v[k], d->acc[k])))
                return kb_error_prefix(rc, "run %s: ", d->r->info.id);
            if (r == 0 || !c->nfit_total) {
                if (k == 0)
                    snprintf(c->vdesc, sizeof c->vdesc, "Savitzky-Golay degree %d over %d samples (%.1f ms)",
                             p.order, 2 * p.half_window + 1, 1e3 * (2 * p.half_window) / rate);
            }
        }
        /* selection and window */
        size_t edge = 2 * (size_t)sg.half_window + 1, first = d->n, last = 0, nsel = 0;
        for (size_t i = 0; i < d->n; i++)
            if (is_selected(d, i, d->role == ROLE_FIT, opt->all_cycles, edge)) {
                if (first == d->n)
                    first = i;
                last = i;
                nsel++;
            }
        if (nsel < 16) {
            /* e.g. a run the frame aborted on an interlock: left out, said in the report */
            if (d->role == ROLE_FIT)
                return kb_error(KB_EINVAL, "fit run %s: only %zu usable samples", d->r->info.id, nsel);
            d->role = ROLE_UNUSED;
            continue;
        }
        size_t margin = (size_t)lround(0.5 * rate);
        d->w0 = first > margin ? first - margin : 0;
        d->nw = last + 1 - d->w0;
        d->sel = calloc(d->nw, 1);
        d->e_base = malloc(sizeof(double) * d->nw);
        d->e_cur = malloc(sizeof(double) * d->nw);
        d->e_new = malloc(sizeof(double) * d->nw);
        d->p_base = malloc(sizeof(double) * d->nw);
        d->p_ext = malloc(sizeof(double) * d->nw);
        d->block = malloc(sizeof(int) * d->nw);
        if (!d->sel || !d->e_base || !d->e_cur || !d->e_new || !d->p_base ||
            !d->p_ext || !d->block)
            return kb_error(KB_ENOMEM, "diagnose: out of memory");
        for (size_t i = 0; i < d->nw; i++) {
            d->sel[i] = (unsigned char)is_selected(d, d->w0 + i, d->role == ROLE_FIT, opt->all_cycles, edge);
            d->block[i] = -1;
        }
        if (d->role == ROLE_FIT) {
            c->nfit_total += nsel;
            c->dt_med = 1.0 / rate;
        }
        if (d->r->time[d->w0 + d->nw - 1] > c->t_max)
            c->t_max = d->r->time[d->w0 + d->nw - 1];
    }
    c->scratchW = malloc(sizeof(double) * maxn * (size_t)c->np);
    size_t maxw = 0;
    for (size_t r = 0; r < nruns; r++)
        if (c->runs[r].role != ROLE_UNUSED && c->runs[r].nw > maxw)
            maxw = c->runs[r].nw;
    c->sW = malloc(sizeof(double) * maxw * (size_t)c->np);
    c->sA = malloc(sizeof(double) * maxw * (size_t)c->nb);
    c->sZ = malloc(sizeof(double) * maxw * KZ_MAX);
    if (!c->scratchW || !c->sW || !c->sA || !c->sZ)
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    for (size_t r = 0; r < nruns; r++) {
        c->runs[r].W = c->sW;
        c->runs[r].A = c->sA;
        c->runs[r].Z = c->sZ;
    }
    for (size_t r = 0; r < nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role == ROLE_UNUSED)
            continue;
        for (int k = 0; k < 1; k++) { /* the second estimate's weights: on demand */
            d->Wdef[k] = malloc(sizeof(double) * d->nw * (size_t)c->np);
            if (!d->Wdef[k])
                return kb_error(KB_ENOMEM, "diagnose: out of memory");
            if ((rc = kb_model_weights(c->kind, &opt->sw, d->n, d->r->time, d->xs[k], d->v[k], c->scratchW, NULL)))
                return kb_error_prefix(rc, "run %s: ", d->r->info.id);
            memcpy(d->Wdef[k], c->scratchW + d->w0 * (size_t)c->np, sizeof(double) * d->nw * (size_t)c->np);
        }
    }
    /* group buffers */
    size_t maxg = 0;
    for (size_t gi = 0; gi < c->ngroups; gi++) {
        size_t m = 0;
        for (size_t r = 0; r < nruns; r++)
            if (c->runs[r].role == ROLE_FIT && c->runs[r].group == (int)gi)
                for (size_t i = 0; i < c->runs[r].nw; i++)
                    m += c->runs[r].sel[i];
        dgroup *g = &c->g[gi];
        g->A = malloc(sizeof(double) * m * (size_t)c->nb);
        g->U = malloc(sizeof(double) * m * (size_t)c->nb);
        g->Z = malloc(sizeof(double) * m * KZ_MAX);
        g->y = malloc(sizeof(double) * m);
        g->yt = malloc(sizeof(double) * m);
        if (!g->A || !g->U || !g->Z || !g->y || !g->yt)
            return kb_error(KB_ENOMEM, "diagnose: out of memory");
        if (m > maxg)
            maxg = m;
    }
    size_t N = c->nfit_total;
    c->lsq = kb_lsq_new(N, (size_t)(c->nb > KZ_MAX ? c->nb : KZ_MAX));
    c->Zt = malloc(sizeof(double) * N * KZ_MAX);
    c->yt = malloc(sizeof(double) * N);
    c->svd_a = malloc(sizeof(double) * (N > maxg ? N : maxg) * KZ_MAX);
    c->svd_s = malloc(sizeof(double) * KZ_MAX);
    c->svd_vt = malloc(sizeof(double) * KZ_MAX * KZ_MAX);
    c->tmp = malloc(sizeof(double) * (N > maxg ? N : maxg));
    c->rng = gsl_rng_alloc(gsl_rng_mt19937);
    if (!c->lsq || !c->Zt || !c->yt || !c->svd_a || !c->svd_s || !c->svd_vt || !c->tmp || !c->rng)
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    return KB_OK;
}

/* Bootstrap blocks over the held-out samples: gait cycles of held-out runs; for a
 * record that is not gait cycles, consecutive blocks of ten residual correlation
 * times (at least 1/50 of the record, at most 1/10 so there are ten or more). */
static int make_blocks(ctx *c, double tdec)
{
    int nb = 0;
    c->block_s = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != ROLE_HELDOUT)
            continue;
        if (d->gait) {
            int lastcyc = -1000, cur = -1;
            for (size_t i = 0; i < d->nw; i++) {
                if (!d->sel[i])
                    continue;
                int cy = d->r->cycle[d->w0 + i];
                if (cy != lastcyc) {
                    cur = nb++;
                    lastcyc = cy;
                }
                d->block[i] = cur;
            }
        } else {
            size_t ns = 0;
            for (size_t i = 0; i < d->nw; i++)
                ns += d->sel[i];
            double rate = (d->nw - 1) / (d->r->time[d->w0 + d->nw - 1] - d->r->time[d->w0]);
            size_t L = (size_t)lround(10 * tdec * rate);
            if (L < ns / 50)
                L = ns / 50;
            if (L > ns / 10)
                L = ns / 10;
            if (L < 1)
                L = 1;
            c->block_s = L / rate;
            size_t k = 0;
            int cur = nb;
            for (size_t i = 0; i < d->nw; i++) {
                if (!d->sel[i])
                    continue;
                if (k > 0 && k % L == 0 && ns - k >= L / 2)
                    cur = ++nb;
                d->block[i] = cur;
                k++;
            }
            nb = cur + 1;
        }
    }
    c->nblocks = nb;
    /* halves for cross-fitting: alternate the held-out runs of each dial setting
     * (slow / fast), or alternate globally when a setting has one */
    {
        int nho = 0, k = 0;
        size_t tot = 0;
        for (size_t r = 0; r < c->nruns; r++) {
            tot += c->runs[r].nw;
            if (c->runs[r].role == ROLE_HELDOUT)
                nho++;
        }
        int cnt[2] = {0, 0};
        for (size_t gi = 0; gi < c->ngroups; gi++)
            for (size_t r = 0; r < c->nruns; r++) {
                drun *d = &c->runs[r];
                if (d->role == ROLE_HELDOUT && d->group == (int)gi) {
                    d->half = k++ % 2;
                    cnt[d->half]++;
                }
            }
        c->halves = nho >= 2 && cnt[0] > 0 && cnt[1] > 0;
        c->xfit_e = calloc(tot ? tot : 1, sizeof(double));
        if (!c->xfit_e)
            return kb_error(KB_ENOMEM, "diagnose: out of memory");
    }
    c->bs_cur = calloc((size_t)nb, sizeof(double));
    c->bs_new = calloc((size_t)nb, sizeof(double));
    if (!c->bs_cur || !c->bs_new)
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    return KB_OK;
}

/* Lag-1 autocorrelation of the fit-set residual e_new (for standard-error inflation)
 * and the decorrelation time (first lag below 1/e). */
static void residual_corr(ctx *c, int role, double *rho1, double *tdec)
{
    double s0 = 0, s1 = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != role)
            continue;
        for (size_t i = 0; i < d->nw; i++)
            if (d->sel[i]) {
                s0 += d->e_new[i] * d->e_new[i];
                if (i + 1 < d->nw && d->sel[i + 1])
                    s1 += d->e_new[i] * d->e_new[i + 1];
            }
    }
    *rho1 = s0 > 0 ? s1 / s0 : 0;
    *tdec = 0;
    for (int lag = 1; lag < 2000; lag++) {
        double a = 0, b = 0, dtsum = 0;
        size_t cnt = 0;
        for (size_t r = 0; r < c->nruns; r++) {
            drun *d = &c->runs[r];
            if (d->role != role)
                continue;
            for (size_t i = 0; i + lag < d->nw; i++)
                if (d->sel[i] && d->sel[i + lag]) {
                    a += d->e_new[i] * d->e_new[i + lag];
                    b += d->e_new[i] * d->e_new[i];
                    dtsum += d->r->time[d->w0 + i + lag] - d->r->time[d->w0 + i];
                    cnt++;
                }
        }
        if (!cnt || !(b > 0))
            break;
        if (a / b < exp(-1)) {
            *tdec = dtsum / (double)cnt;
            break;
        }
    }
}

/* ---------------------------------------------------------------- where it is wrong */

static int dominant(const double *w, int np)
{
    int b = 0;
    for (int p = 1; p < np; p++)
        if (w[p] > w[b])
            b = p;
    return b;
}

/* Error structure over every evaluated sample (fit and held-out): by gait phase bin,
 * by model phase (weighted by W_p), around phase transitions, the worst samples, the
 * residual's autocorrelation and spectrum peaks (GSL mixed-radix real FFT of each
 * run's selection, Hann window, powers pooled in 0.5 Hz bins). use_ext: the extended
 * model's errors (e_new) instead of the base model's (e_base). */
static void where_wrong(ctx *c, int use_ext, kb_diag_where *w)
{
    int np = c->np;
    double bss[KB_DIAG_BINS] = {0}, bn[KB_DIAG_BINS] = {0};
    double pss[KB_MODEL_MAX_PHASES] = {0}, pw[KB_MODEL_MAX_PHASES] = {0}, tot = 0;
    memset(w, 0, sizeof *w);
    for (int k = 0; k < KB_DIAG_WORST; k++)
        w->worst[k].error = 0;

    struct { int from, to, count; double sum_b, sum_a; size_t n; double worst; char run[KB_RUN_ID_MAX]; double t; } tr[16];
    int ntr = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role == ROLE_UNUSED)
            continue;
        const double *e = use_ext ? d->e_new : d->e_base;
        double rate = (d->nw - 1) / (d->r->time[d->w0 + d->nw - 1] - d->r->time[d->w0]);
        int half = (int)lround(0.01 * rate);
        if (half < 2)
            half = 2;
        for (size_t i = 0; i < d->nw; i++) {
            if (!d->sel[i])
                continue;
            double e2 = e[i] * e[i], ph = d->r->phase[d->w0 + i];
            int b = (int)floor(ph * KB_DIAG_BINS);
            if (b < 0) b = 0;
            if (b >= KB_DIAG_BINS) b = KB_DIAG_BINS - 1;
            bss[b] += e2;
            bn[b] += 1;
            const double *W = d->Wdef[0] + i * np;
            for (int p = 0; p < np; p++) {
                pss[p] += W[p] * e2;
                pw[p] += W[p];
            }
            tot += e2;
            /* worst samples (insertion into a short sorted list) */
            double ae = fabs(e[i]);
            for (int k = 0; k < KB_DIAG_WORST; k++)
                if (ae > fabs(w->worst[k].error)) {
                    memmove(&w->worst[k + 1], &w->worst[k], sizeof w->worst[0] * (KB_DIAG_WORST - 1 - k));
                    snprintf(w->worst[k].run, sizeof w->worst[k].run, "%s", d->r->info.id);
                    w->worst[k].time = d->r->time[d->w0 + i];
                    w->worst[k].gait_phase = ph;
                    w->worst[k].error = e[i];
                    w->worst[k].model_phase = dominant(W, np);
                    break;
                }
            /* transitions of the dominant phase */
            if (np > 1 && i > 0 && d->sel[i - 1]) {
                int from = dominant(d->Wdef[0] + (i - 1) * np, np), to = dominant(W, np);
                if (from != to) {
                    int k;
                    for (k = 0; k < ntr; k++)
                        if (tr[k].from == from && tr[k].to == to)
                            break;
                    if (k == ntr && ntr < 16) {
                        memset(&tr[k], 0, sizeof tr[k]);
                        tr[k].from = from;
                        tr[k].to = to;
                        ntr++;
                    }
                    if (k < ntr) {
                        tr[k].count++;
                        for (long j = (long)i - half; j <= (long)i + half; j++) {
                            if (j < 0 || j >= (long)d->nw || !d->sel[j])
                                continue;
                            tr[k].sum_b += fabs(d->e_base[j]);
                            tr[k].sum_a += fabs(d->e_new[j]);
                            tr[k].n++;
                            if (fabs(e[j]) > tr[k].worst) {
                                tr[k].worst = fabs(e[j]);
                                snprintf(tr[k].run, sizeof tr[k].run, "%s", d->r->info.id);
                                tr[k].t = d->r->time[d->w0 + j];
                            }
                        }
                    }
                }
            }
        }
    }
    for (int b = 0; b < KB_DIAG_BINS; b++)
        w->bin_rmse[b] = bn[b] > 0 ? sqrt(bss[b] / bn[b]) : NAN;
    for (int p = 0; p < np; p++) {
        w->phase_rmse[p] = pw[p] > 0 ? sqrt(pss[p] / pw[p]) : NAN;
        w->phase_share[p] = tot > 0 ? pss[p] / tot : NAN;
    }
    /* transitions, worst mean |e| first */
    for (int a = 0; a < ntr; a++)
        for (int b = a + 1; b < ntr; b++) {
            double ma = tr[a].n ? tr[a].sum_b / tr[a].n : 0, mb = tr[b].n ? tr[b].sum_b / tr[b].n : 0;
            if (use_ext) {
                ma = tr[a].n ? tr[a].sum_a / tr[a].n : 0;
                mb = tr[b].n ? tr[b].sum_a / tr[b].n : 0;
            }
            if (mb > ma) {
                __typeof__(tr[0]) t = tr[a];
                tr[a] = tr[b];
                tr[b] = t;
            }
        }
    w->ntrans = ntr < KB_DIAG_TRANS ? ntr : KB_DIAG_TRANS;
    for (int k = 0; k < w->ntrans; k++) {
        kb_diag_transition *t = &w->trans[k];
        t->from = tr[k].from;
        t->to = tr[k].to;
        t->count = tr[k].count;
        t->mean_abs_before = tr[k].n ? tr[k].sum_b / tr[k].n : NAN;
        t->mean_abs_after = tr[k].n ? tr[k].sum_a / tr[k].n : NAN;
        t->worst_abs = tr[k].worst;
        snprintf(t->worst_run, sizeof t->worst_run, "%s", tr[k].run);
        t->worst_time = tr[k].t;
    }
    /* autocorrelation */
    static const int lags[KB_DIAG_ACF_LAGS] = {1, 2, 5, 10, 50};
    double s0 = 0;
    double sl[KB_DIAG_ACF_LAGS] = {0};
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role == ROLE_UNUSED)
            continue;
        const double *e = use_ext ? d->e_new : d->e_base;
        for (size_t i = 0; i < d->nw; i++) {
            if (!d->sel[i])
                continue;
            s0 += e[i] * e[i];
            for (int k = 0; k < KB_DIAG_ACF_LAGS; k++)
                if (i + lags[k] < d->nw && d->sel[i + lags[k]])
                    sl[k] += e[i] * e[i + lags[k]];
        }
    }
    /* white part of the held-out error: first differences remove what is smooth */
    {
        double sd = 0;
        size_t nd = 0;
        for (size_t r = 0; r < c->nruns; r++) {
            drun *d = &c->runs[r];
            if (d->role != ROLE_HELDOUT)
                continue;
            const double *e = use_ext ? d->e_new : d->e_base;
            for (size_t i = 1; i < d->nw; i++)
                if (d->sel[i] && d->sel[i - 1]) {
                    sd += (e[i] - e[i - 1]) * (e[i] - e[i - 1]);
                    nd++;
                }
        }
        w->noise_floor = nd ? sqrt(sd / (2.0 * (double)nd)) : NAN;
    }
    for (int k = 0; k < KB_DIAG_ACF_LAGS; k++) {
        w->acf_lag[k] = lags[k];
        w->acf[k] = s0 > 0 ? sl[k] / s0 : NAN;
    }
    /* spectrum */
    enum { NSB = 2000 };
    static double pbin[NSB], fbin[NSB], wbin[NSB];
    memset(pbin, 0, sizeof pbin);
    memset(fbin, 0, sizeof fbin);
    memset(wbin, 0, sizeof wbin);
    int nruns_spec = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role == ROLE_UNUSED)
            continue;
        const double *e = use_ext ? d->e_new : d->e_base;
        /* longest contiguous selection */
        size_t bs = 0, bl = 0, s = 0, l = 0;
        for (size_t i = 0; i < d->nw; i++) {
            if (d->sel[i]) {
                if (l == 0)
                    s = i;
                l++;
                if (l > bl)
                    bl = l, bs = s;
            } else
                l = 0;
        }
        if (bl < 64)
            continue;
        double *x = malloc(sizeof(double) * bl);
        gsl_fft_real_wavetable *wt = gsl_fft_real_wavetable_alloc(bl);
        gsl_fft_real_workspace *ws = gsl_fft_real_workspace_alloc(bl);
        if (x && wt && ws) {
            double mean = 0, wsum = 0;
            for (size_t i = 0; i < bl; i++)
                mean += e[bs + i];
            mean /= (double)bl;
            for (size_t i = 0; i < bl; i++) {
                double hw = 0.5 * (1 - cos(2 * M_PI * (double)i / (double)(bl - 1)));
                x[i] = (e[bs + i] - mean) * hw;
                wsum += hw;
            }
            double rate = (bl - 1) / (d->r->time[d->w0 + bs + bl - 1] - d->r->time[d->w0 + bs]);
            if (gsl_fft_real_transform(x, 1, bl, wt, ws) == GSL_SUCCESS) {
                for (size_t k = 1; k < bl / 2; k++) {
                    double re = x[2 * k - 1], im = x[2 * k];
                    double amp = 2 * sqrt(re * re + im * im) / wsum;
                    double f = (double)k * rate / (double)bl;
                    int b = (int)(f / 0.5);
                    if (b >= 0 && b < NSB) {
                        double p2 = amp * amp;
                        if (p2 > wbin[b]) {
                            wbin[b] = p2;
                            fbin[b] = f;
                        }
                        pbin[b] += p2;
                    }
                }
                nruns_spec++;
            }
        }
        free(x);
        gsl_fft_real_wavetable_free(wt);
        gsl_fft_real_workspace_free(ws);
    }
    for (int k = 0; k < KB_DIAG_PEAKS; k++)
        w->peak_hz[k] = w->peak_amp[k] = NAN;
    if (nruns_spec > 0) {
        for (int k = 0; k < KB_DIAG_PEAKS; k++) {
            int best = -1;
            for (int b = 1; b < NSB - 1; b++) {
                if (!(pbin[b] > 0) || pbin[b] < pbin[b - 1] || pbin[b] < pbin[b + 1])
                    continue;
                int taken = 0;
                for (int j = 0; j < k; j++)
                    if (fabs(w->peak_hz[j] - fbin[b]) < 0.75)
                        taken = 1;
                if (!taken && (best < 0 || pbin[b] > pbin[best]))
                    best = b;
            }
            if (best < 0)
                break;
            w->peak_hz[k] = fbin[best];
            w->peak_amp[k] = sqrt(pbin[best] / nruns_spec);
        }
    }
}

/* ---------------------------------------------------------------- main */

static void set_cur_from_new(ctx *c)
{
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != ROLE_UNUSED)
            memcpy(d->e_cur, d->e_new, sizeof(double) * d->nw);
    }
}

static int spec_has(const spec *s, kb_effect e)
{
    for (int i = 0; i < s->n; i++)
        if (s->a[i].e == e)
            return 1;
    return 0;
}

static void spec_remove(spec *s, kb_effect e)
{
    for (int i = 0; i < s->n; i++)
        if (s->a[i].e == e) {
            memmove(&s->a[i], &s->a[i + 1], sizeof s->a[0] * (size_t)(s->n - i - 1));
            s->n--;
            return;
        }
}

static int push_effect(kb_diag_effect **arr, size_t *n, size_t *cap, const kb_diag_effect *e)
{
    if (*n == *cap) {
        size_t nc = *cap ? 2 * *cap : 16;
        kb_diag_effect *na = realloc(*arr, nc * sizeof *na);
        if (!na)
            return kb_error(KB_ENOMEM, "diagnose: out of memory");
        *arr = na;
        *cap = nc;
    }
    (*arr)[(*n)++] = *e;
    return KB_OK;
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

/* A cause must have the sign its physics allows: a positive mass, friction that
 * dissipates (Fc > 0, both directions), quadratic damping that dissipates in the phase
 * where it is best determined. A negative "mass" that wins is a symptom of something
 * else (a force lag looks like -tau dF/dt) and is not named. */
static int admissible(const kb_diag_effect *e)
{
    switch (e->effect) {
    case KB_EFFECT_INERTIA:
    case KB_EFFECT_COULOMB: return e->param[0].value > 0;
    case KB_EFFECT_ASYMMETRIC: return e->param[0].value > 0 && e->param[1].value > 0;
    case KB_EFFECT_QUADRATIC: return e->param[main_param(e)].value > 0;
    default: return 1;
    }
}

static void fill_effect(ctx *c, const cand_eval *ce, int round, double sigma2, double infl, kb_diag_effect *o)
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
    o->explained = c->ho_var > 0 ? (ce->rmse_before * ce->rmse_before - ce->rmse_after * ce->rmse_after) / c->ho_var : NAN;
    o->stability = NAN;
    o->round = round;
    effect_params(c, ce, sigma2, infl, o);
}

static double fit_rss_of_current(ctx *c, const spec *s)
{
    fitres fr;
    if (fit_spec(c, s, &fr))
        return NAN;
    return fr.rss;
}

int kb_diagnose(kb_run *const *runs, size_t nruns, const kb_diag_options *opt_in, kb_diag_report **out)
{
    kb_diag_options optd;
    const kb_diag_options *opt = opt_in;
    ctx C;
    ctx *c = &C;
    int rc;
    kb_diag_report *rep = NULL;
    size_t cap_t = 0, cap_c = 0, cap_f = 0;

    *out = NULL;
    if (!opt) {
        kb_diag_options_default(&optd);
        opt = &optd;
    }
    memset(c, 0, sizeof *c);
    gsl_set_error_handler_off();
    /* Every problem here is small (thousands of rows, a dozen columns): BLAS threads
     * only cost (spinning and yielding on a shared machine), and LAPACKE's NaN scan of
     * every input repeats what kb_lsq and build_run already guarantee. */
    {
        void (*set_threads)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "openblas_set_num_threads");
        if (set_threads)
            set_threads(1);
        LAPACKE_set_nancheck(0);
    }
    rep = calloc(1, sizeof *rep);
    if (!rep)
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    if ((rc = setup(c, runs, nruns, opt)))
        goto fail;
    rep->model = c->kind;
    for (size_t r = 0; r < c->nruns; r++)
        if (c->runs[r].role != ROLE_UNUSED && c->runs[r].gait)
            rep->gait = 1;
    snprintf(rep->velocity_method, sizeof rep->velocity_method, "%s", c->vdesc);
    if (opt->validate_run)
        snprintf(rep->heldout_desc, sizeof rep->heldout_desc, "run %s", opt->validate_run);
    else
        snprintf(rep->heldout_desc, sizeof rep->heldout_desc, "the other cadences of each dial setting");

    /* base model */
    progress(c, "fitting the %s base model on %zu samples", kb_model_name(c->kind), c->nfit_total);
    spec model = {0};
    fitres fr;
    if ((rc = fit_spec(c, &model, &fr)) || (rc = predict_spec(c, &model, &fr)))
        goto fail;
    rep->ngroups = c->ngroups;
    rep->groups = calloc(c->ngroups, sizeof *rep->groups);
    if (!rep->groups) {
        rc = kb_error(KB_ENOMEM, "diagnose: out of memory");
        goto fail;
    }
    for (size_t gi = 0; gi < c->ngroups; gi++) {
        kb_diag_group *G = &rep->groups[gi];
        G->dial_flexion = c->g[gi].df;
        G->dial_extension = c->g[gi].de;
        G->ncoef = c->nb;
        memcpy(G->coef_before, c->g[gi].beta, sizeof(double) * c->nb);
        memcpy(G->se_before, c->g[gi].se, sizeof(double) * c->nb);
    }
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role == ROLE_UNUSED)
            continue;
        memcpy(d->e_base, d->e_new, sizeof(double) * d->nw);
        memcpy(d->p_base, d->p_ext, sizeof(double) * d->nw);
    }
    set_cur_from_new(c);
    double rho_ho, tdec;
    residual_corr(c, ROLE_HELDOUT, &rho_ho, &tdec);
    if ((rc = make_blocks(c, tdec)))
        goto fail;
    rep->nblocks = c->nblocks;
    {
        /* held-out force variance about each run's mean */
        double ss = 0;
        size_t n = 0;
        for (size_t r = 0; r < c->nruns; r++) {
            drun *d = &c->runs[r];
            if (d->role != ROLE_HELDOUT)
                continue;
            double m = 0;
            size_t k = 0;
            for (size_t i = 0; i < d->nw; i++)
                if (d->block[i] >= 0)
                    m += d->r->force[d->w0 + i], k++;
            m /= (double)(k ? k : 1);
            for (size_t i = 0; i < d->nw; i++)
                if (d->block[i] >= 0) {
                    double e = d->r->force[d->w0 + i] - m;
                    ss += e * e;
                }
            n += k;
        }
        c->ho_var = n ? ss / (double)n : 0;
        rep->heldout_var = c->ho_var;
    }
    rep->block_s = c->block_s;
    if (c->nblocks < 4) {
        rc = kb_error(KB_EINVAL, "diagnose: only %d held-out blocks (cycles); too few to test anything",
                      c->nblocks);
        goto fail;
    }

    /* greedy selection */
    int coulomb_confounded = 0;
    for (int round = 0; round < (opt->max_causes > 0 ? opt->max_causes : 6); round++) {
        cand_eval ce[KB_EFFECT_COUNT], best;
        int nce = 0, ib = -1, neligible = 0;
        double rho_fit, tdec_fit;
        /* residual correlation of the current model on the fit set (SE inflation) */
        {
            fitres f0;
            if ((rc = fit_spec(c, &model, &f0)) || (rc = predict_spec(c, &model, &f0)))
                goto fail;
            residual_corr(c, ROLE_FIT, &rho_fit, &tdec_fit);
        }
        double rss_cur = fit_rss_of_current(c, &model);
        if (rho_fit > 0.995)
            rho_fit = 0.995;
        double infl = rho_fit > 0 ? sqrt((1 + rho_fit) / (1 - rho_fit)) : 1;
        double sigma2 = rss_cur / (double)(c->nfit_total > 1 ? c->nfit_total - 1 : 1);
        for (int e = 0; e < KB_EFFECT_COUNT; e++) {
            if (!(opt->effects & (1u << e)) || spec_has(&model, (kb_effect)e))
                continue;
            if (effect_defs[e].needs_latch && c->kind == KB_MODEL_LINEAR)
                continue;
            spec base = model;
            if (e == KB_EFFECT_ASYMMETRIC) {
                /* the refinement of coulomb_friction: tested once that is in (and
                 * replaces it), or to report it confounded too */
                if (!spec_has(&model, KB_EFFECT_COULOMB) && !coulomb_confounded)
                    continue;
                spec_remove(&base, KB_EFFECT_COULOMB);
            }
            if (e == KB_EFFECT_COULOMB && spec_has(&model, KB_EFFECT_ASYMMETRIC))
                continue;
            progress(c, "round %d: testing %s", round + 1, effect_defs[e].name);
            if ((rc = eval_candidate(c, &base, (kb_effect)e, &ce[nce])))
                goto fail;
            cand_eval *x = &ce[nce];
            /* confounding */
            if (e == KB_EFFECT_ASYMMETRIC) {
                /* the direction that separates it from coulomb: each column on the rest */
                for (int j = 0; j < x->ncol; j++)
                    if (!(x->r2max >= x->fr.r2col[x->col0 + j]))
                        x->r2max = x->fr.r2col[x->col0 + j];
            } else if (x->ncol > 0) {
                x->r2max = contrib_r2(c, &x->fr, x->col0, x->ncol);
            } else
                x->r2max = NAN;
            x->rss_fit = x->fr.rss;
            nce++;
        }
        /* verdicts */
        kb_diag_effect eff[KB_EFFECT_COUNT];
        for (int k = 0; k < nce; k++) {
            fill_effect(c, &ce[k], round, sigma2, infl, &eff[k]);
            eff[k].fit_gain = rss_cur > 0 ? 1 - ce[k].rss_fit / rss_cur : 0;
            /* With the 4-phase model, sum of the flexion phases' weights minus the
             * extension weight is exactly tanh(v/v0)·S8: friction of any level per
             * direction is spanned by the offsets f_p up to the shape of the switch,
             * and that shape is where velocity-estimation error lives. Structural
             * confounding (SPEC §7), whatever the numbers say. */
            int structural = c->kind == KB_MODEL_4PHASE &&
                             (ce[k].a.e == KB_EFFECT_COULOMB || ce[k].a.e == KB_EFFECT_ASYMMETRIC);
            if (structural || ce[k].r2max > opt->confound_r2) {
                snprintf(eff[k].verdict, sizeof eff[k].verdict, "confounded");
                if (ce[k].a.e == KB_EFFECT_COULOMB || ce[k].a.e == KB_EFFECT_ASYMMETRIC) {
                    if (ce[k].a.e == KB_EFFECT_COULOMB)
                        coulomb_confounded = 1;
                    snprintf(eff[k].detail, sizeof eff[k].detail,
                             c->kind == KB_MODEL_4PHASE
                                 ? "absorbed by the per-phase offsets f_p (tanh(v/vc) ~ 2 S1 - 1)"
                                 : "not separable from the offsets f");
                } else
                    snprintf(eff[k].detail, sizeof eff[k].detail,
                             "%.2f %% of its force is reproduced by the base model", 100 * ce[k].r2max);
            } else {
                neligible++;
                if (ib < 0 || ce[k].gain > ce[ib].gain)
                    ib = k;
            }
        }
        int accepted = 0;
        double level = neligible > 0 ? opt->alpha / neligible : opt->alpha;
        /* candidates in decreasing held-out gain: the first that passes every test is
         * kept (an artefact rejected by the stability test does not hide a real effect
         * with a smaller gain) */
        int order[KB_EFFECT_COUNT], no = 0;
        for (int k = 0; k < nce; k++)
            if (!eff[k].verdict[0])
                order[no++] = k;
        for (int a = 0; a < no; a++)
            for (int b = a + 1; b < no; b++)
                if (ce[order[b]].gain > ce[order[a]].gain) {
                    int t = order[a];
                    order[a] = order[b];
                    order[b] = t;
                }
        for (int oi = 0; oi < no && !accepted; oi++) {
            int k = order[oi];
            kb_diag_effect *be = &eff[k];
            if (ce[k].gain < opt->min_gain || !(be->explained >= opt->min_explained)) {
                snprintf(be->verdict, sizeof be->verdict, "small_gain");
                continue;
            }
            /* (a cross-fitted parameter need not improve the fit cadence: that is why
             * it is cross-fitted) */
            if (ce[k].p > level || (be->fit_gain <= 0 && !ce[k].xfit)) {
                snprintf(be->verdict, sizeof be->verdict, "not_significant");
                continue;
            }
            if (ce[k].a.e == KB_EFFECT_FORCE_LAG && ce[k].a.theta < 0.25 * c->dt_med) {
                /* a lag of a fraction of a sample cannot be told from timing and velocity
                 * error at the sharp switch transitions (SPEC §9) */
                snprintf(be->verdict, sizeof be->verdict, "unresolved");
                snprintf(be->detail, sizeof be->detail, "tau below a quarter of the sample period (%.2f ms)",
                         0.25e3 * c->dt_med);
                continue;
            }
            if (!admissible(be)) {
                snprintf(be->verdict, sizeof be->verdict, "unphysical");
                continue;
            }
            int ok = 1;
            if (opt->check_stability) {
                /* the same candidate with the second velocity estimate */
                cand_eval ca;
                spec base = model;
                if (ce[k].a.e == KB_EFFECT_ASYMMETRIC)
                    spec_remove(&base, KB_EFFECT_COULOMB);
                c->alt = 1;
                c->cache_valid = 0;
                fitres f1;
                rc = fit_spec(c, &model, &f1);
                if (!rc)
                    rc = predict_spec(c, &model, &f1);
                if (!rc) {
                    set_cur_from_new(c);
                    rc = eval_candidate(c, &base, ce[k].a.e, &ca);
                }
                c->alt = 0;
                c->cache_valid = 0;
                if (rc)
                    goto fail;
                kb_diag_effect ea;
                fill_effect(c, &ca, round, sigma2, infl, &ea);
                int mp = main_param(be);
                double p1 = be->param[mp].value, p2 = ea.param[mp].value;
                double sc = fabs(p1) > 0 ? fabs(p1) : 1;
                be->stability = fabs(p2 - p1) / sc;
                /* unstable: the parameter moves by more than 25 % and more than three
                 * standard errors, or the gain does not survive */
                double se1 = be->param[mp].se;
                int moved = be->stability > 0.25 && !(fabs(p2 - p1) <= 3 * se1);
                if (moved || ca.gain < 0.5 * opt->min_gain || ca.p > level) {
                    ok = 0;
                    snprintf(be->verdict, sizeof be->verdict, "unstable");
                    size_t used = strlen(be->detail);
                    snprintf(be->detail + used, sizeof be->detail - used,
                             "%swith the second velocity estimate %s = %.4g (gain %.2f %%)", used ? "; " : "",
                             ea.param[mp].name, p2, 100 * ca.gain);
                }
                /* restore the current model's held-out errors */
                if ((rc = fit_spec(c, &model, &f1)) || (rc = predict_spec(c, &model, &f1)))
                    goto fail;
                set_cur_from_new(c);
            }
            if (ok) {
                accepted = 1;
                ib = k;
                best = ce[k];
                snprintf(be->verdict, sizeof be->verdict, "cause");
            }
        }
        for (int k = 0; k < nce; k++) {
            if (!eff[k].verdict[0])
                snprintf(eff[k].verdict, sizeof eff[k].verdict, "not_best");
            if ((rc = push_effect(&rep->tested, &rep->ntested, &cap_t, &eff[k])))
                goto fail;
            if (!strcmp(eff[k].verdict, "confounded")) {
                int seen = 0;
                for (size_t j = 0; j < rep->nconfounded; j++)
                    if (rep->confounded[j].effect == eff[k].effect)
                        seen = 1;
                if (!seen && (rc = push_effect(&rep->confounded, &rep->nconfounded, &cap_f, &eff[k])))
                    goto fail;
            }
        }
        if (!accepted)
            break;
        /* take it */
        kb_diag_effect cause = eff[ib];
        cause.selected = 1;
        if (best.a.e == KB_EFFECT_ASYMMETRIC) {
            spec_remove(&model, KB_EFFECT_COULOMB);
            for (size_t j = 0; j < rep->ncauses; j++)
                if (rep->causes[j].effect == KB_EFFECT_COULOMB) {
                    memmove(&rep->causes[j], &rep->causes[j + 1], sizeof rep->causes[0] * (rep->ncauses - j - 1));
                    rep->ncauses--;
                    break;
                }
            snprintf(cause.detail, sizeof cause.detail, "replaces coulomb_friction");
        }
        model.a[model.n++] = best.a;
        if ((rc = push_effect(&rep->causes, &rep->ncauses, &cap_c, &cause)))
            goto fail;
        progress(c, "cause %zu: %s (held-out gain %.1f %%)", rep->ncauses, effect_defs[best.a.e].name,
                 100 * best.gain);
        if ((rc = fit_spec(c, &model, &fr)) || (rc = predict_spec(c, &model, &fr)))
            goto fail;
        set_cur_from_new(c);
    }

    /* Back-fitting of the cross-fitted parameters. A latch rate is chosen by how the
     * held-out cadences' error changes with it, and an effect named in a later round
     * was still in that error then: a viscosity drift, for one, differs between the
     * cadences because their runs differ in length, and a latch chosen before the drift
     * was in came out 7 % short in our trials. So each cross-fitted parameter that
     * another effect followed is searched again, once, around its value, with every
     * other effect of the final model in place (the rest were chosen on the fit set
     * with this one already in, or do not move with it). */
    for (int i = 0; i + 1 < model.n; i++) {
        const effect_def *ed = &effect_defs[model.a[i].e];
        if (!ed->xfit || !c->halves)
            continue;
        spec s2 = model;
        act mine = s2.a[i];
        memmove(&s2.a[i], &s2.a[i + 1], sizeof s2.a[0] * (size_t)(s2.n - i - 1));
        s2.a[s2.n - 1] = mine;
        double th = mine.theta, rr, cv;
        progress(c, "back-fitting %s with the effects named after it", ed->name);
        if ((rc = search_theta_win(c, &s2, 3, fmax(th / 1.5, ed->lo), fmin(th * 1.5, ed->hi), &th, &rr, &cv)))
            goto fail;
        model.a[i].theta = th;
    }

    /* final extended model: refit, final parameters of every cause */
    if ((rc = fit_spec(c, &model, &fr)) || (rc = predict_spec(c, &model, &fr)))
        goto fail;
    {
        double rho_fit, tdec_fit;
        residual_corr(c, ROLE_FIT, &rho_fit, &tdec_fit);
        if (rho_fit > 0.995)
            rho_fit = 0.995;
        double infl = rho_fit > 0 ? sqrt((1 + rho_fit) / (1 - rho_fit)) : 1;
        double sigma2 = fr.rss / (double)(c->nfit_total > 1 ? c->nfit_total - 1 : 1);
        int col = 0;
        for (int i = 0; i < model.n; i++) {
            cand_eval ce;
            memset(&ce, 0, sizeof ce);
            ce.a = model.a[i];
            ce.fr = fr;
            ce.col0 = col;
            ce.ncol = ncols_of(c, model.a[i].e);
            col += ce.ncol;
            for (size_t j = 0; j < rep->ncauses; j++)
                if (rep->causes[j].effect == model.a[i].e) {
                    kb_diag_effect tmp = rep->causes[j];
                    /* keep the curvature-based SE of the inner parameter from selection */
                    double th_se = NAN;
                    for (int q = 0; q < tmp.nparam; q++)
                        if (effect_defs[tmp.effect].theta_name &&
                            !strcmp(tmp.param[q].name, effect_defs[tmp.effect].theta_name))
                            th_se = tmp.param[q].se;
                    char det[96];
                    snprintf(det, sizeof det, "%s", tmp.detail);
                    effect_params(c, &ce, sigma2, infl, &tmp);
                    for (int q = 0; q < tmp.nparam; q++)
                        if (effect_defs[tmp.effect].theta_name &&
                            !strcmp(tmp.param[q].name, effect_defs[tmp.effect].theta_name))
                            tmp.param[q].se = th_se;
                    if (det[0] && tmp.effect != KB_EFFECT_QUADRATIC)
                        snprintf(tmp.detail, sizeof tmp.detail, "%s", det);
                    rep->causes[j] = tmp;
                }
        }
    }
    spec_derive(c, &model, &rep->sw_after, &(double){0}, &(double){0});
    for (size_t gi = 0; gi < c->ngroups; gi++) {
        memcpy(rep->groups[gi].coef_after, c->g[gi].beta, sizeof(double) * c->nb);
        memcpy(rep->groups[gi].se_after, c->g[gi].se, sizeof(double) * c->nb);
    }

    /* per-run metrics and series */
    rep->nruns = c->nruns;
    rep->runs = calloc(c->nruns, sizeof *rep->runs);
    if (!rep->runs) {
        rc = kb_error(KB_ENOMEM, "diagnose: out of memory");
        goto fail;
    }
    double *mf = malloc(sizeof(double) * (c->nfit_total + 1)), *pf = NULL;
    size_t nsel_all = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        kb_diag_run *R = &rep->runs[r];
        snprintf(R->id, sizeof R->id, "%s", d->r->info.id);
        static const char *const roles[] = {"unused", "fit", "held-out", "other"};
        snprintf(R->role, sizeof R->role, "%s", roles[d->role]);
        R->group = d->group;
        if (d->role == ROLE_UNUSED)
            continue;
        const double *y = d->r->force + d->w0;
        kb_metrics_compute(d->nw, y, d->p_base, d->sel, &R->before);
        kb_metrics_compute(d->nw, y, d->p_ext, d->sel, &R->after);
        size_t ns = 0;
        for (size_t i = 0; i < d->nw; i++)
            ns += d->sel[i];
        R->n = ns;
        R->time = malloc(sizeof(double) * ns);
        R->gait_phase = malloc(sizeof(double) * ns);
        R->measured = malloc(sizeof(double) * ns);
        R->base = malloc(sizeof(double) * ns);
        R->extended = malloc(sizeof(double) * ns);
        if (!R->time || !R->gait_phase || !R->measured || !R->base || !R->extended) {
            free(mf);
            rc = kb_error(KB_ENOMEM, "diagnose: out of memory");
            goto fail;
        }
        size_t k = 0;
        for (size_t i = 0; i < d->nw; i++)
            if (d->sel[i]) {
                R->time[k] = d->r->time[d->w0 + i];
                R->gait_phase[k] = d->r->phase[d->w0 + i];
                R->measured[k] = y[i];
                R->base[k] = d->p_base[i];
                R->extended[k] = d->p_ext[i];
                k++;
            }
        nsel_all += ns;
    }
    free(mf);
    (void)pf;
    /* pooled metrics over held-out and fit samples */
    for (int pass = 0; pass < 2; pass++) {
        size_t n = 0;
        for (size_t r = 0; r < c->nruns; r++)
            if (c->runs[r].role == ROLE_HELDOUT || c->runs[r].role == ROLE_FIT)
                n += rep->runs[r].n;
        double *ym = malloc(sizeof(double) * (n + 1)), *yb = malloc(sizeof(double) * (n + 1)),
               *ye = malloc(sizeof(double) * (n + 1));
        unsigned char *mk = calloc(n + 1, 1);
        if (!ym || !yb || !ye || !mk) {
            free(ym); free(yb); free(ye); free(mk);
            rc = kb_error(KB_ENOMEM, "diagnose: out of memory");
            goto fail;
        }
        size_t k = 0;
        int role = pass == 0 ? ROLE_HELDOUT : ROLE_FIT;
        for (size_t r = 0; r < c->nruns; r++) {
            if (c->runs[r].role != ROLE_HELDOUT && c->runs[r].role != ROLE_FIT)
                continue;
            for (size_t i = 0; i < rep->runs[r].n; i++, k++) {
                ym[k] = rep->runs[r].measured[i];
                yb[k] = rep->runs[r].base[i];
                ye[k] = rep->runs[r].extended[i];
                mk[k] = c->runs[r].role == role;
            }
        }
        kb_metrics mb, ma;
        memset(&mb, 0, sizeof mb);
        memset(&ma, 0, sizeof ma);
        kb_metrics_compute(n, ym, yb, mk, &mb);
        kb_metrics_compute(n, ym, ye, mk, &ma);
        kb_error_clear();
        if (pass == 0)
            rep->before.heldout = mb, rep->after.heldout = ma;
        else
            rep->before.fit = mb, rep->after.fit = ma;
        free(ym); free(yb); free(ye); free(mk);
    }
    (void)nsel_all;
    {
        kb_metrics h0 = rep->before.heldout, h1 = rep->after.heldout, f0 = rep->before.fit, f1 = rep->after.fit;
        where_wrong(c, 0, &rep->before);
        where_wrong(c, 1, &rep->after);
        rep->before.heldout = h0;
        rep->after.heldout = h1;
        rep->before.fit = f0;
        rep->after.fit = f1;
        /* decorrelation times */
        for (size_t r = 0; r < c->nruns; r++) {
            drun *d = &c->runs[r];
            if (d->role != ROLE_UNUSED) {
                double *tmp = d->e_new;
                d->e_new = d->e_base;
                d->e_base = tmp;
            }
        }
        double rho, td;
        residual_corr(c, ROLE_HELDOUT, &rho, &td);
        rep->before.decorrelation_s = td;
        for (size_t r = 0; r < c->nruns; r++) {
            drun *d = &c->runs[r];
            if (d->role != ROLE_UNUSED) {
                double *tmp = d->e_new;
                d->e_new = d->e_base;
                d->e_base = tmp;
            }
        }
        residual_corr(c, ROLE_HELDOUT, &rho, &td);
        rep->after.decorrelation_s = td;
    }
    ctx_free(c);
    *out = rep;
    return KB_OK;
fail:
    ctx_free(c);
    kb_diag_report_free(rep);
    return rc;
}

void kb_diag_report_free(kb_diag_report *rep)
{
    if (!rep)
        return;
    if (rep->runs)
        for (size_t r = 0; r < rep->nruns; r++) {
            free(rep->runs[r].time);
            free(rep->runs[r].gait_phase);
            free(rep->runs[r].measured);
            free(rep->runs[r].base);
            free(rep->runs[r].extended);
        }
    free(rep->runs);
    free(rep->groups);
    free(rep->causes);
    free(rep->tested);
    free(rep->confounded);
    free(rep);
}

/* ---------------------------------------------------------------- save */

/* /diagnoses/<name>: attributes base_model, created, velocity_method, heldout,
 * n_causes, causes (comma-separated names); a group causes/<k>_<effect> per cause with
 * attributes effect, gain, p_value, detail and one attribute per parameter (SI) plus
 * <name>_se; datasets per run: run_id (strings, in file order), role, and
 * before_/after_ ME, RMSE, R2. Plain attributes and 1-D datasets: h5py and MATLAB
 * read them without kneebench. An earlier diagnosis of that name is replaced. */
int kb_diag_save(kb_file *f, const char *name, const kb_diag_report *rep)
{
    hid_t fid = (hid_t)kb_file_hid(f), top = -1, g = -1, cg = -1;
    int rc = KB_OK;
    char created[40], list[512] = "";

    kb_h5_quiet();
    if (!name || !*name || strchr(name, '/'))
        return kb_error(KB_EINVAL, "diagnosis name '%s': must be non-empty and without '/'", name ? name : "");
    if (H5Lexists(fid, "diagnoses", H5P_DEFAULT) > 0)
        top = H5Gopen2(fid, "diagnoses", H5P_DEFAULT);
    else
        top = H5Gcreate2(fid, "diagnoses", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (top < 0)
        return kb_h5_fail(KB_EIO, "cannot open or create /diagnoses");
    if (H5Lexists(top, name, H5P_DEFAULT) > 0 && H5Ldelete(top, name, H5P_DEFAULT) < 0) {
        rc = kb_h5_fail(KB_EIO, "cannot replace /diagnoses/%s", name);
        goto out;
    }
    if ((g = H5Gcreate2(top, name, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT)) < 0) {
        rc = kb_h5_fail(KB_EIO, "cannot create /diagnoses/%s", name);
        goto out;
    }
    kb_h5_now_iso8601(created, sizeof created);
    for (size_t i = 0; i < rep->ncauses; i++) {
        size_t u = strlen(list);
        snprintf(list + u, sizeof list - u, "%s%s", i ? "," : "", kb_effect_name(rep->causes[i].effect));
    }
    if ((rc = kb_h5_attr_set_string(g, "base_model", kb_model_name(rep->model))) ||
        (rc = kb_h5_attr_set_string(g, "created", created)) ||
        (rc = kb_h5_attr_set_string(g, "velocity_method", rep->velocity_method)) ||
        (rc = kb_h5_attr_set_string(g, "heldout", rep->heldout_desc)) ||
        (rc = kb_h5_attr_set_int(g, "n_causes", (long long)rep->ncauses)) ||
        (rc = kb_h5_attr_set_string(g, "causes", list)) ||
        (rc = kb_h5_attr_set_double(g, "heldout_rmse_before", rep->before.heldout.rmse)) ||
        (rc = kb_h5_attr_set_double(g, "heldout_rmse_after", rep->after.heldout.rmse)))
        goto out;
    if ((cg = H5Gcreate2(g, "causes", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT)) < 0) {
        rc = kb_h5_fail(KB_EIO, "cannot create /diagnoses/%s/causes", name);
        goto out;
    }
    for (size_t i = 0; i < rep->ncauses && !rc; i++) {
        const kb_diag_effect *e = &rep->causes[i];
        char gn[64];
        snprintf(gn, sizeof gn, "%zu_%s", i + 1, kb_effect_name(e->effect));
        hid_t eg = H5Gcreate2(cg, gn, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        if (eg < 0) {
            rc = kb_h5_fail(KB_EIO, "cannot create cause group %s", gn);
            break;
        }
        rc = kb_h5_attr_set_string(eg, "effect", kb_effect_name(e->effect));
        if (!rc) rc = kb_h5_attr_set_double(eg, "gain", e->gain);
        if (!rc) rc = kb_h5_attr_set_double(eg, "p_value", e->p_value);
        if (!rc) rc = kb_h5_attr_set_string(eg, "detail", e->detail);
        for (int k = 0; k < e->nparam && !rc; k++) {
            char an[40];
            rc = kb_h5_attr_set_double(eg, e->param[k].name, e->param[k].value);
            snprintf(an, sizeof an, "%s_se", e->param[k].name);
            if (!rc) rc = kb_h5_attr_set_double(eg, an, e->param[k].se);
        }
        H5Gclose(eg);
    }
    if (rc)
        goto out;
    {
        size_t n = rep->nruns;
        double *v[6];
        char *ids = calloc(n ? n : 1, KB_RUN_ID_MAX), *roles = calloc(n ? n : 1, 12);
        static const char *const names[6] = {"before_ME", "before_RMSE", "before_R2", "after_ME", "after_RMSE", "after_R2"};
        static const char *const units[6] = {"N", "N", "%", "N", "N", "%"};
        int ok = ids && roles;
        for (int k = 0; k < 6; k++)
            ok = ok && (v[k] = malloc(sizeof(double) * (n ? n : 1)));
        if (!ok) {
            free(ids);
            free(roles);
            rc = kb_error(KB_ENOMEM, "diagnose save: out of memory");
            goto out;
        }
        for (size_t i = 0; i < n; i++) {
            const kb_diag_run *R = &rep->runs[i];
            int used = strcmp(R->role, "unused") != 0;
            snprintf(ids + i * KB_RUN_ID_MAX, KB_RUN_ID_MAX, "%s", R->id);
            snprintf(roles + i * 12, 12, "%s", R->role);
            v[0][i] = used ? R->before.me : NAN;
            v[1][i] = used ? R->before.rmse : NAN;
            v[2][i] = used ? R->before.r2_pct : NAN;
            v[3][i] = used ? R->after.me : NAN;
            v[4][i] = used ? R->after.rmse : NAN;
            v[5][i] = used ? R->after.r2_pct : NAN;
        }
        hid_t st = H5Tcopy(H5T_C_S1), st2 = H5Tcopy(H5T_C_S1);
        H5Tset_size(st, KB_RUN_ID_MAX);
        H5Tset_strpad(st, H5T_STR_NULLTERM);
        H5Tset_size(st2, 12);
        H5Tset_strpad(st2, H5T_STR_NULLTERM);
        rc = kb_h5_write_1d(g, "run_id", st, st, n, ids, NULL, 0);
        if (!rc) rc = kb_h5_write_1d(g, "role", st2, st2, n, roles, NULL, 0);
        for (int k = 0; k < 6 && !rc; k++)
            rc = kb_h5_write_1d(g, names[k], H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, n, v[k], units[k], 0);
        H5Tclose(st);
        H5Tclose(st2);
        free(ids);
        free(roles);
        for (int k = 0; k < 6; k++)
            free(v[k]);
    }
out:
    if (cg >= 0) H5Gclose(cg);
    if (g >= 0) H5Gclose(g);
    if (top >= 0) H5Gclose(top);
    if (!rc && H5Fflush(fid, H5F_SCOPE_GLOBAL) < 0)
        rc = kb_h5_fail(KB_EIO, "cannot flush the diagnosis to the file");
    return rc;
}
