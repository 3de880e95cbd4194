/* kb_identify.c — per-dial-setting identification of the 2-phase, 4-phase and linear
 * models (SPEC §4, thesis §4.4) and the /models layout (kb_identify.h). */
#include "kb_identify.h"

#include <hdf5.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_h5.h"

#ifndef PACKAGE_VERSION
#define PACKAGE_VERSION "unknown"
#endif

kb_identify_opts kb_identify_default(void)
{
    kb_identify_opts o;
    memset(&o, 0, sizeof o);
    o.sw = kb_switch_default();
    snprintf(o.sw_preset, sizeof o.sw_preset, "spec");
    o.sg = kb_sg_default();
    snprintf(o.fit_cadence, sizeof o.fit_cadence, "normal");
    o.cycles_all = 0;
    o.fit_cycle = 2;
    o.rcond = 0;
    return o;
}

void kb_prep_run_free(kb_prep_run *p)
{
    if (!p)
        return;
    free(p->t);
    free(p->x);
    free(p->v);
    free(p->a);
    free(p->F);
    free(p->L);
    free(p->sel);
    free(p);
}

/* Selection (SPEC §4): a run of gait cycles counts one cycle (fit_cycle, heel strike
 * to the next heel strike) or all of them; a run that is not gait cycles (cycles <= 1,
 * imported data) counts whole. Interlock-flagged samples never count: the frame was
 * being stopped, not driven through the profile. */
int kb_prep_run_new(const kb_run *run, const kb_identify_opts *o, kb_prep_run **out)
{
    kb_prep_run *p;
    double *W = NULL;
    int rc, cmin = 0, cmax = -1;
    const char *id = run->info.id;

    *out = NULL;
    if (run->n == 0)
        return kb_error(KB_EFORMAT, "run %s: the run is empty (0 samples)", id);
    p = calloc(1, sizeof *p);
    if (!p)
        return kb_error(KB_ENOMEM, "run %s: out of memory", id);
    p->info = run->info;
    p->n = run->n;
    p->t = malloc(sizeof(double) * p->n);
    p->x = malloc(sizeof(double) * p->n);
    p->v = malloc(sizeof(double) * p->n);
    p->a = malloc(sizeof(double) * p->n);
    p->F = malloc(sizeof(double) * p->n);
    p->L = malloc(sizeof(double) * p->n);
    p->sel = calloc(p->n, 1);
    W = malloc(sizeof(double) * 2 * p->n);
    if (!p->t || !p->x || !p->v || !p->a || !p->F || !p->L || !p->sel || !W) {
        rc = kb_error(KB_ENOMEM, "run %s: out of memory for %zu samples", id, p->n);
        goto fail;
    }
    memcpy(p->t, run->time, sizeof(double) * p->n);
    memcpy(p->F, run->force, sizeof(double) * p->n);
    for (size_t i = 0; i < p->n; i++)
        if (!isfinite(p->F[i])) {
            rc = kb_error(KB_EFORMAT, "run %s: dataset 'force' is not finite at sample %zu", id, i);
            goto fail;
        }
    rc = kb_signal_sg(p->n, p->t, 0, run->position, &o->sg, p->x, p->v, p->a);
    if (rc) {
        kb_error_prefix(rc, "run %s: dataset 'position': velocity estimation: ", id);
        goto fail;
    }
    rc = kb_model_weights(KB_MODEL_2PHASE, &o->sw, p->n, p->t, p->x, p->v, W, p->L);
    if (rc) {
        kb_error_prefix(rc, "run %s: ", id);
        goto fail;
    }
    for (size_t i = 0; i < p->n; i++) {
        int c = run->cycle[i];
        int use;
        if (c >= 0) {
            if (cmax < cmin)
                cmin = cmax = c;
            if (c < cmin)
                cmin = c;
            if (c > cmax)
                cmax = c;
        }
        if (run->info.cycles <= 1 || o->cycles_all)
            use = c >= 0;
        else
            use = c == o->fit_cycle;
        if (run->flags && (run->flags[i] & KB_FLAG_INTERLOCK))
            use = 0;
        p->sel[i] = (unsigned char)use;
        p->nsel += (size_t)use;
    }
    if (p->nsel == 0) {
        if (cmax < cmin)
            rc = kb_error(KB_ENOENT, "run %s: dataset 'cycle' marks no sample as inside a gait cycle", id);
        else if (run->info.cycles <= 1 || o->cycles_all)
            rc = kb_error(KB_ENOENT, "run %s: no usable sample (every sample in a cycle is interlock-flagged)", id);
        else
            rc = kb_error(KB_ENOENT,
                          "run %s: dataset 'cycle' has no sample in gait cycle %d (it holds cycles %d..%d); "
                          "use --cycles all, or a run with more cycles",
                          id, o->fit_cycle, cmin, cmax);
        goto fail;
    }
    free(W);
    *out = p;
    return KB_OK;
fail:
    free(W);
    kb_prep_run_free(p);
    return rc;
}

