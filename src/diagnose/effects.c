/* effects.c — the table of effects: one const struct of operations per effect, saying
 * how diagnose fits it and how the emulator's world applies it (SPEC §7 forms;
 * kneebench-diagnose(1), EFFECTS; kneebench-frame(1), WORLD FILE).
 *
 * Recipe: adding an effect
 *  1. Its name: one X(...) line in KB_EFFECT_LIST (src/kb_effects.h); in_world 1 if
 *     the emulator should be able to hide it.
 *  2. Its entry in `table` below, its functions beside their neighbours' above it.
 *     How diagnose fits it: linear in its coefficients: ncols + columns (the
 *     regressors over a run window) + params (coefficients -> SI parameters). A
 *     parameter inside (time constant, rate): search (SEARCH_LOG or SEARCH_LIN),
 *     lo/hi (the admissible range; a minimum at its edge is reported unresolved),
 *     theta_name/unit; columns get theta. Changes the base model instead (switch
 *     constants, lag, drift): derive. admissible: the sign its physics allows.
 *     refines: it replaces a simpler one (asymmetric for coulomb friction); above: it
 *     sits on one (a Stribeck peak on the Coulomb level), tested once that is in.
 *     family (FAM_*): the physics it is a form of; its members are alternatives (the
 *     rival and swap tests) whose searched thetas are found again beside it. axis:
 *     what its force grows with, so what a test must vary to tell it from a rival.
 *     How the world applies it (in_world 1; kb_world_fx.h): .world = {stage, W_ON,
 *     key[] (W_KEY: the world-file key named as its field, unit, required or its
 *     default, the sign rule kb_world_params_check enforces, KB_FX_PER_PHASE for a
 *     value per phase), and the operation of its stage}: force (PISTON: on the piston;
 *     SENSOR: at the load cell, after the lag, which also tells diagnose not to lag its
 *     columns; DAMPING: the factor on every c_p), phase_force (PHASE), switches
 *     (SWITCH), lag (LAG), plus advance if it has an internal state (Dahl w). Write
 *     the world's function with the same form as diagnose's columns (a shared helper
 *     where one fits: friction_shape, kb_dahl_step, kb_lag_step). The world's
 *     parser, check and force loops (src/kb_world.c) take it from there: no code there.
 *     Its settings need no field anywhere: stored by effect and by their place in
 *     FX_KEYS (kb_world_effects), its functions read them as WP(fx, ID, k).
 *     The extended model and the export (.ext, kb_ext_fx.h): its stage, parameters
 *     (X_PARAMS, stored by their place there, read as XP(fx, ID, k)), the operation
 *     of its stage, and for a knee effect its export term (xterm), for a state its
 *     ports and C step. At most KB_EFFECT_MAX_PARAMS of either (the build says so).
 *  3. Its tests: a golden row and a diagnose case (dcases[], hidden in the emulator's
 *     world) in tests/test_effect_recipe.c (which names any part left out), a case in
 *     tests/diagnose_hidden.py; in tests/test_world.c
 *     its keys in test_fx_table_keys' reference rows, its form at a few states in
 *     test_fx_table_forces' rows and a trajectory case in test_effects; its row in
 *     SPEC §7's form in kneebench-diagnose(1) and its group in kneebench-frame(1),
 *     WORLD FILE.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "internal.h"

/* ---------------------------------------------------------------- per effect
 *
 * For each effect, side by side: diagnose's regressor columns (over a run window,
 * theta the searched parameter) and the world's contribution at one state (its
 * parameters from kb_world_effects), computing the same SPEC §7 form. The world's
 * functions keep the evaluation order the world always had, so a world's output does
 * not change by a bit with this table. */

/* An effect's parameter k, k its index in the entry's key list (WP, the world's,
 * kb_world_effects) or parameter list (XP, the extended model's, kb_ext_effects);
 * WPP, XPP: phase p of a per-phase one. By index, not by name: the world and the
 * extended model evaluate these at every sample. */
#define WP(fx, id, k) kb_fx_param(fx, KB_EFFECT_##id, k)
#define WPP(fx, id, k, p) ((fx)->of[KB_EFFECT_##id].v[k][p])
#define XP(fx, id, k) kb_ext_fx_param(fx, KB_EFFECT_##id, k)
#define XPP(fx, id, k, p) ((fx)->v[KB_EFFECT_##id][k][p])

static int one(const ctx *c) { (void)c; return 1; }
static int two(const ctx *c) { (void)c; return 2; }

/* coulomb_friction, asymmetric_friction: the smooth sign tanh(v/vc) */
static double friction_shape(double v, double vc) { return tanh(v / vc); }

static void coulomb_cols(const ctx *c, const colin *in, double th, double *Z, int kz)
{
    (void)c;
    for (size_t i = 0; i < in->nw; i++)
        Z[i * kz] = friction_shape(in->v[i], th);
}

static double coulomb_world(const kb_world_effects *fx, const kb_fx_state *s)
{
    return WP(fx, COULOMB, 0) * friction_shape(s->v, WP(fx, COULOMB, 1));
}

static void asym_cols(const ctx *c, const colin *in, double th, double *Z, int kz)
{
    (void)c;
    for (size_t i = 0; i < in->nw; i++) {
        double T = friction_shape(in->v[i], th);
        Z[i * kz] = T > 0 ? T : 0;
        Z[i * kz + 1] = T < 0 ? T : 0;
    }
}

static double asym_world(const kb_world_effects *fx, const kb_fx_state *s)
{
    double T = friction_shape(s->v, WP(fx, ASYMMETRIC, 2));
    return T > 0 ? WP(fx, ASYMMETRIC, 0) * T : WP(fx, ASYMMETRIC, 1) * T;
}

/* quadratic_damping: W_p q_p v|v| per phase. Diagnose leaves out hyperextension: the
 * piston is (nearly) still there, v|v| ~ 0, and the column only soaks up switch-
 * transition error. */
static int quad_ncols(const ctx *c) { return c->kind == KB_MODEL_4PHASE ? 3 : c->np; }

static void quad_cols(const ctx *c, const colin *in, double th, double *Z, int kz)
{
    int nc = quad_ncols(c);
    (void)th;
    for (size_t i = 0; i < in->nw; i++)
        for (int p = 0; p < nc; p++)
            Z[i * kz + p] = in->W[i * in->np + p] * in->v[i] * fabs(in->v[i]);
}

/* added to phase p's force, which the world then weights by W_p */
static double quad_world(const kb_world_effects *fx, const kb_fx_state *s, int p)
{
    return WPP(fx, QUADRATIC, 0, p) * s->v * fabs(s->v);
}

