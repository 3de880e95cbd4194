/* The emulated frame (kb_world.h): servo lag against the analytic second-order loop,
 * the clean world's force against kb_model_force with Table 2 coefficients, every
 * effect of SPEC §7 in its stated form, noise statistics and seed reproducibility,
 * world files, and the register-level frame (kb_emu) semantics of
 * kneebench-registers(7). */
#include "kb_error.h"
#include "kb_model.h"
#include "kb_regmap.h"
#include "kb_test.h"
#include "kb_world.h"
#include "kb_world_fx.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define DT (1.0 / KB_FRAME_RATE_HZ)
#define N 3000

/* A gait-like test trajectory that visits all four phases: stance flexion bump,
 * hyperextension hold at 0, swing flexion to 20 mm, extension; period 1.1 s. */
static double traj(double t)
{
    double ph = fmod(t, 1.1) / 1.1;
    if (ph < 0.15) return 0.003 * sin(M_PI * ph / 0.3) + 0.0005 * (1 - ph / 0.15);
    if (ph < 0.30) return 0.003 * sin(M_PI * ph / 0.3);
    if (ph < 0.45) return 0.0;
    if (ph < 0.75) return 0.010 * (1 - cos(M_PI * (ph - 0.45) / 0.30));
    return 0.0005 + (0.020 - 0.0005) * 0.5 * (1 + cos(M_PI * (ph - 0.75) / 0.25));
}

typedef struct rec {
    double t[N], x[N], v[N], a[N], L[N], w[N], Fm[N], F[N], mx[N], mF[N];
} rec;

/* Drive a world along traj() the way the frame does: measure at t_i, command, step. */
static int drive(const kb_world_params *p, int df, int de, rec *r)
{
    kb_world *w;
    kb_world_state st;
    int rc = kb_world_new(p, &w);
    if (rc)
        return rc;
    kb_world_set_dials(w, df, de);
    kb_world_place(w, traj(0));
    kb_world_start_run(w, 1);
    for (int i = 0; i < N; i++) {
        kb_world_get_state(w, &st);
        r->t[i] = st.t_run;
        r->x[i] = st.x;
        r->v[i] = st.v;
        r->a[i] = st.a;
        r->L[i] = st.L;
        r->w[i] = st.w;
        r->Fm[i] = st.force_model;
        r->F[i] = st.force;
        kb_world_measure(w, &r->mx[i], &r->mF[i]);
        kb_world_command(w, traj((i + 1) * DT));
        if ((rc = kb_world_step(w, DT)))
            break;
    }
    kb_world_free(w);
    return rc;
}

static double maxabs_diff(const double *a, const double *b, int n)
{
    double m = 0;
    for (int i = 0; i < n; i++)
        if (fabs(a[i] - b[i]) > m || a[i] != a[i] || b[i] != b[i])
            m = fabs(a[i] - b[i]) > m ? fabs(a[i] - b[i]) : INFINITY;
    return m;
}

static void test_servo(void)
{
    kb_world_params p;
    kb_world *w;
    kb_world_state st;
    kb_world_params_clean(&p);
    kb_world_new(&p, &w);

    /* Step command from rest. The path ramps to a new command over one period T and the
     * setpoint is that path averaged over T (a quadratic B-spline, kb_world.c), so the
     * setpoint is (h/T²)(q(t) - 2q(t-T) + q(t-2T)), q(t) = t²/2 for t > 0, and the
     * response (h/T²)(Q(t) - 2Q(t-T) + Q(t-2T)) with Q the textbook response of
     * xdd = wn²(u-x) - 2 zeta wn xd to u = t²/2, the integral of the ramp response
     *   r(t) = t - 2 zeta/wn + exp(-zeta wn t) (2 zeta/wn cos wd t + (2 zeta² - 1)/wd sin wd t);
     * r and its derivative are Q's velocity and acceleration. 1 mm keeps the peak
     * velocity (~0.1 m/s) under the limit. RK4 on 1/8-period substeps: local error
     * ~(wn h)^5 ≈ 1e-6 relative, so 1e-8 m on a 1 mm step is a real bound that a wrong
     * wn, zeta, interpolator or integrator would break. */
    double wn = 2 * M_PI * p.servo.bandwidth_hz, z = p.servo.damping, wd = wn * sqrt(1 - z * z);
    double x0 = 0.005, step = 0.001, worst = 0, worst_v = 0, worst_a = 0;
    kb_world_place(w, x0);
    kb_world_command(w, x0 + step);
    for (int i = 1; i <= 200; i++) {
        kb_world_command(w, x0 + step); /* the frame repeats the command every period */
        kb_world_step(w, DT);
        kb_world_get_state(w, &st);
        double Q[3] = {0}, r[3] = {0}, ra[3] = {0};
        for (int k = 0; k < 3; k++) {
            double t = i * DT - k * DT, e = exp(-z * wn * t), A = 2 * z / wn, B = (2 * z * z - 1) / wd;
            double al = z * wn, den = al * al + wd * wd;
            if (t <= 0)
                continue;
            /* integral over [0, t] of e^{-al s}(A cos wd s + B sin wd s) */
            double ic = (e * (-al * cos(wd * t) + wd * sin(wd * t)) + al) / den;
            double is = (e * (-al * sin(wd * t) - wd * cos(wd * t)) + wd) / den;
            Q[k] = t * t / 2 - 2 * z / wn * t + A * ic + B * is;
            r[k] = t - 2 * z / wn + e * (A * cos(wd * t) + B * sin(wd * t));
            ra[k] = 1 - e * (cos(wd * t) + z / sqrt(1 - z * z) * sin(wd * t));
        }
        double g = step / (DT * DT);
        worst = fmax(worst, fabs(st.x - (x0 + g * (Q[0] - 2 * Q[1] + Q[2]))));
        worst_v = fmax(worst_v, fabs(st.v - g * (r[0] - 2 * r[1] + r[2])));
        worst_a = fmax(worst_a, fabs(st.a - g * (ra[0] - 2 * ra[1] + ra[2])));
    }
    KB_CHECK_CLOSE(worst, 0, 1e-8, "servo step response vs analytic [m]");
    KB_CHECK_CLOSE(worst_v, 0, 1e-5, "servo step velocity vs analytic [m/s]");
    KB_CHECK_CLOSE(worst_a, 0, 2e-2, "servo step acceleration (state, not differentiated) [m/s2]");

    /* Sinusoid at 5 Hz: the setpoint is the command samples interpolated by a quadratic
     * B-spline 1.5 periods late, whose fundamental is sinc³(wT/2) e^{-1.5jwT}; so gain
     * |H(jw)| sinc³ and phase arg H(jw) - 1.5 wT. Sampling images alias back at ~1e-5
     * relative, hence the 2e-3 tolerances. */
    double f = 5.0, w5 = 2 * M_PI * f, T = DT;
    kb_world_place(w, 0.01);
    double sc = 0, ss = 0;
    int n0 = 1446, n1 = n0 + 1446; /* 4 s settling, then 4 s = 20 whole periods */
    for (int i = 0; i < n1; i++) {
        kb_world_command(w, 0.01 + 0.001 * sin(w5 * i * T));
        kb_world_step(w, T);
        if (i + 1 >= n0 + 1) {
            kb_world_get_state(w, &st);
            double t = (i + 1) * T;
            sc += (st.x - 0.01) * cos(w5 * t);
            ss += (st.x - 0.01) * sin(w5 * t);
        }
    }
    double amp = 2 * sqrt(sc * sc + ss * ss) / 1446 / 0.001, phase = atan2(sc, ss);
    double re = wn * wn - w5 * w5, im = 2 * z * wn * w5;
    double sn = sin(w5 * T / 2) / (w5 * T / 2);
    double gain = wn * wn / sqrt(re * re + im * im) * sn * sn * sn;
    double lag = -atan2(im, re) - 1.5 * w5 * T;
    KB_CHECK_CLOSE(amp, gain, 2e-3, "servo gain at 5 Hz");
    KB_CHECK_CLOSE(phase, lag, 2e-3, "servo phase at 5 Hz [rad]");
    /* about a 30 Hz loop: the lag at 5 Hz is 0.236 rad (+ the interpolator's 0.130) */
    KB_CHECK(phase < -0.34 && phase > -0.40, "phase lag at 5 Hz is that of a 30 Hz loop: %g", phase);

    /* Velocity limit: a 20 mm step saturates at velocity_max exactly. */
    kb_world_place(w, 0.0);
    kb_world_clear_saturated(w);
    kb_world_command(w, 0.02);
    double vpeak = 0;
    for (int i = 0; i < 100; i++) {
        kb_world_step(w, DT);
        kb_world_get_state(w, &st);
        vpeak = fmax(vpeak, st.v);
    }
    KB_CHECK_CLOSE(vpeak, p.servo.velocity_max, 1e-12, "velocity limit [m/s]");
    KB_CHECK(st.saturated, "saturation reported");

    /* Stroke: commands beyond are clamped, the piston never leaves the stroke. */
    KB_CHECK(kb_world_command(w, 1.0) == 1, "command beyond stroke reported clamped");
    double xmax = 0;
    for (int i = 0; i < 400; i++) {
        kb_world_step(w, DT);
        kb_world_get_state(w, &st);
        xmax = fmax(xmax, st.x);
    }
    KB_CHECK(xmax <= p.servo.stroke_max, "stays inside stroke: %g", xmax);
    KB_CHECK_CLOSE(st.x, p.servo.stroke_max, 1e-6, "settles at the stroke end [m]");
    KB_CHECK(kb_world_step(w, 0) == KB_EINVAL, "dt = 0 refused");
    kb_world_free(w);
}

