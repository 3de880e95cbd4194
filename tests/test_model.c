/* Switch variables, latch and phase models (SPEC §4): weights form a partition of
 * unity, the latch follows its ODE (checked against GSL's rk8pd with tight
 * tolerances), sets in the zone, holds through swing flexion, resets in terminal
 * swing, and the design matrix reproduces the model force. */
#include "kb_error.h"
#include "kb_model.h"
#include "kb_test.h"

#include <gsl/gsl_errno.h>
#include <gsl/gsl_odeiv2.h>
#include <string.h>

struct trajectory { double A, T; }; /* x(t) = A (1 - cos(2 pi t / T)) / 2, a smooth stroke */

static double traj_x(const struct trajectory *tr, double t) { return tr->A * 0.5 * (1 - cos(2 * M_PI * t / tr->T)); }
static double traj_v(const struct trajectory *tr, double t) { return tr->A * M_PI / tr->T * sin(2 * M_PI * t / tr->T); }

struct ode_ctx { const kb_switch_params *sp; const struct trajectory *tr; };

/* The latch ODE with continuously varying inputs: kb_latch_step holds the inputs
 * over each sample, so the two agree to O(dt) — checked with a fine step below. */
static int latch_rhs(double t, const double y[], double dydt[], void *p)
{
    const struct ode_ctx *c = p;
    double x = traj_x(c->tr, t), v = traj_v(c->tr, t);
    double H = kb_switch_h(c->sp, x);
    double R = 0.5 * (1 + tanh((x - (c->sp->x_hy + 4 * c->sp->x0)) / c->sp->x0));
    dydt[0] = c->sp->k_set * H * (1 - y[0]) - c->sp->k_reset * R * (1 - kb_switch_s1(c->sp, v)) * y[0];
    return GSL_SUCCESS;
}