/* inertia: m a */
static void inertia_cols(const ctx *c, const colin *in, double th, double *Z, int kz)
{
    (void)c, (void)th;
    for (size_t i = 0; i < in->nw; i++)
        Z[i * kz] = in->a[i];
}

static double inertia_world(const kb_world_effects *fx, const kb_fx_state *s) { return WP(fx, INERTIA, 0) * s->a; }

/* offset_drift: d T (the load cell's, after the lag), T on the bench's clock where the
 * file gives it (timebase.c: the runs' starts), else from the run's start */
static void drift_cols(const ctx *c, const colin *in, double th, double *Z, int kz)
{
    (void)c, (void)th;
    for (size_t i = 0; i < in->nw; i++)
        Z[i * kz] = in->t0 + in->t[i];
}

static double drift_world(const kb_world_effects *fx, const kb_fx_state *s)
{
    return WP(fx, OFFSET_DRIFT, 0) * s->t_run;
}

/* mains_hum: A sin(2 pi f t + phi); diagnose fits it linearly as a sin + b cos at
 * the searched f (p_hum turns a, b into A, phi) */
static void hum_cols(const ctx *c, const colin *in, double th, double *Z, int kz)
{
    (void)c;
    for (size_t i = 0; i < in->nw; i++) {
        double ph = 2 * M_PI * th * in->t[i];
        Z[i * kz] = sin(ph);
        Z[i * kz + 1] = cos(ph);
    }
}

static double hum_world(const kb_world_effects *fx, const kb_fx_state *s)
{
    return WP(fx, MAINS_HUM, 0) * sin(2.0 * M_PI * WP(fx, MAINS_HUM, 1) * s->t_run + WP(fx, MAINS_HUM, 2));
}

/* stiffness_nonlinear: k2 x^2 */
static void stiff2_cols(const ctx *c, const colin *in, double th, double *Z, int kz)
{
    (void)c, (void)th;
    for (size_t i = 0; i < in->nw; i++)
        Z[i * kz] = in->x[i] * in->x[i];
}

static double stiff2_world(const kb_world_effects *fx, const kb_fx_state *s)
{
    return WP(fx, STIFFNESS2, 0) * s->x * s->x;
}

/* Dahl pre-yield hysteresis (SPEC §7), w by kb_dahl_step in both: diagnose over the
 * samples (exact for a position linear between them), integrated from the run's start
 * (w = 0 there) so the window sees the state its history left; the world over each
 * servo substep (dahl_advance), its force fh w. */
static void dahl_cols(const ctx *c, const colin *in, double th, double *Z, int kz)
{
    const double *x0 = in->x - in->w0;
    double w = 0;
    (void)c;
    for (size_t i = 1; i <= in->w0; i++)
        w = kb_dahl_step(w, x0[i] - x0[i - 1], th);
    Z[0] = w;
    for (size_t i = 1; i < in->nw; i++)
        Z[i * kz] = w = kb_dahl_step(w, in->x[i] - in->x[i - 1], th);
}

static double dahl_advance(const kb_world_effects *fx, double w, double dx)
{
    return kb_dahl_step(w, dx, WP(fx, HYSTERESIS, 1));
}

static double dahl_world(const kb_world_effects *fx, const kb_fx_state *s)
{
    return WP(fx, HYSTERESIS, 0) * s->z[KB_EFFECT_HYSTERESIS];
}

/* stribeck_friction (SPEC §7): Fs tanh(v/vc) exp(-(v/vs)^2), the breakaway friction
 * above the Coulomb level, gone once the seal's lubricating film forms (|v| >> vs).
 * It nests in coulomb_friction as vs -> inf (exp -> 1) and vanishes as vs -> 0, so
 * what tells it from Coulomb is vs alone (theta_defines) and its range keeps both
 * ends away: vs at the upper end is Coulomb friction, refused as a stand-in. The
 * smooth sign's vc is not searched: one theta a search, and the shape at |v| > a few
 * vc does not depend on it; diagnose and the extended model take STRIBECK_VC, the
 * world's default (a world may set another vc; diagnose then misses only the
 * reversal's first millimetres per second). Its peak sits above the Coulomb level
 * (.above): tested once coulomb_friction is in the model, refined or absorbed, and
 * beside it; tested first, at a large vs it took the level too. Absorbed (the 4-phase
 * model: the offsets f_p take the level, so coulomb_friction never enters) the level
 * is fitted with the peak as a second column, tanh(v/vc), not reported: the offsets
 * follow the sign of v only through the phase weights, and what of the level they miss
 * (in hyperextension, where the piston turns, and in the switch's own width) is a
 * force at low speed that the peak's column alone took: Fs came out 14-42 % high,
 * growing with Fc, on emulated 4-phase worlds (8-13 % low with no Coulomb level), and
 * one peak was refused as unstable; with the level beside it, within 4 % (bench/
 * stribeck_sweep.py). */
#define STRIBECK_VC 1e-3
static double stribeck_shape(double v, double vc, double vs)
{
    double u = v / vs;
    return tanh(v / vc) * exp(-u * u);
}

static int stribeck_ncols(const ctx *c) { return c->kind == KB_MODEL_4PHASE ? 2 : 1; }

static void stribeck_cols(const ctx *c, const colin *in, double th, double *Z, int kz)
{
    int lvl = stribeck_ncols(c) > 1;
    for (size_t i = 0; i < in->nw; i++) {
        Z[i * kz] = stribeck_shape(in->v[i], STRIBECK_VC, th);
        if (lvl)
            Z[i * kz + 1] = friction_shape(in->v[i], STRIBECK_VC);
    }
}

static double stribeck_world(const kb_world_effects *fx, const kb_fx_state *s)
{
    return WP(fx, STRIBECK, 0) * stribeck_shape(s->v, WP(fx, STRIBECK, 2), WP(fx, STRIBECK, 1));
}

/* ---------------------------------------------------------------- base changes */

/* latch_delay: the latch sets at k_set = 1/tau (diagnose searches tau) */
static void latch_rate(double tau, kb_switch_params *sw) { sw->k_set = 1.0 / tau; }
static void d_latch(double th, derived *d) { latch_rate(th, &d->sw); }
static void latch_world(const kb_world_effects *fx, kb_switch_params *sw) { latch_rate(WP(fx, LATCH_DELAY, 0), sw); }

static void d_reset(double th, derived *d) { d->sw.k_reset = 1.0 / th; }
static void d_xhy(double th, derived *d) { d->sw.x_hy = th; }
static void d_x0(double th, derived *d) { d->sw.x0 = th; }
static void d_v0(double th, derived *d) { d->sw.v0 = th; }