/* The clean world reproduces the 4-phase model exactly (the latch integrated per
 * sample as kb_model_weights does), with the coefficients of the dial setting. */
static void test_clean_model(rec *r)
{
    kb_world_params p;
    kb_world_params_clean(&p);
    static double W[N * 4], Fw[N], coef[12];
    int dials[][2] = {{0, 0}, {180, 90}, {90, 180}};
    for (int d = 0; d < 3; d++) {
        KB_CHECK(drive(&p, dials[d][0], dials[d][1], r) == KB_OK, "drive clean world");
        KB_CHECK(kb_world_table2(dials[d][0], dials[d][1], coef) == KB_OK, "table 2");
        KB_CHECK(kb_model_weights(KB_MODEL_4PHASE, &p.sw, N, r->t, r->x, r->v, W, NULL) == KB_OK,
                 "weights");
        kb_model_force(KB_MODEL_4PHASE, N, W, r->x, r->v, coef, Fw);
        KB_CHECK_CLOSE(maxabs_diff(Fw, r->F, N), 0, 1e-9, "clean world force == kb_model_force [N]");
        KB_CHECK_CLOSE(maxabs_diff(r->mF, r->F, N), 0, 0, "no noise on force in the clean world");
        KB_CHECK_CLOSE(maxabs_diff(r->mx, r->x, N), 0, 0, "no noise on position");
    }
    /* The trajectory really exercises every phase and the latch. */
    double wmax[4] = {0}, Lmax = 0;
    for (int i = 0; i < N; i++) {
        for (int k = 0; k < 4; k++)
            wmax[k] = fmax(wmax[k], W[4 * i + k]);
        Lmax = fmax(Lmax, r->L[i]);
    }
    for (int k = 0; k < 4; k++)
        KB_CHECK(wmax[k] > 0.9, "phase %d reached (max weight %g)", k, wmax[k]);
    KB_CHECK(Lmax > 0.99, "latch sets (max %g)", Lmax);
    /* Different dial settings give different forces (coefficients really switch). */
    static rec r2;
    drive(&p, 0, 0, &r2);
    KB_CHECK(maxabs_diff(r2.F, r->F, N) > 10, "dial setting changes the force");
}

/* Table 2 as compiled in equals the CSV in the tree, entry by entry. */
static void test_table(void)
{
    char path[4096];
    const char *src = getenv("KB_SRCDIR");
    snprintf(path, sizeof path, "%s/src/data/thesis-table2-4phase.csv", src ? src : KB_SRCDIR);
    FILE *f = fopen(path, "r");
    KB_CHECK(f != NULL, "open %s", path);
    if (!f)
        return;
    char line[256], ph[64];
    int n = 0;
    while (fgets(line, sizeof line, f)) {
        int df, de;
        double fv, k, c, coef[12];
        if (sscanf(line, "%d,%d,%63[^,],%lf,%lf,%lf", &df, &de, ph, &fv, &k, &c) != 6)
            continue;
        int p = -1;
        for (int q = 0; q < 4; q++)
            if (!strcmp(ph, kb_model_phase_name(KB_MODEL_4PHASE, q)))
                p = q;
        KB_CHECK(p >= 0 && kb_world_table2(df, de, coef) == KB_OK, "entry %s", line);
        if (p < 0)
            continue;
        KB_CHECK(coef[3 * p + KB_COEF_C] == c && coef[3 * p + KB_COEF_K] == k && coef[3 * p + KB_COEF_F] == fv,
                 "compiled table equals CSV for %s", line);
        n++;
    }
    fclose(f);
    KB_CHECK(n == 36, "36 entries in the CSV (%d)", n);
    double coef[12];
    KB_CHECK(kb_world_table2(45, 0, coef) == KB_EINVAL, "dial 45 refused");
}

