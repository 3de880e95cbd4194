/* kb_extended.c — the extended model of a diagnosis: from the report, to and from
 * /diagnoses/<name>/extended, and its force along a run (kb_extended.h). */
#include "kb_extended.h"

#include <hdf5.h>
#include <hdf5_hl.h>
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_h5.h"

/* Where each effect's parameters go: (effect, parameter name as diagnose reports it,
 * offset of the field in kb_ext_effects). One row per parameter, one loop reads or
 * writes them all. Quadratic damping's per-phase q are named by phase (below). */
typedef struct fx_param {
    kb_effect e;
    const char *name, *unit;
    size_t off;
} fx_param;

#define FX(e, n, u, field) {KB_EFFECT_##e, n, u, offsetof(kb_ext_effects, field)}
static const fx_param fx_params[] = {
    FX(COULOMB, "Fc", "N", Fc),
    FX(COULOMB, "vc", "m/s", vc),
    FX(ASYMMETRIC, "Fc_plus", "N", Fc_plus),
    FX(ASYMMETRIC, "Fc_minus", "N", Fc_minus),
    FX(ASYMMETRIC, "vc", "m/s", vc_asym),
    FX(INERTIA, "m", "kg", m),
    FX(STIFFNESS2, "k2", "N/m^2", k2),
    FX(HYSTERESIS, "Fh", "N", Fh),
    FX(HYSTERESIS, "rho", "1/m", rho),
    FX(FORCE_LAG, "tau", "s", tau_lag),
    FX(LATCH_DELAY, "tau", "s", tau_set),
    FX(LATCH_RESET, "tau", "s", tau_reset),
    FX(VISCOSITY, "beta", "1/s", beta),
    FX(OFFSET_DRIFT, "d", "N/s", d),
    FX(MAINS_HUM, "A", "N", A),
    FX(MAINS_HUM, "f", "Hz", f),
    FX(MAINS_HUM, "phi", "rad", phi),
};
#undef FX
#define NFX (sizeof fx_params / sizeof fx_params[0])

static double *fx_field(kb_ext_effects *fx, const fx_param *p) { return (double *)((char *)fx + p->off); }

/* quadratic damping: "q" (one phase) or "q_<phase>" */
static void quad_name(kb_model_kind kind, int p, char *out, size_t len)
{
    if (kb_model_nphases(kind) == 1)
        snprintf(out, len, "q");
    else
        snprintf(out, len, "q_%s", kb_model_phase_name(kind, p));
}

/* Set a parameter of effect e by name; 0 when it is not one the model uses (the
 * switch effects' own parameters are in the switch constants). */
static int fx_set(kb_model_kind kind, kb_ext_effects *fx, kb_effect e, const char *name, double v)
{
    for (size_t i = 0; i < NFX; i++)
        if (fx_params[i].e == e && !strcmp(fx_params[i].name, name)) {
            *fx_field(fx, &fx_params[i]) = v;
            return 1;
        }
    for (int p = 0; e == KB_EFFECT_QUADRATIC && p < kb_model_nphases(kind); p++) {
        char nm[32];
        quad_name(kind, p, nm, sizeof nm);
        if (!strcmp(nm, name)) {
            fx->q[p] = v;
            return 1;
        }
    }
    return 0;
}

int kb_ext_in_knee(kb_effect e)
{
    return e != KB_EFFECT_VISCOSITY && e != KB_EFFECT_OFFSET_DRIFT && e != KB_EFFECT_MAINS_HUM;
}