/* force_lag: diagnose lags the base design and the cylinder's columns by tau
 * (kbd_lag_filter), the world its cylinder force; both by kb_lag_step */
static void d_lag(double th, derived *d) { d->lag = th; }
static double lag_world(const kb_world_effects *fx, double y, double u0, double u1, double dt)
{
    double tau = WP(fx, FORCE_LAG, 0);
    return kb_lag_step(y, u0, u1, exp(-dt / tau), tau / dt);
}

/* viscosity_drift: c_p (1 + beta t). Diagnose's base design takes the linear law
 * over its runs; the world holds the factor at KB_WORLD_VISC_FLOOR once it gets
 * there (kb_world.h says why). */
static void d_visc(double th, derived *d) { d->visc = th; }
static double visc_world(const kb_world_effects *fx, const kb_fx_state *s)
{
    return fmax(KB_WORLD_VISC_FLOOR, 1.0 + WP(fx, VISCOSITY, 0) * s->t_run);
}

/* kb_world.h: the viscosity drift's own facts, here with the rest of the effect. */
double kb_world_drift_beta(const kb_world_params *p)
{
    return kb_fx_is_on(&p->fx, KB_EFFECT_VISCOSITY) ? kb_fx_param(&p->fx, KB_EFFECT_VISCOSITY, 0) : 0.0;
}

double kb_world_drift_floor_time(const kb_world_params *p)
{
    const double beta = kb_world_drift_beta(p);
    return beta < 0 ? (1.0 - KB_WORLD_VISC_FLOOR) / -beta : INFINITY;
}

/* ---------------------------------------------------------------- search grids */

/* mains_hum: +-0.02 Hz around the residual's periodogram peak (the admissible range is
 * 12 Hz wide, the peak a fraction of a bin) */
static void hum_grid(ctx *c, double *lo, double *hi, int *ng)
{
    double f0 = kbd_hum_peak(c);
    *lo = f0 - 0.02, *hi = f0 + 0.02, *ng = 9;
}

/* switch_x_hy: a factor of 5 either side of the switch constant assumed */
static void xhy_grid(ctx *c, double *lo, double *hi, int *ng)
{
    (void)ng;
    *lo = 0.2 * c->opt->sw.x_hy, *hi = 5 * c->opt->sw.x_hy;
}

/* viscosity_drift: damping from 1/2.5 to 2.5 times its start value over the drifts'
 * clock (the longest run, or the campaign when the runs' starts are the bench's clock:
 * timebase.c); an odd grid has beta = 0 (no drift) on it */
static void visc_grid(ctx *c, double *lo, double *hi, int *ng)
{
    if (c->t_max > 0)
        *lo = -1.5 / c->t_max, *hi = 1.5 / c->t_max, *ng = 15;
}

/* ---------------------------------------------------------------- extended model, export
 *
 * The extended model's force (kb_ext_predict) and the exported graph's term of each
 * effect, SPEC §7's forms again: each adds its term to F in the order the extended
 * model always had, so neither output changes by a bit with this table. */

static double coulomb_ext(const kb_ext_effects *fx, const kb_ext_at *s, double F)
{
    return F + XP(fx, COULOMB, 0) * tanh(s->v / XP(fx, COULOMB, 1));
}

static int coulomb_x(const kb_xb *b, const kb_ext_effects *fx, const kb_xin *in, int f, int *sd)
{
    void *g = b->g;
    (void)sd;
    return b->add(
        g, f,
        b->mul(g, b->k(g, "Fc", XP(fx, COULOMB, 0)), b->tanh(g, b->div(g, in->V, b->k(g, "vc", XP(fx, COULOMB, 1))))));
}

/* smoothed, Fc+ max(T, 0) + Fc- min(T, 0) = Fc+ (T + |T|)/2 + Fc- (T - |T|)/2 with
 * |T| = tanh(|v|/vc) */
static double asym_ext(const kb_ext_effects *fx, const kb_ext_at *s, double F)
{
    double T = tanh(s->v / XP(fx, ASYMMETRIC, 2)), aT = tanh(s->av / XP(fx, ASYMMETRIC, 2)); /* aT = |T| when exact */
    return F + (s->smooth ? XP(fx, ASYMMETRIC, 0) * 0.5 * (T + aT) + XP(fx, ASYMMETRIC, 1) * 0.5 * (T - aT)
                          : XP(fx, ASYMMETRIC, 0) * (T > 0 ? T : 0) + XP(fx, ASYMMETRIC, 1) * (T < 0 ? T : 0));
}

static int asym_x(const kb_xb *b, const kb_ext_effects *fx, const kb_xin *in, int f, int *sd)
{
    void *g = b->g;
    int vc = b->k(g, "vc_asym", XP(fx, ASYMMETRIC, 2)), T = b->tanh(g, b->div(g, in->V, vc)),
        aT = b->tanh(g, b->div(g, in->av, vc));
    int half = b->c(g, 0.5);
    (void)sd;
    f = b->add(g, f, b->mul(g, b->k(g, "Fc_plus", XP(fx, ASYMMETRIC, 0)), b->mul(g, half, b->add(g, T, aT))));
    return b->add(g, f, b->mul(g, b->k(g, "Fc_minus", XP(fx, ASYMMETRIC, 1)), b->mul(g, half, b->sub(g, T, aT))));
}

static double quad_ext(const kb_ext_effects *fx, const kb_ext_at *s, double F)
{
    for (int p = 0; p < s->np; p++)
        F += XPP(fx, QUADRATIC, 0, p) * s->W[p] * s->v * s->av;
    return F;
}

/* a phase without it (q_p = 0) is left out of the generated code */
static int quad_x(const kb_xb *b, const kb_ext_effects *fx, const kb_xin *in, int f, int *sd)
{
    void *g = b->g;
    (void)sd;
    for (int p = 0; p < in->np; p++) {
        char nm[40];
        if (XPP(fx, QUADRATIC, 0, p) == 0)
            continue;
        snprintf(nm, sizeof nm, "q_%s", kb_model_phase_name(in->kind, p));
        f = b->add(g, f,
                   b->mul(g, b->mul(g, b->mul(g, b->k(g, nm, XPP(fx, QUADRATIC, 0, p)), in->W[p]), in->V), in->av));
    }
    return f;
}

static double inertia_ext(const kb_ext_effects *fx, const kb_ext_at *s, double F)
{
    return F + XP(fx, INERTIA, 0) * s->a;
}

