/* kb_export_model.c — the knee model built once as an expression graph from a spec
 * (SPEC §4 switches and latch, §2 geometry, thesis Eq. 5.2–5.6, the extended model's
 * effects from the effects table), at the joint and at the piston, with its Jacobians:
 * what every target and kb_export_eval are generated from (kb_export_graph.h). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_export_graph.h"

/* The switches the exported model runs with: the fitted ones, their smoothing widths
 * scaled (kb_export.h). Here, beside the model built from them, so that every file of
 * the exporter reaches it downward. */
kb_switch_params kb_export_switch(const kb_export_spec *s)
{
    kb_switch_params sw = s->sw_fit;
    sw.v0 *= s->smooth;
    sw.x0 *= s->smooth;
    return sw;
}


const char *kbx_cname(int var)
{
    static const char *const in[V_FX0] = {"q", "qd", "qdd", "L", "x", "xd", "xdd"};
    return var < V_FX0 ? in[var] : kb_effect_ext((kb_effect)(var - V_FX0))->state_cname;
}

/* The extended part of effect e when the model exports it (the knee's effects). */
const kb_ext_fx *kbx_has(const kb_export_spec *s, int e)
{
    const kb_ext_fx *x;
    if (!s->extended || !(s->fx.present & KB_EFFECT_BIT(e)) || !(x = kb_effect_ext((kb_effect)e)) || !x->in_knee)
        return NULL;
    return x;
}

/* ... at stage st */
const kb_ext_fx *kbx_has_at(const kb_export_spec *s, int e, kb_ext_stage st)
{
    const kb_ext_fx *x = kbx_has(s, e);
    return x && x->stage == st ? x : NULL;
}

/* Piston outputs of xmodel_piston; sdot: each effect state's derivative. */
typedef struct xpiston {
    int F, fcyl, ra, rb, Ldot, sdot[KB_EFFECT_COUNT];
} xpiston;

/* |v| as exported: exact (as diagnose computes it) unless the switches are widened
 * (--smooth), then v tanh(v / v0) with the widened flexion switch scale v0, so that
 * every sign in the model is smoothed on the same scale (kneebench-export(1)). */
static int xabs_v(xg *g, const kb_export_spec *s, int V, int v0)
{
    return s->smooth == 1 ? xfn(g, X_ABS, V) : xmul(g, V, xfn(g, X_TANH, xdiv(g, V, v0)));
}

/* The extended model's effects at the piston (kb_extended.h): their force, added to
 * the base's before the lag, in the table's order; their states' derivatives. */
static int xmodel_effects(xg *g, const kb_export_spec *s, int X, int V, int A, const int *zn, const int *w, int v0,
                          int *sdot)
{
    kb_xb b = kbx_ops(g);
    int f = xc(g, 0), av = xabs_v(g, s, V, v0), np = kb_model_nphases(s->kind);
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        const kb_ext_fx *x = kbx_has_at(s, e, KB_EXT_CYLINDER);
        kb_xin in = {X, V, A, av, w, np, s->kind, -1, zn[e]};
        if (x && x->xterm)
            f = x->xterm(&b, &s->fx, &in, f, &sdot[e]);
    }
    return f;
}

/* Piston force (SPEC §4, the same operations in the same order as kb_model.c): the
 * switches S1, H, R, the latch rates a = k_set H, b = k_reset R (1 - S1) and
 * dL/dt = a (1 - L) - b L, the phase weights and F = sum_p W_p (c_p xd + k_p x + f_p);
 * the extended model's effects added, then the force lag dy/dt = (F - y)/tau, the
 * knee feeling y. */
