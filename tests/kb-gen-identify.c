/* kb-gen-identify — a synthetic campaign with a known truth, for the identify tests
 * and benchmark (a direct generator: no emulator, no Modbus).
 *
 * Motion: a knee-like flexion curve (below; a synthetic shape with the features of the
 * modified Winter profile, SPEC §3 — stance flexion, a hold at 0° in the
 * hyperextension zone, swing flexion to ~57°, terminal swing above the floor — not
 * Winter's numbers), interpolated with GSL's Steffen spline (monotone, no overshoot),
 * converted to piston displacement (kb_geometry), five cycles with 0.5 s holds at
 * 361.4 Hz; the actuator follows the command through a critically damped second-order
 * servo of 30 Hz bandwidth, integrated with RK4 at 20 substeps per sample, so its x
 * and v are exact.
 * Force: the 4-phase model with thesis Table 2 coefficients (or 2-phase with Table 1,
 * --truth 2phase) on the exact x and v, with the latch of SPEC §4, plus Gaussian
 * noise; the measured position carries Gaussian noise too. Noise levels and the seed
 * are command-line options; nothing about the truth is written into the file.
 *
 * usage: kb-gen-identify --out FILE [--settings all|F000E000,...] [--cadences slow,normal,fast]
 *        [--force-noise N] [--position-noise M] [--seed S] [--truth 4phase|2phase]
 */
#include <getopt.h>
#include <gsl/gsl_errno.h>
#include <gsl/gsl_interp.h>
#include <gsl/gsl_randist.h>
#include <gsl/gsl_rng.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_file.h"
#include "kb_geometry.h"
#include "kb_model.h"
#include "kb_thesis.h"

#define RATE 361.4
#define SUBSTEPS 20
#define SERVO_HZ 30.0

/* % gait cycle -> knee flexion [deg]; periodic (100 % = 0 %). */
static const double knot_pct[] = {0, 8, 15, 25, 32, 36, 40, 44, 50, 60, 70, 80, 90, 96};
static const double knot_deg[] = {2, 12, 15, 8, 2, 0, 0, 0, 6, 35, 57, 45, 15, 2};
#define NKNOT (sizeof knot_pct / sizeof knot_pct[0])

typedef struct {
    gsl_interp *it;
    gsl_interp_accel *acc;
    double p[3 * NKNOT], d[3 * NKNOT];
    size_t n;
} curve;

static int curve_init(curve *c)
{
    /* Wrap two knots either side so the spline is periodic to within its locality. */
    size_t k = 0;
    for (int w = -1; w <= 1; w++)
        for (size_t i = 0; i < NKNOT; i++) {
            double pct = knot_pct[i] + 100.0 * w;
            if (pct < -20 || pct > 120)
                continue;
            c->p[k] = pct;
            c->d[k] = knot_deg[i];
            k++;
        }
    c->n = k;
    c->it = gsl_interp_alloc(gsl_interp_steffen, k);
    c->acc = gsl_interp_accel_alloc();
    if (!c->it || !c->acc)
        return -1;
    return gsl_interp_init(c->it, c->p, c->d, k);
}

static double curve_deg(curve *c, double pct) { return gsl_interp_eval(c->it, c->p, c->d, pct, c->acc); }

/* One run: command from the curve, servo response, model force, noise. */
static kb_run *make_run(curve *cv, const kb_geometry *g, const kb_switch_params *sw, kb_model_kind truth,
                        const double *coef, int df, int de, const char *cadence, double period, double fnoise,
                        double xnoise, gsl_rng *r)
{
    const double hold = 0.5;
    const int cycles = 5;
    size_t n = (size_t)floor((2 * hold + cycles * period) * RATE) + 1;
    kb_run *run = kb_run_new(n, 0);
    double *xa = malloc(sizeof(double) * n), *va = malloc(sizeof(double) * n);
    int np = kb_model_nphases(truth);
    double *W = malloc(sizeof(double) * n * (size_t)np), *F = malloc(sizeof(double) * n);
    if (!run || !xa || !va || !W || !F)
        goto fail;
    kb_run_id(run->info.id, sizeof run->info.id, df, de, cadence);
    run->info.dial_flexion = df;
    run->info.dial_extension = de;
    snprintf(run->info.cadence, sizeof run->info.cadence, "%s", cadence);
    run->info.cycle_period_s = period;
    run->info.rate_hz = RATE;
    run->info.cycles = cycles;
    snprintf(run->info.status, sizeof run->info.status, "complete");
    snprintf(run->info.started, sizeof run->info.started, "2026-12-13T12:00:00Z");

    /* Command at any time t (s from run start). */
#define CMD(tt)                                                                                   \
    ({                                                                                            \
        double t_ = (tt) - hold, ph_ = t_ < 0 ? 0 : (t_ >= cycles * period ? 0 : fmod(t_, period) / period); \
        kb_geometry_x(g, curve_deg(cv, 100 * ph_) * M_PI / 180);                                  \
    })
    double wn = 2 * M_PI * SERVO_HZ, x = CMD(0), v = 0, h = 1 / RATE / SUBSTEPS;
    for (size_t i = 0; i < n; i++) {
        double t = i / RATE;
        if (i > 0)
            for (int s = 0; s < SUBSTEPS; s++) {
                /* RK4 on x'' = wn² (u - x) - 2 wn x' (critically damped). */
                double t0 = t - 1 / RATE + s * h;
                double u0 = CMD(t0), um = CMD(t0 + h / 2), u1 = CMD(t0 + h);
                double k1x = v, k1v = wn * wn * (u0 - x) - 2 * wn * v;
                double k2x = v + h / 2 * k1v, k2v = wn * wn * (um - (x + h / 2 * k1x)) - 2 * wn * (v + h / 2 * k1v);
                double k3x = v + h / 2 * k2v, k3v = wn * wn * (um - (x + h / 2 * k2x)) - 2 * wn * (v + h / 2 * k2v);
                double k4x = v + h * k3v, k4v = wn * wn * (u1 - (x + h * k3x)) - 2 * wn * (v + h * k3v);
                x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
                v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
            }
        double tc = t - hold;
        run->time[i] = t;
        run->position_cmd[i] = CMD(t);
        xa[i] = x;
        va[i] = v;
        if (tc >= 0 && tc < cycles * period) {
            int c = (int)floor(tc / period);
            run->cycle[i] = c;
            run->phase[i] = tc / period - c;
        } else {
            run->cycle[i] = -1;
            run->phase[i] = 0;
        }
    }
#undef CMD
    if (kb_model_weights(truth, sw, n, run->time, xa, va, W, NULL) != KB_OK)
        goto fail;
    kb_model_force(truth, n, W, xa, va, coef, F);
    for (size_t i = 0; i < n; i++) {
        run->force[i] = F[i] + (fnoise > 0 ? gsl_ran_gaussian(r, fnoise) : 0);
        run->position[i] = xa[i] + (xnoise > 0 ? gsl_ran_gaussian(r, xnoise) : 0);
    }
    free(xa), free(va), free(W), free(F);
    return run;
fail:
    free(xa), free(va), free(W), free(F);
    kb_run_free(run);
    return NULL;
}