/* Every effect adds exactly its SPEC §7 form to the clean world's force. */
static void test_effects(void)
{
    static rec c, e;
    static double W[N * 4], dF[N], want[N];
    kb_world_params p0, p;
    kb_world_params_clean(&p0);
    drive(&p0, 90, 90, &c);
    kb_model_weights(KB_MODEL_4PHASE, &p0.sw, N, c.t, c.x, c.v, W, NULL);
    double coef[12];
    kb_world_table2(90, 90, coef);

#define DIFF() for (int i = 0; i < N; i++) dF[i] = e.F[i] - c.F[i]
    p = p0;
    p.fx.of[KB_EFFECT_COULOMB].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_COULOMB, "fc") = 25;
    *kb_fx_named(&p.fx, KB_EFFECT_COULOMB, "vc") = 1e-3;
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++) want[i] = 25 * tanh(c.v[i] / 1e-3);
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-9, "coulomb_friction = Fc tanh(v/vc)");

    /* stribeck_friction: the breakaway peak above the Coulomb level, gone at |v| >> vs */
    p = p0;
    p.fx.of[KB_EFFECT_STRIBECK].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_STRIBECK, "fs") = 30;
    *kb_fx_named(&p.fx, KB_EFFECT_STRIBECK, "vs") = 0.015;
    *kb_fx_named(&p.fx, KB_EFFECT_STRIBECK, "vc") = 1e-3;
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++)
        want[i] = 30 * tanh(c.v[i] / 1e-3) * exp(-(c.v[i] / 0.015) * (c.v[i] / 0.015));
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-9, "stribeck_friction = Fs tanh(v/vc) exp(-(v/vs)^2)");

    p = p0;
    p.fx.of[KB_EFFECT_ASYMMETRIC].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_ASYMMETRIC, "fc_plus") = 40;
    *kb_fx_named(&p.fx, KB_EFFECT_ASYMMETRIC, "fc_minus") = 10;
    *kb_fx_named(&p.fx, KB_EFFECT_ASYMMETRIC, "vc") = 1e-3;
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++) want[i] = (c.v[i] > 0 ? 40 : 10) * tanh(c.v[i] / 1e-3);
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-9, "asymmetric_friction per direction");

    p = p0;
    p.fx.of[KB_EFFECT_QUADRATIC].on = 1;
    kb_fx_named(&p.fx, KB_EFFECT_QUADRATIC, "q")[0] = 3e5;
    kb_fx_named(&p.fx, KB_EFFECT_QUADRATIC, "q")[2] = 1e5;
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++) want[i] = (3e5 * W[4 * i] + 1e5 * W[4 * i + 2]) * c.v[i] * fabs(c.v[i]);
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-9, "quadratic_damping = W_p q_p v|v| per phase");
    KB_CHECK(maxabs_diff(dF, (double[N]){0}, N) > 1, "quadratic damping is visible");

    p = p0;
    p.fx.of[KB_EFFECT_INERTIA].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_INERTIA, "m") = 3.0;
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++) want[i] = 3.0 * c.a[i];
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-9, "inertia = m a (servo acceleration)");
    /* ... and the acceleration is the motion's: regressing the inertia force on the
     * second central difference of the sampled position recovers m (a setpoint that
     * jumped at each sample would make the sampled acceleration differ from the
     * motion's and show about 0.6 m here). 3 %: the difference's own O(h²) error. */
    double saa = 0, saf = 0;
    for (int i = 1; i < N - 1; i++) {
        double ad = (c.x[i + 1] - 2 * c.x[i] + c.x[i - 1]) / (DT * DT);
        saa += ad * ad;
        saf += ad * dF[i];
    }
    KB_CHECK_REL(saf / saa, 3.0, 0.03, "inertia seen through the sampled motion [kg]");

    p = p0;
    p.fx.of[KB_EFFECT_VISCOSITY].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_VISCOSITY, "beta") = 0.01;
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++) {
        double s = 0;
        for (int k = 0; k < 4; k++) s += W[4 * i + k] * coef[3 * k + KB_COEF_C];
        want[i] = 0.01 * c.t[i] * s * c.v[i];
    }
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-8, "viscosity_drift = beta t sum W_p c_p v");
    /* thinning to the floor halfway through (beta -0.2 /s: at 4.75 s of 8.3 s), then held */
    p = p0;
    p.fx.of[KB_EFFECT_VISCOSITY].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_VISCOSITY, "beta") = -0.2;
    KB_CHECK_CLOSE(kb_world_drift_floor_time(&p), 4.75, 1e-12, "drift floor reached at (1 - 0.05) / 0.2 s");
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++) {
        double s = 0;
        for (int k = 0; k < 4; k++) s += W[4 * i + k] * coef[3 * k + KB_COEF_C];
        want[i] = (fmax(KB_WORLD_VISC_FLOOR, 1 - 0.2 * c.t[i]) - 1) * s * c.v[i];
    }
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-8, "viscosity_drift held at the floor after 4.75 s");
    *kb_fx_named(&p.fx, KB_EFFECT_VISCOSITY, "beta") = 0.01;
    KB_CHECK(isinf(kb_world_drift_floor_time(&p)), "a thickening drift has no floor");

    p = p0;
    p.fx.of[KB_EFFECT_OFFSET_DRIFT].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_OFFSET_DRIFT, "d") = 2.5;
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++) want[i] = 2.5 * c.t[i];
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-9, "offset_drift = d t");

    p = p0;
    p.fx.of[KB_EFFECT_MAINS_HUM].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_MAINS_HUM, "a") = 7;
    *kb_fx_named(&p.fx, KB_EFFECT_MAINS_HUM, "f") = 60;
    *kb_fx_named(&p.fx, KB_EFFECT_MAINS_HUM, "phi") = 0.3;
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++) want[i] = 7 * sin(2 * M_PI * 60 * c.t[i] + 0.3);
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-9, "mains_hum = A sin(2 pi f t + phi)");
    /* and at the right frequency seen in the samples: project on 60 Hz vs 50 Hz */
    double p60 = 0, p50 = 0;
    for (int i = 0; i < N; i++) {
        p60 += dF[i] * sin(2 * M_PI * 60 * c.t[i] + 0.3);
        p50 += dF[i] * sin(2 * M_PI * 50 * c.t[i] + 0.3);
    }
    KB_CHECK_CLOSE(2 * p60 / N, 7, 0.05, "hum amplitude at 60 Hz [N]");
    KB_CHECK(fabs(2 * p50 / N) < 0.2, "nothing at 50 Hz (%g)", 2 * p50 / N);

    p = p0;
    p.fx.of[KB_EFFECT_STIFFNESS2].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_STIFFNESS2, "k2") = 2e6;
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++) want[i] = 2e6 * c.x[i] * c.x[i];
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-9, "stiffness_nonlinear = k2 x^2");

    /* hysteresis: F += fh w with the Dahl state; w from the run's start at 0. The
     * world steps w over each servo substep, exact for a piston moving one way in it;
     * the same recurrence on the frame samples alone (kb_dahl_step) differs only where
     * the piston reverses inside a sample period: the travel it misses there is about
     * a dt^2 / 8 each way (a few m/s^2 on this path), rho times twice that is
     * of order 0.01 (0.016 measured); bound 0.03. Forward Euler at the frame rate (rho v dt reaches 0.8 here)
     * must be far worse, or the test would not tell exact from crude. */
    p = p0;
    p.fx.of[KB_EFFECT_HYSTERESIS].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_HYSTERESIS, "fh") = 40;
    *kb_fx_named(&p.fx, KB_EFFECT_HYSTERESIS, "rho") = 3000;
    drive(&p, 90, 90, &e); DIFF();
    for (int i = 0; i < N; i++) want[i] = 40 * e.w[i];
    KB_CHECK_CLOSE(maxabs_diff(dF, want, N), 0, 1e-9, "hysteresis = fh w");
    {
        double ws = 0, we = 0, worst = 0, worst_euler = 0, wmax = 0;
        for (int i = 1; i < N; i++) {
            ws = kb_dahl_step(ws, e.x[i] - e.x[i - 1], 3000);
            we += 3000 * (e.v[i - 1] - fabs(e.v[i - 1]) * we) * DT;
            worst = fmax(worst, fabs(ws - e.w[i]));
            worst_euler = fmax(worst_euler, fabs(we - e.w[i]));
            wmax = fmax(wmax, fabs(e.w[i]));
        }
        KB_CHECK(e.w[0] == 0 && wmax <= 1 && wmax > 0.9, "w starts at 0, stays in [-1, 1] and saturates (%g)", wmax);
        KB_CHECK(worst < 0.03, "w against the exact recurrence on the samples: %g", worst);
        KB_CHECK(worst_euler > 5 * worst, "forward Euler at the frame rate is worse (%g against %g)", worst_euler,
                 worst);
    }
    /* closed form: from w = 0, a move one way by dx gives w = 1 - exp(-rho dx) */
    KB_CHECK_CLOSE(kb_dahl_step(0, 2e-4, 3000), 1 - exp(-0.6), 1e-15, "Dahl step from rest");
    KB_CHECK_CLOSE(kb_dahl_step(0.5, -1e-4, 3000), -1 + 1.5 * exp(-0.3), 1e-15, "Dahl step on reversal");
    KB_CHECK(kb_dahl_step(0.25, 0, 3000) == 0.25, "no motion, no change");

    /* latch_delay: the latch follows the SPEC §4 ODE with k_set = 1/tau. */
    p = p0;
    p.fx.of[KB_EFFECT_LATCH_DELAY].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_LATCH_DELAY, "tau") = 0.1;
    drive(&p, 90, 90, &e);
    kb_switch_params sw = p0.sw;
    sw.k_set = 1 / 0.1;
    static double Ld[N], W2[4 * N], F2[N];
    kb_model_weights(KB_MODEL_4PHASE, &sw, N, e.t, e.x, e.v, W2, Ld);
    kb_model_force(KB_MODEL_4PHASE, N, W2, e.x, e.v, coef, F2);
    KB_CHECK_CLOSE(maxabs_diff(Ld, e.L, N), 0, 1e-12, "latch_delay: latch with k_set = 1/tau");
    KB_CHECK_CLOSE(maxabs_diff(F2, e.F, N), 0, 1e-9, "latch_delay: force of the delayed latch");
    KB_CHECK(maxabs_diff(e.F, c.F, N) > 10, "latch_delay changes the force");

    /* force_lag: the exact first-order lag of the model force taken as linear over
     * each sample, y_i = g y_{i-1} + F_i - g F_{i-1} - (F_i - F_{i-1}) (tau/dt)(1 - g). */
    p = p0;
    p.fx.of[KB_EFFECT_FORCE_LAG].on = 1;
    *kb_fx_named(&p.fx, KB_EFFECT_FORCE_LAG, "tau") = 0.004;
    drive(&p, 90, 90, &e);
    KB_CHECK_CLOSE(maxabs_diff(e.Fm, c.F, N), 0, 1e-9, "force_lag leaves the model force");
    double g = exp(-DT / 0.004), wl = 0;
    KB_CHECK_CLOSE(e.F[0], c.F[0], 1e-9, "lag settled at run start");
    for (int i = 1; i < N; i++)
        wl = fmax(wl, fabs(e.F[i] - (g * e.F[i - 1] + c.F[i] - g * c.F[i - 1] -
                                     (c.F[i] - c.F[i - 1]) * (0.004 / DT) * (1 - g))));
    KB_CHECK_CLOSE(wl, 0, 1e-9, "force_lag recurrence with tau = 4 ms");
    KB_CHECK(maxabs_diff(e.F, c.F, N) > 10, "force_lag visible");
#undef DIFF
}

/* The world's part of the effects table (kb_world_fx.h): every effect the world can
 * hide has its operations, and only those; its world-file keys are those of
 * kneebench-frame(1), WORLD FILE (the reference rows below), each read into its field of
 * kb_world_effects, a missing required one and an unknown one refused, its sign rule
 * enforced. */
