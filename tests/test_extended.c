/* The extended model of a diagnosis (kb_extended.h) against diagnose itself, on a
 * campaign recorded from the emulator's world (diag_synth.h) with hidden effects drawn from a seed (a force lag,
 * quadratic damping in stance flexion, mains hum: a state, a |v| term and a sensor
 * term; the code under test only sees the runs):
 *  - kb_ext_predict (KB_EXT_ALL, the lag started at each run's window start w0)
 *    reproduces diagnose's own extended prediction on every selected sample of every
 *    run, to 1e-12 relative to the run's largest force: it is the reference the
 *    exported C is tested against (tests/export_extended.sh);
 *  - kb_diag_save writes /diagnoses/NAME/extended and kb_ext_read reads back the same
 *    model, bit for bit;
 *  - the errors: no /diagnoses, no such diagnosis, a diagnosis saved without its
 *    extended model (an older file), an unknown dial setting; the sensor effects are
 *    not the knee's. */
#include <gsl/gsl_rng.h>
#include <hdf5.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "diag_synth.h"
#include "kb_error.h"
#include "kb_extended.h"
#include "kb_signal.h"
#include "kb_test.h"

#define NG 2

/* diagnose's prediction of run r against kb_ext_predict on the same SG estimates */
static double compare_run(const kb_ext_model *m, const kb_diag_report *rep, size_t r, const kb_run *run)
{
    const kb_diag_run *R = &rep->runs[r];
    const kb_ext_group *g = NULL;
    size_t n = run->n;
    double *x = malloc(sizeof(double) * n), *v = malloc(sizeof(double) * n), *a = malloc(sizeof(double) * n),
           *vd = malloc(sizeof(double) * n), *F = malloc(sizeof(double) * n), err = 0, Fmax = 0;
    kb_sg_params sg = {m->sg_order, m->sg_half_window}, sgl = {m->sg_order_linear, m->sg_half_window};
    int rc = kb_ext_find_group(m, run->info.dial_flexion, run->info.dial_extension, &g);
    KB_CHECK(rc == KB_OK, "group of run %s: %s", run->info.id, kb_strerror(rc));
    if (!rc)
        rc = kb_signal_sg(n, run->time, 0, run->position, &sg, x, v, NULL);
    if (!rc) /* the damping and inertia regressors' estimate (kb_diag_report) */
        rc = kb_signal_sg(n, run->time, 0, run->position, &sgl, NULL, vd, a);
    if (!rc)
        rc = kb_ext_predict(m, g->coef, KB_EXT_ALL, n, R->w0, run->time, x, v, vd, a, F, NULL, NULL, NULL);
    KB_CHECK(rc == KB_OK, "predict run %s: %s", run->info.id, kb_strerror(rc));
    for (size_t k = 0, i = R->w0; !rc && k < R->n; k++) {
        while (i < n && run->time[i] != R->time[k])
            i++;
        KB_CHECK(i < n, "run %s: sample at %.6f s not found", run->info.id, R->time[k]);
        if (i == n)
            break;
        err = fmax(err, fabs(F[i] - R->extended[k]));
        Fmax = fmax(Fmax, fabs(R->extended[k]));
    }
    free(x), free(v), free(a), free(vd), free(F);
    return Fmax > 0 ? err / Fmax : INFINITY;
}

static void check_errors(const char *path, const kb_diag_report *rep)
{
    kb_geometry geom = kb_geometry_default();
    kb_file *f = NULL;
    kb_ext_model m;
    const kb_ext_group *g;
    int rc = kb_file_create(path, &geom, &f);
    KB_CHECK(rc == KB_OK, "create: %s", kb_strerror(rc));
    if (rc)
        return;
    rc = kb_ext_read(f, "4phase", &m);
    KB_CHECK(rc == KB_ENOENT && strstr(kb_strerror(rc), "no /diagnoses"), "no /diagnoses: %s", kb_strerror(rc));
    kb_diag_save(f, "4phase", rep);
    rc = kb_ext_read(f, "other", &m);
    KB_CHECK(rc == KB_ENOENT && strstr(kb_strerror(rc), "no diagnosis"), "no such diagnosis: %s", kb_strerror(rc));
    /* an older file: the diagnosis without its extended group */
    H5Ldelete((hid_t)kb_file_hid(f), "/diagnoses/4phase/extended", H5P_DEFAULT);
    rc = kb_ext_read(f, "4phase", &m);
    KB_CHECK(rc == KB_ENOENT && strstr(kb_strerror(rc), "no extended model"), "old diagnosis: %s", kb_strerror(rc));
    kb_file_close(f);
    kb_ext_from_report(rep, &m);
    rc = kb_ext_find_group(&m, 180, 0, &g);
    KB_CHECK(rc == KB_ENOENT && strstr(kb_strerror(rc), "F180E000"), "unknown dial: %s", kb_strerror(rc));
    KB_CHECK(!kb_ext_in_knee(KB_EFFECT_MAINS_HUM) && !kb_ext_in_knee(KB_EFFECT_OFFSET_DRIFT) &&
                 !kb_ext_in_knee(KB_EFFECT_VISCOSITY) && kb_ext_in_knee(KB_EFFECT_FORCE_LAG) &&
                 kb_ext_in_knee(KB_EFFECT_HYSTERESIS),
             "the sensor chain and the warm-up drift are not the knee's");
}

