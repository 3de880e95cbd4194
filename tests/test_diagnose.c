/* Diagnose engine (kb_diagnose.h) on small campaigns recorded from the emulator's world
 * (diag_synth.h: kb_world with thesis Table 2 coefficients, one effect of the table on,
 * sensor noise), three dial settings x three cadences each:
 *  - nothing hidden (with and without noise, and with central-difference velocity):
 *    no cause (SPEC §8.4, §9);
 *  - one hidden effect: named first, parameter within a tolerance, positive gain,
 *    held-out RMSE down;
 *  - coulomb friction under the 4-phase model: confounded, not named (SPEC §7);
 *  - options and errors; the /diagnoses group written back to a campaign file. */
#include <gsl/gsl_rng.h>
#include <hdf5.h>
#include <stdlib.h>
#include <unistd.h>

#include "diag_synth.h"
#include "diagnose/internal.h"
#include "kb_error.h"
#include "kb_test.h"

#define NG 3

typedef struct outcome {
    int rc;
    size_t ncauses;
    kb_effect first;
    double p[KB_DIAG_MAX_PARAMS];
    char names[KB_DIAG_MAX_PARAMS][24];
    int np;
    double gain, rmse_before, rmse_after;
    int coulomb_confounded;
} outcome;

static double param(const outcome *o, const char *name)
{
    for (int k = 0; k < o->np; k++)
        if (!strcmp(o->names[k], name))
            return o->p[k];
    return NAN;
}

static outcome diagnose(const kb_world_params *p, void (*tweak)(kb_diag_options *))
{
    kb_run *runs[3 * NG];
    outcome o;
    memset(&o, 0, sizeof o);
    size_t n = synth_campaign(NG, p, runs);
    kb_diag_options opt;
    kb_diag_options_default(&opt);
    if (tweak)
        tweak(&opt);
    kb_diag_report *rep = NULL;
    o.rc = kb_diagnose(runs, n, &opt, &rep);
    if (o.rc == KB_OK) {
        o.ncauses = rep->ncauses;
        if (rep->ncauses) {
            const kb_diag_effect *e = &rep->causes[0];
            o.first = e->effect;
            o.np = e->nparam;
            for (int k = 0; k < e->nparam; k++) {
                o.p[k] = e->param[k].value;
                snprintf(o.names[k], sizeof o.names[k], "%s", e->param[k].name);
            }
            o.gain = e->gain;
        }
        o.rmse_before = rep->before.heldout.rmse;
        o.rmse_after = rep->after.heldout.rmse;
        for (size_t i = 0; i < rep->nconfounded; i++)
            if (rep->confounded[i].effect == KB_EFFECT_COULOMB)
                o.coulomb_confounded = 1;
    }
    kb_diag_report_free(rep);
    for (size_t i = 0; i < n; i++)
        kb_run_free(runs[i]);
    return o;
}

static void central_differences(kb_diag_options *o)
{
    /* degree 2 over 3 samples: exactly the central difference */
    o->sg_order = 2;
    o->sg_half_window = 1;
}

static void check_cause(const char *what, const outcome *o, kb_effect want, const char *pname, double pwant,
                        double tol)
{
    KB_CHECK(o->rc == KB_OK, "%s: diagnose failed (%d)", what, o->rc);
    KB_CHECK(o->ncauses == 1 && o->first == want, "%s: %zu causes, first %s (want exactly %s)", what, o->ncauses,
             o->ncauses ? kb_effect_name(o->first) : "-", kb_effect_name(want));
    printf("%-30s %s = %.5g (hidden %.5g), gain %.3f, held-out RMSE %.3g -> %.3g N\n", what, pname, param(o, pname),
           pwant, o->gain, o->rmse_before, o->rmse_after);
    if (o->ncauses && o->first == want) {
        KB_CHECK_CLOSE(param(o, pname), pwant, tol, what);
        KB_CHECK(o->gain > 0, "%s: gain %g must be positive", what, o->gain);
        KB_CHECK(o->rmse_after < o->rmse_before, "%s: held-out RMSE %g -> %g must drop", what, o->rmse_before,
                 o->rmse_after);
    }
}

