/* diag_synth.h — a small in-test campaign generator for the diagnose unit tests:
 * a gait-like displacement command (cosine ramps: stance flexion bump, extension,
 * a hold in the hyperextension zone, swing flexion, terminal extension), a
 * second-order servo (30 Hz, zeta 0.7, integrated by RK4 in 8 substeps a sample, so
 * x, v, a are exact states), the 4-phase model force from the exact states with an
 * optional effect, and Gaussian sensor noise. The coefficients are plausible sizes,
 * not thesis values. Only what a recorder would see goes into the kb_run. */
#ifndef DIAG_SYNTH_H
#define DIAG_SYNTH_H

#include <gsl/gsl_randist.h>
#include <gsl/gsl_rng.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "kb_diagnose.h"
#include "kb_file.h"
#include "kb_model.h"

typedef struct synth_fx {
    double fc, vc;              /* coulomb */
    double q[4];                /* quadratic damping per phase */
    double tau_lag;             /* force lag */
    double m;                   /* inertia */
    double beta;                /* viscosity drift */
    double d;                   /* offset drift */
    double hum_a, hum_f, hum_phi;
    double k2;
    double tau_latch;           /* latch delay: k_set = 1/tau */
    double noise_x, noise_f;
} synth_fx;

static double synth_cmd(double ph)
{
    /* cosine ramp from a to b over [p0, p1] */
#define RAMP(p0, p1, a, b) ((a) + ((b) - (a)) * 0.5 * (1 - cos(M_PI * (ph - (p0)) / ((p1) - (p0)))))
    if (ph < 0.15) return RAMP(0.0, 0.15, 2.5e-4, 7e-3);
    if (ph < 0.40) return RAMP(0.15, 0.40, 7e-3, 0.0);
    if (ph < 0.50) return 0.0;
    if (ph < 0.73) return RAMP(0.50, 0.73, 0.0, 2.3e-2);
    return RAMP(0.73, 1.0, 2.3e-2, 2.5e-4);
#undef RAMP
}

static double synth_u(double t, double hold, double period, int cycles)
{
    double tc = t - hold;
    if (tc < 0 || tc >= cycles * period)
        return synth_cmd(0);
    return synth_cmd(tc / period - floor(tc / period));
}

/* Coefficients [phase][c,k,f] for dial setting index g (0..8): plausible sizes. */
static void synth_coef(int g, double *coef)
{
    static const double base[4][3] = {
        {16500, 28000, -220}, {600, 2000, 40}, {400, 9000, -150}, {15000, 650000, -550}};
    for (int p = 0; p < 4; p++)
        for (int j = 0; j < 3; j++)
            coef[3 * p + j] = base[p][j] * (1 + 0.06 * ((g * 7 + p * 3 + j) % 5 - 2));
}

