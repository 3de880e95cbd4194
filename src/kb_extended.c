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
#include "kb_ext_fx.h"
#include "kb_h5.h"

/* Each effect's parameters are its extended part in the effects table (kb_ext_fx.h):
 * one loop reads, writes or sets them all. An effect without that part, or a
 * parameter it does not list, is an error naming it: a diagnosis is never exported
 * without one of its causes. */
static int ext_of(kb_effect e, const kb_ext_fx **x)
{
    if (!(*x = kb_effect_ext(e)))
        return kb_error(KB_EINVAL, "effect %s has no extended model (its entry in src/diagnose/effects.c has no .ext)",
                        kb_effect_name(e));
    return KB_OK;
}

/* How many values parameter p has in the model, and the name of the one of phase ph:
 * "q" with one phase, "q_<phase>" with several. */
static int param_count(kb_model_kind kind, const kb_ext_param *p) { return p->per_phase ? kb_model_nphases(kind) : 1; }

static void param_name(kb_model_kind kind, const kb_ext_param *p, int ph, char *out, size_t len)
{
    if (!p->per_phase || kb_model_nphases(kind) == 1)
        snprintf(out, len, "%s", p->name);
    else
        snprintf(out, len, "%s_%s", p->name, kb_model_phase_name(kind, ph));
}

int kb_ext_fx_set(kb_model_kind kind, kb_ext_effects *fx, kb_effect e, const char *name, double v)
{
    const kb_ext_fx *x;
    int rc = ext_of(e, &x);
    if (rc)
        return rc;
    fx->present |= KB_EFFECT_BIT(e);
    if (x->sw_only) /* the switch effects' own parameters are in the switch constants */
        return KB_OK;
    for (int k = 0; k < kb_ext_nparams(x); k++)
        for (int ph = 0; ph < param_count(kind, &x->param[k]); ph++) {
            char nm[40];
            param_name(kind, &x->param[k], ph, nm, sizeof nm);
            if (!strcmp(nm, name)) {
                kb_ext_value(fx, e, k)[ph] = v;
                return KB_OK;
            }
        }
    return kb_error(KB_EINVAL, "effect %s: parameter %s is not in its extended model (src/diagnose/effects.c, .ext.param)",
                    kb_effect_name(e), name);
}

int kb_ext_in_knee(kb_effect e)
{
    const kb_ext_fx *x = kb_effect_ext(e);
    return x && x->in_knee;
}