/* ---- the engine's parts on closed-form cases ---- */

static double parabola(double u, void *p)
{
    double u0 = *(double *)p;
    return (u - u0) * (u - u0) + 1.0;
}

/* Grid + Brent: the minimum of a parabola inside the range, to the tolerance; at an
 * end of the range when the minimum lies outside (grid index 0 reported). */
static void test_grid_brent(void)
{
    double u0 = 0.3718, fmin;
    int bi;
    double u = kbd_grid_brent(parabola, &u0, 0.0, 1.0, 14, 1e-6, &fmin, &bi);
    KB_CHECK_CLOSE(u, u0, 1e-5, "grid+Brent minimiser of (u - 0.3718)^2");
    KB_CHECK_CLOSE(fmin, 1.0, 1e-9, "its minimum");
    KB_CHECK(bi > 0 && bi < 13, "interior grid point (%d)", bi);
    u0 = -0.5;
    u = kbd_grid_brent(parabola, &u0, 0.0, 1.0, 14, 1e-6, &fmin, &bi);
    KB_CHECK(u == 0.0 && bi == 0, "minimum outside the range: at its lower end (u %g, grid %d)", u, bi);
}

/* Projection: y = 2 + 3 t + r with r orthogonal to [1, t] on a symmetric grid (the
 * Legendre P2 there, centred) comes out as r exactly; a repeated column costs rank. */
static void test_projection(void)
{
    enum { M = 41, NB = 3 };
    double A[M * NB], U[M * NB], s[NB], vt[NB * NB], scale[NB], y[M], yt[M], r[M], mean = 0;
    kbd_svd w;
    for (int i = 0; i < M; i++) {
        double t = -1 + 2.0 * i / (M - 1);
        r[i] = 1.5 * t * t;
        mean += r[i] / M;
    }
    for (int i = 0; i < M; i++) {
        double t = -1 + 2.0 * i / (M - 1);
        r[i] -= mean;
        A[i * NB] = 1, A[i * NB + 1] = t, A[i * NB + 2] = 2 * t; /* third column = 2 x second */
        y[i] = 2 + 3 * t + r[i];
    }
    KB_CHECK(kbd_svd_init(&w, M, NB) == 0, "SVD workspace");
    double Rinv[NB * NB];
    KB_CHECK(kbd_qr_basis(&w, M, NB, A, U, Rinv, s, scale) == 0, "QR refuses the short rank of [1, t, 2t]");
    int rank = kbd_orth_basis(&w, M, NB, A, U, s, vt, scale);
    KB_CHECK(rank == 2, "rank of [1, t, 2t] is 2 (%d)", rank);
    KB_CHECK_CLOSE(scale[1], sqrt(M * (M + 1) / (3.0 * (M - 1))), 1e-12, "column norm of t");
    kbd_project_off(M, rank, U, y, yt);
    double err = 0;
    for (int i = 0; i < M; i++)
        err = fmax(err, fabs(yt[i] - r[i]));
    KB_CHECK(err < 1e-12, "projected force is the orthogonal part (max error %g)", err);
    /* full rank [1, t] (first two columns, ld NB): QR's basis projects the same, and
     * R^-1 Q^T y / D are the coefficients 2 and 3 */
    double A2[M * 2];
    for (int i = 0; i < M; i++)
        A2[i * 2] = A[i * NB], A2[i * 2 + 1] = A[i * NB + 1];
    KB_CHECK(kbd_qr_basis(&w, M, 2, A2, U, Rinv, s, scale) == 2, "QR basis of [1, t]");
    kbd_project_off(M, 2, U, y, yt);
    err = 0;
    for (int i = 0; i < M; i++)
        err = fmax(err, fabs(yt[i] - r[i]));
    KB_CHECK(err < 1e-12, "QR: projected force is the orthogonal part (max error %g)", err);
    double qy[2] = {0, 0}, coef[2];
    for (int k = 0; k < 2; k++)
        for (int i = 0; i < M; i++)
            qy[k] += U[k * M + i] * y[i];
    for (int j = 0; j < 2; j++)
        coef[j] = (Rinv[0 * 2 + j] * qy[0] + Rinv[1 * 2 + j] * qy[1]) / scale[j];
    KB_CHECK_CLOSE(coef[0], 2.0, 1e-12, "QR: offset coefficient");
    KB_CHECK_CLOSE(coef[1], 3.0, 1e-12, "QR: slope coefficient");
    kbd_svd_free(&w);
}