static kb_run *synth_run(int g, const char *cadence, const synth_fx *fx, unsigned long seed)
{
    double period = !strcmp(cadence, "slow") ? 1.382 : !strcmp(cadence, "fast") ? 0.975 : 1.1396;
    double rate = 361.4, dt = 1 / rate, hold = 0.5;
    int cycles = 5;
    size_t n = (size_t)floor((2 * hold + cycles * period) * rate);
    kb_run *r = kb_run_new(n, 0);
    if (!r)
        return NULL;
    int df = (g / 3) * 90, de = (g % 3) * 90;
    kb_run_id(r->info.id, sizeof r->info.id, df, de, cadence);
    r->info.dial_flexion = df;
    r->info.dial_extension = de;
    snprintf(r->info.cadence, sizeof r->info.cadence, "%s", cadence);
    r->info.cycle_period_s = period;
    r->info.rate_hz = rate;
    r->info.cycles = cycles;
    snprintf(r->info.status, sizeof r->info.status, "complete");
    snprintf(r->info.started, sizeof r->info.started, "2026-12-13T00:00:00Z");
    double coef[12];
    synth_coef(g, coef);
    kb_switch_params sw = kb_switch_default();
    if (fx->tau_latch > 0)
        sw.k_set = 1 / fx->tau_latch;
    gsl_rng *rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, seed);
    double wn = 2 * M_PI * 30, z = 0.7;
    double x = synth_cmd(0), v = 0, a = 0, L = 0, Flag = 0, vprev = 0, Fprev = 0;
    for (size_t i = 0; i < n; i++) {
        double t = i * dt;
        double tc = t - hold;
        int cyc = tc >= 0 && tc < cycles * period ? (int)floor(tc / period) : -1;
        double ph = cyc >= 0 ? tc / period - cyc : 0;
        double u = synth_cmd(cyc >= 0 ? ph : 0);
        if (i > 0) {
            double h = dt / 8;
            for (int s = 0; s < 8; s++) {
                /* RK4 on (x, v); the command is the continuous profile (a frame
                 * controller interpolating its profile), so the acceleration is
                 * continuous and its sample value is what the record can show */
                double ts = t - dt + s * h;
                double ua = synth_u(ts, hold, period, cycles), um = synth_u(ts + 0.5 * h, hold, period, cycles),
                       ub = synth_u(ts + h, hold, period, cycles);
                double k1x = v, k1v = wn * wn * (ua - x) - 2 * z * wn * v;
                double k2x = v + 0.5 * h * k1v, k2v = wn * wn * (um - (x + 0.5 * h * k1x)) - 2 * z * wn * (v + 0.5 * h * k1v);
                double k3x = v + 0.5 * h * k2v, k3v = wn * wn * (um - (x + 0.5 * h * k2x)) - 2 * z * wn * (v + 0.5 * h * k2v);
                double k4x = v + h * k3v, k4v = wn * wn * (ub - (x + h * k3x)) - 2 * z * wn * (v + h * k3v);
                x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
                v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
            }
            L = kb_latch_step(&sw, L, x, v, dt);
        }
        a = wn * wn * (u - x) - 2 * z * wn * v;
        (void)vprev;
        double w[4];
        kb_model_phase_weights(KB_MODEL_4PHASE, &sw, x, v, L, w);
        double F = 0;
        for (int p = 0; p < 4; p++)
            F += w[p] * (coef[3 * p] * v * (1 + fx->beta * t) + coef[3 * p + 1] * x + coef[3 * p + 2] +
                         fx->q[p] * v * fabs(v));
        if (fx->fc != 0) F += fx->fc * tanh(v / fx->vc);
        F += fx->m * a + fx->d * t + fx->k2 * x * x;
        if (fx->hum_a != 0) F += fx->hum_a * sin(2 * M_PI * fx->hum_f * t + fx->hum_phi);
        if (fx->tau_lag > 0) {
            /* exact for F linear between samples */
            if (i == 0) Flag = F;
            else {
                double al = exp(-dt / fx->tau_lag);
                Flag = al * Flag + F - al * Fprev - (F - Fprev) * (fx->tau_lag / dt) * (1 - al);
            }
            Fprev = F;
            F = Flag;
        }
        r->time[i] = t;
        r->position_cmd[i] = u;
        r->position[i] = x + (fx->noise_x > 0 ? gsl_ran_gaussian(rng, fx->noise_x) : 0);
        r->force[i] = F + (fx->noise_f > 0 ? gsl_ran_gaussian(rng, fx->noise_f) : 0);
        r->cycle[i] = cyc;
        r->phase[i] = ph;
        r->flags[i] = 0;
    }
    gsl_rng_free(rng);
    return r;
}

/* ngroups dial settings x 3 cadences. */
static size_t synth_campaign(int ngroups, const synth_fx *fx, unsigned long seed, kb_run **runs)
{
    static const char *const cad[] = {"slow", "normal", "fast"};
    size_t k = 0;
    for (int g = 0; g < ngroups; g++)
        for (int c = 0; c < 3; c++) {
            runs[k] = synth_run(g, cad[c], fx, seed * 1000 + k);
            k++;
        }
    return k;
}

#endif