void kb_ext_why_not(kb_effect e, const kb_ext_effects *fx, char *out, size_t len)
{
    const kb_ext_fx *x = kb_effect_ext(e);
    if (x && x->why_not)
        x->why_not(fx, out, len);
    else
        snprintf(out, len, "%s", kb_effect_name(e));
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
        int rc = KB_OK;
        m->fx.present |= KB_EFFECT_BIT(e->effect);
        for (int k = 0; k < e->nparam && !rc; k++)
            rc = kb_ext_fx_set(m->kind, &m->fx, e->effect, e->param[k].name, e->param[k].value);
        if (rc)
            return rc;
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
/* its parameters as attributes, their units listed in units */
static int write_params(hid_t g, kb_model_kind kind, const kb_ext_effects *fx, kb_effect e, char *units, size_t len)
{
    const kb_ext_fx *x;
    int rc = ext_of(e, &x);
    for (int k = 0; !rc && !x->sw_only && k < kb_ext_nparams(x); k++)
        for (int ph = 0; ph < param_count(kind, &x->param[k]) && !rc; ph++) {
            char nm[40];
            size_t u = strlen(units);
            param_name(kind, &x->param[k], ph, nm, sizeof nm);
            snprintf(units + u, len - u, "%s%s [%s]", u ? ", " : "", nm, x->param[k].unit);
            rc = kb_h5_attr_set_double(g, nm, fx->v[e][k][ph]);
        }
    return rc;
}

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
        rc = write_params(g, kind, fx, (kb_effect)e, units, sizeof units);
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

static int read_params(hid_t g, kb_ext_model *m, kb_effect e, const char *what)
{
    const kb_ext_fx *x;
    int rc = ext_of(e, &x);
    for (int k = 0; !rc && !x->sw_only && k < kb_ext_nparams(x); k++)
        for (int ph = 0; ph < param_count(m->kind, &x->param[k]) && !rc; ph++) {
            char nm[40];
            param_name(m->kind, &x->param[k], ph, nm, sizeof nm);
            rc = kb_h5_attr_get_double(g, nm, kb_ext_value(&m->fx, e, k) + ph, what);
        }
    return rc;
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
        rc = read_params(g, m, e, what);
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

/* The effects present at a stage, in the table's order (the order of kb_extended.h). */
static int at_stage(const kb_ext_model *m, int e, kb_ext_stage st, const kb_ext_fx **x)
{
    return (m->fx.present & KB_EFFECT_BIT(e)) && (*x = kb_effect_ext((kb_effect)e)) && (*x)->stage == st;
}

/* The cylinder's force at one sample before the lag: base with the drift of its damping
 * (what = KB_EXT_ALL), then the effects. */
static double cylinder_force(const kb_ext_model *m, const double *coef, int what, double vd, const kb_ext_at *s)
{
    const kb_ext_fx *x;
    double drift = 1.0, F = 0;
    for (int e = 0; e < KB_EFFECT_COUNT && what == KB_EXT_ALL; e++)
        if (at_stage(m, e, KB_EXT_DAMPING, &x))
            drift *= x->factor(&m->fx, s->t);
    for (int p = 0; p < s->np; p++)
        F += s->W[p] * (coef[3 * p] * drift * vd + coef[3 * p + 1] * s->x + coef[3 * p + 2]);
    for (int e = 0; e < KB_EFFECT_COUNT; e++)
        if (at_stage(m, e, KB_EXT_CYLINDER, &x))
            F = x->add(&m->fx, s, F);
    return F;
}

static double sensor_force(const kb_ext_model *m, const kb_ext_at *s)
{
    const kb_ext_fx *x;
    double F = 0;
    for (int e = 0; e < KB_EFFECT_COUNT; e++)
        if (at_stage(m, e, KB_EXT_SENSOR, &x))
            F = x->add(&m->fx, s, F);
    return F;
}

/* Every effect the model has must have its extended part (KB_EINVAL naming it); the
 * lag, if any; the effect whose state is reported as w (the first that has one). */
static int predict_parts(const kb_ext_model *m, const kb_ext_fx **lag, int *zout)
{
    *lag = NULL;
    *zout = -1;
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        const kb_ext_fx *x;
        int rc;
        if (!(m->fx.present & KB_EFFECT_BIT(e)))
            continue;
        if ((rc = ext_of((kb_effect)e, &x)))
            return rc;
        if (x->stage == KB_EXT_LAG)
            *lag = x;
        if (x->advance && *zout < 0)
            *zout = e;
    }
    return KB_OK;
}

/* The states over the interval ending at sample i (0 at sample 0). */
static void advance_states(const kb_ext_model *m, const double *x, size_t i, double *z)
{
    for (int e = 0; e < KB_EFFECT_COUNT && i > 0; e++) {
        const kb_ext_fx *p;
        if ((m->fx.present & KB_EFFECT_BIT(e)) && (p = kb_effect_ext((kb_effect)e)) && p->advance)
            z[e] = p->advance(&m->fx, z[e], x[i] - x[i - 1]);
    }
}

int kb_ext_predict(const kb_ext_model *m, const double *coef, int what, size_t n, size_t i0, const double *t,
                   const double *x, const double *v, const double *vd, const double *a, double *F, double *L,
                   double *w, double *y)
{
    int np = kb_model_nphases(m->kind), zw;
    const kb_ext_fx *lag;
    double *W = malloc(sizeof(double) * (size_t)np * (n ? n : 1)), *Lw = malloc(sizeof(double) * (n ? n : 1));
    int rc = W && Lw ? KB_OK : kb_error(KB_ENOMEM, "extended model: out of memory");
    if (!rc)
        rc = predict_parts(m, &lag, &zw);
    if (!rc)
        rc = kb_model_weights(m->kind, &m->sw, n, t, x, v, W, Lw);
    double z[KB_EFFECT_COUNT] = {0}, yl = 0, uprev = 0;
    for (size_t i = 0; i < n && !rc; i++) {
        advance_states(m, x, i, z);
        kb_ext_at s = {.t = t[i], .x = x[i], .v = v[i], .a = a ? a[i] : 0, .smooth = m->abs_v0 > 0,
                       .W = W + i * (size_t)np, .np = np, .z = z};
        s.av = m->abs_v0 > 0 ? v[i] * tanh(v[i] / m->abs_v0) : fabs(v[i]);
        double u = cylinder_force(m, coef, what, vd ? vd[i] : v[i], &s);
        yl = !lag || i <= i0 ? u : lag->filter(&m->fx, yl, uprev, u, t[i] - t[i - 1]);
        uprev = u;
        F[i] = yl + (what == KB_EXT_ALL ? sensor_force(m, &s) : 0);
        if (L)
            L[i] = Lw[i];
        if (w)
            w[i] = zw >= 0 ? z[zw] : 0;
        if (y)
            y[i] = yl;
    }
    free(W);
    free(Lw);
    return rc;
}