static void test_fx_table_keys(void)
{
#define K(id_, key_, idx_) KB_EFFECT_##id_, #key_, idx_
    static const struct key_row {
        kb_effect e;
        const char *key;
        int idx;      /* its index in the entry's keys: where its value is (kb_fx_value) */
        int required; /* else def when absent */
        double def;
        int rule;     /* KB_FX_POSITIVE: > 0, KB_FX_NONNEG: >= 0 */
    } ref[] = {
        /* effect      key     index      required default rule */
        {K(COULOMB, fc, 0), 1, 0, KB_FX_ANY},
        {K(COULOMB, vc, 1), 0, 1e-3, KB_FX_POSITIVE},
        {K(ASYMMETRIC, fc_plus, 0), 1, 0, KB_FX_ANY},
        {K(ASYMMETRIC, fc_minus, 1), 1, 0, KB_FX_ANY},
        {K(ASYMMETRIC, vc, 2), 0, 1e-3, KB_FX_POSITIVE},
        {K(QUADRATIC, q, 0), 1, 0, KB_FX_ANY},
        {K(LATCH_DELAY, tau, 0), 1, 0, KB_FX_POSITIVE},
        {K(FORCE_LAG, tau, 0), 1, 0, KB_FX_POSITIVE},
        {K(INERTIA, m, 0), 1, 0, KB_FX_NONNEG},
        {K(VISCOSITY, beta, 0), 1, 0, KB_FX_ANY},
        {K(OFFSET_DRIFT, d, 0), 1, 0, KB_FX_ANY},
        {K(MAINS_HUM, a, 0), 1, 0, KB_FX_ANY},
        {K(MAINS_HUM, f, 1), 0, 50, KB_FX_POSITIVE},
        {K(MAINS_HUM, phi, 2), 0, 0, KB_FX_ANY},
        {K(STIFFNESS2, k2, 0), 1, 0, KB_FX_ANY},
        {K(HYSTERESIS, fh, 0), 1, 0, KB_FX_ANY},
        {K(HYSTERESIS, rho, 1), 1, 0, KB_FX_POSITIVE},
        {K(STRIBECK, fs, 0), 1, 0, KB_FX_ANY},
        {K(STRIBECK, vs, 1), 1, 0, KB_FX_POSITIVE},
        {K(STRIBECK, vc, 2), 0, 1e-3, KB_FX_POSITIVE},
        {K(WEAR, dc, 0), 1, 0, KB_FX_ANY},
        {K(WEAR, t0, 1), 0, 0, KB_FX_NONNEG},
        {K(WEAR, ramp, 2), 0, 0, KB_FX_NONNEG},
    };
#undef K
    const size_t nref = sizeof ref / sizeof ref[0];
    kb_world_params p;
    char txt[512];
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        const char *nm = kb_effect_name((kb_effect)e);
        const kb_fx_world *o = kb_effect_world((kb_effect)e);
        int in_world = kb_effect_in_world((kb_effect)e), nk = 0, nr = 0;
        KB_CHECK((o != NULL) == in_world, "%s: world operations %s, in_world %d", nm, o ? "present" : "absent",
                 in_world);
        if (!o)
            continue;
        int op_ok = o->stage == KB_FX_PISTON || o->stage == KB_FX_SENSOR || o->stage == KB_FX_DAMPING
                        ? o->force != NULL
                    : o->stage == KB_FX_PHASE  ? o->phase_force != NULL
                    : o->stage == KB_FX_SWITCH ? o->switches != NULL
                    : o->stage == KB_FX_LAG    ? o->lag != NULL
                                               : 0;
        KB_CHECK(op_ok, "%s: stage %d has its operation", nm, o->stage);
        /* the table's keys are the reference's, each with its field and rules */
        for (; nk < KB_FX_MAX_KEYS && o->key[nk].name; nk++) {
            const kb_fx_key *k = &o->key[nk];
            const struct key_row *R = NULL;
            for (size_t r = 0; r < nref; r++)
                if ((int)ref[r].e == e && !strcmp(ref[r].key, k->name))
                    R = &ref[r];
            KB_CHECK(R && k->unit && R->idx == nk && R->required == k->required && R->rule == k->rule &&
                         (R->required || R->def == k->def),
                     "%s.%s: in the reference with its index, rule and default", nm, k->name);
        }
        for (size_t r = 0; r < nref; r++)
            nr += (int)ref[r].e == e;
        KB_CHECK(nk == nr && nk > 0, "%s: %d keys in the table, %d in the reference", nm, nk, nr);
        KB_CHECK(kb_fx_nkeys(o) == nk, "%s: %d keys counted, %d listed (write them with FX_KEYS)", nm, kb_fx_nkeys(o),
                 nk);
        snprintf(txt, sizeof txt, "effects = { %s = { %s = 1.5; no_such_key = 1; }; };", nm, o->key[0].name);
        int rc = kb_world_params_parse(txt, "k.world", &p);
        KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), "unknown setting 'no_such_key'"), "%s -> %s", txt,
                 kb_strerror(rc));
    }
    /* through the parser, by the reference alone: each key in turn at a value of its
     * own (read into its field), left out (refused when required, else its default),
     * at 0 and -1 (refused by its rule); the effect's other keys at 1.5 */
    for (size_t r = 0; r < nref; r++) {
        const struct key_row *R = &ref[r];
        struct {
            double v; /* NAN: left out */
            int want_rc;
        } cases[] = {
            {2.75, KB_OK},
            {NAN, R->required ? KB_EFORMAT : KB_OK},
            {0.0, R->rule == KB_FX_POSITIVE ? KB_ERANGE : KB_OK},
            {-1.0, R->rule == KB_FX_ANY ? KB_OK : KB_ERANGE},
        };
        for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
            int n = snprintf(txt, sizeof txt, "effects = { %s = { ", kb_effect_name(R->e));
            for (size_t j = 0; j < nref; j++) {
                double v = j == r ? cases[c].v : 1.5;
                if (ref[j].e == R->e && !isnan(v))
                    n += snprintf(txt + n, sizeof txt - (size_t)n, "%s = %.17g; ", ref[j].key, v);
            }
            snprintf(txt + n, sizeof txt - (size_t)n, "}; };");
            int rc = kb_world_params_parse(txt, "k.world", &p);
            double got = kb_fx_param(&p.fx, R->e, R->idx);
            KB_CHECK(rc == cases[c].want_rc, "%s -> %s (want %d)", txt, rc ? kb_strerror(rc) : "ok",
                     cases[c].want_rc);
            if (rc == KB_OK)
                KB_CHECK(got == (isnan(cases[c].v) ? R->def : cases[c].v), "%s.%s = %g in its field (%s)",
                         kb_effect_name(R->e), R->key, got, txt);
            if (rc == KB_EFORMAT)
                KB_CHECK(strstr(kb_strerror(rc), R->key) != NULL, "the message names %s: %s", R->key,
                         kb_strerror(rc));
        }
    }
}

/* Each effect's contribution from the table against SPEC §7's form computed by hand
 * (reference values from the closed forms, legend below), at a few states. */