int kb_fit_predict(const kb_fit *fit, const kb_switch_params *sw, const kb_prep_run *run, double *F)
{
    int np = kb_model_nphases(fit->kind);
    double *W = malloc(sizeof(double) * (size_t)np * run->n);
    int rc;
    if (!W)
        return kb_error(KB_ENOMEM, "run %s: out of memory", run->info.id);
    rc = kb_model_weights(fit->kind, sw, run->n, run->t, run->x, run->v, W, NULL);
    if (rc == KB_OK)
        kb_model_force(fit->kind, run->n, W, run->x, run->v, fit->coef, F);
    else
        kb_error_prefix(rc, "run %s: ", run->info.id);
    free(W);
    return rc;
}

/* One linear least-squares problem for all coefficients of the model jointly (SPEC
 * §4): rows are the selected samples of every fit run, columns W_p·{v, x, 1}. The
 * phase weights come from the whole run so the latch has its history. */
int kb_fit_runs(kb_model_kind kind, const kb_switch_params *sw, double rcond, kb_prep_run *const *runs,
                size_t nruns, kb_fit *fit)
{
    int np = kb_model_nphases(kind), nc = kb_model_ncoef(kind), rc;
    size_t rows = 0, maxn = 0, r = 0;
    double *A = NULL, *y = NULL, *W = NULL, *Arun = NULL;
    kb_lsq *w = NULL;
    char names[KB_IDENT_MAX_COEF][48];
    const char *np_names[KB_IDENT_MAX_COEF];
    static const char *const cname[3] = {"c", "k", "f"};

    memset(fit, 0, sizeof *fit);
    fit->kind = kind;
    fit->ncoef = nc;
    if (np <= 0 || nc > KB_IDENT_MAX_COEF)
        return kb_error(KB_EINVAL, "fit: unknown model kind %d", (int)kind);
    for (size_t k = 0; k < nruns; k++) {
        rows += runs[k]->nsel;
        if (runs[k]->n > maxn)
            maxn = runs[k]->n;
    }
    if (rows == 0)
        return kb_error(KB_EINVAL, "fit: no sample selected");
    A = malloc(sizeof(double) * rows * (size_t)nc);
    y = malloc(sizeof(double) * rows);
    W = malloc(sizeof(double) * maxn * (size_t)np);
    Arun = malloc(sizeof(double) * maxn * (size_t)nc);
    w = kb_lsq_new(rows, (size_t)nc);
    if (!A || !y || !W || !Arun || !w) {
        rc = kb_error(KB_ENOMEM, "fit: out of memory for %zu x %d", rows, nc);
        goto out;
    }
    for (size_t k = 0; k < nruns; k++) {
        const kb_prep_run *p = runs[k];
        rc = kb_model_weights(kind, sw, p->n, p->t, p->x, p->v, W, NULL);
        if (rc) {
            kb_error_prefix(rc, "run %s: ", p->info.id);
            goto out;
        }
        kb_model_design(kind, p->n, W, p->x, p->v, Arun);
        for (size_t i = 0; i < p->n; i++) {
            if (!p->sel[i])
                continue;
            memcpy(A + r * (size_t)nc, Arun + i * (size_t)nc, sizeof(double) * (size_t)nc);
            y[r++] = p->F[i];
        }
    }
    for (int j = 0; j < nc; j++) {
        snprintf(names[j], sizeof names[j], "%s.%s", kb_model_phase_name(kind, j / 3), cname[j % 3]);
        np_names[j] = names[j];
    }
    kb_lsq_set_names(w, np_names);
    rc = kb_lsq_solve(w, rows, (size_t)nc, A, y, rcond, fit->coef, fit->se, &fit->info);
    if (rc == KB_ERANK) {
        fit->rank_deficient = 1;
        snprintf(fit->note, sizeof fit->note, "%s", kb_strerror(rc));
    }
out:
    kb_lsq_free(w);
    free(A);
    free(y);
    free(W);
    free(Arun);
    return rc;
}