int main(int argc, char **argv)
{
    static const struct option lo[] = {{"out", required_argument, 0, 'o'},
                                       {"settings", required_argument, 0, 's'},
                                       {"cadences", required_argument, 0, 'c'},
                                       {"force-noise", required_argument, 0, 'f'},
                                       {"position-noise", required_argument, 0, 'x'},
                                       {"seed", required_argument, 0, 'r'},
                                       {"truth", required_argument, 0, 't'},
                                       {0, 0, 0, 0}};
    const char *out = NULL, *settings = "all", *cadences = "slow,normal,fast";
    double fnoise = 2.0, xnoise = 0.5e-6;
    unsigned long seed = 1;
    kb_model_kind truth = KB_MODEL_4PHASE;
    int opt;
    while ((opt = getopt_long(argc, argv, "o:", lo, NULL)) != -1) {
        switch (opt) {
        case 'o': out = optarg; break;
        case 's': settings = optarg; break;
        case 'c': cadences = optarg; break;
        case 'f': fnoise = atof(optarg); break;
        case 'x': xnoise = atof(optarg); break;
        case 'r': seed = strtoul(optarg, NULL, 10); break;
        case 't':
            if (kb_model_parse(optarg, &truth) != KB_OK || truth == KB_MODEL_LINEAR) {
                fprintf(stderr, "kb-gen-identify: --truth 4phase or 2phase\n");
                return 2;
            }
            break;
        default: return 2;
        }
    }
    if (!out) {
        fprintf(stderr, "usage: kb-gen-identify --out FILE [options]\n");
        return 2;
    }
    gsl_set_error_handler_off();
    curve cv;
    if (curve_init(&cv)) {
        fprintf(stderr, "kb-gen-identify: spline failed\n");
        return 1;
    }
    gsl_rng *r = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(r, seed);
    kb_geometry g = kb_geometry_default();
    kb_switch_params sw = kb_switch_default();
    kb_file *f;
    int rc = kb_file_create(out, &g, &f);
    if (rc) {
        fprintf(stderr, "kb-gen-identify: %s\n", kb_strerror(rc));
        return 1;
    }
    static const int dials[3] = {0, 90, 180};
    int nruns = 0;
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            char name[16];
            snprintf(name, sizeof name, "F%03dE%03d", dials[a], dials[b]);
            if (strcmp(settings, "all") && !strstr(settings, name))
                continue;
            double coef[12];
            if ((rc = kb_thesis_coef(truth, dials[a], dials[b], coef)) != KB_OK) {
                fprintf(stderr, "kb-gen-identify: %s\n", kb_strerror(rc));
                return 1;
            }
            static const char *const cads[3] = {"slow", "normal", "fast"};
            static const double periods[3] = {1.382, 1.1396, 0.975};
            for (int c = 0; c < 3; c++) {
                if (!strstr(cadences, cads[c]))
                    continue;
                kb_run *run = make_run(&cv, &g, &sw, truth, coef, dials[a], dials[b], cads[c], periods[c], fnoise,
                                       xnoise, r);
                if (!run || (rc = kb_file_write_run(f, run)) != KB_OK) {
                    fprintf(stderr, "kb-gen-identify: %s\n", run ? kb_strerror(rc) : "out of memory");
                    return 1;
                }
                kb_run_free(run);
                nruns++;
            }
        }
    kb_file_close(f);
    gsl_rng_free(r);
    gsl_interp_free(cv.it);
    gsl_interp_accel_free(cv.acc);
    printf("kb-gen-identify: wrote %d runs to %s\n", nruns, out);
    return 0;
}