static void test_fx_table_forces(void)
{
    enum { FORCE, ADVANCE };
    static const struct fx_row {
        kb_effect e;
        const char *settings;   /* the effect's world-file group */
        int op;                 /* FORCE: the operation of its stage; ADVANCE: its state */
        double x, v, a, t_run;  /* state */
        double W[KB_WORLD_NPHASES];
        double z;               /* its internal state (Dahl w) */
        double y, u0, u1, dt;   /* LAG: previous output, input from u0 to u1 over dt */
        double dx;              /* ADVANCE: piston move */
        double want, tol;
        const char *form;
    } rows[] = {
        /* effect          settings                       op     x     v       a    t_run W                    z    y   u0  u1   dt           dx     want                 tol    form */
        {KB_EFFECT_COULOMB, "fc = 20; vc = 1e-3;",        FORCE, 0,    2e-3,   0,   0,    {0},                 0,   0,  0,  0,   0,           0,     19.280551601516336,  1e-12, "Fc tanh(v/vc), v = 2 vc"},
        {KB_EFFECT_COULOMB, "fc = 20;",                   FORCE, 0,    -5e-4,  0,   0,    {0},                 0,   0,  0,  0,   0,           0,     -9.242343145200195,  1e-12, "Fc tanh(v/vc), vc default 1e-3"},
        {KB_EFFECT_ASYMMETRIC, "fc_plus = 30; fc_minus = 10; vc = 2e-3;", FORCE, 0, 4e-3, 0, 0, {0},         0,   0,  0,  0,   0,           0,     28.920827402274508,  1e-12, "Fc+ tanh(v/vc) in flexion"},
        {KB_EFFECT_ASYMMETRIC, "fc_plus = 30; fc_minus = 10; vc = 2e-3;", FORCE, 0, -1e-3, 0, 0, {0},        0,   0,  0,  0,   0,           0,     -4.6211715726000975, 1e-12, "Fc- tanh(v/vc) in extension"},
        {KB_EFFECT_QUADRATIC, "q = [1e5, 2e5, 3e4, 7.0];", FORCE, 0,   0.05,   0,   0,    {0.1, 0.6, 0.3, 0},  0,   0,  0,  0,   0,           0,     347.5,               1e-9,  "sum W_p q_p v|v|"},
        {KB_EFFECT_QUADRATIC, "q = 2e5; phases = [\"extension\"];", FORCE, 0, -0.03, 0, 0, {0, 0.5, 0.5, 0},   0,   0,  0,  0,   0,           0,     -90.0,               1e-9,  "q in extension only"},
        {KB_EFFECT_LATCH_DELAY, "tau = 0.05;",            FORCE, 0,    0,      0,   0,    {0},                 0,   0,  0,  0,   0,           0,     20.0,                1e-12, "k_set = 1/tau"},
        {KB_EFFECT_FORCE_LAG, "tau = 0.013;",             FORCE, 0,    0,      0,   0,    {0},                 0,   0,  0,  100, 1 / 361.4,   0,     9.925833272661114,   1e-9,  "ramp from rest: (u1/dt)(dt - tau(1 - e^(-dt/tau)))"},
        {KB_EFFECT_FORCE_LAG, "tau = 0.013;",             FORCE, 0,    0,      0,   0,    {0},                 0,   0,  50, 50,  1 / 361.4,   0,     9.586029407787972,   1e-9,  "step: u(1 - e^(-dt/tau))"},
        {KB_EFFECT_FORCE_LAG, "tau = 0.013;",             FORCE, 0,    0,      0,   0,    {0},                 0,   80, 0,  0,   1 / 361.4,   0,     64.66235294753925,   1e-9,  "decay: y e^(-dt/tau)"},
        {KB_EFFECT_INERTIA, "m = 1.5;",                   FORCE, 0,    0.1,    -12, 0,    {0},                 0,   0,  0,  0,   0,           0,     -18.0,               1e-12, "m a"},
        {KB_EFFECT_VISCOSITY, "beta = -0.08;",            FORCE, 0,    0,      0,   2.0,  {0},                 0,   0,  0,  0,   0,           0,     0.84,                1e-12, "factor 1 + beta t"},
        {KB_EFFECT_VISCOSITY, "beta = -0.08;",            FORCE, 0,    0,      0,   20.0, {0},                 0,   0,  0,  0,   0,           0,     KB_WORLD_VISC_FLOOR, 1e-12, "factor held at the floor"},
        {KB_EFFECT_OFFSET_DRIFT, "d = 0.5;",              FORCE, 0,    0,      0,   3.0,  {0},                 0,   0,  0,  0,   0,           0,     1.5,                 1e-12, "d t"},
        {KB_EFFECT_MAINS_HUM, "a = 4; f = 60; phi = 1;",  FORCE, 0,    0,      0,   0.01, {0},                 0,   0,  0,  0,   0,           0,     -3.993384216607684,  1e-12, "A sin(2 pi f t + phi)"},
        {KB_EFFECT_MAINS_HUM, "a = 4;",                   FORCE, 0,    0,      0,   0.013, {0},                0,   0,  0,  0,   0,           0,     -3.2360679774997894, 1e-12, "f = 50 Hz, phi = 0 by default"},
        {KB_EFFECT_STIFFNESS2, "k2 = 1e6;",               FORCE, 0.02, 0,      0,   0,    {0},                 0,   0,  0,  0,   0,           0,     400.0,               1e-9,  "k2 x^2"},
        {KB_EFFECT_STRIBECK, "fs = 30; vs = 0.02;",      FORCE, 0,    0.01,   0,   0,    {0},                 0,   0,  0,  0,   0,           0,     23.364023395828465,  1e-12, "Fs tanh(v/vc) exp(-(v/vs)^2), vc default 1e-3"},
        {KB_EFFECT_STRIBECK, "fs = 30; vs = 0.02; vc = 2e-3;", FORCE, 0, -4e-3, 0,   0,    {0},                 0,   0,  0,  0,   0,           0,     -27.786825539652465, 1e-12, "in extension, vc = 2e-3"},
        {KB_EFFECT_HYSTERESIS, "fh = 50; rho = 4.3e4;",   FORCE, 0,    0.1,    0,   0,    {0},                 0.3, 0,  0,  0,   0,           0,     15.0,                1e-12, "Fh w"},
        {KB_EFFECT_HYSTERESIS, "fh = 50; rho = 4.3e4;",   ADVANCE, 0,  0,      0,   0,    {0},                 0,   0,  0,  0,   0,           1e-5,  0.3494909052766835,  1e-12, "w from 0 over dx: 1 - e^(-rho dx)"},
        {KB_EFFECT_HYSTERESIS, "fh = 50; rho = 4.3e4;",   ADVANCE, 0,  0,      0,   0,    {0},                 0.3, 0,  0,  0,   0,           -2e-5, -0.4498892929869265, 1e-12, "reversal: -1 + (w + 1) e^(-rho |dx|)"},
        {KB_EFFECT_WEAR, "dc = [-800.0, 0.0, 0.0, 0.0]; t0 = 10;", FORCE, 0, 0.05, 0, 9.99, {1, 0, 0, 0},       0,   0,  0,  0,   0,           0,     0.0,                 1e-12, "no change before t0"},
        {KB_EFFECT_WEAR, "dc = [-800.0, 0.0, 0.0, 0.0]; t0 = 10;", FORCE, 0, 0.05, 0, 10.0, {0.5, 0.5, 0, 0},   0,   0,  0,  0,   0,           0,     -20.0,               1e-12, "step: W_p dc_p v from t0"},
        {KB_EFFECT_WEAR, "dc = 300; phases = [\"extension\"]; t0 = 2; ramp = 8;", FORCE, 0, -0.04, 0, 4.0, {0, 0, 1, 0}, 0, 0, 0, 0, 0, 0,  -3.0,                1e-12, "ramp: W_p dc_p v (t - t0)/ramp"},
        {KB_EFFECT_WEAR, "dc = 300; phases = [\"extension\"]; t0 = 2; ramp = 8;", FORCE, 0, -0.04, 0, 50.0, {0, 0, 1, 0}, 0, 0, 0, 0, 0, 0, -12.0,               1e-12, "held after the ramp"},
    };
    int seen[KB_EFFECT_COUNT] = {0};
    for (size_t r = 0; r < sizeof rows / sizeof rows[0]; r++) {
        const struct fx_row *R = &rows[r];
        const kb_fx_world *o = kb_effect_world(R->e);
        kb_world_params p;
        char txt[256];
        double z[KB_EFFECT_COUNT] = {0}, got = NAN;
        snprintf(txt, sizeof txt, "effects = { %s = { %s }; };", kb_effect_name(R->e), R->settings);
        int rc = kb_world_params_parse(txt, "f.world", &p);
        KB_CHECK(rc == KB_OK && o, "%s: %s", txt, rc ? kb_strerror(rc) : "no world operations");
        if (rc || !o)
            continue;
        seen[R->e] = 1;
        z[R->e] = R->z;
        kb_fx_state st = {R->x, R->v, R->a, R->t_run, R->W, z};
        kb_switch_params sw = p.sw;
        if (R->op == ADVANCE)
            got = o->advance ? o->advance(&p.fx, R->z, R->dx) : NAN;
        else if (o->stage == KB_FX_PHASE) {
            got = 0;
            for (int ph = 0; ph < KB_WORLD_NPHASES; ph++)
                got += R->W[ph] * o->phase_force(&p.fx, &st, ph);
        } else if (o->stage == KB_FX_SWITCH) {
            o->switches(&p.fx, &sw);
            got = sw.k_set;
        } else if (o->stage == KB_FX_LAG)
            got = o->lag(&p.fx, R->y, R->u0, R->u1, R->dt);
        else
            got = o->force(&p.fx, &st);
        char what[160];
        snprintf(what, sizeof what, "%s: %s", kb_effect_name(R->e), R->form);
        KB_CHECK_CLOSE(got, R->want, R->tol * fmax(1, fabs(R->want)), what);
    }
    for (int e = 0; e < KB_EFFECT_COUNT; e++)
        KB_CHECK(seen[e] == kb_effect_in_world((kb_effect)e), "%s: a reference row for each effect the world hides",
                 kb_effect_name((kb_effect)e));
}