static void xmodel_piston(xmodel *m, const kb_export_spec *s, int X, int V, int A, int L, const int *zn, xpiston *o)
{
    xg *g = &m->g;
    kb_switch_params sw = kb_export_switch(s);
    int one = xc(g, 1), half = xc(g, 0.5), w[KB_MODEL_MAX_PHASES], np = kb_model_nphases(s->kind);
    int v0 = xk(g, "v0", sw.v0), x0 = xk(g, "x0", sw.x0), xhy = xk(g, "x_hy", sw.x_hy),
        xr = xk(g, "x_r", sw.x_hy + 4.0 * sw.x0), kset = xk(g, "k_set", sw.k_set),
        kreset = xk(g, "k_reset", sw.k_reset);
    int s1 = xmul(g, half, xadd(g, one, xfn(g, X_TANH, xdiv(g, V, v0))));
    int H = xmul(g, half, xsub(g, one, xfn(g, X_TANH, xdiv(g, xsub(g, X, xhy), x0))));
    int R = xmul(g, half, xadd(g, one, xfn(g, X_TANH, xdiv(g, xsub(g, X, xr), x0))));
    o->ra = xmul(g, kset, H);
    o->rb = xmul(g, xmul(g, kreset, R), xsub(g, one, s1));
    o->Ldot = xsub(g, xmul(g, o->ra, xsub(g, one, L)), xmul(g, o->rb, L));
    for (int e = 0; e < KB_EFFECT_COUNT; e++)
        o->sdot[e] = -1;
    if (s->kind == KB_MODEL_2PHASE) {
        w[1] = xmul(g, s1, xsub(g, one, L));
        w[0] = xsub(g, one, w[1]);
    } else if (s->kind == KB_MODEL_4PHASE) {
        int s8 = xsub(g, one, H);
        w[0] = xmul(g, xmul(g, s1, xsub(g, one, L)), s8);
        w[1] = xmul(g, xmul(g, s1, L), s8);
        w[2] = xmul(g, xsub(g, one, s1), s8);
        w[3] = xsub(g, one, s8);
    } else {
        w[0] = one;
    }
    int f = xc(g, 0);
    for (int p = 0; p < np; p++) {
        char cn[3][40];
        static const char *const suffix[3] = {"c", "k", "f"};
        for (int j = 0; j < 3; j++)
            snprintf(cn[j], sizeof cn[j], "%s_%s", kb_model_phase_name(s->kind, p), suffix[j]);
        int c = xk(g, cn[0], s->coef[3 * p]), k = xk(g, cn[1], s->coef[3 * p + 1]),
            ff = xk(g, cn[2], s->coef[3 * p + 2]);
        f = xadd(g, f, xmul(g, w[p], xadd(g, xadd(g, xmul(g, c, V), xmul(g, k, X)), ff)));
    }
    if (s->extended)
        f = xadd(g, f, xmodel_effects(g, s, X, V, A, zn, w, v0, o->sdot));
    o->fcyl = o->F = f;
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        const kb_ext_fx *x = kbx_has_at(s, e, KB_EXT_LAG);
        kb_xb b = kbx_ops(g);
        kb_xin in = {X, V, A, -1, w, np, s->kind, f, zn[e]};
        if (x)
            o->F = x->xterm(&b, &s->fx, &in, o->F, &o->sdot[e]);
    }
}

/* Outputs of one level: the force or moment, then the derivative of each state. */
static void xmodel_outputs(const xmodel *m, const xpiston *o, int first, int *y)
{
    y[0] = first;
    for (int k = 0; k < m->nstate; k++)
        y[1 + k] = m->svar[k] == V_L ? o->Ldot : o->sdot[m->svar[k] - V_FX0];
}

/* Joint level (thesis Eq. 5.4–5.6 as kb_geometry.c computes them): theta = sign q +
 * offset, alpha = theta + pi/2, x = bc(alpha) - bc(pi/2), xd = dbc/dalpha thetad,
 * xdd = dxd/dt by the chain rule, moment on q = sign (-F dbc/dalpha). */