struct kb_identify {
    kb_identify_opts opts;
    int nmodels;
    kb_model_kind models[KB_IDENT_MAX_MODELS];
    size_t nruns;
    kb_prep_run **runs;
    size_t nsettings;
    kb_ident_setting *settings;
    size_t ncad;
    char cad[32][16];
    size_t nnotes;
    char notes[KB_IDENT_MAX_NOTES][600];
};

void kb_identify_free(kb_identify *id)
{
    if (!id)
        return;
    for (size_t i = 0; i < id->nruns; i++)
        kb_prep_run_free(id->runs[i]);
    free(id->runs);
    for (size_t i = 0; i < id->nsettings; i++)
        free(id->settings[i].eval);
    free(id->settings);
    free(id);
}

int kb_identify_nmodels(const kb_identify *id) { return id->nmodels; }
kb_model_kind kb_identify_model(const kb_identify *id, int k) { return id->models[k]; }
size_t kb_identify_nsettings(const kb_identify *id) { return id->nsettings; }
const kb_ident_setting *kb_identify_setting(const kb_identify *id, size_t i) { return &id->settings[i]; }
size_t kb_identify_nruns(const kb_identify *id) { return id->nruns; }
const kb_prep_run *kb_identify_run(const kb_identify *id, size_t i) { return id->runs[i]; }
const kb_identify_opts *kb_identify_options(const kb_identify *id) { return &id->opts; }
size_t kb_identify_ncadences(const kb_identify *id) { return id->ncad; }
size_t kb_identify_nnotes(const kb_identify *id) { return id->nnotes; }
const char *kb_identify_note(const kb_identify *id, size_t i) { return id->notes[i]; }
const char *kb_identify_cadence(const kb_identify *id, size_t i) { return id->cad[i]; }

static int kb_setting_cmp(const void *a, const void *b)
{
    const kb_ident_setting *x = a, *y = b;
    if (x->dial_flexion != y->dial_flexion)
        return x->dial_flexion - y->dial_flexion;
    return x->dial_extension - y->dial_extension;
}

static void kb_identify_add_cadence(kb_identify *id, const char *c)
{
    for (size_t i = 0; i < id->ncad; i++)
        if (!strcmp(id->cad[i], c))
            return;
    if (id->ncad < sizeof id->cad / sizeof id->cad[0])
        snprintf(id->cad[id->ncad++], sizeof id->cad[0], "%s", c);
}

/* Reads and prepares every run of f into id->runs, checking each before any fitting so a
 * bad file fails first. An aborted or incomplete run that stopped before the selected
 * cycle is left out with a note; a complete run without it is an error. */
static int ident_read_runs(kb_file *f, const kb_identify_opts *o, size_t nr, kb_identify *id)
{
    int rc;

    for (size_t i = 0; i < nr; i++) {
        kb_run *run = NULL;
        rc = kb_file_read_run(f, kb_file_run_name(f, i), &run);
        if (rc)
            return rc;
        rc = kb_prep_run_new(run, o, &id->runs[id->nruns]);
        if (rc == KB_ENOENT && strcmp(run->info.status, "complete") && id->nnotes < KB_IDENT_MAX_NOTES) {
            snprintf(id->notes[id->nnotes++], sizeof id->notes[0], "run %s (%s) left out: %s", run->info.id,
                     run->info.status, kb_strerror(rc));
            kb_run_free(run);
            continue;
        }
        kb_run_free(run);
        if (rc)
            return rc;
        id->nruns++;
    }
    if (id->nruns == 0)
        return kb_error(KB_ENOENT, "no run of the campaign has the samples to fit (%s)",
                        id->nnotes ? id->notes[0] : "none");
    return KB_OK;
}