int kb_ext_from_report(const kb_diag_report *rep, kb_ext_model *m)
{
    memset(m, 0, sizeof *m);
    m->kind = rep->model;
    m->sw = rep->sw_after;
    if (rep->ngroups > KB_EXT_MAX_GROUPS)
        return kb_error(KB_ERANGE, "extended model: %zu dial settings, at most %d", rep->ngroups, KB_EXT_MAX_GROUPS);
    /* a --folds diagnosis: the representative fold's own model, so the parameters
       belong with its coefficients (the report's are means over the folds) */
    const kb_diag_effect *causes = rep->model_causes ? rep->model_causes : rep->causes;
    size_t ncauses = rep->model_causes ? rep->nmodel_causes : rep->ncauses;
    for (size_t i = 0; i < ncauses; i++) {
        const kb_diag_effect *e = &causes[i];
        m->fx.present |= KB_EFFECT_BIT(e->effect);
        for (int k = 0; k < e->nparam; k++)
            fx_set(m->kind, &m->fx, e->effect, e->param[k].name, e->param[k].value);
    }
    m->sg_order = rep->sg_order;
    m->sg_half_window = rep->sg_half_window;
    m->sg_order_linear = rep->sg_order_linear;
    m->nfolds = rep->nfolds;
    m->ngroups = rep->ngroups;
    for (size_t g = 0; g < rep->ngroups; g++) {
        m->group[g].dial_flexion = rep->groups[g].dial_flexion;
        m->group[g].dial_extension = rep->groups[g].dial_extension;
        memcpy(m->group[g].coef, rep->groups[g].coef_after, sizeof m->group[g].coef);
        memcpy(m->group[g].coef_before, rep->groups[g].coef_before, sizeof m->group[g].coef_before);
    }
    return KB_OK;
}

int kb_ext_find_group(const kb_ext_model *m, int df, int de, const kb_ext_group **g)
{
    char have[256] = "";
    for (size_t i = 0; i < m->ngroups; i++) {
        size_t u = strlen(have);
        if (m->group[i].dial_flexion == df && m->group[i].dial_extension == de) {
            *g = &m->group[i];
            return KB_OK;
        }
        snprintf(have + u, sizeof have - u, "%sF%03dE%03d", i ? ", " : "", m->group[i].dial_flexion,
                 m->group[i].dial_extension);
    }
    return kb_error(KB_ENOENT, "the extended model has no dial setting F%03dE%03d (it has %s)", df, de,
                    m->ngroups ? have : "none");
}

/* ---- the file ---------------------------------------------------------------------- */

/* /diagnoses/<name>/extended: attributes base_model, effects (comma separated), the
 * switch constants, sg_order, sg_half_window; a group effects/<effect> per effect with
 * one attribute per parameter (SI, a units attribute listing them); a group per dial
 * setting FxxxExxx with attributes dial_flexion, dial_extension and datasets coef and
 * coef_before ([c, k, f] per phase, kneebench-file(5)). */