static void xmodel_joint(xmodel *m, const kb_export_spec *s, int L, const int *zn)
{
    xg *g = &m->g;
    int Q = xvar(g, V_Q), QD = xvar(g, V_QD), QDD = xvar(g, V_QDD), neg = s->angle_sign < 0;
    int th = neg ? xneg(g, Q) : Q, thd = neg ? xneg(g, QD) : QD;
    if (s->angle_offset != 0)
        th = xadd(g, th, xk(g, "angle_offset", s->angle_offset));
    int ac = xk(g, "ac", s->geom.ac), ab = xk(g, "ab", s->geom.ab);
    int alpha = xadd(g, th, xc(g, 1.57079632679489661923)); /* M_PI_2 */
    int bc = xfn(g, X_SQRT,
                 xsub(g, xadd(g, xmul(g, ac, ac), xmul(g, ab, ab)),
                      xmul(g, xmul(g, xmul(g, xc(g, 2), ac), ab), xfn(g, X_COS, alpha))));
    int bc0 = xk(g, "bc0", kb_geometry_bc(&s->geom, M_PI_2));
    int dxdth = xdiv(g, xmul(g, xmul(g, ac, ab), xfn(g, X_SIN, alpha)), bc);
    m->xq = xsub(g, bc, bc0);
    m->vq = xmul(g, dxdth, thd);
    m->aq = xadd(g, xmul(g, kbx_diff(g, m->vq, V_Q), QD), xmul(g, kbx_diff(g, m->vq, V_QD), QDD));
    xpiston o;
    xmodel_piston(m, s, m->xq, m->vq, m->aq, L, zn, &o);
    int M = xmul(g, xneg(g, o.F), dxdth);
    xmodel_outputs(m, &o, neg ? xneg(g, M) : M, m->yq);
}

int kbx_model_build(const kb_export_spec *s, xmodel *m)
{
    memset(m, 0, sizeof *m);
    m->g.n = calloc(XG_MAX, sizeof(xnode));
    if (!m->g.n)
        return kb_error(KB_ENOMEM, "export: out of memory");
    xg *g = &m->g;
    if (!s->latch_fixed)
        m->svar[m->nstate++] = V_L;
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        const kb_ext_fx *x = kbx_has(s, e);
        if (!x || !kbx_fx_state(x))
            continue;
        if (m->nstate == 3) {
            free(g->n);
            g->n = NULL;
            return kb_error(KB_EINVAL, "export: %s would be a third effect state (the targets carry the latch and two)",
                            kb_effect_name((kb_effect)e));
        }
        m->svar[m->nstate++] = V_FX0 + e;
    }
    m->stateful = m->nstate > 0;
    m->nin = 3 + m->nstate;
    m->nout = 1 + m->nstate;
    int L = s->latch_fixed ? xk(g, "L_fixed", s->latch_value) : xvar(g, V_L);
    int zn[KB_EFFECT_COUNT];
    for (int e = 0; e < KB_EFFECT_COUNT; e++)
        zn[e] = -1;
    for (int k = 0; k < m->nstate; k++)
        if (m->svar[k] >= V_FX0)
            zn[m->svar[k] - V_FX0] = xvar(g, m->svar[k]);
    xmodel_joint(m, s, L, zn);
    xpiston o;
    xmodel_piston(m, s, xvar(g, V_X), xvar(g, V_XD), xvar(g, V_XDD), L, zn, &o);
    xmodel_outputs(m, &o, o.F, m->yp);
    m->ra = o.ra;
    m->rb = o.rb;
    m->fcyl = o.fcyl;
    for (int i = 0; i < m->nout; i++)
        for (int j = 0; j < m->nin; j++) {
            int vq = j < 3 ? V_Q + j : m->svar[j - 3], vp = j < 3 ? V_X + j : m->svar[j - 3];
            m->jac_q[i][j] = kbx_diff(g, m->yq[i], vq);
            m->jac_p[i][j] = kbx_diff(g, m->yp[i], vp);
        }
    if (g->full) {
        free(g->n);
        g->n = NULL;
        return kb_error(KB_ENOMEM, "export: the model's expression graph exceeds %d nodes", XG_MAX);
    }
    return KB_OK;
}

void kbx_model_free(xmodel *m) { free(m->g.n); }