static void check_roundtrip(const char *path, const kb_diag_report *rep, const kb_ext_model *m)
{
    kb_geometry geom = kb_geometry_default();
    kb_file *f = NULL;
    kb_ext_model back;
    char name[64];
    int rc = kb_file_create(path, &geom, &f);
    if (!rc)
        rc = kb_diag_save(f, "4phase", rep);
    if (!rc)
        rc = kb_ext_only_name(f, name, sizeof name);
    if (!rc)
        rc = kb_ext_read(f, name, &back);
    KB_CHECK(rc == KB_OK, "save and read back: %s", kb_strerror(rc));
    KB_CHECK(!rc && !memcmp(&back, m, sizeof back), "the model read back is the one saved, bit for bit");
    kb_file_close(f);
}

/* A --folds diagnosis: the extended model is the representative fold's own (its
 * parameters with its coefficients), so it predicts what the report's series hold; the
 * fold means beside one fold's coefficients did not (1e-3 here). */
static void check_folds(kb_run *const *runs, size_t n)
{
    kb_diag_options opt;
    kb_diag_report *rep = NULL;
    kb_ext_model m;
    kb_diag_options_default(&opt);
    opt.folds = 3;
    int rc = kb_diagnose(runs, n, &opt, &rep);
    KB_CHECK(rc == KB_OK && rep->nfolds == 3 && rep->model_causes, "diagnose --folds 3: %s", kb_strerror(rc));
    if (rc || !rep->model_causes) {
        kb_diag_report_free(rep);
        return;
    }
    rc = kb_ext_from_report(rep, &m);
    KB_CHECK(rc == KB_OK && m.nfolds == 3, "from a folds report: %s", kb_strerror(rc));
    for (size_t r = 0; r < n && !rc; r++) {
        if (!strcmp(rep->runs[r].role, "unused"))
            continue;
        double e = compare_run(&m, rep, r, runs[r]);
        printf("folds: %-18s %-8s kb_ext_predict vs the report's series %.2e\n", runs[r]->info.id, rep->runs[r].role, e);
        KB_CHECK(e <= 1e-12, "folds: run %s: the saved model differs from the report's series by %.3g",
                 runs[r]->info.id, e);
    }
    kb_diag_report_free(rep);
}

int main(void)
{
    gsl_rng *rng = gsl_rng_alloc(gsl_rng_mt19937);
    kb_world_params fx;
    kb_run *runs[3 * NG];
    kb_diag_report *rep = NULL;
    kb_diag_options opt;
    kb_ext_model m;
    char path[4096];

    /* hidden effects, sizes from the seed (never shown to the code under test) */
    gsl_rng_set(rng, 20261217);
    synth_world(&fx, 1e-6, 2, 7);
    fx.fx.of[KB_EFFECT_FORCE_LAG].on = 1,
    *kb_fx_named(&fx.fx, KB_EFFECT_FORCE_LAG, "tau") = 0.003 + 0.004 * gsl_rng_uniform(rng);
    fx.fx.of[KB_EFFECT_QUADRATIC].on = 1,
    kb_fx_named(&fx.fx, KB_EFFECT_QUADRATIC, "q")[0] = 6e4 + 8e4 * gsl_rng_uniform(rng);
    fx.fx.of[KB_EFFECT_MAINS_HUM].on = 1, *kb_fx_named(&fx.fx, KB_EFFECT_MAINS_HUM, "a") = 6 + 6 * gsl_rng_uniform(rng);
    *kb_fx_named(&fx.fx, KB_EFFECT_MAINS_HUM, "f") = 50;
    *kb_fx_named(&fx.fx, KB_EFFECT_MAINS_HUM, "phi") = 2 * gsl_rng_uniform(rng) - 1;
    gsl_rng_free(rng);
    size_t n = synth_campaign(NG, &fx, runs);
    kb_diag_options_default(&opt);
    opt.folds = -1;
    int rc = kb_diagnose(runs, n, &opt, &rep);
    KB_CHECK(rc == KB_OK, "diagnose: %s", kb_strerror(rc));
    if (rc)
        return kb_test_done("test_extended");
    rc = kb_ext_from_report(rep, &m);
    KB_CHECK(rc == KB_OK, "from report: %s", kb_strerror(rc));
    printf("causes:");
    for (size_t i = 0; i < rep->ncauses; i++)
        printf(" %s", kb_effect_name(rep->causes[i].effect));
    printf("; velocity SG degree %d (damping and inertia %d), half window %d\n", m.sg_order, m.sg_order_linear,
           m.sg_half_window);
    KB_CHECK(m.fx.present & (1u << KB_EFFECT_FORCE_LAG), "the force lag is among the causes (a state to test)");
    KB_CHECK(m.sg_order > 0 && m.sg_half_window > 0, "diagnose's velocity estimate recorded");
    for (size_t r = 0; r < n; r++) {
        if (!strcmp(rep->runs[r].role, "unused"))
            continue;
        double e = compare_run(&m, rep, r, runs[r]);
        printf("%-18s %-8s %5zu samples: kb_ext_predict vs diagnose %.2e (relative to the largest force)\n",
               runs[r]->info.id, rep->runs[r].role, rep->runs[r].n, e);
        KB_CHECK(e <= 1e-12, "run %s: kb_ext_predict differs from diagnose's prediction by %.3g", runs[r]->info.id, e);
    }
    snprintf(path, sizeof path, "%s/test_extended_%d.h5", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp", (int)getpid());
    check_roundtrip(path, rep, &m);
    remove(path);
    check_errors(path, rep);
    remove(path);
    check_folds(runs, 3); /* one dial setting's three cadences, each held out in turn */
    kb_diag_report_free(rep);
    for (size_t r = 0; r < n; r++)
        kb_run_free(runs[r]);
    return kb_test_done("test_extended");
}