static int inertia_x(const kb_xb *b, const kb_ext_effects *fx, const kb_xin *in, int f, int *sd)
{
    (void)sd;
    return b->add(b->g, f, b->mul(b->g, b->k(b->g, "mass", XP(fx, INERTIA, 0)), in->A));
}

static double stiff2_ext(const kb_ext_effects *fx, const kb_ext_at *s, double F)
{
    return F + XP(fx, STIFFNESS2, 0) * s->x * s->x;
}

static int stiff2_x(const kb_xb *b, const kb_ext_effects *fx, const kb_xin *in, int f, int *sd)
{
    (void)sd;
    return b->add(b->g, f, b->mul(b->g, b->k(b->g, "k2", XP(fx, STIFFNESS2, 0)), b->mul(b->g, in->X, in->X)));
}

static double dahl_ext(const kb_ext_effects *fx, const kb_ext_at *s, double F)
{
    return F + XP(fx, HYSTERESIS, 0) * s->z[KB_EFFECT_HYSTERESIS];
}

static double dahl_ext_advance(const kb_ext_effects *fx, double w, double dx)
{
    return kb_dahl_step(w, dx, XP(fx, HYSTERESIS, 1));
}

/* Fh w, dw/dt = rho (v - |v| w) */
static int dahl_x(const kb_xb *b, const kb_ext_effects *fx, const kb_xin *in, int f, int *sd)
{
    void *g = b->g;
    int rho = b->k(g, "rho", XP(fx, HYSTERESIS, 1));
    f = b->add(g, f, b->mul(g, b->k(g, "Fh", XP(fx, HYSTERESIS, 0)), in->state));
    *sd = b->mul(g, rho, b->sub(g, in->V, b->mul(g, in->av, in->state)));
    return f;
}

static double stribeck_ext(const kb_ext_effects *fx, const kb_ext_at *s, double F)
{
    return F + XP(fx, STRIBECK, 0) * stribeck_shape(s->v, STRIBECK_VC, XP(fx, STRIBECK, 1));
}

/* The export's graph has no exp (every target renders tanh): exp(-u) =
 * (1 - tanh(u/2)) / (1 + tanh(u/2)), exact; where u is so large that tanh(u/2)
 * rounds to 1 the term is below 1e-16 Fs, under the export's 1e-12. */
static int stribeck_x(const kb_xb *b, const kb_ext_effects *fx, const kb_xin *in, int f, int *sd)
{
    void *g = b->g;
    int vs = b->k(g, "vs", XP(fx, STRIBECK, 1)), u = b->div(g, in->V, vs);
    int h = b->tanh(g, b->mul(g, b->c(g, 0.5), b->mul(g, u, u))), one_ = b->c(g, 1.0);
    int decay = b->div(g, b->sub(g, one_, h), b->add(g, one_, h));
    int sgn = b->tanh(g, b->div(g, in->V, b->c(g, STRIBECK_VC)));
    (void)sd;
    return b->add(g, f, b->mul(g, b->k(g, "Fs", XP(fx, STRIBECK, 0)), b->mul(g, sgn, decay)));
}

/* exact in position over the interval (kb_dahl_step), as kb_ext_predict steps it */
static void dahl_c_step(kb_xprintf pr, void *b, const char *n, const char *U, const char *lit)
{
    (void)n;
    pr(b,
       "    {\n        const double rho = %s, dx = p1[%s_P_X] - p0[%s_P_X];\n"
       "        const double sg = dx > 0 ? 1.0 : dx < 0 ? -1.0 : 0.0;\n"
       "        p[%s_P_W] = s1[%s_S_W] = sg == 0.0 ? p0[%s_P_W] : sg + (p0[%s_P_W] - sg) * exp(-rho * fabs(dx));\n"
       "    }\n",
       lit, U, U, U, U, U, U);
}

/* kbd_lag_filter's step, the same operations (kb_lag_step); no lag without a tau */
static double lag_ext(const kb_ext_effects *fx, double y, double u0, double u1, double dt)
{
    double tau = XP(fx, FORCE_LAG, 0), al;
    if (!(tau > 0))
        return u1;
    al = exp(-dt / tau);
    return kb_lag_step(y, u0, u1, al, tau / dt);
}

static int lag_x(const kb_xb *b, const kb_ext_effects *fx, const kb_xin *in, int f, int *sd)
{
    *sd = b->div(b->g, b->sub(b->g, f, in->state), b->k(b->g, "tau_lag", XP(fx, FORCE_LAG, 0)));
    return in->state;
}

/* exact for the cylinder force linear over the interval, as kb_ext_predict steps it */
static void lag_c_step(kb_xprintf pr, void *b, const char *n, const char *U, const char *lit)
{
    pr(b,
       "    {\n        const double tau_lag = %s, al = exp(-dt / tau_lag);\n"
       "        double r0[3], r1[3];\n"
       "        %s_cyl(p0, r0);\n        %s_cyl(p, r1);\n"
       "        s1[%s_S_Y] = al * p0[%s_P_Y] + r1[2] - al * r0[2] - (r1[2] - r0[2]) * (tau_lag / dt) * (1.0 - al);\n"
       "    }\n",
       lit, n, n, U, U);
}

static double visc_ext(const kb_ext_effects *fx, double t) { return 1.0 + XP(fx, VISCOSITY, 0) * t; }

static void visc_why(const kb_ext_effects *fx, char *out, size_t len)
{
    snprintf(out, len,
             "viscosity_drift (beta = %.4g 1/s, the damping's warm-up over a test: exported at t = 0, "
             "the start of a run, where c_p (1 + beta t) = c_p)",
             XP(fx, VISCOSITY, 0));
}

static double drift_ext(const kb_ext_effects *fx, const kb_ext_at *s, double F)
{
    return F + XP(fx, OFFSET_DRIFT, 0) * s->t;
}

static void drift_why(const kb_ext_effects *fx, char *out, size_t len)
{
    snprintf(out, len, "offset_drift (d = %.4g N/s: the load cell's drift, not the knee's)", XP(fx, OFFSET_DRIFT, 0));
}

static double hum_ext(const kb_ext_effects *fx, const kb_ext_at *s, double F)
{
    return F + XP(fx, MAINS_HUM, 0) * sin(2 * M_PI * XP(fx, MAINS_HUM, 1) * s->t + XP(fx, MAINS_HUM, 2));
}

static void hum_why(const kb_ext_effects *fx, char *out, size_t len)
{
    snprintf(out, len, "mains_hum (A = %.4g N at %.4g Hz: pickup in the force signal, not the knee's)",
             XP(fx, MAINS_HUM, 0), XP(fx, MAINS_HUM, 1));
}