/* Lists the cadences of the runs (fast, normal, slow first, then any other in run order)
 * and the dial settings, sorted. */
static void ident_group_runs(kb_identify *id)
{
    static const char *const order[3] = {"fast", "normal", "slow"};
    size_t nr = id->nruns;

    for (int c = 0; c < 3; c++)
        for (size_t i = 0; i < nr; i++)
            if (!strcmp(id->runs[i]->info.cadence, order[c])) {
                kb_identify_add_cadence(id, order[c]);
                break;
            }
    for (size_t i = 0; i < nr; i++)
        kb_identify_add_cadence(id, id->runs[i]->info.cadence);

    for (size_t i = 0; i < nr; i++) {
        const kb_run_info *ri = &id->runs[i]->info;
        size_t s;
        for (s = 0; s < id->nsettings; s++)
            if (id->settings[s].dial_flexion == ri->dial_flexion && id->settings[s].dial_extension == ri->dial_extension)
                break;
        if (s == id->nsettings) {
            kb_ident_setting *st = &id->settings[id->nsettings++];
            st->dial_flexion = ri->dial_flexion;
            st->dial_extension = ri->dial_extension;
            snprintf(st->name, sizeof st->name, "F%03dE%03d", ri->dial_flexion, ri->dial_extension);
        }
    }
    qsort(id->settings, id->nsettings, sizeof *id->settings, kb_setting_cmp);
}

/* Fits each model on the runs of setting st recorded at the fit cadence (collected in
 * fitset, room for every run) and lists all its runs in st->eval. A rank-deficient fit
 * is kept: the report says so per model. */
static int ident_fit_setting(kb_identify *id, kb_ident_setting *st, kb_prep_run **fitset)
{
    const kb_identify_opts *o = &id->opts;
    size_t nr = id->nruns, nfit = 0;
    char others[512] = "";
    int rc;

    st->eval = calloc(nr, sizeof *st->eval);
    if (!st->eval)
        return kb_error(KB_ENOMEM, "out of memory");
    for (size_t i = 0; i < nr; i++) {
        const kb_run_info *ri = &id->runs[i]->info;
        if (ri->dial_flexion != st->dial_flexion || ri->dial_extension != st->dial_extension)
            continue;
        kb_ident_eval *ev = &st->eval[st->neval++];
        ev->run = i;
        ev->fitted_on = !strcmp(ri->cadence, o->fit_cadence);
        if (ev->fitted_on)
            fitset[nfit++] = id->runs[i];
        size_t used = strlen(others);
        snprintf(others + used, sizeof others - used, "%s%s", used ? ", " : "", ri->id);
    }
    if (nfit == 0)
        return kb_error(KB_ENOENT,
                        "dial setting %s: no %s run to fit (its runs: %s); record one, or choose the fit "
                        "cadence with --fit-cadence",
                        st->name, o->fit_cadence, others);
    for (int k = 0; k < id->nmodels; k++) {
        rc = kb_fit_runs(id->models[k], &o->sw, o->rcond, fitset, nfit, &st->fit[k]);
        if (rc && rc != KB_ERANK)
            return kb_error_prefix(rc, "dial setting %s, %s model: ", st->name, kb_model_name(id->models[k]));
    }
    return KB_OK;
}

/* The metrics of every model fitted for st on each run of st->eval. */
static int ident_evaluate_setting(kb_identify *id, kb_ident_setting *st)
{
    int rc;

    for (size_t e = 0; e < st->neval; e++) {
        kb_prep_run *p = id->runs[st->eval[e].run];
        double *pred = malloc(sizeof(double) * p->n);
        if (!pred)
            return kb_error(KB_ENOMEM, "out of memory");
        for (int k = 0; k < id->nmodels; k++) {
            rc = kb_fit_predict(&st->fit[k], &id->opts.sw, p, pred);
            if (rc == KB_OK)
                rc = kb_metrics_compute(p->n, p->F, pred, p->sel, &st->eval[e].m[k]);
            if (rc) {
                free(pred);
                return kb_error_prefix(rc, "run %s: ", p->info.id);
            }
        }
        free(pred);
    }
    return KB_OK;
}