int main(void)
{
    kb_switch_params sp = kb_switch_default();
    KB_CHECK(kb_switch_check(&sp) == KB_OK, "defaults valid");
    KB_CHECK_CLOSE(sp.x_hy, 5e-5, 0, "x_hy default");
    kb_switch_params th;
    KB_CHECK(kb_switch_preset("thesis", &th) == KB_OK, "thesis preset exists");
    KB_CHECK(kb_switch_preset("bogus", &th) == KB_EINVAL, "unknown preset refused");
    kb_model_kind k;
    KB_CHECK(kb_model_parse("4phase", &k) == KB_OK && k == KB_MODEL_4PHASE, "parse 4phase");
    KB_CHECK(kb_model_parse("3phase", &k) == KB_EINVAL, "parse refuses 3phase");
    KB_CHECK(!strcmp(kb_model_phase_name(KB_MODEL_4PHASE, 3), "hyperextension"), "phase name");
    KB_CHECK(!strcmp(kb_model_phase_name(KB_MODEL_2PHASE, 1), "high_force"), "phase name");

    /* Latch against the ODE: a slow latch (k = 200 /s) so its dynamics are resolved
     * by both integrators; the trajectory goes 0 -> 2 mm -> 0, entering the zone at
     * both ends. Held-input integration at 1e-5 s must match rk8pd within 1e-3. */
    kb_switch_params slow = sp;
    slow.k_set = slow.k_reset = 200;
    slow.x0 = 2e-4;
    slow.x_hy = 3e-4;
    struct trajectory tr = {2e-3, 1.0};
    struct ode_ctx ctx = {&slow, &tr};
    gsl_odeiv2_system sys = {latch_rhs, NULL, 1, &ctx};
    gsl_odeiv2_driver *d = gsl_odeiv2_driver_alloc_y_new(&sys, gsl_odeiv2_step_rk8pd, 1e-6, 1e-10, 1e-10);
    double y[1] = {0}, t = 0, L = 0, dt = 1e-5, worst = 0;
    for (int i = 1; i <= 100000; i++) {
        double ti = i * dt;
        L = kb_latch_step(&slow, L, traj_x(&tr, ti), traj_v(&tr, ti), dt);
        gsl_odeiv2_driver_apply(d, &t, ti, y);
        if (fabs(L - y[0]) > worst) worst = fabs(L - y[0]);
        KB_CHECK(L >= 0 && L <= 1, "latch bounded at %g", ti);
    }
    gsl_odeiv2_driver_free(d);
    KB_CHECK_CLOSE(worst, 0, 1e-3, "exact held-input latch vs rk8pd");

    /* Gait-like sequence with the default (fast) latch at 361.4 Hz:
     * extension to the zone (sets), dwell, swing flexion (holds), terminal-swing
     * extension outside the zone (resets). */
    double h = 1 / 361.4;
    L = 0;
    for (int i = 0; i < 40; i++) L = kb_latch_step(&sp, L, 0.0, 0.0, h); /* dwell in zone */
    KB_CHECK(L > 0.999, "latch set in the zone (L = %g)", L);
    for (int i = 0; i < 100; i++) L = kb_latch_step(&sp, L, 5e-3 + i * 1e-4, 0.05, h); /* swing flexion */
    KB_CHECK(L > 0.999, "latch holds through swing flexion (L = %g)", L);
    for (int i = 0; i < 20; i++) L = kb_latch_step(&sp, L, 8e-3, -0.05, h); /* terminal swing */
    KB_CHECK(L < 1e-3, "latch resets in terminal swing (L = %g)", L);
    /* Extension inside the zone must not reset a set latch (the reset gate). */
    L = 1;
    for (int i = 0; i < 20; i++) L = kb_latch_step(&sp, L, 1e-5, -0.01, h);
    KB_CHECK(L > 0.999, "no reset inside the zone (L = %g)", L);

    /* Weights: partition of unity; design matrix times coefficients = model force. */
    enum { N = 400 };
    double tt[N], x[N], v[N], W[N * 4], Lr[N], A[N * 12], F1[N], F2[N];
    for (int i = 0; i < N; i++) {
        tt[i] = i * h;
        struct trajectory g = {0.02, 1.1396};
        x[i] = traj_x(&g, tt[i]);
        v[i] = traj_v(&g, tt[i]);
    }
    kb_model_kind kinds[] = {KB_MODEL_LINEAR, KB_MODEL_2PHASE, KB_MODEL_4PHASE};
    double coef[12] = {16419.23, 27633.70, -228.05, 552.97, 1981.32, 26.09,
                       264.38, 7614.59, -126.08, 13365.61, 650584.41, -506.00};
    for (int m = 0; m < 3; m++) {
        int np = kb_model_nphases(kinds[m]), nc = kb_model_ncoef(kinds[m]);
        KB_CHECK(kb_model_weights(kinds[m], &sp, N, tt, x, v, W, Lr) == KB_OK, "weights");
        double worstsum = 0, worstf = 0;
        for (int i = 0; i < N; i++) {
            double s = 0;
            for (int p = 0; p < np; p++) s += W[i * np + p];
            if (fabs(s - 1) > worstsum) worstsum = fabs(s - 1);
        }
        KB_CHECK_CLOSE(worstsum, 0, 1e-12, "weights sum to one");
        kb_model_design(kinds[m], N, W, x, v, A);
        kb_model_force(kinds[m], N, W, x, v, coef, F1);
        for (int i = 0; i < N; i++) {
            F2[i] = 0;
            for (int c = 0; c < nc; c++) F2[i] += A[i * nc + c] * coef[c];
            if (fabs(F1[i] - F2[i]) > worstf) worstf = fabs(F1[i] - F2[i]);
        }
        KB_CHECK_CLOSE(worstf, 0, 1e-8, "design x coef = force");
        /* from the switches computed once, with other latch rates too: the same
         * weights and latch, bit for bit */
        double S[N * 3], W2[N * 4], L2[N];
        kb_switch_params fast = sp;
        fast.k_set = 3 * sp.k_set, fast.k_reset = 0.5 * sp.k_reset;
        KB_CHECK(kb_model_switches(&sp, N, x, v, S) == KB_OK, "switches");
        for (int r = 0; r < 2; r++) {
            const kb_switch_params *q = r ? &fast : &sp;
            KB_CHECK(kb_model_weights(kinds[m], q, N, tt, x, v, W, Lr) == KB_OK, "weights");
            KB_CHECK(kb_model_weights_sw(kinds[m], q, N, tt, S, W2, L2) == KB_OK, "weights from switches");
            int same = 1;
            for (int i = 0; i < N; i++) {
                same = same && L2[i] == Lr[i];
                for (int p = 0; p < np; p++)
                    same = same && W2[i * np + p] == W[i * np + p];
            }
            KB_CHECK(same, "%s, latch rates %g/%g: weights from switches are kb_model_weights'",
                     kb_model_name(kinds[m]), q->k_set, q->k_reset);
        }
    }
    KB_CHECK_CLOSE(Lr[0], 0, 0, "latch starts at 0");
    tt[5] = tt[4];
    KB_CHECK(kb_model_weights(KB_MODEL_4PHASE, &sp, N, tt, x, v, W, NULL) == KB_EFORMAT,
             "non-increasing time refused");
    return kb_test_done("test_model");
}
