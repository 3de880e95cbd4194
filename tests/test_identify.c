/* kb_identify (library level): the sample selection of SPEC §4 (one gait cycle, all
 * cycles, imported runs whole, interlock samples never), an exact fit on noise-free
 * data, prediction against kb_model_force, a campaign in a temporary file, the saved
 * model read back, and the errors for a setting without a fit run. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_file.h"
#include "kb_identify.h"
#include "kb_test.h"

#define RATE 361.4

/* A knee-like run: x oscillates through the hyperextension zone once per cycle, force
 * from the 4-phase model with known coefficients on the run's own smoothed x and
 * estimated v (so the fit is exact up to rounding). Five cycles of period T, cycle
 * index -1 in 0.5 s holds either side. */
static kb_run *make_run(const char *cadence, double T, int df, int de, const double *coef, int with_force)
{
    size_t n = (size_t)((1.0 + 5 * T) * RATE);
    kb_run *r = kb_run_new(n, 0);
    if (!r)
        return NULL;
    kb_run_id(r->info.id, sizeof r->info.id, df, de, cadence);
    r->info.dial_flexion = df;
    r->info.dial_extension = de;
    snprintf(r->info.cadence, sizeof r->info.cadence, "%s", cadence);
    r->info.cycle_period_s = T;
    r->info.rate_hz = RATE;
    r->info.cycles = 5;
    snprintf(r->info.started, sizeof r->info.started, "2026-12-13T12:00:00Z");
    for (size_t i = 0; i < n; i++) {
        double t = i / RATE, tc = t - 0.5;
        r->time[i] = t;
        int c = tc >= 0 && tc < 5 * T ? (int)floor(tc / T) : -1;
        double ph = c >= 0 ? tc / T - c : 0;
        r->cycle[i] = c;
        r->phase[i] = ph;
        /* From 0.5 mm: stance flexion to 5.5 mm and back (0-40 %), a dip into the
         * hyperextension zone to -0.1 mm (40-50 %: the latch sets), swing flexion to
         * 20.5 mm and back (50-100 %: the latch resets on the way back, x > x_r). */
        double xx;
        if (c < 0)
            xx = 5e-4;
        else if (ph < 0.4)
            xx = 5e-4 + 5e-3 * pow(sin(M_PI * ph / 0.4), 2);
        else if (ph < 0.5)
            xx = 5e-4 - 6e-4 * sin(M_PI * (ph - 0.4) / 0.1);
        else
            xx = 5e-4 + 0.02 * pow(sin(M_PI * (ph - 0.5) / 0.5), 2);
        r->position[i] = xx;
        r->position_cmd[i] = r->position[i];
    }
    if (with_force) {
        kb_identify_opts o = kb_identify_default();
        kb_prep_run *p = NULL;
        if (kb_prep_run_new(r, &o, &p) != KB_OK)
            return r;
        kb_fit f = {.kind = KB_MODEL_4PHASE, .ncoef = 12};
        memcpy(f.coef, coef, sizeof f.coef);
        kb_fit_predict(&f, &o.sw, p, r->force);
        kb_prep_run_free(p);
    }
    return r;
}

static const double truth[12] = {16000, 27000, -230, 550, 2000, 26, 260, 7600, -126, 13000, 650000, -506};