int kb_identify_campaign(kb_file *f, const kb_identify_opts *o, const kb_model_kind *models, int nmodels,
                         kb_identify **out)
{
    kb_identify *id;
    int rc;
    size_t nr = kb_file_nruns(f);
    kb_prep_run **fitset = NULL;

    *out = NULL;
    if (nmodels < 1 || nmodels > KB_IDENT_MAX_MODELS)
        return kb_error(KB_EINVAL, "identify: 1..%d models, not %d", KB_IDENT_MAX_MODELS, nmodels);
    if ((rc = kb_switch_check(&o->sw)) || (rc = kb_sg_check(&o->sg)))
        return rc;
    if (nr == 0)
        return kb_error(KB_ENOENT, "the campaign file has no runs (group /runs is empty)");
    id = calloc(1, sizeof *id);
    if (!id)
        return kb_error(KB_ENOMEM, "out of memory");
    id->opts = *o;
    id->nmodels = nmodels;
    memcpy(id->models, models, sizeof(kb_model_kind) * (size_t)nmodels);
    id->runs = calloc(nr, sizeof *id->runs);
    id->settings = calloc(nr, sizeof *id->settings);
    fitset = calloc(nr, sizeof *fitset);
    if (!id->runs || !id->settings || !fitset) {
        rc = kb_error(KB_ENOMEM, "out of memory");
        goto fail;
    }

    if ((rc = ident_read_runs(f, o, nr, id)))
        goto fail;
    ident_group_runs(id);
    for (size_t s = 0; s < id->nsettings; s++)
        if ((rc = ident_fit_setting(id, &id->settings[s], fitset)) ||
            (rc = ident_evaluate_setting(id, &id->settings[s])))
            goto fail;
    free(fitset);
    *out = id;
    return KB_OK;
fail:
    free(fitset);
    kb_identify_free(id);
    return rc;
}

/* ---- /models ------------------------------------------------------------------ */