static void test_noise_seed(void)
{
    static rec a, b, d;
    kb_world_params p;
    kb_world_params_clean(&p);
    p.noise_position = 2e-6;
    p.noise_force = 12;
    p.seed = 42;
    drive(&p, 0, 0, &a);
    drive(&p, 0, 0, &b);
    KB_CHECK(maxabs_diff(a.mF, b.mF, N) == 0 && maxabs_diff(a.mx, b.mx, N) == 0, "same seed, same data");
    p.seed = 43;
    drive(&p, 0, 0, &d);
    KB_CHECK(maxabs_diff(a.mF, d.mF, N) > 1, "another seed, other noise");
    double sx = 0, sf = 0, mf = 0;
    for (int i = 0; i < N; i++) {
        sx += (a.mx[i] - a.x[i]) * (a.mx[i] - a.x[i]);
        sf += (a.mF[i] - a.F[i]) * (a.mF[i] - a.F[i]);
        mf += a.mF[i] - a.F[i];
    }
    /* sample std of N = 3000 normals: relative standard error 1/sqrt(2N) = 1.3 %;
     * 6 % is > 4 standard errors */
    KB_CHECK_REL(sqrt(sx / N), 2e-6, 0.06, "position noise std [m]");
    KB_CHECK_REL(sqrt(sf / N), 12.0, 0.06, "force noise std [N]");
    KB_CHECK_CLOSE(mf / N, 0, 4 * 12 / sqrt(N), "force noise mean [N]");

    /* A run's noise does not depend on what happened before it. */
    kb_world *w1, *w2;
    double x1, f1, x2, f2;
    kb_world_new(&p, &w1);
    kb_world_new(&p, &w2);
    for (int i = 0; i < 50; i++) {
        kb_world_measure(w2, &x2, &f2);
        kb_world_step(w2, DT);
    }
    kb_world_place(w2, 0.005);
    kb_world_start_run(w1, 7);
    kb_world_start_run(w2, 7);
    int same = 1;
    for (int i = 0; i < 100; i++) {
        kb_world_measure(w1, &x1, &f1);
        kb_world_measure(w2, &x2, &f2);
        same &= x1 == x2 && f1 == f2;
        kb_world_step(w1, DT);
        kb_world_step(w2, DT);
    }
    KB_CHECK(same, "run noise reseeded from (seed, run)");
    kb_world_free(w1);
    kb_world_free(w2);
}

static void test_world_file(void)
{
    kb_world_params p;
    const char *text =
        "seed = 9;\n"
        "switch = { v0 = 3e-3; };\n"
        "servo = { bandwidth_hz = 25; safe_position = 0.01; };\n"
        "noise = { position = 1e-6; force = 5; };\n"
        "effects = {\n"
        "  coulomb_friction = { fc = 20; };\n"
        "  asymmetric_friction = { fc_plus = 30.0; fc_minus = 10.0; vc = 2e-3; };\n"
        "  quadratic_damping = { q = 1e5; phases = [\"extension\", \"swing_flexion\"]; };\n"
        "  latch_delay = { tau = 0.02; };\n"
        "  force_lag = { tau = 0.003; };\n"
        "  inertia = { m = 1.5; };\n"
        "  viscosity_drift = { beta = 1e-3; };\n"
        "  offset_drift = { d = 0.5; };\n"
        "  mains_hum = { a = 4; f = 60; phi = 1; };\n"
        "  stiffness_nonlinear = { k2 = 1e6; };\n"
        "  hysteresis = { fh = 50; rho = 4.3e4; };\n"
        "};\n";
    KB_CHECK(kb_world_params_parse(text, "t.world", &p) == KB_OK, "full world parses: %s", kb_strerror(-1));
    KB_CHECK(p.seed == 9 && p.sw.v0 == 3e-3 && p.sw.x0 == 2e-5 && p.servo.bandwidth_hz == 25 &&
                 p.servo.safe_position == 0.01 && p.noise_force == 5,
             "scalars read, others default");
    KB_CHECK(p.fx.of[KB_EFFECT_COULOMB].on && *kb_fx_named(&p.fx, KB_EFFECT_COULOMB, "fc") == 20 &&
                 *kb_fx_named(&p.fx, KB_EFFECT_COULOMB, "vc") == 1e-3,
             "coulomb with default vc");
    KB_CHECK(kb_fx_named(&p.fx, KB_EFFECT_QUADRATIC, "q")[0] == 0 &&
                 kb_fx_named(&p.fx, KB_EFFECT_QUADRATIC, "q")[1] == 1e5 &&
                 kb_fx_named(&p.fx, KB_EFFECT_QUADRATIC, "q")[2] == 1e5 &&
                 kb_fx_named(&p.fx, KB_EFFECT_QUADRATIC, "q")[3] == 0,
             "quadratic damping on named phases");
    KB_CHECK(p.fx.of[KB_EFFECT_MAINS_HUM].on && *kb_fx_named(&p.fx, KB_EFFECT_MAINS_HUM, "f") == 60 &&
                 *kb_fx_named(&p.fx, KB_EFFECT_MAINS_HUM, "phi") == 1,
             "hum");
    KB_CHECK(*kb_fx_named(&p.fx, KB_EFFECT_STIFFNESS2, "k2") == 1e6 &&
                 *kb_fx_named(&p.fx, KB_EFFECT_INERTIA, "m") == 1.5 &&
                 *kb_fx_named(&p.fx, KB_EFFECT_LATCH_DELAY, "tau") == 0.02 &&
                 *kb_fx_named(&p.fx, KB_EFFECT_FORCE_LAG, "tau") == 0.003 &&
                 *kb_fx_named(&p.fx, KB_EFFECT_VISCOSITY, "beta") == 1e-3 &&
                 *kb_fx_named(&p.fx, KB_EFFECT_OFFSET_DRIFT, "d") == 0.5 &&
                 *kb_fx_named(&p.fx, KB_EFFECT_ASYMMETRIC, "fc_minus") == 10 && p.fx.of[KB_EFFECT_HYSTERESIS].on &&
                 *kb_fx_named(&p.fx, KB_EFFECT_HYSTERESIS, "fh") == 50 &&
                 *kb_fx_named(&p.fx, KB_EFFECT_HYSTERESIS, "rho") == 4.3e4,
             "all effects read");
    KB_CHECK(kb_world_params_parse("effects = { hysteresis = { fh = 5; rho = 0; }; };", "h", &p) == KB_ERANGE,
             "hysteresis rho = 0 refused");
    /* the world's effect names are the one list's (kb_effects.h): every in_world name
     * is a known setting (an empty group fails for its missing parameters, not as
     * unknown), the others are unknown settings */
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        char txt[128];
        snprintf(txt, sizeof txt, "effects = { %s = { }; };", kb_effect_name((kb_effect)e));
        int rc = kb_world_params_parse(txt, "names", &p);
        int unknown = rc != KB_OK && strstr(kb_strerror(rc), "unknown setting") != NULL;
        KB_CHECK(unknown == !kb_effect_in_world((kb_effect)e), "%s: %s", kb_effect_name((kb_effect)e),
                 rc ? kb_strerror(rc) : "accepted");
    }
    KB_CHECK(kb_world_params_parse("effects = { quadratic_damping = { q = [1.0, 2.0, 3.5, 4.0]; }; };", "q", &p) ==
                     KB_OK &&
                 kb_fx_named(&p.fx, KB_EFFECT_QUADRATIC, "q")[2] == 3.5,
             "q per phase as a list");

    int rc = kb_world_params_parse("seed = 1;\neffects = {\n  force_lag = { tua = 0.003; };\n};\n", "typo.world", &p);
    KB_CHECK(rc == KB_EFORMAT, "typo refused");
    KB_CHECK(strstr(kb_strerror(rc), "typo.world:3") && strstr(kb_strerror(rc), "tua"),
             "message names file, line and setting: %s", kb_strerror(rc));
    rc = kb_world_params_parse("effects = { friction = { fc = 1; }; };", "u.world", &p);
    KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), "friction"), "unknown effect: %s", kb_strerror(rc));
    rc = kb_world_params_parse("noise = { force = -1; };", "n.world", &p);
    KB_CHECK(rc == KB_ERANGE, "negative noise refused");
    rc = kb_world_params_parse("seed = 1\nnoise = {", "s.world", &p);
    KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), "s.world:"), "syntax error: %s", kb_strerror(rc));
    rc = kb_world_params_parse("effects = { force_lag = { }; };", "m.world", &p);
    KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), "tau"), "missing parameter: %s", kb_strerror(rc));
    rc = kb_world_params_read("/nonexistent/x.world", &p);
    KB_CHECK(rc == KB_ENOENT, "missing file");

    /* coefficients = "FILE": another table, relative to the world file's folder. */
    {
        const char *tmp = getenv("TMPDIR");
        char dir[4096], tpath[4200], wpath[4200];
        snprintf(dir, sizeof dir, "%s", tmp && *tmp ? tmp : "/tmp");
        snprintf(tpath, sizeof tpath, "%s/kbw-table.csv", dir);
        snprintf(wpath, sizeof wpath, "%s/kbw.world", dir);
        FILE *t = fopen(tpath, "w"), *wf = fopen(wpath, "w");
        KB_CHECK(t && wf, "temp files in %s", dir);
        if (t && wf) {
            fprintf(t, "# a linear knee: every phase alike\n"
                       "dial_flexion,dial_extension,phase,f_N,k_N_per_m,c_Ns_per_m\n");
            for (int df = 0; df <= 180; df += 90)
                for (int de = 0; de <= 180; de += 90)
                    for (int q = 0; q < 4; q++)
                        fprintf(t, "%d,%d,%s,-12.5,3000,%d\n", df, de, kb_model_phase_name(KB_MODEL_4PHASE, q),
                                1000 + df + de);
            fprintf(wf, "coefficients = \"kbw-table.csv\";\n");
            fclose(t);
            fclose(wf);
            rc = kb_world_params_read(wpath, &p);
            KB_CHECK(rc == KB_OK, "world with its own table: %s", kb_strerror(rc));
            KB_CHECK(p.coef[2][1][3][KB_COEF_C] == 1270 && p.coef[0][0][1][KB_COEF_F] == -12.5 &&
                         p.coef[1][2][0][KB_COEF_K] == 3000,
                     "table read relative to the world file");
            /* a table missing a row is refused, naming what is missing */
            t = fopen(tpath, "w");
            fprintf(t, "dial_flexion,dial_extension,phase,f_N,k_N_per_m,c_Ns_per_m\n0,0,extension,1,2,3\n");
            fclose(t);
            rc = kb_world_params_read(wpath, &p);
            KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), "no coefficients for"), "incomplete table: %s",
                     kb_strerror(rc));
            remove(tpath);
            remove(wpath);
        }
    }

    KB_CHECK(kb_world_params_default(&p) == KB_OK, "default world parses: %s", kb_strerror(-4));
    KB_CHECK(p.noise_force > 0, "default world has noise");
}

