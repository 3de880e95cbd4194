/* kb_export_target.c — the identified knee handed to simulators (kb_export.h,
 * kneebench-export(1)): the spec and its checks, the numeric evaluator, and the one
 * table of targets the renderers are reached through. The graph, its differentiation
 * and each renderer have a file of their own (kb_export_graph.h lists them). */
#include "kb_export.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_export_graph.h"

void kb_export_spec_init(kb_export_spec *s)
{
    memset(s, 0, sizeof *s);
    snprintf(s->name, sizeof s->name, "knee");
    s->kind = KB_MODEL_4PHASE;
    s->sw_fit = kb_switch_default();
    s->smooth = 1;
    s->geom = kb_geometry_default();
    s->angle_sign = 1;
    snprintf(s->coordinate, sizeof s->coordinate, "knee_angle_r");
    snprintf(s->joint, sizeof s->joint, "knee");
    snprintf(s->version, sizeof s->version, "unknown");
}

static int kb_is_ident(const char *p)
{
    if (!*p || !(*p == '_' || (*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z')))
        return 0;
    for (; *p; p++)
        if (!(*p == '_' || (*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9')))
            return 0;
    return 1;
}

/* The extended model's parameters the export uses: finite, and the scales positive. */
static int kb_fx_check(const kb_export_spec *s)
{
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        const kb_ext_fx *x = kbx_has(s, e);
        for (int k = 0; x && k < kb_ext_nparams(x); k++) {
            const kb_ext_param *p = &x->param[k];
            const double *v = s->fx.v[e][k];
            for (int ph = 0; ph < (p->per_phase ? kb_model_nphases(s->kind) : 1); ph++) {
                if (!isfinite(v[ph]))
                    return kb_error(KB_ENUMERIC, "export: %s's %s is not finite", kb_effect_name((kb_effect)e),
                                    p->name);
                if (p->positive && !(v[ph] > 0))
                    return kb_error(KB_EINVAL, "export: %s's %s must be > 0, not %g", kb_effect_name((kb_effect)e),
                                    p->name, v[ph]);
            }
        }
        if (x && kbx_fx_state(x) && (!x->xterm || !x->c_step || !x->state_cname))
            return kb_error(KB_EINVAL,
                            "export: effect %s has a state but no export term, step or state name in "
                            "the effects table (src/diagnose/effects.c, .ext)",
                            kb_effect_name((kb_effect)e));
        if (x && x->stage == KB_EXT_CYLINDER && !x->xterm)
            return kb_error(KB_EINVAL,
                            "export: effect %s has no export term in the effects table "
                            "(src/diagnose/effects.c, .ext.xterm)",
                            kb_effect_name((kb_effect)e));
    }
    return KB_OK;
}

int kb_export_spec_check(const kb_export_spec *s)
{
    kb_switch_params sw = kb_export_switch(s);
    int rc;
    if (!kb_is_ident(s->name) || strlen(s->name) > 40)
        return kb_error(KB_EINVAL, "export name '%s' is not a C identifier of at most 40 characters", s->name);
    if (s->kind != KB_MODEL_2PHASE && s->kind != KB_MODEL_4PHASE)
        return kb_error(KB_EINVAL, "export: model %s cannot be exported (2phase or 4phase)", kb_model_name(s->kind));
    if (s->angle_sign != 1 && s->angle_sign != -1)
        return kb_error(KB_EINVAL, "export: angle sign must be +1 or -1, not %g", s->angle_sign);
    if (!isfinite(s->angle_offset) || fabs(s->angle_offset) > M_PI)
        return kb_error(KB_EINVAL, "export: angle offset %g rad is not within +-pi", s->angle_offset);
    if (!(s->smooth >= 1) || !(s->smooth <= 1000))
        return kb_error(KB_EINVAL, "export: smoothing factor %g is not in [1, 1000] (it widens v0 and x0)", s->smooth);
    if (s->latch_fixed && !(s->latch_value >= 0 && s->latch_value <= 1))
        return kb_error(KB_EINVAL, "export: a fixed latch must be in [0, 1], not %g", s->latch_value);
    if ((rc = kb_geometry_check(&s->geom)) || (rc = kb_switch_check(&sw)))
        return rc;
    /* names go into XML attributes and comments: checked like any input (bad data) */
    if ((rc = kb_name_check(KB_NAME_COORDINATE, s->coordinate)))
        return kb_error_prefix(rc, "export: --coordinate: ");
    if ((rc = kb_name_check(KB_NAME_JOINT, s->joint)))
        return kb_error_prefix(rc, "export: --joint: ");
    if (s->model_group[0] && (rc = kb_name_check(KB_NAME_GROUP, s->model_group)))
        return kb_error_prefix(rc, "export: --group: ");
    for (int i = 0; i < 3 * kb_model_nphases(s->kind); i++)
        if (!isfinite(s->coef[i]))
            return kb_error(KB_ENUMERIC, "export: coefficient %d is not finite", i);
    return s->extended ? kb_fx_check(s) : KB_OK;
}

/* ---- the targets ------------------------------------------------------------------ */

/* One generated file of a target: NAME<suffix>, written by fn. */
typedef struct kb_export_part {
    const char *suffix;
    kb_renderer fn;
} kb_export_part;

#define KB_EXPORT_MAX_PARTS 6

/* A target (the GSL / libmodbus pattern of a const backend table): everything that
 * differs between targets is a row here, so a new target is a renderer file and a row,
 * and the name table, the error naming the known targets and the files written cannot
 * disagree. The c target's NAME.h and NAME.c come with mex and mujoco too, because
 * their glue only calls it. stateless_only: a model with a state, or one using the
 * acceleration, is refused with refuse's error (it says what and the ways out). */
typedef struct kb_export_backend {
    const char *name; /* --target */
    kb_export_target target;
    kb_export_part files[KB_EXPORT_MAX_PARTS]; /* in the order written; ends at NULL */
    int stateless_only;
    int (*refuse)(const kb_render *r);
} kb_export_backend;

static const kb_export_backend kb_backends[] = {
    {.name = "c",
     .target = KB_EXPORT_C,
     .files = {{".h", kbx_render_h}, {".c", kbx_render_c}, {".json", kbx_render_json}}},
    {.name = "mex",
     .target = KB_EXPORT_MEX,
     .files = {{".h", kbx_render_h}, {".c", kbx_render_c}, {"_mex.c", kbx_render_mex}, {".json", kbx_render_json}}},
    {.name = "opensim",
     .target = KB_EXPORT_OPENSIM,
     .files = {{"_forceset.xml", kbx_render_opensim}, {".json", kbx_render_json}},
     .stateless_only = 1,
     .refuse = kbx_opensim_refuse},
    {.name = "mujoco",
     .target = KB_EXPORT_MUJOCO,
     .files = {{".h", kbx_render_h},
               {".c", kbx_render_c},
               {"_mujoco.h", kbx_render_mujoco_h},
               {"_mujoco.c", kbx_render_mujoco_c},
               {"_actuator.xml", kbx_render_mujoco_xml},
               {".json", kbx_render_json}}},
    /* the complex-step twin is for verification only: no sidecar */
    {.name = "c-complex", .target = KB_EXPORT_C_COMPLEX, .files = {{"_cs.c", kbx_render_cs}}},
};
#define KB_NBACKENDS (sizeof kb_backends / sizeof kb_backends[0])

static const kb_export_backend *kb_backend(kb_export_target t)
{
    for (size_t i = 0; i < KB_NBACKENDS; i++)
        if (kb_backends[i].target == t)
            return &kb_backends[i];
    return NULL;
}

int kb_export_target_parse(const char *name, kb_export_target *t)
{
    char known[256] = "";
    for (size_t i = 0; i < KB_NBACKENDS; i++) {
        if (!strcmp(name, kb_backends[i].name)) {
            *t = kb_backends[i].target;
            return KB_OK;
        }
        size_t u = strlen(known);
        snprintf(known + u, sizeof known - u, "%s%s", i ? ", " : "", kb_backends[i].name);
    }
    return kb_error(KB_EINVAL, "unknown target '%s' (known: %s)", name, known);
}

int kb_export_eval_n(const kb_export_spec *s, const double *u, double *y, double *jac, int *nin, int *nout)
{
    xmodel m;
    int rc = kb_export_spec_check(s);
    if (rc || (rc = kbx_model_build(s, &m)))
        return rc;
    double in[V_COUNT] = {0}, *v = malloc(sizeof(double) * (size_t)m.g.nn);
    if (!v) {
        kbx_model_free(&m);
        return kb_error(KB_ENOMEM, "export: out of memory");
    }
    for (int j = 0; j < m.nin; j++)
        in[j < 3 ? V_Q + j : m.svar[j - 3]] = u[j];
    kbx_eval(&m.g, in, v);
    for (int i = 0; i < m.nout; i++) {
        y[i] = v[m.yq[i]];
        for (int j = 0; jac && j < m.nin; j++)
            jac[m.nin * i + j] = v[m.jac_q[i][j]];
    }
    *nin = m.nin;
    *nout = m.nout;
    free(v);
    kbx_model_free(&m);
    return KB_OK;
}

int kb_export_eval(const kb_export_spec *s, const double *u, double *y, double *jac)
{
    double yy[KB_EXPORT_MAX_NOUT], J[KB_EXPORT_MAX_NOUT * KB_EXPORT_MAX_NIN];
    int nin, nout, rc;
    if (s->extended)
        return kb_error(KB_EINVAL, "kb_export_eval: an extended model has more states (kb_export_eval_n)");
    if ((rc = kb_export_eval_n(s, u, yy, J, &nin, &nout)))
        return rc;
    y[0] = yy[0];
    y[1] = nout > 1 ? yy[1] : 0;
    if (jac)
        for (int i = 0; i < 2; i++)
            for (int j = 0; j < 4; j++)
                jac[4 * i + j] = i < nout && j < nin ? J[nin * i + j] : 0;
    return KB_OK;
}

/* ---- rendering ------------------------------------------------------------------- */

/* The render context of a checked spec: its model built and its ports named. */
static int kb_render_init(kb_render *r, const kb_export_spec *s)
{
    memset(r, 0, sizeof *r);
    r->s = s;
    for (size_t i = 0; s->name[i] && i + 1 < sizeof r->up; i++)
        r->up[i] = (char)(s->name[i] >= 'a' && s->name[i] <= 'z' ? s->name[i] - 32 : s->name[i]);
    int rc = kbx_model_build(s, &r->m);
    if (!rc)
        kbx_render_ports(r);
    return rc;
}

/* The backend's refusal when a stateless-only target meets a state or the
 * acceleration (the moment's dependence on qdd: the inertia term). */
static int kb_backend_check(const kb_export_backend *be, const kb_render *r)
{
    if (!be->stateless_only || (!r->m.stateful && !kbx_uses(&r->m.g, r->m.yq[0], V_QDD)))
        return KB_OK;
    return be->refuse(r);
}

int kb_export_render(const kb_export_spec *s, kb_export_target t, kb_export_file **files, size_t *nfiles)
{
    const kb_export_backend *be = kb_backend(t);
    kb_render r;
    int rc;
    *files = NULL;
    *nfiles = 0;
    if (!be)
        return kb_error(KB_EINVAL, "export: unknown target %d", (int)t);
    if ((rc = kb_export_spec_check(s)) || (rc = kb_render_init(&r, s)))
        return rc;
    rc = kb_backend_check(be, &r);
    for (int i = 0; !rc && i < KB_EXPORT_MAX_PARTS && be->files[i].suffix; i++)
        rc = kbx_emit(files, nfiles, &r, be->files[i].suffix, be->files[i].fn);
    kbx_model_free(&r.m);
    if (rc) {
        kb_export_files_free(*files, *nfiles);
        *files = NULL;
        *nfiles = 0;
    }
    return rc;
}

void kb_export_files_free(kb_export_file *files, size_t nfiles)
{
    for (size_t i = 0; i < nfiles; i++)
        free(files[i].text);
    free(files);
}