/* ---------------------------------------------------------------- parameters */

void kbd_add_param(kb_diag_effect *e, const char *name, const char *unit, double value, double se)
{
    if (e->nparam >= KB_DIAG_MAX_PARAMS)
        return;
    kb_diag_param *P = &e->param[e->nparam++];
    snprintf(P->name, sizeof P->name, "%s", name);
    snprintf(P->unit, sizeof P->unit, "%s", unit);
    P->value = value;
    P->se = se;
}

#define UNUSED_P (void)c, (void)gm, (void)se, (void)ncol, (void)th, (void)th_se
static void p_coulomb(const ctx *c, const double *gm, const double *se, int ncol, double th, double th_se,
                      kb_diag_effect *o)
{
    UNUSED_P;
    kbd_add_param(o, "Fc", "N", gm[0], se[0]);
    kbd_add_param(o, "vc", "m/s", th, th_se);
}

static void p_asym(const ctx *c, const double *gm, const double *se, int ncol, double th, double th_se,
                   kb_diag_effect *o)
{
    UNUSED_P;
    kbd_add_param(o, "Fc_plus", "N", gm[0], se[0]);
    kbd_add_param(o, "Fc_minus", "N", gm[1], se[1]);
    kbd_add_param(o, "vc", "m/s", th, th_se);
}

/* q per phase; the detail lists the phases where it is clearly there (3 se and a
 * tenth of the largest) */
static void p_quad(const ctx *c, const double *gm, const double *se, int ncol, double th, double th_se,
                   kb_diag_effect *o)
{
    char nm[24], det[96] = "phases:";
    double qmax = 0;
    UNUSED_P;
    for (int j = 0; j < ncol; j++)
        qmax = fmax(qmax, fabs(gm[j]));
    for (int p = 0; p < ncol; p++) {
        if (c->np == 1)
            snprintf(nm, sizeof nm, "q");
        else
            snprintf(nm, sizeof nm, "q_%s", kb_model_phase_name(c->kind, p));
        kbd_add_param(o, nm, "N*s^2/m^2", gm[p], se[p]);
        if (fabs(gm[p]) > 3 * se[p] && fabs(gm[p]) >= 0.1 * qmax && strlen(det) + 24 < sizeof det) {
            strcat(det, " ");
            strcat(det, kb_model_phase_name(c->kind, p));
        }
    }
    if (c->np > 1)
        snprintf(o->detail, sizeof o->detail, "%s", det);
}

static void p_hum(const ctx *c, const double *gm, const double *se, int ncol, double th, double th_se,
                  kb_diag_effect *o)
{
    double a = gm[0], b = gm[1], A = hypot(a, b);
    /* a sin + b cos = A sin(2 pi f t + phi) */
    double sA = A > 0 ? sqrt(a * a * se[0] * se[0] + b * b * se[1] * se[1]) / A : NAN;
    UNUSED_P;
    kbd_add_param(o, "A", "N", A, sA);
    kbd_add_param(o, "f", "Hz", th, th_se);
    kbd_add_param(o, "phi", "rad", atan2(b, a), A > 0 ? sA / A : NAN);
}

/* one linear coefficient, or theta alone: named by the table's theta_name or below */
#define P_LIN(fn, nm, un)                                                                                   \
    static void fn(const ctx *c, const double *gm, const double *se, int ncol, double th, double th_se,   \
                   kb_diag_effect *o)                                                                        \
    {                                                                                                        \
        UNUSED_P;                                                                                            \
        kbd_add_param(o, nm, un, gm[0], se[0]);                                                              \
    }
P_LIN(p_inertia, "m", "kg")
P_LIN(p_drift, "d", "N/s")
P_LIN(p_stiff2, "k2", "N/m^2")

static void p_dahl(const ctx *c, const double *gm, const double *se, int ncol, double th, double th_se,
                   kb_diag_effect *o)
{
    UNUSED_P;
    kbd_add_param(o, "Fh", "N", gm[0], se[0]);
    kbd_add_param(o, "rho", "1/m", th, th_se);
}
#undef P_LIN

static void p_stribeck(const ctx *c, const double *gm, const double *se, int ncol, double th, double th_se,
                       kb_diag_effect *o)
{
    UNUSED_P;
    kbd_add_param(o, "Fs", "N", gm[0], se[0]);
    kbd_add_param(o, "vs", "m/s", th, th_se);
}

static void p_theta(const ctx *c, const double *gm, const double *se, int ncol, double th, double th_se,
                    kb_diag_effect *o);

/* ---------------------------------------------------------------- physics signs */

/* A cause must have the sign and size its physics allows: a positive mass no larger
 * than the specimen's moving parts allow, friction that dissipates (Fc > 0, both
 * directions), quadratic damping that dissipates in the phase where it is best
 * determined, a pre-yield displacement 1/rho within the stroke. A negative "mass"
 * that wins is a symptom of something else (a force lag looks like -tau dF/dt). */
static int a_first_positive(const ctx *c, const kb_diag_effect *e, char *why, size_t len)
{
    (void)c;
    snprintf(why, len, "%s = %.3g %s: must be > 0", e->param[0].name, e->param[0].value, e->param[0].unit);
    return e->param[0].value > 0;
}

static int a_both_positive(const ctx *c, const kb_diag_effect *e, char *why, size_t len)
{
    (void)c;
    snprintf(why, len, "both levels must be > 0 (%.3g, %.3g N)", e->param[0].value, e->param[1].value);
    return e->param[0].value > 0 && e->param[1].value > 0;
}

static int a_quad(const ctx *c, const kb_diag_effect *e, char *why, size_t len)
{
    int b = 0;
    double bt = -1;
    (void)c;
    for (int k = 0; k < e->nparam; k++) {
        double t = e->param[k].se > 0 ? fabs(e->param[k].value) / e->param[k].se : 0;
        if (t > bt)
            bt = t, b = k;
    }
    snprintf(why, len, "%s = %.3g: must be > 0", e->param[b].name, e->param[b].value);
    return e->param[b].value > 0;
}

static int a_mass(const ctx *c, const kb_diag_effect *e, char *why, size_t len)
{
    double m = e->param[0].value;
    if (!(m > 0))
        return a_first_positive(c, e, why, len);
    snprintf(why, len, "m = %.3g kg above the %.3g kg the moving parts allow", m, c->max_mass);
    return m <= c->max_mass;
}