/* Block bootstrap: every block halved gives gain 0.5 in every replicate (p at its
 * floor 1/(B+1), interval [0.5, 0.5]); no change: gain 0, p = 1; half the blocks
 * better and half as much worse: gain 0 on average, p near one half. */
static void test_bootstrap(void)
{
    enum { NBL = 40, B = 999 };
    double cur[NBL], nw[NBL], gain, p, lo, hi;
    gsl_rng *rng = gsl_rng_alloc(gsl_rng_mt19937);
    for (int b = 0; b < NBL; b++)
        cur[b] = 1.0 + b % 3, nw[b] = 0.5 * cur[b];
    kbd_block_bootstrap(rng, 7, B, NBL, cur, nw, &gain, &p, &lo, &hi);
    KB_CHECK_CLOSE(gain, 0.5, 1e-12, "halved: gain");
    KB_CHECK_CLOSE(p, 1.0 / (B + 1), 1e-12, "halved: p at its floor");
    KB_CHECK(fabs(lo - 0.5) < 1e-12 && fabs(hi - 0.5) < 1e-12, "halved: interval [%g, %g]", lo, hi);
    kbd_block_bootstrap(rng, 7, B, NBL, cur, cur, &gain, &p, &lo, &hi);
    KB_CHECK(gain == 0 && p == 1.0, "unchanged: gain %g, p %g", gain, p);
    for (int b = 0; b < NBL; b++)
        cur[b] = 1.0, nw[b] = b % 2 ? 0.5 : 1.5;
    kbd_block_bootstrap(rng, 7, B, NBL, cur, nw, &gain, &p, &lo, &hi);
    KB_CHECK(fabs(gain) < 1e-12 && p > 0.4 && p < 0.7 && lo < 0 && hi > 0,
             "balanced: gain %g, p %g, interval [%g, %g]", gain, p, lo, hi);
    gsl_rng_free(rng);
}