static void exchange(kb_emu *e, uint16_t ctl, uint16_t run, uint16_t seq, double x, kb_frame_meas *m)
{
    uint16_t cmd[KB_REG_CMD_COUNT], meas[KB_REG_MEAS_COUNT];
    kb_frame_cmd c = {ctl, run, seq, x};
    kb_regmap_pack_cmd(&c, cmd);
    KB_CHECK(kb_emu_exchange(e, cmd, meas) == KB_OK, "exchange");
    kb_regmap_unpack_meas(meas, m);
}

static void test_emu(void)
{
    kb_world_params p;
    kb_emu *e;
    kb_frame_meas m;
    kb_frame_info in;
    kb_world_params_clean(&p);
    KB_CHECK(kb_emu_new(&p, KB_CLOCK_LOCKSTEP, &e) == KB_OK, "emu");
    KB_CHECK(kb_regmap_unpack_info(kb_emu_regs(e) + KB_REG_INFO_BASE, &in) == KB_OK, "info block valid");
    KB_CHECK(in.clock_mode == KB_CLOCK_LOCKSTEP && in.stroke_max == kb_reg_f32_round(p.servo.stroke_max),
             "info values");

    /* Not enabled: holds the safe position whatever is commanded. */
    for (int i = 0; i < 10; i++)
        exchange(e, 0, 0, (uint16_t)i, 0.02, &m);
    KB_CHECK(m.sample == 9 && m.seq == 9, "sample counter and seq echo");
    KB_CHECK_CLOSE(m.clock, 9.0 / KB_FRAME_RATE_HZ, 0, "lockstep clock counts whole periods");
    KB_CHECK_CLOSE(m.position, kb_reg_f32_round(p.servo.safe_position), 1e-9, "disabled: holds");
    KB_CHECK(!(m.status & KB_ST_ENABLED) && (m.status & KB_ST_LOCKSTEP) && (m.status & KB_ST_EMULATOR) &&
                 (m.status & KB_ST_AT_SAFE),
             "status 0x%x", m.status);

    /* Dials through registers select the coefficients. */
    uint16_t dials[2] = {180, 90}, bad[2] = {45, 0};
    KB_CHECK(kb_emu_write(e, KB_REG_INFO_BASE + KB_INFO_DIAL_FLEXION, 2, dials) == KB_OK, "dials written");
    KB_CHECK(kb_emu_write(e, KB_REG_INFO_BASE + KB_INFO_DIAL_FLEXION, 2, bad) == KB_EINVAL, "dial 45 refused");
    KB_CHECK(kb_emu_regs(e)[KB_REG_INFO_BASE + KB_INFO_DIAL_FLEXION] == 180, "refused write changed nothing");
    uint16_t junk[2] = {1, 2};
    KB_CHECK(kb_emu_write(e, KB_REG_MEAS_BASE, 2, junk) == KB_ERANGE, "measurement block read-only");

    /* A run: first sample has run_time 0 and run_sample 0; then counts. */
    double x0 = 0.005;
    exchange(e, KB_CTL_ENABLE, 1, 100, x0, &m);
    KB_CHECK(m.run == 1 && m.run_sample == 0 && m.run_time == 0 && (m.status & KB_ST_RUN) &&
                 (m.status & KB_ST_ENABLED),
             "run start: run_sample %u run_time %g", m.run_sample, m.run_time);
    for (int i = 1; i <= 400; i++)
        exchange(e, KB_CTL_ENABLE, 1, (uint16_t)(100 + i), x0 + 0.005 * sin(i * 0.02), &m);
    KB_CHECK(m.run_sample == 400, "run_sample %u", m.run_sample);
    KB_CHECK_CLOSE(m.run_time, 400 / KB_FRAME_RATE_HZ, 1e-12, "run time");
    /* The reply is measured before the command just written acts: the position
     * lags the command by the servo's lag plus the one-sample delay. */
    KB_CHECK(fabs(m.position - (x0 + 0.005 * sin(400 * 0.02))) < 5e-4, "follows command");
    KB_CHECK(m.position_cmd == kb_reg_f32_round(x0 + 0.005 * sin(400 * 0.02)), "command in effect echoed");

    /* SAFE: goes to the safe position and reports it. */
    for (int i = 0; i < 200; i++)
        exchange(e, KB_CTL_ENABLE | KB_CTL_SAFE, 1, 0, 0.03, &m);
    KB_CHECK((m.status & KB_ST_SAFE) && (m.status & KB_ST_AT_SAFE) && !(m.status & KB_ST_ENABLED),
             "safe: status 0x%x", m.status);
    KB_CHECK_CLOSE(m.position, p.servo.safe_position, 1e-5, "at safe position [m]");
    /* Commands beyond the stroke are clamped and flagged. */
    exchange(e, KB_CTL_ENABLE, 2, 0, 1.0, &m);
    KB_CHECK((m.status & KB_ST_CLAMPED) && m.position_cmd == kb_reg_f32_round(p.servo.stroke_max),
             "clamped: status 0x%x, command in effect %.9g", m.status, m.position_cmd);
    KB_CHECK(m.run == 2 && m.run_sample == 0, "new run number restarts the run");
    /* ... and rushing there at the velocity limit overloads the load cell: the frame
     * trips its force interlock and goes back to the safe position. */
    for (int i = 0; i < 5; i++)
        exchange(e, KB_CTL_ENABLE, 2, 0, 1.0, &m);
    KB_CHECK((m.status & KB_ST_INTERLOCK) && (m.interlock & KB_IL_FORCE) && m.run_sample == 5,
             "velocity-limited rush trips the force interlock (0x%x)", m.status);
    kb_emu_free(e);

    /* SAFE ramps at safe_velocity (a step would hit the velocity limit and overload the
     * load cell): 25 mm at 0.02 m/s take 1.25 s = 452 samples, plus the servo's
     * settling to 10 um and rest (a few tens of ms). */
    kb_world_params_clean(&p);
    kb_emu_new(&p, KB_CLOCK_LOCKSTEP, &e);
    kb_world_place(kb_emu_world(e), 0.03);
    int arrived = -1, il = 0;
    double vmax = 0, prev = 0.03;
    for (int i = 0; i < 1000 && arrived < 0; i++) {
        exchange(e, KB_CTL_SAFE, 1, 0, 0.03, &m);
        if (i > 0)
            vmax = fmax(vmax, fabs(m.position - prev) * KB_FRAME_RATE_HZ);
        prev = m.position;
        il |= m.status & KB_ST_INTERLOCK;
        if (m.status & KB_ST_AT_SAFE)
            arrived = i;
    }
    KB_CHECK(arrived >= 440 && arrived <= 500, "SAFE ramp arrives after %d samples (452 + settling)", arrived);
    KB_CHECK(vmax < 1.05 * p.servo.safe_velocity, "SAFE ramp speed %g m/s", vmax);
    KB_CHECK(!il, "a SAFE move does not trip the force interlock");
    kb_emu_free(e);

    /* A force beyond the load cell range trips the frame's interlock. */
    kb_world_params_clean(&p);
    p.servo.force_max = 300;
    kb_emu_new(&p, KB_CLOCK_LOCKSTEP, &e);
    int tripped = 0;
    for (int i = 0; i < 2000 && !tripped; i++) {
        exchange(e, KB_CTL_ENABLE, 1, 0, traj(i * DT), &m);
        tripped = (m.status & KB_ST_INTERLOCK) != 0;
    }
    KB_CHECK(tripped && (m.interlock & KB_IL_FORCE) && (m.status & KB_ST_SAFE), "force interlock trips");
    for (int i = 0; i < 300; i++)
        exchange(e, KB_CTL_ENABLE, 1, 0, traj(0), &m);
    KB_CHECK((m.status & KB_ST_INTERLOCK) && fabs(m.position - p.servo.safe_position) < 1e-5,
             "latched: held at the safe position");
    exchange(e, KB_CTL_ENABLE | KB_CTL_CLEAR, 1, 0, p.servo.safe_position, &m);
    exchange(e, KB_CTL_ENABLE, 1, 0, p.servo.safe_position, &m);
    KB_CHECK(!(m.status & KB_ST_INTERLOCK) && m.interlock == 0, "CLEAR clears (0x%x)", m.interlock);
    kb_emu_free(e);
}