static int a_dahl(const ctx *c, const kb_diag_effect *e, char *why, size_t len)
{
    if (!(e->param[0].value > 0))
        return a_first_positive(c, e, why, len);
    snprintf(why, len, "pre-yield displacement 1/rho = %.3g m beyond the %.3g m stroke", 1 / e->param[1].value,
             c->stroke);
    return !(c->stroke > 0) || 1 / e->param[1].value <= c->stroke;
}

/* wear (in the world only): the damping c_p of each phase changed by dc_p over the run,
 * W_p dc_p g(t) xd added to phase p's force. g: 0 before t0, then a linear share over
 * `ramp` seconds held at 1 after (ramp 0: a step at t0, a seal leak; a ramp longer
 * than the run: a linear drift; shorter: a drift that saturates, warming). Diagnose fits
 * one model to a whole run and has no column for a change in time: it never tests it
 * (.world_only); kneebench-trend(1) tracks it block by block. */
static double wear_share(const kb_world_effects *fx, double t)
{
    double t0 = WP(fx, WEAR, 1), ramp = WP(fx, WEAR, 2);
    if (t < t0)
        return 0.0;
    return ramp > 0 ? fmin(1.0, (t - t0) / ramp) : 1.0;
}

static double wear_world(const kb_world_effects *fx, const kb_fx_state *s, int p)
{
    return WPP(fx, WEAR, 0, p) * wear_share(fx, s->t_run) * s->v;
}

/* ---------------------------------------------------------------- the table */

/* One entry per effect; fields left out are 0 / NULL (internal.h, effect_ops; the
 * world's part: kb_world_fx.h). FX_KEYS lists its world-file settings (W_KEY: a key,
 * its unit), X_PARAMS its extended-model parameters (X_PAR: diagnose's name, its
 * unit); a setting's or parameter's place in its list is where its value is stored
 * (kb_world_effects, kb_ext_effects), and the lists are counted here, the build
 * stopping on one longer than that storage (KB_EFFECT_MAX_PARAMS, kb_effects.h). */
#define N_FITS(T, ...)                                                                                                 \
    ((int)(sizeof((T[]){__VA_ARGS__}) / sizeof(T)) +                                                                   \
     0 * (int)sizeof(struct {                                                                                          \
         _Static_assert(sizeof((T[]){__VA_ARGS__}) / sizeof(T) <= KB_EFFECT_MAX_PARAMS,                                \
                        "an effect lists more than KB_EFFECT_MAX_PARAMS parameters: raise it (kb_effects.h)");         \
         char c_;                                                                                                      \
     }))