int main(void)
{
    kb_identify_opts o = kb_identify_default();
    kb_run *r = make_run("normal", 1.1396, 90, 0, truth, 1);
    kb_prep_run *p = NULL;
    KB_CHECK(r != NULL, "run");
    if (!r)
        return kb_test_done("test_identify");

    /* Selection: cycle 2 only, then all cycles, then an interlock flag, then whole. */
    int rc = kb_prep_run_new(r, &o, &p);
    KB_CHECK(rc == KB_OK, "prep: %s", kb_strerror(rc));
    size_t want = 0;
    for (size_t i = 0; i < r->n; i++)
        want += r->cycle[i] == 2;
    KB_CHECK(p && p->nsel == want && want > 400, "cycle 2: %zu selected, want %zu", p ? p->nsel : 0, want);
    for (size_t i = 0; p && i < r->n; i++)
        if (p->sel[i] != (r->cycle[i] == 2)) {
            KB_CHECK(0, "sample %zu selected wrongly", i);
            break;
        }
    KB_CHECK(p && p->L[0] == 0.0, "latch 0 at run start");
    double Lmax = 0;
    for (size_t i = 0; p && i < r->n; i++)
        Lmax = fmax(Lmax, p->L[i]);
    KB_CHECK(Lmax > 0.99, "latch sets in the hyperextension zone (max %g)", Lmax);
    kb_prep_run_free(p);
    o.cycles_all = 1;
    kb_prep_run_new(r, &o, &p);
    want = 0;
    for (size_t i = 0; i < r->n; i++)
        want += r->cycle[i] >= 0;
    KB_CHECK(p && p->nsel == want, "all cycles: %zu, want %zu", p ? p->nsel : 0, want);
    kb_prep_run_free(p);
    r->flags[1000] = KB_FLAG_INTERLOCK;
    kb_prep_run_new(r, &o, &p);
    KB_CHECK(p && p->nsel == want - 1 && !p->sel[1000], "interlock sample never selected");
    kb_prep_run_free(p);
    r->flags[1000] = 0;
    o.cycles_all = 0;
    r->info.cycles = 1;
    for (size_t i = 0; i < r->n; i++)
        r->cycle[i] = 0;
    kb_prep_run_new(r, &o, &p);
    KB_CHECK(p && p->nsel == r->n, "cycles = 1: used whole");
    kb_prep_run_free(p);
    kb_run_free(r);

    /* Exact data: the 4-phase fit recovers the truth to rounding (cond ~ 10 after
     * equilibration; force ~1e3 N, so 1e-6 relative is rounding with a wide margin),
     * and the 2-phase fit is worse. */
    r = make_run("normal", 1.1396, 90, 0, truth, 1);
    kb_prep_run_new(r, &o, &p);
    kb_fit fit;
    rc = kb_fit_runs(KB_MODEL_4PHASE, &o.sw, 0, &p, 1, &fit);
    KB_CHECK(rc == KB_OK && fit.info.rank == 12, "4-phase fit: %s", kb_strerror(rc));
    for (int j = 0; j < 9; j++) /* dominant phases; hyperextension x, v hardly vary */
        KB_CHECK_REL(fit.coef[j], truth[j], 1e-6, "exact recovery");
    KB_CHECK(fit.info.sigma < 1e-6, "residual SD %g on exact data", fit.info.sigma);
    kb_fit fit2;
    kb_fit_runs(KB_MODEL_2PHASE, &o.sw, 0, &p, 1, &fit2);
    KB_CHECK(fit2.info.sigma > 100 * fit.info.sigma + 1, "2-phase worse: %g N", fit2.info.sigma);
    double *pred = malloc(sizeof(double) * r->n);
    kb_fit_predict(&fit, &o.sw, p, pred);
    double worst = 0;
    for (size_t i = 0; i < r->n; i++)
        worst = fmax(worst, fabs(pred[i] - r->force[i]));
    KB_CHECK_CLOSE(worst, 0, 1e-5, "prediction equals the generating force [N]");
    free(pred);
    kb_prep_run_free(p);
    kb_run_free(r);

    /* A campaign in a file: two settings, three cadences; save and read back. */
    char path[512];
    const char *tmp = getenv("TMPDIR");
    snprintf(path, sizeof path, "%s/test_identify.h5", tmp && *tmp ? tmp : "/tmp");
    kb_geometry g = kb_geometry_default();
    kb_file *f = NULL;
    KB_CHECK(kb_file_create(path, &g, &f) == KB_OK, "create %s", path);
    static const char *const cads[3] = {"slow", "normal", "fast"};
    static const double T[3] = {1.382, 1.1396, 0.975};
    for (int s = 0; s < 2; s++)
        for (int c = 0; c < 3; c++) {
            kb_run *rr = make_run(cads[c], T[c], s ? 180 : 0, 90, truth, 1);
            KB_CHECK(kb_file_write_run(f, rr) == KB_OK, "write run");
            kb_run_free(rr);
        }
    kb_model_kind models[2] = {KB_MODEL_2PHASE, KB_MODEL_4PHASE};
    kb_identify *id = NULL;
    rc = kb_identify_campaign(f, &o, models, 2, &id);
    KB_CHECK(rc == KB_OK, "campaign: %s", kb_strerror(rc));
    if (id) {
        KB_CHECK(kb_identify_nsettings(id) == 2, "settings");
        KB_CHECK(kb_identify_ncadences(id) == 3 && !strcmp(kb_identify_cadence(id, 0), "fast") &&
                     !strcmp(kb_identify_cadence(id, 2), "slow"),
                 "cadences in table order fast, normal, slow");
        const kb_ident_setting *st = kb_identify_setting(id, 1);
        KB_CHECK(st->dial_flexion == 180 && !strcmp(st->name, "F180E090"), "settings sorted: %s", st->name);
        KB_CHECK(st->neval == 3, "three runs evaluated");
        for (size_t e = 0; e < st->neval; e++) {
            KB_CHECK(st->eval[e].m[1].r2_pct > 99.9999, "4-phase R² %g on exact data", st->eval[e].m[1].r2_pct);
            KB_CHECK(st->eval[e].m[0].r2_pct < st->eval[e].m[1].r2_pct, "2-phase less accurate");
            KB_CHECK(st->eval[e].fitted_on == !strcmp(kb_identify_run(id, st->eval[e].run)->info.cadence, "normal"),
                     "fitted_on marks the normal run");
        }
        KB_CHECK(kb_identify_save(f, id, "t_") == KB_OK, "save: %s", kb_strerror(KB_EIO));
        kb_saved_model sm;
        rc = kb_saved_model_read(f, "t_4phase", "F180E090", &sm);
        KB_CHECK(rc == KB_OK && sm.kind == KB_MODEL_4PHASE && sm.dial_flexion == 180, "read back: %s",
                 kb_strerror(rc));
        for (int j = 0; j < 12; j++)
            KB_CHECK(sm.coef[j] == st->fit[1].coef[j], "saved coefficient %d round-trips", j);
        KB_CHECK(sm.sw.v0 == o.sw.v0 && sm.sw.k_set == o.sw.k_set, "switch constants saved");
        rc = kb_saved_model_read(f, "t_4phase", NULL, &sm);
        KB_CHECK(rc == KB_EINVAL && strstr(kb_strerror(rc), "F000E090"), "several settings: %s", kb_strerror(rc));
        rc = kb_saved_model_read(f, "nope", NULL, &sm);
        KB_CHECK(rc == KB_ENOENT && strstr(kb_strerror(rc), "t_2phase"), "unknown model lists saved: %s",
                 kb_strerror(rc));
        kb_identify_free(id);
    }
    /* Fitting on a cadence the file lacks names the setting and its runs. */
    snprintf(o.fit_cadence, sizeof o.fit_cadence, "brisk");
    rc = kb_identify_campaign(f, &o, models, 2, &id);
    KB_CHECK(rc == KB_ENOENT && strstr(kb_strerror(rc), "F000E090") && strstr(kb_strerror(rc), "brisk") &&
                 strstr(kb_strerror(rc), "F000E090_slow"),
             "no fit run: %s", kb_strerror(rc));
    kb_file_close(f);
    remove(path);
    return kb_test_done("test_identify");
}