int main(void)
{
    test_grid_brent();
    test_projection();
    test_bootstrap();
    kb_world_params fx, f1;
    outcome o;

    /* names */
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        kb_effect back;
        KB_CHECK(kb_effect_parse(kb_effect_name((kb_effect)e), &back) == KB_OK && back == (kb_effect)e,
                 "effect name round trip %d", e);
    }
    kb_effect dummy;
    KB_CHECK(kb_effect_parse("warp_drive", &dummy) == KB_EINVAL, "unknown effect refused");

    /* nothing hidden */
    synth_world(&fx, 0, 0, 1);
    o = diagnose(&fx, NULL);
    KB_CHECK(o.rc == KB_OK && o.ncauses == 0, "noise-free null: %zu causes (first %s)", o.ncauses,
             o.ncauses ? kb_effect_name(o.first) : "-");
    synth_world(&fx, 1e-6, 3, 2);
    o = diagnose(&fx, NULL);
    KB_CHECK(o.rc == KB_OK && o.ncauses == 0, "noisy null: %zu causes (first %s)", o.ncauses,
             o.ncauses ? kb_effect_name(o.first) : "-");
    /* SPEC §9: central differences leave switch-transition error that looks like
     * force_lag and inertia; the selection rule must still name nothing */
    synth_world(&fx, 0, 0, 3);
    o = diagnose(&fx, central_differences);
    KB_CHECK(o.rc == KB_OK && o.ncauses == 0, "null with central differences: %zu causes (first %s)", o.ncauses,
             o.ncauses ? kb_effect_name(o.first) : "-");

    /* one effect each, hidden in the world. Tolerances: the world is exact (a
     * continuous setpoint, the lag integrated exactly), so what is left is noise and
     * the velocity estimate: 5 % for the lag, 10 % for the mass (second derivative of a
     * noisy position; 15 % below, why), 3 % for the linear-in-force effects. */
    synth_world(&fx, 1e-6, 2, 4);
    f1 = fx;
    f1.fx.of[KB_EFFECT_FORCE_LAG].on = 1, *kb_fx_named(&f1.fx, KB_EFFECT_FORCE_LAG, "tau") = 0.006;
    o = diagnose(&f1, NULL);
    check_cause("force_lag", &o, KB_EFFECT_FORCE_LAG, "tau", 0.006, 0.05 * 0.006);
    f1 = fx, f1.seed = 5;
    f1.fx.of[KB_EFFECT_INERTIA].on = 1, *kb_fx_named(&f1.fx, KB_EFFECT_INERTIA, "m") = 8;
    o = diagnose(&f1, NULL);
    /* the world's setpoint ramps over each frame period, so its servo acceleration has
     * a kink at every sample that the smoothed estimate rounds off: m comes out 4-10 %
     * low (7.18-7.63 kg for 8 over seeds 5, 11-15; the old closed-form generator's
     * exact servo states gave under 10 %), so 15 % */
    check_cause("inertia", &o, KB_EFFECT_INERTIA, "m", 8, 0.15 * 8);
    f1 = fx, f1.seed = 6;
    f1.fx.of[KB_EFFECT_MAINS_HUM].on = 1, *kb_fx_named(&f1.fx, KB_EFFECT_MAINS_HUM, "a") = 4,
    *kb_fx_named(&f1.fx, KB_EFFECT_MAINS_HUM, "f") = 60, *kb_fx_named(&f1.fx, KB_EFFECT_MAINS_HUM, "phi") = 1.0;
    o = diagnose(&f1, NULL);
    check_cause("mains_hum", &o, KB_EFFECT_MAINS_HUM, "A", 4, 0.12);
    KB_CHECK_CLOSE(param(&o, "f"), 60, 0.01, "mains_hum f [Hz]");
    f1 = fx, f1.seed = 7;
    f1.fx.of[KB_EFFECT_OFFSET_DRIFT].on = 1, *kb_fx_named(&f1.fx, KB_EFFECT_OFFSET_DRIFT, "d") = -1.5;
    o = diagnose(&f1, NULL);
    check_cause("offset_drift", &o, KB_EFFECT_OFFSET_DRIFT, "d", -1.5, 0.05);
    f1 = fx, f1.seed = 8;
    f1.fx.of[KB_EFFECT_QUADRATIC].on = 1, kb_fx_named(&f1.fx, KB_EFFECT_QUADRATIC, "q")[2] = 3e4;
    o = diagnose(&f1, NULL);
    check_cause("quadratic_damping (extension)", &o, KB_EFFECT_QUADRATIC, "q_extension", 3e4, 0.05 * 3e4);
    KB_CHECK(fabs(param(&o, "q_stance_flexion")) < 0.05 * 3e4, "no quadratic damping in stance: %g",
             param(&o, "q_stance_flexion"));
    f1 = fx, f1.seed = 9;
    f1.fx.of[KB_EFFECT_LATCH_DELAY].on = 1, *kb_fx_named(&f1.fx, KB_EFFECT_LATCH_DELAY, "tau") = 0.025;
    o = diagnose(&f1, NULL);
    check_cause("latch_delay", &o, KB_EFFECT_LATCH_DELAY, "tau", 0.025, 0.2 * 0.025);

    /* coulomb friction with the 4-phase model: confounded with f_p, never named */
    f1 = fx, f1.seed = 10;
    f1.fx.of[KB_EFFECT_COULOMB].on = 1, *kb_fx_named(&f1.fx, KB_EFFECT_COULOMB, "fc") = 30,
    *kb_fx_named(&f1.fx, KB_EFFECT_COULOMB, "vc") = 3e-3;
    o = diagnose(&f1, NULL);
    KB_CHECK(o.rc == KB_OK && o.ncauses == 0, "coulomb under 4phase: %zu causes (first %s)", o.ncauses,
             o.ncauses ? kb_effect_name(o.first) : "-");
    KB_CHECK(o.coulomb_confounded, "coulomb under 4phase reported confounded");

    /* errors: no held-out run; an unknown --validate run */
    {
        kb_run *runs[3];
        synth_world(&fx, 0, 0, 1);
        runs[0] = synth_run(&fx, 0, "normal", 1);
        kb_diag_options opt;
        kb_diag_report *rep = NULL;
        kb_diag_options_default(&opt);
        KB_CHECK(kb_diagnose(runs, 1, &opt, &rep) == KB_EINVAL && rep == NULL, "only a fit run: KB_EINVAL");
        runs[1] = synth_run(&fx, 0, "slow", 2);
        opt.validate_run = "F000E000_brisk";
        KB_CHECK(kb_diagnose(runs, 2, &opt, &rep) == KB_ENOENT, "unknown validate run: KB_ENOENT");
        KB_CHECK(strstr(kb_strerror(KB_ENOENT), "F000E000_brisk") != NULL, "message names the run: %s",
                 kb_strerror(KB_ENOENT));
        /* --validate with the normal run held out and the slow one fitted */
        opt.validate_run = "F000E000_normal";
        runs[2] = synth_run(&fx, 0, "fast", 3);
        int rc = kb_diagnose(runs, 3, &opt, &rep);
        KB_CHECK(rc == KB_OK, "validate on the normal run: %s", kb_strerror(rc));
        if (rc == KB_OK) {
            KB_CHECK(!strcmp(rep->runs[0].role, "held-out") && !strcmp(rep->runs[1].role, "fit") &&
                         !strcmp(rep->runs[2].role, "fit"),
                     "roles normal/slow/fast: %s %s %s", rep->runs[0].role, rep->runs[1].role, rep->runs[2].role);
            /* the campaign file round trip of --save */
            char path[4096];
            snprintf(path, sizeof path, "%s/diag.h5", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
            kb_geometry geom = kb_geometry_default();
            kb_file *f = NULL;
            int frc = kb_file_create(path, &geom, &f);
            KB_CHECK(frc == KB_OK, "create %s: %s", path, kb_strerror(frc));
            if (frc == KB_OK) {
                frc = kb_diag_save(f, "4phase", rep);
                KB_CHECK(frc == KB_OK, "save: %s", kb_strerror(frc));
                frc = kb_diag_save(f, "4phase", rep); /* replaces */
                KB_CHECK(frc == KB_OK, "save again: %s", kb_strerror(frc));
                kb_file_close(f);
                hid_t fid = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
                hid_t g = fid >= 0 ? H5Gopen2(fid, "/diagnoses/4phase", H5P_DEFAULT) : -1;
                long long nc = -1;
                if (g >= 0) {
                    hid_t a = H5Aopen(g, "n_causes", H5P_DEFAULT);
                    if (a >= 0) {
                        H5Aread(a, H5T_NATIVE_LLONG, &nc);
                        H5Aclose(a);
                    }
                    hid_t d = H5Dopen2(g, "after_RMSE", H5P_DEFAULT);
                    hid_t sp = d >= 0 ? H5Dget_space(d) : -1;
                    hsize_t dims[1] = {0};
                    if (sp >= 0)
                        H5Sget_simple_extent_dims(sp, dims, NULL);
                    KB_CHECK(dims[0] == 3, "after_RMSE has one value per run (%llu)", (unsigned long long)dims[0]);
                    if (sp >= 0) H5Sclose(sp);
                    if (d >= 0) H5Dclose(d);
                    H5Gclose(g);
                }
                KB_CHECK(nc == (long long)rep->ncauses, "n_causes attribute %lld", nc);
                if (fid >= 0)
                    H5Fclose(fid);
            }
        }
        kb_diag_report_free(rep);
        for (int i = 0; i < 3; i++)
            kb_run_free(runs[i]);
    }
    return kb_test_done("test_diagnose");
}