static int write_effects(hid_t x, kb_model_kind kind, const kb_ext_effects *fx)
{
    hid_t eg = H5Gcreate2(x, "effects", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    int rc = eg < 0 ? kb_h5_fail(KB_EIO, "cannot create the extended model's effects") : KB_OK;
    for (int e = 0; e < KB_EFFECT_COUNT && !rc; e++) {
        if (!(fx->present & KB_EFFECT_BIT(e)))
            continue;
        hid_t g = H5Gcreate2(eg, kb_effect_name((kb_effect)e), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        char units[256] = "";
        if (g < 0) {
            rc = kb_h5_fail(KB_EIO, "cannot create the group of effect %s", kb_effect_name((kb_effect)e));
            break;
        }
        for (size_t i = 0; i < NFX && !rc; i++)
            if (fx_params[i].e == (kb_effect)e) {
                size_t u = strlen(units);
                snprintf(units + u, sizeof units - u, "%s%s [%s]", u ? ", " : "", fx_params[i].name, fx_params[i].unit);
                rc = kb_h5_attr_set_double(g, fx_params[i].name, *fx_field((kb_ext_effects *)fx, &fx_params[i]));
            }
        for (int p = 0; e == KB_EFFECT_QUADRATIC && p < kb_model_nphases(kind) && !rc; p++) {
            char nm[32];
            size_t u = strlen(units);
            quad_name(kind, p, nm, sizeof nm);
            snprintf(units + u, sizeof units - u, "%s%s [N*s^2/m^2]", u ? ", " : "", nm);
            rc = kb_h5_attr_set_double(g, nm, fx->q[p]);
        }
        if (!rc)
            rc = kb_h5_attr_set_string(g, "units", units);
        H5Gclose(g);
    }
    if (eg >= 0)
        H5Gclose(eg);
    return rc;
}

static int write_group(hid_t x, kb_model_kind kind, const kb_ext_group *G)
{
    char nm[16];
    snprintf(nm, sizeof nm, "F%03dE%03d", G->dial_flexion, G->dial_extension);
    hid_t g = H5Gcreate2(x, nm, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    size_t nc = (size_t)kb_model_ncoef(kind);
    if (g < 0)
        return kb_h5_fail(KB_EIO, "cannot create the extended model's %s", nm);
    int rc = kb_h5_attr_set_int(g, "dial_flexion", G->dial_flexion);
    if (!rc) rc = kb_h5_attr_set_int(g, "dial_extension", G->dial_extension);
    if (!rc) rc = kb_h5_write_1d(g, "coef", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, nc, G->coef, "[c N*s/m, k N/m, f N] per phase", 0);
    if (!rc) rc = kb_h5_write_1d(g, "coef_before", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, nc, G->coef_before, "[c N*s/m, k N/m, f N] per phase", 0);
    H5Gclose(g);
    return rc;
}

int kb_ext_write(kb_file *f, const char *name, const kb_ext_model *m)
{
    hid_t fid = (hid_t)kb_file_hid(f), x;
    char path[160], list[512] = "";
    int rc;
    kb_h5_quiet();
    snprintf(path, sizeof path, "/diagnoses/%s/extended", name);
    if (H5Lexists(fid, path, H5P_DEFAULT) > 0 && H5Ldelete(fid, path, H5P_DEFAULT) < 0)
        return kb_h5_fail(KB_EIO, "cannot replace %s", path);
    if ((x = H5Gcreate2(fid, path, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT)) < 0)
        return kb_h5_fail(KB_EIO, "cannot create %s", path);
    for (int e = 0; e < KB_EFFECT_COUNT; e++)
        if (m->fx.present & KB_EFFECT_BIT(e)) {
            size_t u = strlen(list);
            snprintf(list + u, sizeof list - u, "%s%s", u ? "," : "", kb_effect_name((kb_effect)e));
        }
    rc = kb_h5_attr_set_int(x, "format_version", 1);
    if (!rc) rc = kb_h5_attr_set_string(x, "base_model", kb_model_name(m->kind));
    if (!rc) rc = kb_h5_attr_set_string(x, "effects", list);
    if (!rc) rc = kb_h5_attr_set_double(x, "v0_m_per_s", m->sw.v0);
    if (!rc) rc = kb_h5_attr_set_double(x, "x0_m", m->sw.x0);
    if (!rc) rc = kb_h5_attr_set_double(x, "x_hy_m", m->sw.x_hy);
    if (!rc) rc = kb_h5_attr_set_double(x, "k_set_per_s", m->sw.k_set);
    if (!rc) rc = kb_h5_attr_set_double(x, "k_reset_per_s", m->sw.k_reset);
    if (!rc) rc = kb_h5_attr_set_int(x, "sg_order", m->sg_order);
    if (!rc) rc = kb_h5_attr_set_int(x, "sg_half_window", m->sg_half_window);
    if (!rc) rc = kb_h5_attr_set_int(x, "sg_order_linear", m->sg_order_linear);
    if (!rc) rc = kb_h5_attr_set_int(x, "n_folds", m->nfolds);
    if (!rc) rc = write_effects(x, m->kind, &m->fx);
    for (size_t g = 0; g < m->ngroups && !rc; g++)
        rc = write_group(x, m->kind, &m->group[g]);
    H5Gclose(x);
    return rc;
}

static int read_coef(hid_t g, const char *dset, size_t nc, double *out, const char *what)
{
    size_t n;
    double *v = NULL;
    int rc = kb_h5_read_1d(g, dset, H5T_NATIVE_DOUBLE, H5T_FLOAT, &n, (void **)&v, what);
    if (!rc && n != nc)
        rc = kb_error(KB_EFORMAT, "%s: %s has %zu coefficients, the model %zu", what, dset, n, nc);
    if (!rc)
        memcpy(out, v, sizeof(double) * nc);
    free(v);
    return rc;
}

typedef struct read_ctx {
    kb_ext_model *m;
    const char *what;
    int rc;
} read_ctx;

static herr_t read_one_group(hid_t x, const char *name, const H5L_info_t *info, void *p)
{
    read_ctx *r = p;
    int df, de;
    char tail;
    (void)info;
    if (sscanf(name, "F%3dE%3d%c", &df, &de, &tail) != 2)
        return 0;
    if (r->m->ngroups == KB_EXT_MAX_GROUPS) {
        r->rc = kb_error(KB_EFORMAT, "%s: more than %d dial settings", r->what, KB_EXT_MAX_GROUPS);
        return 1;
    }
    kb_ext_group *G = &r->m->group[r->m->ngroups];
    hid_t g = H5Gopen2(x, name, H5P_DEFAULT);
    size_t nc = (size_t)kb_model_ncoef(r->m->kind);
    if (g < 0) {
        r->rc = kb_h5_fail(KB_EFORMAT, "%s: cannot open %s", r->what, name);
        return 1;
    }
    G->dial_flexion = df;
    G->dial_extension = de;
    r->rc = read_coef(g, "coef", nc, G->coef, r->what);
    if (!r->rc)
        r->rc = read_coef(g, "coef_before", nc, G->coef_before, r->what);
    H5Gclose(g);
    r->m->ngroups++;
    return r->rc ? 1 : 0;
}

static int read_effects(hid_t x, kb_ext_model *m, const char *effects, const char *what)
{
    char list[512], *save = NULL;
    hid_t eg = H5Gopen2(x, "effects", H5P_DEFAULT);
    int rc = KB_OK;
    if (eg < 0)
        return kb_h5_fail(KB_EFORMAT, "%s has no effects group", what);
    snprintf(list, sizeof list, "%s", effects);
    for (char *tok = strtok_r(list, ",", &save); tok && !rc; tok = strtok_r(NULL, ",", &save)) {
        kb_effect e;
        hid_t g;
        if ((rc = kb_effect_parse(tok, &e)))
            break;
        if ((g = H5Gopen2(eg, tok, H5P_DEFAULT)) < 0) {
            rc = kb_h5_fail(KB_EFORMAT, "%s: effect %s listed but not there", what, tok);
            break;
        }
        m->fx.present |= KB_EFFECT_BIT(e);
        for (size_t i = 0; i < NFX && !rc; i++)
            if (fx_params[i].e == e)
                rc = kb_h5_attr_get_double(g, fx_params[i].name, fx_field(&m->fx, &fx_params[i]), what);
        for (int p = 0; e == KB_EFFECT_QUADRATIC && p < kb_model_nphases(m->kind) && !rc; p++) {
            char nm[32];
            quad_name(m->kind, p, nm, sizeof nm);
            rc = kb_h5_attr_get_double(g, nm, &m->fx.q[p], what);
        }
        H5Gclose(g);
    }
    H5Gclose(eg);
    return rc;
}

typedef struct names_ctx {
    int n;
    char first[64], all[256];
} names_ctx;

static herr_t add_name(hid_t g, const char *name, const H5L_info_t *info, void *p)
{
    names_ctx *c = p;
    size_t u = strlen(c->all);
    (void)g, (void)info;
    if (!c->n++)
        snprintf(c->first, sizeof c->first, "%s", name);
    snprintf(c->all + u, sizeof c->all - u, "%s%s", u ? ", " : "", name);
    return 0;
}

int kb_ext_only_name(kb_file *f, char *name, size_t len)
{
    hid_t fid = (hid_t)kb_file_hid(f), g;
    names_ctx c = {0, "", ""};
    hsize_t idx = 0;
    kb_h5_quiet();
    if (H5Lexists(fid, "diagnoses", H5P_DEFAULT) <= 0 || (g = H5Gopen2(fid, "diagnoses", H5P_DEFAULT)) < 0)
        return kb_error(KB_ENOENT, "the file has no /diagnoses (run kneebench diagnose --save first)");
    H5Literate(g, H5_INDEX_NAME, H5_ITER_INC, &idx, add_name, &c);
    H5Gclose(g);
    if (c.n == 0)
        return kb_error(KB_ENOENT, "/diagnoses holds no diagnosis (run kneebench diagnose --save first)");
    if (c.n > 1)
        return kb_error(KB_EINVAL, "/diagnoses holds %d diagnoses (%s): name one with --group", c.n, c.all);
    snprintf(name, len, "%s", c.first);
    return KB_OK;
}

int kb_ext_read(kb_file *f, const char *name, kb_ext_model *m)
{
    hid_t fid = (hid_t)kb_file_hid(f), x;
    char path[160], what[200], base[32], effects[512];
    long long order, hw;
    int rc;
    kb_h5_quiet();
    memset(m, 0, sizeof *m);
    snprintf(path, sizeof path, "/diagnoses/%s", name);
    snprintf(what, sizeof what, "%s/extended", path);
    if (H5Lexists(fid, "diagnoses", H5P_DEFAULT) <= 0)
        return kb_error(KB_ENOENT, "the file has no /diagnoses (run kneebench diagnose --save first)");
    if (H5Lexists(fid, path, H5P_DEFAULT) <= 0)
        return kb_error(KB_ENOENT, "the file has no diagnosis %s (kneebench diagnose --save %s)", path, name);
    if (H5Lexists(fid, what, H5P_DEFAULT) <= 0)
        return kb_error(KB_ENOENT, "%s has no extended model: it was saved by an older kneebench, which kept the "
                                   "causes but not the base coefficients refitted with them (kneebench diagnose "
                                   "--save again)", path);
    if ((x = H5Gopen2(fid, what, H5P_DEFAULT)) < 0)
        return kb_h5_fail(KB_EFORMAT, "cannot open %s", what);
    rc = kb_h5_attr_get_string(x, "base_model", base, sizeof base, what);
    if (!rc && (rc = kb_model_parse(base, &m->kind)))
        kb_error_prefix(rc, "%s: ", what);
    if (!rc) rc = kb_h5_attr_get_string(x, "effects", effects, sizeof effects, what);
    if (!rc) rc = kb_h5_attr_get_double(x, "v0_m_per_s", &m->sw.v0, what);
    if (!rc) rc = kb_h5_attr_get_double(x, "x0_m", &m->sw.x0, what);
    if (!rc) rc = kb_h5_attr_get_double(x, "x_hy_m", &m->sw.x_hy, what);
    if (!rc) rc = kb_h5_attr_get_double(x, "k_set_per_s", &m->sw.k_set, what);
    if (!rc) rc = kb_h5_attr_get_double(x, "k_reset_per_s", &m->sw.k_reset, what);
    if (!rc) rc = kb_h5_attr_get_int(x, "sg_order", &order, what);
    if (!rc) rc = kb_h5_attr_get_int(x, "sg_half_window", &hw, what);
    if (!rc && kb_h5_attr_exists(x, "n_folds")) {
        long long nf;
        if (!(rc = kb_h5_attr_get_int(x, "n_folds", &nf, what)))
            m->nfolds = (int)nf;
    }
    if (!rc && kb_h5_attr_exists(x, "sg_order_linear")) { /* older files: one degree */
        long long ol;
        if (!(rc = kb_h5_attr_get_int(x, "sg_order_linear", &ol, what)))
            m->sg_order_linear = (int)ol;
    } else
        m->sg_order_linear = (int)order;
    if (!rc) {
        m->sg_order = (int)order;
        m->sg_half_window = (int)hw;
        rc = read_effects(x, m, effects, what);
    }
    if (!rc) {
        read_ctx r = {m, what, KB_OK};
        hsize_t idx = 0;
        if (H5Literate(x, H5_INDEX_NAME, H5_ITER_INC, &idx, read_one_group, &r) < 0 && !r.rc)
            r.rc = kb_h5_fail(KB_EFORMAT, "%s: cannot list its dial settings", what);
        rc = r.rc;
        if (!rc && m->ngroups == 0)
            rc = kb_error(KB_EFORMAT, "%s has no dial setting", what);
    }
    if (!rc && (rc = kb_switch_check(&m->sw)))
        kb_error_prefix(rc, "%s: ", what);
    H5Gclose(x);
    return rc;
}

/* ---- prediction ------------------------------------------------------------------- */

/* The cylinder's force at one sample before the lag: base with the drift of its damping
 * (what = KB_EXT_ALL), then the effects in the order of kb_extended.h. */
static double cylinder_force(const kb_ext_model *m, const double *coef, int what, const double *W, double t, double x,
                             double v, double vd, double a, double w)
{
    const kb_ext_effects *fx = &m->fx;
    int np = kb_model_nphases(m->kind);
    double drift = what == KB_EXT_ALL && (fx->present & (1u << KB_EFFECT_VISCOSITY)) ? 1.0 + fx->beta * t : 1.0, F = 0;
    for (int p = 0; p < np; p++)
        F += W[p] * (coef[3 * p] * drift * vd + coef[3 * p + 1] * x + coef[3 * p + 2]);
    if (fx->present & (1u << KB_EFFECT_COULOMB))
        F += fx->Fc * tanh(v / fx->vc);
    double av = m->abs_v0 > 0 ? v * tanh(v / m->abs_v0) : fabs(v);
    if (fx->present & (1u << KB_EFFECT_ASYMMETRIC)) {
        double T = tanh(v / fx->vc_asym), aT = tanh(av / fx->vc_asym); /* aT = |T| when exact */
        F += m->abs_v0 > 0 ? fx->Fc_plus * 0.5 * (T + aT) + fx->Fc_minus * 0.5 * (T - aT)
                           : fx->Fc_plus * (T > 0 ? T : 0) + fx->Fc_minus * (T < 0 ? T : 0);
    }
    if (fx->present & (1u << KB_EFFECT_QUADRATIC))
        for (int p = 0; p < np; p++)
            F += fx->q[p] * W[p] * v * av;
    if (fx->present & (1u << KB_EFFECT_INERTIA))
        F += fx->m * a;
    if (fx->present & (1u << KB_EFFECT_STIFFNESS2))
        F += fx->k2 * x * x;
    if (fx->present & (1u << KB_EFFECT_HYSTERESIS))
        F += fx->Fh * w;
    return F;
}

static double sensor_force(const kb_ext_effects *fx, double t)
{
    double F = 0;
    if (fx->present & (1u << KB_EFFECT_OFFSET_DRIFT))
        F += fx->d * t;
    if (fx->present & (1u << KB_EFFECT_MAINS_HUM))
        F += fx->A * sin(2 * M_PI * fx->f * t + fx->phi);
    return F;
}

int kb_ext_predict(const kb_ext_model *m, const double *coef, int what, size_t n, size_t i0, const double *t,
                   const double *x, const double *v, const double *vd, const double *a, double *F, double *L,
                   double *w, double *y)
{
    int np = kb_model_nphases(m->kind), lag = (m->fx.present & (1u << KB_EFFECT_FORCE_LAG)) && m->fx.tau_lag > 0;
    int dahl = (m->fx.present & (1u << KB_EFFECT_HYSTERESIS)) != 0;
    double *W = malloc(sizeof(double) * (size_t)np * (n ? n : 1)), *Lw = malloc(sizeof(double) * (n ? n : 1));
    int rc = W && Lw ? KB_OK : kb_error(KB_ENOMEM, "extended model: out of memory");
    if (!rc)
        rc = kb_model_weights(m->kind, &m->sw, n, t, x, v, W, Lw);
    double wd = 0, yl = 0, uprev = 0;
    for (size_t i = 0; i < n && !rc; i++) {
        if (dahl && i > 0)
            wd = kb_dahl_step(wd, x[i] - x[i - 1], m->fx.rho);
        double u = cylinder_force(m, coef, what, W + i * (size_t)np, t[i], x[i], v[i], vd ? vd[i] : v[i], a ? a[i] : 0,
                                  wd);
        if (!lag || i <= i0)
            yl = u;
        else { /* kbd_lag_filter's step, the same operations */
            double dt = t[i] - t[i - 1], al = exp(-dt / m->fx.tau_lag);
            yl = al * yl + u - al * uprev - (u - uprev) * (m->fx.tau_lag / dt) * (1.0 - al);
        }
        uprev = u;
        F[i] = yl + (what == KB_EXT_ALL ? sensor_force(&m->fx, t[i]) : 0);
        if (L)
            L[i] = Lw[i];
        if (w)
            w[i] = wd;
        if (y)
            y[i] = yl;
    }
    free(W);
    free(Lw);
    return rc;
}