/* The drifts' clock (kb_world.h, kb_drift_clock; issue 21, item 4). A piston at rest
 * in the clean world, stepped HOLD0 before any run, RUN1 in run 1, HOLD between runs
 * (no run change: the frame holds), then RUN2 in run 2; the force an effect adds at the
 * end (the same world without it subtracted) and the drift time. On the run clock the
 * drifts' t is RUN2; on the bench's it is RUN1 + HOLD + RUN2 (from the first run's
 * start, through the hold; the time before the first run does not count). mains_hum
 * keeps the run's time on both clocks (diagnose fits its phase per run).
 * Legend: clock, effect, key, value, the drift time wanted, the added force wanted [N]. */
#define HOLD0 1.0
#define RUN1 2.0
#define HOLD 1.0
#define RUN2 0.5
static int drift_clock_force(kb_drift_clock clk, const kb_world_params *p, double *F, double *t_drift)
{
    kb_world *w;
    kb_world_state st = {0};
    const double steps[] = {HOLD0, RUN1, HOLD, RUN2};
    int rc = kb_world_new(p, &w);
    if (rc)
        return rc;
    if ((rc = kb_world_set_drift_clock(w, clk)) == KB_OK) {
        kb_world_set_dials(w, 90, 90);
        kb_world_place(w, 0.01);
        for (int k = 0; k < 4 && !rc; k++) {
            if (k == 1 || k == 3)
                kb_world_start_run(w, (unsigned)k);
            for (int i = 0; i < 100 && !rc; i++) /* the frame's steps: many, not one */
                rc = kb_world_step(w, steps[k] / 100);
            kb_world_get_state(w, &st);
            if (k == 0)
                KB_CHECK_CLOSE(st.t_drift, clk == KB_DRIFT_CLOCK_RUN ? HOLD0 : 0.0, 1e-12,
                               "drift time before the first run (run clock: since the world began)");
        }
    }
    *F = st.force;
    *t_drift = st.t_drift;
    kb_world_free(w);
    return rc;
}

static void test_drift_clock(void)
{
    static const struct {
        kb_drift_clock clock;
        kb_effect effect;
        const char *key;
        double value, t_drift, force;
    } rows[] = {
        /* clock              effect                 key   value  t_drift                 force */
        {KB_DRIFT_CLOCK_RUN, KB_EFFECT_OFFSET_DRIFT, "d", 2.0, RUN2, 2.0 * RUN2},
        {KB_DRIFT_CLOCK_BENCH, KB_EFFECT_OFFSET_DRIFT, "d", 2.0, RUN1 + HOLD + RUN2, 2.0 * (RUN1 + HOLD + RUN2)},
        /* a = 10 N at f = 0.5 Hz: sin(pi RUN2) = 1 on the run's time, sin(pi 3.5) = -1 on the bench's */
        {KB_DRIFT_CLOCK_RUN, KB_EFFECT_MAINS_HUM, "a", 10.0, RUN2, 10.0},
        {KB_DRIFT_CLOCK_BENCH, KB_EFFECT_MAINS_HUM, "a", 10.0, RUN1 + HOLD + RUN2, 10.0},
    };
    kb_world_params p0, p;
    kb_world_params_clean(&p0);
    double F0, t0;
    KB_CHECK(drift_clock_force(KB_DRIFT_CLOCK_RUN, &p0, &F0, &t0) == KB_OK, "clean world stepped");
    for (size_t r = 0; r < sizeof rows / sizeof rows[0]; r++) {
        double F, t;
        p = p0;
        kb_fx_set(&p.fx, rows[r].effect, rows[r].key, rows[r].value);
        if (rows[r].effect == KB_EFFECT_MAINS_HUM)
            kb_fx_set(&p.fx, rows[r].effect, "f", 0.5), kb_fx_set(&p.fx, rows[r].effect, "phi", 0.0);
        KB_CHECK(drift_clock_force(rows[r].clock, &p, &F, &t) == KB_OK, "row %zu stepped", r);
        char what[160];
        snprintf(what, sizeof what, "row %zu (%s clock, %s): drift time", r, kb_drift_clock_name(rows[r].clock),
                 kb_effect_name(rows[r].effect));
        KB_CHECK_CLOSE(t, rows[r].t_drift, 1e-9, what);
        snprintf(what, sizeof what, "row %zu (%s clock, %s): the force it adds", r,
                 kb_drift_clock_name(rows[r].clock), kb_effect_name(rows[r].effect));
        KB_CHECK_CLOSE(F - F0, rows[r].force, 1e-6, what);
    }
    kb_world *w;
    KB_CHECK(kb_world_new(&p0, &w) == KB_OK, "world");
    KB_CHECK(kb_world_get_drift_clock(w) == KB_DRIFT_CLOCK_RUN, "a world's drifts default to the run clock");
    KB_CHECK(kb_world_set_drift_clock(w, (kb_drift_clock)7) == KB_EINVAL, "an unknown drift clock is refused");
    kb_world_free(w);
    /* the frame chooses from its clock mode, unless the world file says which (the
     * default world: the run's). Legend: world file, clock mode, the clock wanted;
     * want -1: the file is refused. */
    static const struct {
        const char *world;
        int mode, want;
    } emu[] = {
        {"", KB_CLOCK_REALTIME, KB_DRIFT_CLOCK_BENCH},
        {"", KB_CLOCK_LOCKSTEP, KB_DRIFT_CLOCK_RUN},
        {"drift_clock = \"run\";", KB_CLOCK_REALTIME, KB_DRIFT_CLOCK_RUN},
        {"drift_clock = \"bench\";", KB_CLOCK_LOCKSTEP, KB_DRIFT_CLOCK_BENCH},
        {"drift_clock = \"wall\";", KB_CLOCK_REALTIME, -1},
        {"drift_clock = 1;", KB_CLOCK_REALTIME, -1},
        {NULL, KB_CLOCK_REALTIME, KB_DRIFT_CLOCK_RUN}, /* (the default world) */
    };
    for (size_t i = 0; i < sizeof emu / sizeof emu[0]; i++) {
        kb_world_params pw;
        kb_emu *e;
        int rc = emu[i].world ? kb_world_params_parse(emu[i].world, "c.world", &pw) : kb_world_params_default(&pw);
        if (emu[i].want < 0) {
            KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), "drift_clock"), "'%s' refused: %s", emu[i].world,
                     kb_strerror(rc));
            continue;
        }
        if (rc == KB_OK)
            rc = kb_emu_new(&pw, emu[i].mode, &e);
        KB_CHECK(rc == KB_OK, "row %zu: emu", i);
        if (rc != KB_OK)
            continue;
        KB_CHECK(kb_world_get_drift_clock(kb_emu_world(e)) == (kb_drift_clock)emu[i].want,
                 "row %zu ('%s', clock mode %d): the %s drift clock", i, emu[i].world ? emu[i].world : "default",
                 emu[i].mode, kb_drift_clock_name((kb_drift_clock)emu[i].want));
        kb_emu_free(e);
    }
}

int main(void)
{
    static rec r;
    test_table();
    test_servo();
    test_clean_model(&r);
    test_effects();
    test_noise_seed();
    test_world_file();
    test_fx_table_keys();
    test_fx_table_forces();
    test_emu();
    test_drift_clock();
    return kb_test_done("test_world");
}