static int kb_write_2d(hid_t loc, const char *name, size_t rows, size_t cols, const double *data,
                       const char *units)
{
    hsize_t dims[2] = {rows, cols};
    hid_t sp = H5Screate_simple(2, dims, NULL), ds;
    int rc = KB_OK;
    if (sp < 0)
        return kb_h5_fail(KB_EIO, "cannot create dataspace for %s", name);
    ds = H5Dcreate2(loc, name, H5T_IEEE_F64LE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (ds < 0 || H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
        rc = kb_h5_fail(KB_EIO, "cannot write dataset %s", name);
    else if (units)
        rc = kb_h5_attr_set_string(ds, "units", units);
    if (ds >= 0)
        H5Dclose(ds);
    H5Sclose(sp);
    return rc;
}

typedef struct kb_acc_row {
    char *run;
    char *cadence;
    signed char fitted_on;
    long long n;
    double me, rmse, r2;
} kb_acc_row;

/* Accuracy table as one compound dataset (h5py: a structured array; MATLAB: a struct
 * of columns). */
static int kb_write_accuracy(hid_t loc, const kb_identify *id, const kb_ident_setting *st, int k)
{
    hid_t str = H5Tcopy(H5T_C_S1), mt = -1, ft = -1, sp = -1, ds = -1;
    hsize_t dim = st->neval;
    kb_acc_row *rows = calloc(st->neval ? st->neval : 1, sizeof *rows);
    int rc = KB_OK;
    if (!rows || str < 0) {
        rc = kb_error(KB_ENOMEM, "out of memory");
        goto out;
    }
    H5Tset_size(str, H5T_VARIABLE);
    H5Tset_cset(str, H5T_CSET_UTF8);
    mt = H5Tcreate(H5T_COMPOUND, sizeof(kb_acc_row));
    H5Tinsert(mt, "run", HOFFSET(kb_acc_row, run), str);
    H5Tinsert(mt, "cadence", HOFFSET(kb_acc_row, cadence), str);
    H5Tinsert(mt, "fitted_on", HOFFSET(kb_acc_row, fitted_on), H5T_NATIVE_SCHAR);
    H5Tinsert(mt, "n", HOFFSET(kb_acc_row, n), H5T_NATIVE_LLONG);
    H5Tinsert(mt, "ME_N", HOFFSET(kb_acc_row, me), H5T_NATIVE_DOUBLE);
    H5Tinsert(mt, "RMSE_N", HOFFSET(kb_acc_row, rmse), H5T_NATIVE_DOUBLE);
    H5Tinsert(mt, "R2_pct", HOFFSET(kb_acc_row, r2), H5T_NATIVE_DOUBLE);
    ft = H5Tcopy(mt);
    H5Tpack(ft);
    for (size_t e = 0; e < st->neval; e++) {
        const kb_prep_run *p = id->runs[st->eval[e].run];
        rows[e].run = (char *)p->info.id;
        rows[e].cadence = (char *)p->info.cadence;
        rows[e].fitted_on = (signed char)st->eval[e].fitted_on;
        rows[e].n = (long long)st->eval[e].m[k].n;
        rows[e].me = st->eval[e].m[k].me;
        rows[e].rmse = st->eval[e].m[k].rmse;
        rows[e].r2 = st->eval[e].m[k].r2_pct;
    }
    sp = H5Screate_simple(1, &dim, NULL);
    if (sp < 0 || (ds = H5Dcreate2(loc, "accuracy", ft, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT)) < 0 ||
        H5Dwrite(ds, mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, rows) < 0)
        rc = kb_h5_fail(KB_EIO, "cannot write dataset accuracy");
out:
    if (ds >= 0)
        H5Dclose(ds);
    if (sp >= 0)
        H5Sclose(sp);
    if (ft >= 0)
        H5Tclose(ft);
    if (mt >= 0)
        H5Tclose(mt);
    if (str >= 0)
        H5Tclose(str);
    free(rows);
    return rc;
}

static int kb_save_model(hid_t models, const kb_identify *id, int k, const char *name)
{
    const kb_identify_opts *o = &id->opts;
    kb_model_kind kind = id->models[k];
    int np = kb_model_nphases(kind), rc = KB_OK;
    char phases[128] = "", now[40];
    hid_t g;

    if (H5Lexists(models, name, H5P_DEFAULT) > 0 && H5Ldelete(models, name, H5P_DEFAULT) < 0)
        return kb_h5_fail(KB_EIO, "cannot replace /models/%s", name);
    g = H5Gcreate2(models, name, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (g < 0)
        return kb_h5_fail(KB_EIO, "cannot create /models/%s", name);
    for (int p = 0; p < np; p++) {
        size_t u = strlen(phases);
        snprintf(phases + u, sizeof phases - u, "%s%s", p ? "," : "", kb_model_phase_name(kind, p));
    }
    kb_h5_now_iso8601(now, sizeof now);
    if ((rc = kb_h5_attr_set_string(g, "model", kb_model_name(kind))) ||
        (rc = kb_h5_attr_set_string(g, "phases", phases)) ||
        (rc = kb_h5_attr_set_string(g, "coefficient_columns", "c_Ns_per_m,k_N_per_m,f_N")) ||
        (rc = kb_h5_attr_set_double(g, "v0_m_per_s", o->sw.v0)) ||
        (rc = kb_h5_attr_set_double(g, "x0_m", o->sw.x0)) ||
        (rc = kb_h5_attr_set_double(g, "x_hy_m", o->sw.x_hy)) ||
        (rc = kb_h5_attr_set_double(g, "k_set_per_s", o->sw.k_set)) ||
        (rc = kb_h5_attr_set_double(g, "k_reset_per_s", o->sw.k_reset)) ||
        (rc = kb_h5_attr_set_string(g, "switch_preset", o->sw_preset)) ||
        (rc = kb_h5_attr_set_string(g, "velocity_method", "savitzky-golay")) ||
        (rc = kb_h5_attr_set_int(g, "sg_order", o->sg.order)) ||
        (rc = kb_h5_attr_set_int(g, "sg_half_window", o->sg.half_window)) ||
        (rc = kb_h5_attr_set_string(g, "fit_cadence", o->fit_cadence)) ||
        (rc = kb_h5_attr_set_string(g, "fit_cycles", o->cycles_all ? "all" : "one")) ||
        (rc = kb_h5_attr_set_int(g, "fit_cycle", o->fit_cycle)) ||
        (rc = kb_h5_attr_set_string(g, "created", now)) ||
        (rc = kb_h5_attr_set_string(g, "software", "kneebench " PACKAGE_VERSION)))
        goto out;
    for (size_t s = 0; s < id->nsettings; s++) {
        const kb_ident_setting *st = &id->settings[s];
        const kb_fit *fit = &st->fit[k];
        size_t nfit = 0;
        char fitruns[512] = "";
        hid_t sg = H5Gcreate2(g, st->name, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        if (sg < 0) {
            rc = kb_h5_fail(KB_EIO, "cannot create /models/%s/%s", name, st->name);
            goto out;
        }
        for (size_t e = 0; e < st->neval; e++)
            if (st->eval[e].fitted_on) {
                size_t u = strlen(fitruns);
                snprintf(fitruns + u, sizeof fitruns - u, "%s%s", nfit++ ? "," : "",
                         id->runs[st->eval[e].run]->info.id);
            }
        if ((rc = kb_h5_attr_set_int(sg, "dial_flexion", st->dial_flexion)) ||
            (rc = kb_h5_attr_set_int(sg, "dial_extension", st->dial_extension)) ||
            (rc = kb_h5_attr_set_string(sg, "fit_runs", fitruns)) ||
            (rc = kb_h5_attr_set_int(sg, "n_samples", (long long)fit->info.n)) ||
            (rc = kb_h5_attr_set_int(sg, "rank", fit->info.rank)) ||
            (rc = kb_h5_attr_set_int(sg, "n_coefficients", fit->ncoef)) ||
            (rc = kb_h5_attr_set_double(sg, "condition", fit->info.cond)) ||
            (rc = kb_h5_attr_set_double(sg, "sigma_N", fit->info.sigma)) ||
            (rc = kb_h5_attr_set_int(sg, "rank_deficient", fit->rank_deficient)) ||
            (rc = kb_h5_attr_set_string(sg, "note", fit->note)) ||
            (rc = kb_write_2d(sg, "coefficients", (size_t)np, 3, fit->coef, NULL)) ||
            (rc = kb_write_2d(sg, "standard_errors", (size_t)np, 3, fit->se, NULL)) ||
            (rc = kb_write_accuracy(sg, id, st, k))) {
            kb_error_prefix(rc, "/models/%s/%s: ", name, st->name);
            H5Gclose(sg);
            goto out;
        }
        H5Gclose(sg);
    }
out:
    H5Gclose(g);
    return rc;
}

int kb_identify_save(kb_file *f, const kb_identify *id, const char *prefix)
{
    hid_t fid = (hid_t)kb_file_hid(f), models;
    int rc = KB_OK;
    kb_h5_quiet();
    if (H5Lexists(fid, "models", H5P_DEFAULT) > 0)
        models = H5Gopen2(fid, "models", H5P_DEFAULT);
    else
        models = H5Gcreate2(fid, "models", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (models < 0)
        return kb_h5_fail(KB_EIO, "cannot open or create /models (is the file writable?)");
    for (int k = 0; k < id->nmodels && rc == KB_OK; k++) {
        char name[128];
        snprintf(name, sizeof name, "%s%s", prefix ? prefix : "", kb_model_name(id->models[k]));
        rc = kb_save_model(models, id, k, name);
    }
    H5Gclose(models);
    if (rc == KB_OK && H5Fflush(fid, H5F_SCOPE_GLOBAL) < 0)
        rc = kb_h5_fail(KB_EIO, "cannot flush the file after writing /models");
    return rc;
}

static herr_t kb_collect_groups(hid_t g, const char *name, const H5L_info_t *info, void *data)
{
    char *buf = data;
    size_t u = strlen(buf);
    (void)g;
    (void)info;
    if (u + strlen(name) + 3 < 512)
        snprintf(buf + u, 512 - u, "%s%s", u ? ", " : "", name);
    return 0;
}

int kb_saved_model_read(kb_file *f, const char *name, const char *setting, kb_saved_model *out)
{
    hid_t fid = (hid_t)kb_file_hid(f), g = -1, sg = -1, ds = -1, sp = -1;
    char path[256], model[32], what[320], list[512] = "";
    long long df, de;
    int rc = KB_OK, np;
    hsize_t dims[2];

    memset(out, 0, sizeof *out);
    kb_h5_quiet();
    snprintf(path, sizeof path, "/models/%s", name);
    if (H5Lexists(fid, "models", H5P_DEFAULT) <= 0 || H5Lexists(fid, path, H5P_DEFAULT) <= 0) {
        if (H5Lexists(fid, "models", H5P_DEFAULT) > 0) {
            hid_t m = H5Gopen2(fid, "models", H5P_DEFAULT);
            if (m >= 0) {
                H5Literate(m, H5_INDEX_NAME, H5_ITER_INC, NULL, kb_collect_groups, list);
                H5Gclose(m);
            }
        }
        return kb_error(KB_ENOENT, "model %s is not in the file (saved models: %s); run kneebench identify --save",
                        path, list[0] ? list : "none");
    }
    g = H5Gopen2(fid, path, H5P_DEFAULT);
    if (g < 0)
        return kb_h5_fail(KB_EFORMAT, "%s is not a group", path);
    snprintf(what, sizeof what, "model %s", path);
    if ((rc = kb_h5_attr_get_string(g, "model", model, sizeof model, what)) ||
        (rc = kb_model_parse(model, &out->kind)) ||
        (rc = kb_h5_attr_get_double(g, "v0_m_per_s", &out->sw.v0, what)) ||
        (rc = kb_h5_attr_get_double(g, "x0_m", &out->sw.x0, what)) ||
        (rc = kb_h5_attr_get_double(g, "x_hy_m", &out->sw.x_hy, what)) ||
        (rc = kb_h5_attr_get_double(g, "k_set_per_s", &out->sw.k_set, what)) ||
        (rc = kb_h5_attr_get_double(g, "k_reset_per_s", &out->sw.k_reset, what)))
        goto out;
    H5Literate(g, H5_INDEX_NAME, H5_ITER_INC, NULL, kb_collect_groups, list);
    if (!setting || !*setting) {
        if (!list[0] || strchr(list, ',')) {
            rc = kb_error(KB_EINVAL, "%s holds several dial settings (%s): choose one", path,
                          list[0] ? list : "none");
            goto out;
        }
        setting = list;
    }
    if (H5Lexists(g, setting, H5P_DEFAULT) <= 0) {
        rc = kb_error(KB_ENOENT, "%s has no dial setting %s (it has %s)", path, setting, list);
        goto out;
    }
    sg = H5Gopen2(g, setting, H5P_DEFAULT);
    snprintf(what, sizeof what, "model %s/%s", path, setting);
    if (sg < 0) {
        rc = kb_h5_fail(KB_EFORMAT, "%s is not a group", what);
        goto out;
    }
    if ((rc = kb_h5_attr_get_int(sg, "dial_flexion", &df, what)) ||
        (rc = kb_h5_attr_get_int(sg, "dial_extension", &de, what)))
        goto out;
    out->dial_flexion = (int)df;
    out->dial_extension = (int)de;
    np = kb_model_nphases(out->kind);
    for (int d = 0; d < 2; d++) {
        const char *dn = d ? "standard_errors" : "coefficients";
        double *dst = d ? out->se : out->coef;
        ds = H5Dopen2(sg, dn, H5P_DEFAULT);
        if (ds < 0) {
            rc = kb_error(KB_ENOENT, "%s: dataset '%s' is missing", what, dn);
            goto out;
        }
        sp = H5Dget_space(ds);
        if (H5Sget_simple_extent_ndims(sp) != 2 || H5Sget_simple_extent_dims(sp, dims, NULL) < 0 ||
            dims[0] != (hsize_t)np || dims[1] != 3) {
            rc = kb_error(KB_EFORMAT, "%s: dataset '%s' must be %d x 3 (phases x [c, k, f])", what, dn, np);
            goto out;
        }
        if (H5Dread(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, dst) < 0) {
            rc = kb_h5_fail(KB_EFORMAT, "%s: cannot read dataset '%s' as float64", what, dn);
            goto out;
        }
        H5Sclose(sp);
        H5Dclose(ds);
        sp = ds = -1;
    }
    rc = kb_switch_check(&out->sw);
    if (rc)
        kb_error_prefix(rc, "%s: ", path);
out:
    if (sp >= 0)
        H5Sclose(sp);
    if (ds >= 0)
        H5Dclose(ds);
    if (sg >= 0)
        H5Gclose(sg);
    H5Gclose(g);
    return rc;
}