#define FX_KEYS(...) .key = {__VA_ARGS__}, .nkeys = N_FITS(kb_fx_key, __VA_ARGS__)
#define X_PARAMS(...) .param = {__VA_ARGS__}, .nparams = N_FITS(kb_ext_param, __VA_ARGS__)
#define X_PAR(name_, unit_) .name = name_, .unit = unit_
#define W_KEY(key_, unit_) .name = #key_, .unit = unit_
static const effect_ops table[KB_EFFECT_COUNT] = {
    [KB_EFFECT_COULOMB] = {.id = KB_EFFECT_COULOMB, .family = FAM_FRICTION, .axis = "speed",
        .ext = {.stage = KB_EXT_CYLINDER, .in_knee = 1, .add = coulomb_ext, .xterm = coulomb_x,
            .form = "+ Fc tanh(xd/vc), before the lag",
            X_PARAMS({X_PAR("Fc", "N"), .json = "Fc_N"},
                      {X_PAR("vc", "m/s"), .positive = 1, .json = "vc_m_per_s"})},
        .search = SEARCH_LOG, .lo = 1e-4, .hi = 3e-2,
        .theta_name = "vc", .theta_unit = "m/s", .lo_is_limit = 1, .ncols = one, .columns = coulomb_cols,
        .params = p_coulomb, .offsets_absorb = 1,
        .admissible = a_first_positive,
        .world = {.stage = KB_FX_PISTON, .force = coulomb_world,
            FX_KEYS({W_KEY(fc, "N"), .required = 1},
                    {W_KEY(vc, "m/s"), .def = 1e-3, .rule = KB_FX_POSITIVE})}},
    [KB_EFFECT_ASYMMETRIC] = {.id = KB_EFFECT_ASYMMETRIC, .family = FAM_FRICTION, .axis = "speed",
        .ext = {.stage = KB_EXT_CYLINDER, .in_knee = 1, .add = asym_ext, .xterm = asym_x,
            .form = "+ Fc_plus max(T, 0) + Fc_minus min(T, 0), T = tanh(xd/vc)",
            X_PARAMS({X_PAR("Fc_plus", "N"), .text = "Fc+", .json = "Fc_plus_N"},
                      {X_PAR("Fc_minus", "N"), .text = "Fc-", .json = "Fc_minus_N"},
                      {X_PAR("vc", "m/s"), .positive = 1, .json = "vc_m_per_s"})},
        .search = SEARCH_LOG, .lo = 1e-4, .hi = 3e-2,
        .theta_name = "vc", .theta_unit = "m/s", .lo_is_limit = 1, .ncols = two, .columns = asym_cols,
        .params = p_asym, .offsets_absorb = 1, .refines = 1 + KB_EFFECT_COULOMB,
        .admissible = a_both_positive,
        .world = {.stage = KB_FX_PISTON, .force = asym_world,
            FX_KEYS({W_KEY(fc_plus, "N"), .required = 1},
                    {W_KEY(fc_minus, "N"), .required = 1},
                    {W_KEY(vc, "m/s"), .def = 1e-3, .rule = KB_FX_POSITIVE})}},
    [KB_EFFECT_QUADRATIC] = {.id = KB_EFFECT_QUADRATIC, .family = FAM_VELOCITY, .axis = "speed",
        .ext = {.stage = KB_EXT_CYLINDER, .in_knee = 1, .add = quad_ext, .xterm = quad_x,
            .form = "+ sum_p q_p W_p xd |xd| [N s^2/m^2 per phase]",
            X_PARAMS({X_PAR("q", "N*s^2/m^2"), .per_phase = 1})},
        .ncols = quad_ncols, .columns = quad_cols,
        .params = p_quad, .params_detail = 1, .admissible = a_quad,
        .world = {.stage = KB_FX_PHASE, .phase_force = quad_world,
            FX_KEYS({W_KEY(q, "N*s^2/m^2"), .required = 1, .form = KB_FX_PER_PHASE})}},
    [KB_EFFECT_LATCH_DELAY] = {.id = KB_EFFECT_LATCH_DELAY, .family = FAM_DYNAMICS, .axis = "cadence",
        .ext = {.stage = KB_EXT_SWITCH, .in_knee = 1, .note = " (k_set = 1/tau)",
            .form = "k_set = 1/tau (in switch)", X_PARAMS({X_PAR("tau", "s"), .json = "tau_s"})},
        .search = SEARCH_LOG, .lo = 1e-4, .hi = 0.5,
        .theta_name = "tau", .theta_unit = "s", .needs_latch = 1, .xfit = 1, .derive = d_latch,
        .params = p_theta,
        .world = {.stage = KB_FX_SWITCH, .switches = latch_world,
            FX_KEYS({W_KEY(tau, "s"), .required = 1, .rule = KB_FX_POSITIVE})}},
    [KB_EFFECT_FORCE_LAG] = {.id = KB_EFFECT_FORCE_LAG, .family = FAM_DYNAMICS, .axis = "frequency",
        .ext = {.stage = KB_EXT_LAG, .in_knee = 1, .filter = lag_ext, .xterm = lag_x, .c_step = lag_c_step,
            .state_in = {"Y", "y", "N", "lagged cylinder force (force_lag): the force the knee feels; F at the start of a run"},
            .state_out = {"YDOT", "dy/dt", "N/s", "lag derivative, (F_cyl - y) / tau_lag, F_cyl the force before the lag"},
            .state_cname = "y_lag", .state_text = "the lagged force y (force_lag, dy/dt = (F - y)/tau)",
            .form = "state y, dy/dt = (F - y)/tau; the knee feels y",
            X_PARAMS({X_PAR("tau", "s"), .positive = 1, .json = "tau_s"})},
        .search = SEARCH_LOG, .lo = 1e-5, .hi = 0.1,
        .theta_name = "tau", .theta_unit = "s", .derive = d_lag, .params = p_theta, .min_theta_samples = 0.25,
        .world = {.stage = KB_FX_LAG, .lag = lag_world,
            FX_KEYS({W_KEY(tau, "s"), .required = 1, .rule = KB_FX_POSITIVE})}},
    [KB_EFFECT_INERTIA] = {.id = KB_EFFECT_INERTIA, .family = FAM_DYNAMICS, .axis = "frequency",
        .ext = {.stage = KB_EXT_CYLINDER, .in_knee = 1, .add = inertia_ext, .xterm = inertia_x, .form = "+ m xdd",
            X_PARAMS({X_PAR("m", "kg"), .json = "m_kg"})},
        .ncols = one, .columns = inertia_cols, .params = p_inertia,
        .admissible = a_mass,
        .world = {.stage = KB_FX_PISTON, .force = inertia_world,
            FX_KEYS({W_KEY(m, "kg"), .required = 1, .rule = KB_FX_NONNEG})}},
    /* range: +-1.5 / (longest run) at search time (search.c) */
    [KB_EFFECT_VISCOSITY] = {.id = KB_EFFECT_VISCOSITY, .family = FAM_VELOCITY, .axis = "time",
        .ext = {.stage = KB_EXT_DAMPING, .factor = visc_ext, .why_not = visc_why,
            X_PARAMS({X_PAR("beta", "1/s")})},
        .search = SEARCH_LIN, .lo = -0.2, .hi = 0.2,
        .theta_name = "beta", .theta_unit = "1/s", .derive = d_visc, .params = p_theta, .grid = visc_grid,
        /* its grid spans both signs, so a step is large against a small drift (1e-2 of a
         * step would be 5 % of a 0.005 1/s drift); its RSS is smooth, Brent fast */
        .tol = 1e-3,
        .world = {.stage = KB_FX_DAMPING, .force = visc_world,
            FX_KEYS({W_KEY(beta, "1/s"), .required = 1})}},
    [KB_EFFECT_OFFSET_DRIFT] = {.id = KB_EFFECT_OFFSET_DRIFT, .family = FAM_SIGNAL, .axis = "time",
        .ext = {.stage = KB_EXT_SENSOR, .add = drift_ext, .why_not = drift_why,
            X_PARAMS({X_PAR("d", "N/s")})},
        .ncols = one,
        .columns = drift_cols, .params = p_drift,
        .world = {.stage = KB_FX_SENSOR, .force = drift_world,
            FX_KEYS({W_KEY(d, "N/s"), .required = 1})}},
    [KB_EFFECT_MAINS_HUM] = {.id = KB_EFFECT_MAINS_HUM, .family = FAM_SIGNAL, .axis = "frequency",
        .ext = {.stage = KB_EXT_SENSOR, .add = hum_ext, .why_not = hum_why,
            X_PARAMS({X_PAR("A", "N")}, {X_PAR("f", "Hz")}, {X_PAR("phi", "rad")})},
        .search = SEARCH_LIN, .lo = 49.0, .hi = 61.0,
        .theta_name = "f", .theta_unit = "Hz", .ncols = two, .columns = hum_cols,
        .params = p_hum, .grid = hum_grid, .around = 0.02,
        .world = {.stage = KB_FX_SENSOR, .force = hum_world,
            FX_KEYS({W_KEY(a, "N"), .required = 1},
                    {W_KEY(f, "Hz"), .def = 50.0, .rule = KB_FX_POSITIVE},
                    {W_KEY(phi, "rad"), .def = 0.0})}},
    [KB_EFFECT_STIFFNESS2] = {.id = KB_EFFECT_STIFFNESS2, .family = FAM_SPRING, .axis = "amplitude",
        .ext = {.stage = KB_EXT_CYLINDER, .in_knee = 1, .add = stiff2_ext, .xterm = stiff2_x, .form = "+ k2 x^2",
            X_PARAMS({X_PAR("k2", "N/m^2"), .json = "k2_N_per_m2"})},
        .ncols = one, .columns = stiff2_cols,
        .params = p_stiff2,
        .world = {.stage = KB_FX_PISTON, .force = stiff2_world,
            FX_KEYS({W_KEY(k2, "N/m^2"), .required = 1})}},
    /* rho: a pre-yield displacement 1/rho from 0.5 um to 0.1 m (at the upper end the
     * force is Coulomb friction; below, more than any stroke) */
    [KB_EFFECT_HYSTERESIS] = {.id = KB_EFFECT_HYSTERESIS, .family = FAM_FRICTION, .axis = "amplitude",
        .ext = {.stage = KB_EXT_CYLINDER, .in_knee = 1, .add = dahl_ext, .advance = dahl_ext_advance, .xterm = dahl_x,
            .c_step = dahl_c_step, .step_param = 1, .label = "hysteresis (Dahl)",
            .state_in = {"W", "w", "1", "Dahl pre-yield state (hysteresis), in [-1, 1]; 0 at the start of a run"},
            .state_out = {"WDOT", "dw/dt", "1/s", "Dahl derivative, rho (xd - |xd| w)"},
            .state_cname = "w_dahl", .state_text = "the Dahl state w (hysteresis, dw/dt = rho (xd - |xd| w))",
            .form = "+ Fh w; state w, dw/dt = rho (xd - |xd| w)",
            X_PARAMS({X_PAR("Fh", "N"), .json = "Fh_N"},
                      {X_PAR("rho", "1/m"), .positive = 1, .json = "rho_per_m"})},
        .search = SEARCH_LOG, .lo = 10.0, .hi = 2e6,
        .theta_name = "rho", .theta_unit = "1/m", .theta_defines = 1, .ncols = one, .columns = dahl_cols,
        .params = p_dahl, .admissible = a_dahl,
        .world = {.stage = KB_FX_PISTON, .force = dahl_world, .advance = dahl_advance,
            FX_KEYS({W_KEY(fh, "N"), .required = 1},
                    {W_KEY(rho, "1/m"), .required = 1, .rule = KB_FX_POSITIVE})}},
    /* vs from 2 vc (below, the bump is narrower than the smooth sign) to 0.1 m/s, about
     * the knee's peak speed (above, Coulomb friction over the whole record) */
    [KB_EFFECT_STRIBECK] = {.id = KB_EFFECT_STRIBECK, .family = FAM_FRICTION, .axis = "speed",
        .ext = {.stage = KB_EXT_CYLINDER, .in_knee = 1, .add = stribeck_ext, .xterm = stribeck_x,
            .form = "+ Fs tanh(xd/vc) exp(-(xd/vs)^2), vc = 1e-3 m/s, before the lag",
            X_PARAMS({X_PAR("Fs", "N"), .json = "Fs_N"},
                      {X_PAR("vs", "m/s"), .positive = 1, .json = "vs_m_per_s"})},
        .search = SEARCH_LOG, .lo = 2 * STRIBECK_VC, .hi = 0.1,
        .theta_name = "vs", .theta_unit = "m/s", .theta_defines = 1, .ncols = stribeck_ncols, .columns = stribeck_cols,
        .params = p_stribeck, .admissible = a_first_positive, .above = 1 + KB_EFFECT_COULOMB,
        .world = {.stage = KB_FX_PISTON, .force = stribeck_world,
            FX_KEYS({W_KEY(fs, "N"), .required = 1},
                    {W_KEY(vs, "m/s"), .required = 1, .rule = KB_FX_POSITIVE},
                    {W_KEY(vc, "m/s"), .def = STRIBECK_VC, .rule = KB_FX_POSITIVE})}},
    [KB_EFFECT_SWITCH_XHY] = {.id = KB_EFFECT_SWITCH_XHY,
        .ext = {.stage = KB_EXT_SWITCH, .sw_only = 1, .in_knee = 1},
        .search = SEARCH_LIN, .lo = 0.0, .hi = 3e-4,
        .theta_name = "x_hy", .theta_unit = "m", .needs_latch = 1, .derive = d_xhy, .params = p_theta,
        .grid = xhy_grid, .on_request = 1},
    [KB_EFFECT_SWITCH_X0] = {.id = KB_EFFECT_SWITCH_X0,
        .ext = {.stage = KB_EXT_SWITCH, .sw_only = 1, .in_knee = 1},
        .search = SEARCH_LOG, .lo = 2e-6, .hi = 2e-4,
        .theta_name = "x0", .theta_unit = "m", .needs_latch = 1, .derive = d_x0, .params = p_theta,
        .on_request = 1},
    [KB_EFFECT_SWITCH_V0] = {.id = KB_EFFECT_SWITCH_V0,
        .ext = {.stage = KB_EXT_SWITCH, .sw_only = 1, .in_knee = 1},
        .search = SEARCH_LOG, .lo = 2e-4, .hi = 2e-2,
        .theta_name = "v0", .theta_unit = "m/s", .needs_latch = 1, .derive = d_v0, .params = p_theta,
        .on_request = 1},
    [KB_EFFECT_LATCH_RESET] = {.id = KB_EFFECT_LATCH_RESET,
        .ext = {.stage = KB_EXT_SWITCH, .in_knee = 1, .note = " (k_reset = 1/tau)",
            .form = "k_reset = 1/tau (in switch)", X_PARAMS({X_PAR("tau", "s"), .json = "tau_s"})},
        .search = SEARCH_LOG, .lo = 1e-4, .hi = 0.5,
        .theta_name = "tau", .theta_unit = "s", .needs_latch = 1, .xfit = 1, .derive = d_reset,
        .params = p_theta, .on_request = 1},
    [KB_EFFECT_WEAR] = {.id = KB_EFFECT_WEAR, .world_only = 1,
        .world = {.stage = KB_FX_PHASE, .phase_force = wear_world,
            FX_KEYS({W_KEY(dc, "N*s/m"), .required = 1, .form = KB_FX_PER_PHASE},
                    {W_KEY(t0, "s"), .rule = KB_FX_NONNEG},
                    {W_KEY(ramp, "s"), .rule = KB_FX_NONNEG})}},
};
#undef N_FITS
#undef FX_KEYS
#undef X_PARAMS
#undef W_KEY
#undef X_PAR
#undef WP
#undef WPP
#undef XP
#undef XPP

/* an effect whose only parameter is its theta */
static void p_theta(const ctx *c, const double *gm, const double *se, int ncol, double th, double th_se,
                    kb_diag_effect *o)
{
    UNUSED_P;
    kbd_add_param(o, table[o->effect].theta_name, table[o->effect].theta_unit, th, th_se);
}
#undef UNUSED_P

const effect_ops *kbd_effect(kb_effect e)
{
    return &table[(unsigned)e < KB_EFFECT_COUNT ? e : 0];
}

const kb_fx_world *kb_effect_world(kb_effect e)
{
    return (unsigned)e < KB_EFFECT_COUNT && table[e].world.stage != KB_FX_NONE ? &table[e].world : NULL;
}

kb_effect_mask kb_diag_effects_by_default(int on_request)
{
    kb_effect_mask m = 0;
    for (int e = 0; e < KB_EFFECT_COUNT; e++)
        if (!table[e].on_request == !on_request && !table[e].world_only)
            m |= KB_EFFECT_BIT(e);
    return m;
}

const kb_ext_fx *kb_effect_ext(kb_effect e)
{
    return (unsigned)e < KB_EFFECT_COUNT && table[e].ext.stage != KB_EXT_NONE ? &table[e].ext : NULL;
}
