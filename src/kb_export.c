/* kb_export.c — one expression graph of the knee model, and the targets generated from
 * it (kb_export.h, kneebench-export(1)).
 *
 * Why a hand-written expression graph: the targets need the same formula as C code,
 * as its analytic Jacobian, as a complex-step twin and as a Lepton string, and no
 * C library in Debian does symbolic differentiation with code emission (GiNaC and
 * SymEngine are C++ and would bring a CAS for a dozen operators). The graph is
 * hash-consed (a shared subexpression is one node, emitted once as a temporary) and
 * differentiated by the chain rule node by node. */
#include "kb_export.h"

#include <jansson.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_ext_fx.h"
#include "kb_names.h"

/* ---- expression graph ------------------------------------------------------------ */

typedef enum xop { X_CONST, X_VAR, X_ADD, X_SUB, X_MUL, X_DIV, X_NEG, X_TANH, X_SQRT, X_SIN, X_COS, X_EXP, X_COSH, X_SINH, X_ABS, X_SGN } xop;

typedef struct xnode {
    xop op;
    int a, b;      /* operands (node indices), -1 when unused */
    double val;    /* X_CONST */
    int var;       /* X_VAR: input index */
    char name[40]; /* X_CONST: a named parameter (kept symbolic, emitted by name) */
} xnode;

#define XG_MAX 8192
/* the inputs; an effect e's state (kb_ext_fx.h) is V_FX0 + e */
enum { V_Q, V_QD, V_QDD, V_L, V_X, V_XD, V_XDD, V_FX0, V_COUNT = V_FX0 + KB_EFFECT_COUNT };

typedef struct xg {
    xnode *n;
    int nn;
    int full;
} xg;

static int xg_node(xg *g, xop op, int a, int b, double val, int var, const char *name)
{
    if (!name)
        name = "";
    for (int i = 0; i < g->nn; i++) {
        const xnode *p = &g->n[i];
        if (p->op == op && p->a == a && p->b == b && p->var == var && !memcmp(&p->val, &val, sizeof val) &&
            !strcmp(p->name, name))
            return i;
    }
    if (g->nn == XG_MAX) {
        g->full = 1;
        return 0;
    }
    xnode *p = &g->n[g->nn];
    p->op = op;
    p->a = a;
    p->b = b;
    p->val = val;
    p->var = var;
    snprintf(p->name, sizeof p->name, "%s", name);
    return g->nn++;
}

static int xc(xg *g, double v) { return xg_node(g, X_CONST, -1, -1, v, -1, NULL); }
static int xk(xg *g, const char *name, double v) { return xg_node(g, X_CONST, -1, -1, v, -1, name); }
static int xvar(xg *g, int var) { return xg_node(g, X_VAR, -1, -1, 0, var, NULL); }
/* An unnamed constant: the only kind folded and simplified (parameters stay symbolic). */
static int xg_lit(const xg *g, int i, double *v)
{
    if (g->n[i].op != X_CONST || g->n[i].name[0])
        return 0;
    *v = g->n[i].val;
    return 1;
}

static double xg_apply(xop op, double a, double b)
{
    switch (op) {
    case X_ADD: return a + b;
    case X_SUB: return a - b;
    case X_MUL: return a * b;
    case X_DIV: return a / b;
    case X_NEG: return -a;
    case X_TANH: return tanh(a);
    case X_SQRT: return sqrt(a);
    case X_SIN: return sin(a);
    case X_COS: return cos(a);
    case X_EXP: return exp(a);
    case X_COSH: return cosh(a);
    case X_SINH: return sinh(a);
    case X_ABS: return fabs(a);
    case X_SGN: return a > 0 ? 1.0 : a < 0 ? -1.0 : 0.0;
    default: return NAN;
    }
}

static int xneg(xg *g, int a)
{
    double va;
    if (xg_lit(g, a, &va))
        return xc(g, -va);
    if (g->n[a].op == X_NEG)
        return g->n[a].a;
    return xg_node(g, X_NEG, a, -1, 0, -1, NULL);
}

/* Binary node with the identities that keep derivatives small (x+0, x*1, x*0, ...). */
static int xbin(xg *g, xop op, int a, int b)
{
    double va = 0, vb = 0;
    int la = xg_lit(g, a, &va), lb = xg_lit(g, b, &vb);
    if (la && lb)
        return xc(g, xg_apply(op, va, vb));
    switch (op) {
    case X_ADD:
        if (la && va == 0) return b;
        if (lb && vb == 0) return a;
        break;
    case X_SUB:
        if (lb && vb == 0) return a;
        if (la && va == 0) return xneg(g, b);
        if (a == b) return xc(g, 0);
        break;
    case X_MUL:
        if ((la && va == 0) || (lb && vb == 0)) return xc(g, 0);
        if (la && va == 1) return b;
        if (lb && vb == 1) return a;
        if (la && va == -1) return xneg(g, b);
        if (lb && vb == -1) return xneg(g, a);
        break;
    case X_DIV:
        if (la && va == 0) return xc(g, 0);
        if (lb && vb == 1) return a;
        break;
    default: break;
    }
    return xg_node(g, op, a, b, 0, -1, NULL);
}
static int xadd(xg *g, int a, int b) { return xbin(g, X_ADD, a, b); }
static int xsub(xg *g, int a, int b) { return xbin(g, X_SUB, a, b); }
static int xmul(xg *g, int a, int b) { return xbin(g, X_MUL, a, b); }
static int xdiv(xg *g, int a, int b) { return xbin(g, X_DIV, a, b); }
static int xfn(xg *g, xop op, int a)
{
    double va;
    if (xg_lit(g, a, &va))
        return xc(g, xg_apply(op, va, 0));
    return xg_node(g, op, a, -1, 0, -1, NULL);
}

/* d(node i)/d(input var), memoised per variable (memo[XG_MAX], -1 = not yet). */
static int xdiff(xg *g, int i, int var, int *memo)
{
    if (memo[i] >= 0)
        return memo[i];
    const xnode n = g->n[i];
    int d, da = -1, db = -1;
    if (n.a >= 0)
        da = xdiff(g, n.a, var, memo);
    if (n.b >= 0)
        db = xdiff(g, n.b, var, memo);
    switch (n.op) {
    case X_CONST: d = xc(g, 0); break;
    case X_VAR: d = xc(g, n.var == var ? 1 : 0); break;
    case X_ADD: d = xadd(g, da, db); break;
    case X_SUB: d = xsub(g, da, db); break;
    case X_MUL: d = xadd(g, xmul(g, da, n.b), xmul(g, n.a, db)); break;
    case X_DIV: d = xsub(g, xdiv(g, da, n.b), xdiv(g, xmul(g, i, db), n.b)); break; /* (a' - (a/b) b')/b */
    case X_NEG: d = xneg(g, da); break;
    case X_TANH: { /* sech^2 a, not 1 - tanh^2 a: no cancellation where the switch saturates */
        int ch = xfn(g, X_COSH, n.a);
        d = xdiv(g, da, xmul(g, ch, ch));
        break;
    }
    case X_SQRT: d = xdiv(g, da, xmul(g, xc(g, 2), i)); break;
    case X_SIN: d = xmul(g, xfn(g, X_COS, n.a), da); break;
    case X_COS: d = xneg(g, xmul(g, xfn(g, X_SIN, n.a), da)); break;
    case X_EXP: d = xmul(g, i, da); break;
    case X_COSH: d = xmul(g, xfn(g, X_SINH, n.a), da); break;
    case X_SINH: d = xmul(g, xfn(g, X_COSH, n.a), da); break;
    case X_ABS: d = xmul(g, xfn(g, X_SGN, n.a), da); break; /* sgn(0) = 0: a subgradient */
    case X_SGN: d = xc(g, 0); break;
    default: d = xc(g, NAN); break;
    }
    if (g->full)
        return 0;
    memo[i] = d;
    return d;
}

static int xd(xg *g, int i, int var)
{
    int *memo = malloc(sizeof(int) * XG_MAX), d;
    if (!memo) {
        g->full = 1;
        return 0;
    }
    for (int k = 0; k < XG_MAX; k++)
        memo[k] = -1;
    d = xdiff(g, i, var, memo);
    free(memo);
    return d;
}

/* Whether node i depends on input var. */
static int xg_uses(const xg *g, int i, int var)
{
    const xnode *n = &g->n[i];
    if (n->op == X_VAR)
        return n->var == var;
    return (n->a >= 0 && xg_uses(g, n->a, var)) || (n->b >= 0 && xg_uses(g, n->b, var));
}

/* Numeric value of every node for the given inputs (vals[nn]). */
static void xg_eval(const xg *g, const double *in, double *vals)
{
    for (int i = 0; i < g->nn; i++) {
        const xnode *n = &g->n[i];
        if (n->op == X_CONST)
            vals[i] = n->val;
        else if (n->op == X_VAR)
            vals[i] = in[n->var];
        else
            vals[i] = xg_apply(n->op, vals[n->a], n->b >= 0 ? vals[n->b] : 0);
    }
}

/* ---- the model ------------------------------------------------------------------- */

/* Everything the targets take from the graph. Joint level: inputs q, qd, qdd and the
 * states; piston level: x, xd, xdd and the states. States, those the model has, in
 * this order: the latch L, the lagged force y (force_lag), the Dahl state w
 * (hysteresis). Outputs: the moment (piston: the force the knee feels) and the
 * states' derivatives. */
typedef struct xmodel {
    xg g;
    int stateful, nstate, svar[3]; /* svar: V_L, then the effects' V_FX0 + e */
    int nin, nout;
    int yq[4], yp[4];             /* joint outputs, piston outputs */
    int xq, vq, aq;               /* kinematics x(q), xd(q, qd), xdd(q, qd, qdd) */
    int ra, rb, fcyl;             /* piston: latch set and reset rates, force before the lag */
    int jac_q[4][6], jac_p[4][6];
} xmodel;

static const char *kb_x_cname(int var)
{
    static const char *const in[V_FX0] = {"q", "qd", "qdd", "L", "x", "xd", "xdd"};
    return var < V_FX0 ? in[var] : kb_effect_ext((kb_effect)(var - V_FX0))->state_cname;
}

/* The extended part of effect e when the model exports it (the knee's effects). */
static const kb_ext_fx *kb_has(const kb_export_spec *s, int e)
{
    const kb_ext_fx *x;
    if (!s->extended || !(s->fx.present & KB_EFFECT_BIT(e)) || !(x = kb_effect_ext((kb_effect)e)) || !x->in_knee)
        return NULL;
    return x;
}

/* ... at stage st */
static const kb_ext_fx *kb_has_at(const kb_export_spec *s, int e, kb_ext_stage st)
{
    const kb_ext_fx *x = kb_has(s, e);
    return x && x->stage == st ? x : NULL;
}

/* 1 when the effect carries a state in the exported model */
static int kb_fx_state(const kb_ext_fx *x) { return x->stage == KB_EXT_LAG || (x->stage == KB_EXT_CYLINDER && x->advance); }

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

/* The graph's operations for the effects' terms (kb_ext_fx.h). */
static int xb_c(void *g, double v) { return xc(g, v); }
static int xb_k(void *g, const char *name, double v) { return xk(g, name, v); }
static int xb_add(void *g, int a, int b) { return xadd(g, a, b); }
static int xb_sub(void *g, int a, int b) { return xsub(g, a, b); }
static int xb_mul(void *g, int a, int b) { return xmul(g, a, b); }
static int xb_div(void *g, int a, int b) { return xdiv(g, a, b); }
static int xb_tanh(void *g, int a) { return xfn(g, X_TANH, a); }

static kb_xb xb_of(xg *g)
{
    kb_xb b = {g, xb_c, xb_k, xb_add, xb_sub, xb_mul, xb_div, xb_tanh};
    return b;
}

/* The extended model's effects at the piston (kb_extended.h): their force, added to
 * the base's before the lag, in the table's order; their states' derivatives. */
static int xmodel_effects(xg *g, const kb_export_spec *s, int X, int V, int A, const int *zn, const int *w, int v0,
                          int *sdot)
{
    kb_xb b = xb_of(g);
    int f = xc(g, 0), av = xabs_v(g, s, V, v0), np = kb_model_nphases(s->kind);
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        const kb_ext_fx *x = kb_has_at(s, e, KB_EXT_CYLINDER);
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
        xr = xk(g, "x_r", sw.x_hy + 4.0 * sw.x0), kset = xk(g, "k_set", sw.k_set), kreset = xk(g, "k_reset", sw.k_reset);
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
        int c = xk(g, cn[0], s->coef[3 * p]), k = xk(g, cn[1], s->coef[3 * p + 1]), ff = xk(g, cn[2], s->coef[3 * p + 2]);
        f = xadd(g, f, xmul(g, w[p], xadd(g, xadd(g, xmul(g, c, V), xmul(g, k, X)), ff)));
    }
    if (s->extended)
        f = xadd(g, f, xmodel_effects(g, s, X, V, A, zn, w, v0, o->sdot));
    o->fcyl = o->F = f;
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        const kb_ext_fx *x = kb_has_at(s, e, KB_EXT_LAG);
        kb_xb b = xb_of(g);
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
    int bc = xfn(g, X_SQRT, xsub(g, xadd(g, xmul(g, ac, ac), xmul(g, ab, ab)),
                                 xmul(g, xmul(g, xmul(g, xc(g, 2), ac), ab), xfn(g, X_COS, alpha))));
    int bc0 = xk(g, "bc0", kb_geometry_bc(&s->geom, M_PI_2));
    int dxdth = xdiv(g, xmul(g, xmul(g, ac, ab), xfn(g, X_SIN, alpha)), bc);
    m->xq = xsub(g, bc, bc0);
    m->vq = xmul(g, dxdth, thd);
    m->aq = xadd(g, xmul(g, xd(g, m->vq, V_Q), QD), xmul(g, xd(g, m->vq, V_QD), QDD));
    xpiston o;
    xmodel_piston(m, s, m->xq, m->vq, m->aq, L, zn, &o);
    int M = xmul(g, xneg(g, o.F), dxdth);
    xmodel_outputs(m, &o, neg ? xneg(g, M) : M, m->yq);
}

static int xmodel_build(const kb_export_spec *s, xmodel *m)
{
    memset(m, 0, sizeof *m);
    m->g.n = calloc(XG_MAX, sizeof(xnode));
    if (!m->g.n)
        return kb_error(KB_ENOMEM, "export: out of memory");
    xg *g = &m->g;
    if (!s->latch_fixed)
        m->svar[m->nstate++] = V_L;
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        const kb_ext_fx *x = kb_has(s, e);
        if (!x || !kb_fx_state(x))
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
            m->jac_q[i][j] = xd(g, m->yq[i], vq);
            m->jac_p[i][j] = xd(g, m->yp[i], vp);
        }
    if (g->full) {
        free(g->n);
        g->n = NULL;
        return kb_error(KB_ENOMEM, "export: the model's expression graph exceeds %d nodes", XG_MAX);
    }
    return KB_OK;
}

static void xmodel_free(xmodel *m) { free(m->g.n); }

/* ---- text output ----------------------------------------------------------------- */

typedef struct sbuf {
    char *p;
    size_t len, cap;
    int oom;
} sbuf;

static void sb_printf(sbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void sb_printf(sbuf *b, const char *fmt, ...)
{
    va_list ap;
    if (b->oom)
        return;
    for (;;) {
        va_start(ap, fmt);
        int n = vsnprintf(b->p ? b->p + b->len : NULL, b->p ? b->cap - b->len : 0, fmt, ap);
        va_end(ap);
        if (n < 0) {
            b->oom = 1;
            return;
        }
        if (b->p && b->len + (size_t)n < b->cap) {
            b->len += (size_t)n;
            return;
        }
        size_t cap = (b->cap ? b->cap * 2 : 4096) + (size_t)n;
        char *q = realloc(b->p, cap);
        if (!q) {
            b->oom = 1;
            return;
        }
        b->p = q;
        b->cap = cap;
    }
}

/* Append src escaped by esc (kb_names.h): the one way text that came from a file or a
 * command line (a file name, a run list, a group, a joint) enters a generated file, so
 * that it stays inside its comment, string or attribute whatever it holds. */
static void sb_esc(sbuf *b, kb_escaper esc, const char *src)
{
    char *t = kb_esc_dup(esc, src);
    if (!t) {
        b->oom = 1;
        return;
    }
    sb_printf(b, "%s", t);
    free(t);
}

/* A literal that reads back to the same double (%.17g) and is never an int in C. */
static void fmt_num(double v, char *out, size_t len)
{
    char t[40];
    snprintf(t, sizeof t, "%.17g", v);
    if (!strpbrk(t, ".eEni"))
        strcat(t, ".0");
    snprintf(out, len, v < 0 ? "(%s)" : "%s", t);
}

/* Emission flavours: C double, C complex (the twin), reached through names. */
typedef struct xflavour {
    const char *type;
    const char *fn[X_SGN + 1];
} xflavour;
static const xflavour kb_c_double = {"double", {[X_TANH] = "tanh", [X_SQRT] = "sqrt", [X_SIN] = "sin",
                                                [X_COS] = "cos", [X_EXP] = "exp", [X_COSH] = "cosh", [X_SINH] = "sinh",
                                                [X_ABS] = "fabs", [X_SGN] = "kb_sgn"}};
static const xflavour kb_c_complex = {"double complex", {[X_TANH] = "ctanh", [X_SQRT] = "csqrt", [X_SIN] = "csin",
                                                         [X_COS] = "ccos", [X_EXP] = "cexp", [X_COSH] = "ccosh", [X_SINH] = "csinh",
                                                         [X_ABS] = "kb_cabs", [X_SGN] = "kb_csgn"}};

typedef struct xemit {
    const xg *g;
    int *tmp;       /* node -> temporary number, -1 none */
    int ntmp;
    unsigned char *mark;
} xemit;

static void xe_ref(const xemit *e, int i, char *out, size_t len)
{
    const xnode *n = &e->g->n[i];
    if (n->op == X_CONST && n->name[0])
        snprintf(out, len, "%s", n->name);
    else if (n->op == X_CONST)
        fmt_num(n->val, out, len);
    else if (n->op == X_VAR)
        snprintf(out, len, "%s", kb_x_cname(n->var));
    else
        snprintf(out, len, "t%d", e->tmp[i]);
}

static void xe_mark(xemit *e, int i, unsigned char m)
{
    if (e->mark[i])
        return;
    e->mark[i] = m;
    if (e->g->n[i].a >= 0)
        xe_mark(e, e->g->n[i].a, m);
    if (e->g->n[i].b >= 0)
        xe_mark(e, e->g->n[i].b, m);
}

static void xe_temps(sbuf *b, xemit *e, const xflavour *fl, unsigned char m, const char *indent)
{
    static const char opc[] = {[X_ADD] = '+', [X_SUB] = '-', [X_MUL] = '*', [X_DIV] = '/'};
    for (int i = 0; i < e->g->nn; i++) {
        const xnode *n = &e->g->n[i];
        char ra[48], rb[48];
        if (e->mark[i] != m || n->op == X_CONST || n->op == X_VAR)
            continue;
        e->tmp[i] = e->ntmp++;
        xe_ref(e, n->a, ra, sizeof ra);
        if (n->b >= 0)
            xe_ref(e, n->b, rb, sizeof rb);
        if (n->op == X_NEG)
            sb_printf(b, "%sconst %s t%d = -%s;\n", indent, fl->type, e->tmp[i], ra);
        else if (n->b >= 0)
            sb_printf(b, "%sconst %s t%d = %s %c %s;\n", indent, fl->type, e->tmp[i], ra, opc[n->op], rb);
        else
            sb_printf(b, "%sconst %s t%d = %s(%s);\n", indent, fl->type, e->tmp[i], fl->fn[n->op], ra);
    }
}

/* One function body: the named parameters and inputs it uses, the temporaries of the
 * outputs (roots[0..nval-1], assigned to lhs), then — only when the caller passes a
 * Jacobian — the temporaries the Jacobian entries need and the entries. */
static void xe_body(sbuf *b, const xg *g, const xflavour *fl, const char *inarr, const char *const *inidx,
                    const int *invar, int nin, const int *roots, const char *const *lhs, int nval, int njac,
                    const char *jacname)
{
    xemit e = {g, malloc(sizeof(int) * (size_t)g->nn), 0, calloc((size_t)g->nn, 1)};
    if (!e.tmp || !e.mark) {
        b->oom = 1;
        free(e.tmp);
        free(e.mark);
        return;
    }
    for (int i = 0; i < g->nn; i++)
        e.tmp[i] = -1;
    for (int r = 0; r < nval; r++)
        xe_mark(&e, roots[r], 1);
    for (int r = nval; r < nval + njac; r++)
        xe_mark(&e, roots[r], 2);
    for (int i = 0; i < g->nn; i++)
        if (e.mark[i] && g->n[i].op == X_CONST && g->n[i].name[0]) {
            char lit[48];
            fmt_num(g->n[i].val, lit, sizeof lit);
            sb_printf(b, "    const double %s = %s;\n", g->n[i].name, lit);
        }
    for (int k = 0; k < nin; k++)
        for (int i = 0; i < g->nn; i++)
            if (e.mark[i] && g->n[i].op == X_VAR && g->n[i].var == invar[k]) {
                sb_printf(b, "    const %s %s = %s[%s];\n", fl->type, kb_x_cname(invar[k]), inarr, inidx[k]);
                break;
            }
    xe_temps(b, &e, fl, 1, "    ");
    for (int r = 0; r < nval; r++) {
        char ref[48];
        xe_ref(&e, roots[r], ref, sizeof ref);
        sb_printf(b, "    %s = %s;\n", lhs[r], ref);
    }
    if (njac) {
        sb_printf(b, "    if (!%s)\n        return;\n    {\n", jacname);
        xe_temps(b, &e, fl, 2, "        ");
        for (int r = nval; r < nval + njac; r++) {
            char ref[48];
            xe_ref(&e, roots[r], ref, sizeof ref);
            sb_printf(b, "        %s = %s;\n", lhs[r], ref);
        }
        sb_printf(b, "    }\n");
    }
    free(e.tmp);
    free(e.mark);
}

/* Lepton (OpenSim) text of node i, fully parenthesised and inlined. */
static void xe_lepton(sbuf *b, const xg *g, int i)
{
    static const char *const fn[] = {[X_TANH] = "tanh", [X_SQRT] = "sqrt", [X_SIN] = "sin", [X_COS] = "cos",
                                     [X_EXP] = "exp", [X_COSH] = "cosh", [X_SINH] = "sinh", [X_ABS] = "abs"};
    static const char opc[] = {[X_ADD] = '+', [X_SUB] = '-', [X_MUL] = '*', [X_DIV] = '/'};
    const xnode *n = &g->n[i];
    char lit[48];
    switch (n->op) {
    case X_CONST: fmt_num(n->val, lit, sizeof lit); sb_printf(b, "%s", lit); break;
    case X_VAR: sb_printf(b, "%s", n->var == V_Q ? "q" : n->var == V_QD ? "qdot" : "UNSUPPORTED"); break;
    case X_NEG: sb_printf(b, "(-"); xe_lepton(b, g, n->a); sb_printf(b, ")"); break;
    case X_ADD: case X_SUB: case X_MUL: case X_DIV:
        sb_printf(b, "(");
        xe_lepton(b, g, n->a);
        sb_printf(b, "%c", opc[n->op]);
        xe_lepton(b, g, n->b);
        sb_printf(b, ")");
        break;
    default: sb_printf(b, "%s(", fn[n->op]); xe_lepton(b, g, n->a); sb_printf(b, ")"); break;
    }
}

/* ---- the spec -------------------------------------------------------------------- */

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

kb_switch_params kb_export_switch(const kb_export_spec *s)
{
    kb_switch_params sw = s->sw_fit;
    sw.v0 *= s->smooth;
    sw.x0 *= s->smooth;
    return sw;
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
        const kb_ext_fx *x = kb_has(s, e);
        for (int k = 0; x && k < kb_ext_nparams(x); k++) {
            const kb_ext_param *p = &x->param[k];
            const double *v = kb_ext_value((kb_ext_effects *)&s->fx, p);
            for (int ph = 0; ph < (p->per_phase ? kb_model_nphases(s->kind) : 1); ph++) {
                if (!isfinite(v[ph]))
                    return kb_error(KB_ENUMERIC, "export: %s's %s is not finite", kb_effect_name((kb_effect)e), p->name);
                if (p->positive && !(v[ph] > 0))
                    return kb_error(KB_EINVAL, "export: %s's %s must be > 0, not %g", kb_effect_name((kb_effect)e),
                                    p->name, v[ph]);
            }
        }
        if (x && kb_fx_state(x) && (!x->xterm || !x->c_step || !x->state_cname))
            return kb_error(KB_EINVAL, "export: effect %s has a state but no export term, step or state name in "
                                       "the effects table (src/diagnose/effects.c, .ext)", kb_effect_name((kb_effect)e));
        if (x && x->stage == KB_EXT_CYLINDER && !x->xterm)
            return kb_error(KB_EINVAL, "export: effect %s has no export term in the effects table "
                                       "(src/diagnose/effects.c, .ext.xterm)", kb_effect_name((kb_effect)e));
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

int kb_export_target_parse(const char *name, kb_export_target *t)
{
    static const struct { const char *n; kb_export_target t; } tab[] = {
        {"c", KB_EXPORT_C}, {"mex", KB_EXPORT_MEX}, {"opensim", KB_EXPORT_OPENSIM},
        {"mujoco", KB_EXPORT_MUJOCO}, {"c-complex", KB_EXPORT_C_COMPLEX}};
    for (size_t i = 0; i < sizeof tab / sizeof tab[0]; i++)
        if (!strcmp(name, tab[i].n)) {
            *t = tab[i].t;
            return KB_OK;
        }
    return kb_error(KB_EINVAL, "unknown target '%s' (known: c, mex, opensim, mujoco, c-complex)", name);
}

int kb_export_eval_n(const kb_export_spec *s, const double *u, double *y, double *jac, int *nin, int *nout)
{
    xmodel m;
    int rc = kb_export_spec_check(s);
    if (rc || (rc = xmodel_build(s, &m)))
        return rc;
    double in[V_COUNT] = {0}, *v = malloc(sizeof(double) * (size_t)m.g.nn);
    if (!v) {
        xmodel_free(&m);
        return kb_error(KB_ENOMEM, "export: out of memory");
    }
    for (int j = 0; j < m.nin; j++)
        in[j < 3 ? V_Q + j : m.svar[j - 3]] = u[j];
    xg_eval(&m.g, in, v);
    for (int i = 0; i < m.nout; i++) {
        y[i] = v[m.yq[i]];
        for (int j = 0; jac && j < m.nin; j++)
            jac[m.nin * i + j] = v[m.jac_q[i][j]];
    }
    *nin = m.nin;
    *nout = m.nout;
    free(v);
    xmodel_free(&m);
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

/* ---- names, units, descriptions of the generated interface ------------------------ */

typedef struct kb_port {
    const char *id, *sym, *units, *what;
} kb_port;

static const kb_port kb_in_q[] = {
    {"Q", "q", "rad", "knee angle in the simulator's convention: knee flexion theta = sign*q + offset"},
    {"QD", "qd", "rad/s", "rate of q"},
    {"QDD", "qdd", "rad/s^2", "acceleration of q (unused: the model has no inertia term)"}};
static const kb_port kb_qdd_used = {"QDD", "qdd", "rad/s^2", "acceleration of q (the inertia term)"};
static const kb_port kb_in_p[] = {
    {"X", "x", "m", "piston displacement, 0 at full extension, growing with flexion"},
    {"XD", "xd", "m/s", "piston velocity, > 0 in knee flexion"},
    {"XDD", "xdd", "m/s^2", "piston acceleration (unused: the model has no inertia term)"}};
static const kb_port kb_xdd_used = {"XDD", "xdd", "m/s^2", "piston acceleration (the inertia term m xdd)"};
/* the latch as an input and its derivative as an output (the effects' states: their
 * ports in the effects table) */
static const kb_port kb_latch_in = {"L", "L", "1",
                                    "swing latch (the balance wheel, thesis S2), in [0, 1]; 0 at the start of a run"};
static const kb_port kb_latch_out = {"LDOT", "dL/dt", "1/s",
                                     "latch derivative, k_set H (1 - L) - k_reset R (1 - S1) L (SPEC 4)"};
static const kb_port kb_out_m = {"M", "moment", "N*m",
                                 "knee moment as the generalized force on q: sign*M, M = -F dbc/dalpha (thesis Eq. 5.6)"};
static const kb_port kb_out_f = {"F", "force", "N", "cylinder force, positive when it resists increasing x"};
static const kb_port kb_out_fy = {"F", "force", "N",
                                  "cylinder force the knee feels (the lagged y), positive when it resists increasing x"};

typedef struct kb_render {
    const kb_export_spec *s;
    xmodel m;
    char up[64]; /* NAME in capitals, for the enums */
    int nin, nout;
    kb_port in_q[6], in_p[6], out_q[4], out_p[4];
    int vars_q[6], vars_p[6];
    char file[128]; /* the file being rendered, named once by kb_emit */
} kb_render;

static kb_port kb_port_of(const kb_ext_port *p)
{
    kb_port q = {p->id, p->sym, p->units, p->what};
    return q;
}

/* the input and output ports of state var */
static void kb_state_ports(int var, kb_port *in, kb_port *out)
{
    const kb_ext_fx *x = var >= V_FX0 ? kb_effect_ext((kb_effect)(var - V_FX0)) : NULL;
    *in = x ? kb_port_of(&x->state_in) : kb_latch_in;
    *out = x ? kb_port_of(&x->state_out) : kb_latch_out;
}

/* 1 when the knee feels a lagged force (an effect at the LAG stage) */
static int kb_lagged(const kb_export_spec *s)
{
    for (int e = 0; e < KB_EFFECT_COUNT; e++)
        if (kb_has_at(s, e, KB_EXT_LAG))
            return 1;
    return 0;
}

/* The ports of the model: the kinematic inputs, the states it has. */
static void kb_render_ports(kb_render *r)
{
    int acc = xg_uses(&r->m.g, r->m.yp[0], V_XDD);
    r->nin = r->m.nin;
    r->nout = r->m.nout;
    for (int j = 0; j < 3; j++) {
        r->in_q[j] = j == 2 && acc ? kb_qdd_used : kb_in_q[j];
        r->in_p[j] = j == 2 && acc ? kb_xdd_used : kb_in_p[j];
        r->vars_q[j] = V_Q + j;
        r->vars_p[j] = V_X + j;
    }
    r->out_q[0] = kb_out_m;
    r->out_p[0] = kb_lagged(r->s) ? kb_out_fy : kb_out_f;
    for (int k = 0; k < r->m.nstate; k++) {
        int v = r->m.svar[k];
        kb_state_ports(v, &r->in_q[3 + k], &r->out_q[1 + k]);
        r->in_p[3 + k] = r->in_q[3 + k];
        r->out_p[1 + k] = r->out_q[1 + k];
        r->vars_q[3 + k] = r->vars_p[3 + k] = v;
    }
}

static void kb_ports_enum(sbuf *b, const kb_render *r, const char *prefix, const kb_port *p, int n, const char *count,
                          const char *doc)
{
    sb_printf(b, "/* %s */\nenum {\n", doc);
    for (int i = 0; i < n; i++)
        sb_printf(b, "    %s_%s%s = %d, /* %s [%s]: %s */\n", r->up, prefix, p[i].id, i, p[i].sym, p[i].units, p[i].what);
    sb_printf(b, "    %s_%s = %d\n};\n\n", r->up, count, n);
}

/* The order the export lists the effects in: the cylinder's terms, the lag, what is in
 * the switch constants (the signal path's order, then the table's). */
static const kb_ext_stage kb_list_order[] = {KB_EXT_CYLINDER, KB_EXT_LAG, KB_EXT_SWITCH};
#define KB_NLIST (sizeof kb_list_order / sizeof kb_list_order[0])

/* The i-th effect exported with parameters of its own, in list order (-1: no more). */
static int kb_listed(const kb_export_spec *s, int i, const kb_ext_fx **x)
{
    for (size_t o = 0; o < KB_NLIST; o++)
        for (int e = 0; e < KB_EFFECT_COUNT; e++)
            if ((*x = kb_has_at(s, e, kb_list_order[o])) && !(*x)->sw_only && i-- == 0)
                return e;
    return -1;
}

/* "coulomb_friction Fc = ... N, vc = ... m/s; ..." of the effects exported */
static void kb_effects_text(sbuf *b, const kb_export_spec *s, const char *sep)
{
    const kb_ext_fx *x;
    for (int i = 0, e; (e = kb_listed(s, i, &x)) >= 0; i++) {
        int n = 0;
        sb_printf(b, "%s%s", sep, x->label ? x->label : kb_effect_name((kb_effect)e));
        for (int k = 0; k < kb_ext_nparams(x); k++) {
            const kb_ext_param *p = &x->param[k];
            const double *v = kb_ext_value((kb_ext_effects *)&s->fx, p);
            for (int ph = 0; ph < (p->per_phase ? kb_model_nphases(s->kind) : 1); ph++, n++) {
                sb_printf(b, "%s %s", n ? "," : "", p->text ? p->text : p->name);
                if (p->per_phase)
                    sb_printf(b, "_%s", kb_model_phase_name(s->kind, ph));
                sb_printf(b, " = %.17g %s", v[ph], p->unit);
            }
        }
        sb_printf(b, "%s", x->note ? x->note : "");
    }
}

/* Where the model came from in the campaign file (the sidecar's model_group). */
static void kb_source_text(const kb_export_spec *s, char *out, size_t len)
{
    snprintf(out, len, s->extended ? "/diagnoses/%s/extended" : "/models/%s", s->model_group);
}

/* The same in a comment, the group escaped by esc. */
static void kb_source_path(sbuf *b, const kb_export_spec *s, kb_escaper esc)
{
    sb_printf(b, "%s", s->extended ? "/diagnoses/" : "/models/");
    sb_esc(b, esc, s->model_group);
    sb_printf(b, "%s", s->extended ? "/extended" : "");
}

/* The block comment every generated file starts with: what, from where, how. Every
 * text not our own goes through esc: kb_esc_c_comment here, kb_esc_xml_comment when
 * kb_xml_comment turns it into an XML comment. */
static void kb_provenance(sbuf *b, const kb_render *r, const char *what, kb_escaper esc)
{
    const kb_export_spec *s = r->s;
    kb_switch_params sw = kb_export_switch(s);
    sb_printf(b, "/* ");
    sb_esc(b, esc, r->file);
    sb_printf(b, " — %s\n *\n * Generated by kneebench ", what);
    sb_esc(b, esc, s->version);
    sb_printf(b, " (kneebench export): do not edit, export again.\n * Model: %s%s, dial setting ",
              s->extended ? "extended " : "", kb_model_name(s->kind));
    sb_esc(b, esc, s->setting);
    sb_printf(b, ", from ");
    kb_source_path(b, s, esc);
    sb_printf(b, " of ");
    sb_esc(b, esc, s->source);
    sb_printf(b, "\n");
    if (s->extended) {
        sb_printf(b, " * Effects:");
        kb_effects_text(b, s, "\n *   ");
        sb_printf(b, "%s\n", s->fx.present ? "" : " none");
        if (s->left_out[0]) {
            sb_printf(b, " * Left out (not the knee's): ");
            sb_esc(b, esc, s->left_out);
            sb_printf(b, ".\n");
        }
    }
    sb_printf(b, " * (fit runs ");
    sb_esc(b, esc, s->fit_runs);
    sb_printf(b, "; run data sha256 ");
    sb_esc(b, esc, s->sha256);
    sb_printf(b, ").\n");
    sb_printf(b, " * Switch constants: v0 = %.17g m/s, x0 = %.17g m, x_hy = %.17g m, k_set = %.17g /s,\n"
                 " * k_reset = %.17g /s", sw.v0, sw.x0, sw.x_hy, sw.k_set, sw.k_reset);
    if (s->smooth != 1)
        sb_printf(b, " (v0 and x0 widened %.17g x from the fit's: an explicit --smooth%s)", s->smooth,
                  s->refit ? " --refit, coefficients refitted" : "");
    sb_printf(b, ".\n * Geometry: ac = %.17g m, ab = %.17g m. Angle map: theta = %s*q%s%.17g rad.\n", s->geom.ac,
              s->geom.ab, s->angle_sign < 0 ? "-1" : "+1", s->angle_offset < 0 ? " - " : " + ", fabs(s->angle_offset));
    if (s->latch_fixed)
        sb_printf(b, " * Latch fixed at L = %.17g (stateless).\n", s->latch_value);
    sb_printf(b, " * Valid range (the recorded data): knee flexion %.3f .. %.3f deg, rate %.1f .. %.1f deg/s.\n */\n",
              s->theta_min * 180 / M_PI, s->theta_max * 180 / M_PI, s->rate_min * 180 / M_PI, s->rate_max * 180 / M_PI);
}

static int kb_has_latch(const kb_render *r) { return r->m.nstate > 0 && r->m.svar[0] == V_L; }

static void kb_render_h(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kb_provenance(b, r, "Mauch S-N-S knee cylinder model, C99, <math.h> only", kb_esc_c_comment);
    sb_printf(b, "/*\n * Every function is pure: no globals, no allocation, reentrant. Arrays are indexed by the\n"
                 " * enums below; a Jacobian is row-major, jac[i * NIN + j] = d y[i] / d u[j], and may be NULL.\n");
    if (r->m.nstate == 1 && kb_has_latch(r))
        sb_printf(b, " * The latch L is the model's state: integrate dL/dt with the simulator, or step it exactly\n"
                     " * over a sample interval as kneebench does (%s_latch_step, inputs held).\n", n);
    else if (r->m.stateful)
        sb_printf(b, " * The states (the inputs after the kinematic ones) are the model's: integrate their\n"
                     " * derivatives (the outputs after the first) with the simulator, or step them over a\n"
                     " * sample interval exactly as kneebench predicts them (%s_step).\n", n);
    sb_printf(b, " */\n#ifndef %s_H\n#define %s_H\n\n#ifdef __cplusplus\nextern \"C\" {\n#endif\n\n", U, U);
    kb_ports_enum(b, r, "IN_", r->in_q, r->nin, "NIN", "joint-level inputs u[]");
    kb_ports_enum(b, r, "OUT_", r->out_q, r->nout, "NOUT", "joint-level outputs y[]");
    kb_ports_enum(b, r, "P_", r->in_p, r->nin, "NP", "piston-level inputs p[]");
    kb_ports_enum(b, r, "PO_", r->out_p, r->nout, "NPO", "piston-level outputs y[]");
    if (r->m.stateful)
        kb_ports_enum(b, r, "S_", r->in_q + 3, r->m.nstate, "NSTATE", "states s[] (the inputs after the kinematic ones)");
    else
        sb_printf(b, "enum { %s_NSTATE = 0 };\n\n", U);
    sb_printf(b, "/* Knee moment%s and the full Jacobian, from the knee angle. */\n",
              r->m.stateful ? ", the states' derivatives" : "");
    sb_printf(b, "void %s_eval(const double u[%s_NIN], double y[%s_NOUT], double jac[%s_NOUT * %s_NIN]);\n\n", n, U, U, U, U);
    sb_printf(b, "/* Cylinder force F(x, xd, xdd%s)%s and the full Jacobian, at the piston. */\n",
              r->m.stateful ? ", states" : "", r->m.stateful ? ", the states' derivatives" : "");
    sb_printf(b, "void %s_force(const double p[%s_NP], double y[%s_NPO], double jac[%s_NPO * %s_NP]);\n\n", n, U, U, U, U);
    sb_printf(b, "/* Piston inputs from joint inputs: x = bc(theta + pi/2) - bc(pi/2), xd, xdd by the chain rule. */\n");
    sb_printf(b, "void %s_kinematics(const double u[%s_NIN], double p[%s_NP]);\n\n", n, U, U);
    if (kb_has_latch(r)) {
        sb_printf(b, "/* The latch after an interval dt with x and xd held (the exact solution of the linear\n"
                     " * latch ODE, SPEC 4; bounded in [0, 1] however stiff the rates). */\n");
        sb_printf(b, "double %s_latch_step(const double p[%s_NP], double dt);\n", n, U);
        sb_printf(b, "double %s_latch_step_q(const double u[%s_NIN], double dt);\n\n", n, U);
    }
    if (r->m.stateful) {
        sb_printf(b, "/* The states s1 at the end of an interval dt from inputs p0 (with the states at its start)\n"
                     " * to p1 (its states ignored), as kneebench predicts them: the latch exactly with p1's x, xd\n"
                     " * held, the Dahl state exactly for x linear over the interval, the lag exactly for a force\n"
                     " * linear over it (first-order hold). */\n");
        sb_printf(b, "void %s_step(const double p0[%s_NP], const double p1[%s_NP], double dt, double s1[%s_NSTATE]);\n",
                  n, U, U, U);
        sb_printf(b, "void %s_step_q(const double u0[%s_NIN], const double u1[%s_NIN], double dt, double s1[%s_NSTATE]);\n\n",
                  n, U, U, U);
    }
    sb_printf(b, "#ifdef __cplusplus\n}\n#endif\n#endif\n");
}

static void kb_idx(char out[6][96], const char *U, const char *prefix, const kb_port *p, int n)
{
    for (int i = 0; i < n; i++)
        snprintf(out[i], 96, "%s_%s%s", U, prefix, p[i].id);
}

/* One function from the graph: inputs arr[idx], outputs y[] and (njac) the Jacobian. */
static void kb_fn(sbuf *b, kb_render *r, const xflavour *fl, const char *arr, int piston, int with_jac, const char *yname)
{
    char idx[6][96], lhs_s[28][200], oidx[6][96];
    const char *inidx[6], *lhs[28];
    int roots[28], nv = r->nout, nj = with_jac ? r->nout * r->nin : 0;
    const int *vals = piston ? r->m.yp : r->m.yq;
    kb_idx(idx, r->up, piston ? "P_" : "IN_", piston ? r->in_p : r->in_q, r->nin);
    kb_idx(oidx, r->up, piston ? "PO_" : "OUT_", piston ? r->out_p : r->out_q, r->nout);
    for (int i = 0; i < r->nin; i++)
        inidx[i] = idx[i];
    for (int i = 0; i < nv; i++) {
        roots[i] = vals[i];
        snprintf(lhs_s[i], sizeof lhs_s[i], "%.16s[%.95s]", yname, oidx[i]);
    }
    for (int i = 0; i < nj; i++) {
        roots[nv + i] = piston ? r->m.jac_p[i / r->nin][i % r->nin] : r->m.jac_q[i / r->nin][i % r->nin];
        snprintf(lhs_s[nv + i], sizeof lhs_s[0], "jac[%d]", i);
    }
    for (int i = 0; i < nv + nj; i++)
        lhs[i] = lhs_s[i];
    xe_body(b, &r->m.g, fl, arr, inidx, piston ? r->vars_p : r->vars_q, r->nin, roots, lhs, nv, nj, "jac");
}

static void kb_mark(const xg *g, int i, unsigned char *mk)
{
    if (mk[i])
        return;
    mk[i] = 1;
    if (g->n[i].a >= 0)
        kb_mark(g, g->n[i].a, mk);
    if (g->n[i].b >= 0)
        kb_mark(g, g->n[i].b, mk);
}

/* Whether the outputs (and with_jac their Jacobians) use operation op: a helper to
 * emit, only when it is called (-Werror knows unused static functions). */
static int kb_needs_op(const xmodel *m, xop op, int with_jac)
{
    unsigned char *mk = calloc((size_t)m->g.nn, 1);
    int found = 0;
    if (!mk)
        return 1;
    for (int k = 0; k < m->nout; k++) {
        kb_mark(&m->g, m->yq[k], mk);
        kb_mark(&m->g, m->yp[k], mk);
        for (int j = 0; with_jac && j < m->nin; j++) {
            kb_mark(&m->g, m->jac_q[k][j], mk);
            kb_mark(&m->g, m->jac_p[k][j], mk);
        }
    }
    for (int i = 0; i < m->g.nn && !found; i++)
        found = mk[i] && m->g.n[i].op == op;
    free(mk);
    return found;
}

/* The static inner function a state step needs: latch rates and the force before the lag. */
static void kb_render_cyl(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    char idx[6][96];
    const char *inidx[6], *lhs[3] = {"r[0]", "r[1]", "r[2]"};
    int roots[3] = {r->m.ra, r->m.rb, r->m.fcyl};
    kb_idx(idx, U, "P_", r->in_p, r->nin);
    for (int i = 0; i < r->nin; i++)
        inidx[i] = idx[i];
    sb_printf(b, "\n/* Latch set rate a = k_set H, reset rate b = k_reset R (1 - S1), cylinder force before the lag. */\n");
    sb_printf(b, "static void %s_cyl(const double p[%s_NP], double r[3])\n{\n", n, U);
    xe_body(b, &r->m.g, &kb_c_double, "p", inidx, r->vars_p, r->nin, roots, lhs, 3, 0, NULL);
    sb_printf(b, "}\n");
}

static void kb_render_latch_step(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    sb_printf(b, "\n"
                 "double %s_latch_step(const double p[%s_NP], double dt)\n{\n"
                 "    double r[3], s, Linf;\n"
                 "    %s_cyl(p, r);\n"
                 "    s = r[0] + r[1];\n"
                 "    if (s <= 0.0)\n        return p[%s_P_L];\n"
                 "    Linf = r[0] / s;\n"
                 "    return Linf + (p[%s_P_L] - Linf) * exp(-s * dt);\n}\n\n"
                 "double %s_latch_step_q(const double u[%s_NIN], double dt)\n{\n"
                 "    double p[%s_NP];\n"
                 "    %s_kinematics(u, p);\n"
                 "    return %s_latch_step(p, dt);\n}\n",
              n, U, n, U, U, n, U, U, n, n);
}

/* sb_printf for the table's c_step (kb_xprintf): formatted once, then appended */
static void kb_sb_printf(void *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void kb_sb_printf(void *b, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(NULL, 0, fmt, ap);
    va_end(ap);
    char *text = n >= 0 ? malloc((size_t)n + 1) : NULL;
    if (!text) {
        ((sbuf *)b)->oom = 1;
        return;
    }
    va_start(ap, fmt);
    vsnprintf(text, (size_t)n + 1, fmt, ap);
    va_end(ap);
    sb_printf(b, "%s", text);
    free(text);
}

/* The states over one interval, the same steps as kb_ext_predict (kb_extended.h). */
static void kb_render_step(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    char lit[48];
    sb_printf(b, "\nvoid %s_step(const double p0[%s_NP], const double p1[%s_NP], double dt, double s1[%s_NSTATE])\n{\n"
                 "    double p[%s_NP];\n    int i;\n"
                 "    for (i = 0; i < 3; i++)\n        p[i] = p1[i];\n"
                 "    for (i = 3; i < %s_NP; i++)\n        p[i] = p0[i];\n",
              n, U, U, U, U, U);
    if (kb_has_latch(r))
        sb_printf(b, "    p[%s_P_L] = s1[%s_S_L] = %s_latch_step(p, dt);\n", U, U, n);
    /* the piston's states first: the lag's step sees the force with their new values */
    for (size_t o = 0; o < 2; o++)
        for (int e = 0; e < KB_EFFECT_COUNT; e++) {
            const kb_ext_fx *x = kb_has_at(r->s, e, kb_list_order[o]);
            if (!x || !kb_fx_state(x))
                continue;
            fmt_num(*kb_ext_value((kb_ext_effects *)&r->s->fx, &x->param[x->step_param]), lit, sizeof lit);
            x->c_step(kb_sb_printf, b, n, U, lit);
        }
    sb_printf(b, "}\n\n"
                 "void %s_step_q(const double u0[%s_NIN], const double u1[%s_NIN], double dt, double s1[%s_NSTATE])\n{\n"
                 "    double p0[%s_NP], p1[%s_NP];\n"
                 "    %s_kinematics(u0, p0);\n    %s_kinematics(u1, p1);\n"
                 "    %s_step(p0, p1, dt, s1);\n}\n",
              n, U, U, U, U, U, n, n, n);
}


static void kb_render_c(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kb_provenance(b, r, "the knee model's functions (see the header)", kb_esc_c_comment);
    sb_printf(b, "#include <math.h>\n\n#include \"%s.h\"\n\n", n);
    if (kb_needs_op(&r->m, X_SGN, 1))
        sb_printf(b, "static double kb_sgn(double a)\n{\n    return a > 0 ? 1.0 : a < 0 ? -1.0 : 0.0;\n}\n\n");
    sb_printf(b, "void %s_eval(const double u[%s_NIN], double y[%s_NOUT], double jac[%s_NOUT * %s_NIN])\n{\n", n, U, U, U, U);
    kb_fn(b, r, &kb_c_double, "u", 0, 1, "y");
    sb_printf(b, "}\n\nvoid %s_force(const double p[%s_NP], double y[%s_NPO], double jac[%s_NPO * %s_NP])\n{\n", n, U, U, U, U);
    kb_fn(b, r, &kb_c_double, "p", 1, 1, "y");
    sb_printf(b, "}\n\nvoid %s_kinematics(const double u[%s_NIN], double p[%s_NP])\n{\n", n, U, U);
    {
        char idx[6][96], l[6][96];
        const char *inidx[6], *lhs[6];
        int roots[6] = {r->m.xq, r->m.vq, r->m.aq};
        kb_idx(idx, U, "IN_", r->in_q, r->nin);
        for (int i = 0; i < r->nin; i++) {
            if (i >= 3)
                roots[i] = xvar(&r->m.g, r->vars_q[i]);
            snprintf(l[i], sizeof l[i], "p[%s_P_%s]", U, r->in_p[i].id);
            lhs[i] = l[i];
            inidx[i] = idx[i];
        }
        xe_body(b, &r->m.g, &kb_c_double, "u", inidx, r->vars_q, r->nin, roots, lhs, r->nin, 0, NULL);
    }
    sb_printf(b, "}\n");
    if (!r->m.stateful)
        return;
    kb_render_cyl(b, r);
    if (kb_has_latch(r))
        kb_render_latch_step(b, r);
    kb_render_step(b, r);
}

static void kb_render_cs(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kb_provenance(b, r, "complex-step twin of the C target, for verification only", kb_esc_c_comment);
    sb_printf(b, "#include <complex.h>\n#include <math.h>\n\n#include \"%s.h\"\n\n", n);
    sb_printf(b, "void %s_cs_eval(const double complex u[%s_NIN], double complex y[%s_NOUT]);\n", n, U, U);
    sb_printf(b, "void %s_cs_force(const double complex p[%s_NP], double complex y[%s_NPO]);\n\n", n, U, U);
    if (kb_needs_op(&r->m, X_ABS, 0)) /* |z| continued analytically: its derivative, not the modulus; at 0
                                          the subgradient 0 the C target's sgn(0) takes */
        sb_printf(b, "static double complex kb_cabs(double complex a)\n{\n"
                     "    return creal(a) < 0 ? -a : creal(a) > 0 ? a : (double complex)creal(a);\n}\n\n");
    sb_printf(b, "void %s_cs_eval(const double complex u[%s_NIN], double complex y[%s_NOUT])\n{\n", n, U, U);
    kb_fn(b, r, &kb_c_complex, "u", 0, 0, "y");
    sb_printf(b, "}\n\nvoid %s_cs_force(const double complex p[%s_NP], double complex y[%s_NPO])\n{\n", n, U, U);
    kb_fn(b, r, &kb_c_complex, "p", 1, 0, "y");
    sb_printf(b, "}\n");
}

/* ---- glue that only calls the C target ------------------------------------------- */

static void kb_render_mex(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kb_provenance(b, r, "MATLAB / GNU Octave gateway to the C target", kb_esc_c_comment);
    sb_printf(b,
              "/*\n * Build:  mkoctfile --mex %s_mex.c %s.c   (GNU Octave)\n"
              " *         mex %s_mex.c %s.c               (MATLAB)\n"
              " * Use:    [y, J] = %s_mex(u)            joint level: u is %s_NIN x N (rows in the order of the\n"
              " *                                          %s_IN_* enum), y is NOUT x N, J is NOUT x NIN x N\n"
              " *         [y, J] = %s_mex(p, 'piston')  piston level (rows %s_P_*, outputs %s_PO_*)\n"
              " *         Lnext = %s_mex(u, 'step', dt)  the latch after dt, inputs held (stateful models)\n */\n",
              n, n, n, n, n, U, U, n, U, U, n);
    sb_printf(b, "#include <string.h>\n\n#include \"mex.h\"\n#include \"%s.h\"\n\n", n);
    sb_printf(b,
              "void mexFunction(int nlhs, mxArray *plhs[], int nrhs, const mxArray *prhs[])\n{\n"
              "    char mode[16] = \"joint\";\n"
              "    size_t nin = %s_NIN, n, i, j, k;\n"
              "    const double *u;\n"
              "    double *y, *J = NULL, jac[%s_NOUT * %s_NIN];\n"
              "    int piston, step;\n\n"
              "    if (nrhs < 1 || nrhs > 3)\n"
              "        mexErrMsgIdAndTxt(\"%s:usage\", \"usage: [y, J] = %s_mex(u [, 'joint' | 'piston' | 'step', dt])\");\n"
              "    if (nrhs >= 2 && (!mxIsChar(prhs[1]) || mxGetString(prhs[1], mode, sizeof mode)))\n"
              "        mexErrMsgIdAndTxt(\"%s:usage\", \"the second argument is 'joint', 'piston' or 'step'\");\n"
              "    piston = !strcmp(mode, \"piston\");\n"
              "    step = !strcmp(mode, \"step\");\n"
              "    if (!piston && !step && strcmp(mode, \"joint\"))\n"
              "        mexErrMsgIdAndTxt(\"%s:usage\", \"unknown mode '%%s' (joint, piston, step)\", mode);\n"
              "    if (piston)\n        nin = %s_NP;\n"
              "    if (!mxIsDouble(prhs[0]) || mxIsComplex(prhs[0]) || mxGetM(prhs[0]) != nin)\n"
              "        mexErrMsgIdAndTxt(\"%s:input\", \"u must be a real %%d x N matrix\", (int)nin);\n"
              "    n = mxGetN(prhs[0]);\n"
              "    u = mxGetPr(prhs[0]);\n",
              U, U, U, n, n, n, n, U, n);
    if (kb_has_latch(r) && r->m.nstate == 1)
        sb_printf(b,
                  "    if (step) {\n"
                  "        double dt;\n"
                  "        if (nrhs != 3 || !mxIsDouble(prhs[2]) || mxGetNumberOfElements(prhs[2]) != 1)\n"
                  "            mexErrMsgIdAndTxt(\"%s:usage\", \"'step' takes the interval dt [s] as a scalar\");\n"
                  "        dt = mxGetScalar(prhs[2]);\n"
                  "        plhs[0] = mxCreateDoubleMatrix(1, n, mxREAL);\n"
                  "        y = mxGetPr(plhs[0]);\n"
                  "        for (i = 0; i < n; i++)\n"
                  "            y[i] = %s_latch_step_q(u + i * nin, dt);\n"
                  "        return;\n    }\n",
                  n, n);
    else
        sb_printf(b, "    if (step)\n        mexErrMsgIdAndTxt(\"%s:usage\", \"%s\");\n", n,
                  r->m.stateful ? "'step' steps a latch that is the only state; this model has more: call the C "
                                  "target's _step" : "the model is stateless: no latch to step");
    sb_printf(b,
              "    plhs[0] = mxCreateDoubleMatrix(%s_NOUT, n, mxREAL);\n"
              "    y = mxGetPr(plhs[0]);\n"
              "    if (nlhs > 1) {\n"
              "        mwSize dims[3];\n"
              "        dims[0] = %s_NOUT;\n        dims[1] = nin;\n        dims[2] = n;\n"
              "        plhs[1] = mxCreateNumericArray(3, dims, mxDOUBLE_CLASS, mxREAL);\n"
              "        J = mxGetPr(plhs[1]);\n    }\n"
              "    for (i = 0; i < n; i++) {\n"
              "        if (piston)\n            %s_force(u + i * nin, y + i * %s_NOUT, J ? jac : NULL);\n"
              "        else\n            %s_eval(u + i * nin, y + i * %s_NOUT, J ? jac : NULL);\n"
              "        if (J) /* row-major C to column-major MATLAB */\n"
              "            for (j = 0; j < %s_NOUT; j++)\n"
              "                for (k = 0; k < nin; k++)\n"
              "                    J[i * %s_NOUT * nin + k * %s_NOUT + j] = jac[j * nin + k];\n"
              "    }\n}\n",
              U, U, n, U, n, U, U, U, U);
}

/* The MuJoCo actuator carrying state k: the knee's own (the moment, state 0) is NAME,
 * the others NAME_<state> with no force of their own (MuJoCo 2.2: one activation per
 * actuator). */
static void kb_mj_name(const kb_render *r, int k, char *out, size_t len)
{
    if (k == 0)
        snprintf(out, len, "%s", r->s->name);
    else
        snprintf(out, len, "%s_%s", r->s->name, r->in_q[3 + k].sym);
}

static void kb_render_mujoco_h(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kb_provenance(b, r, "MuJoCo callbacks for the exported knee actuator", kb_esc_c_comment);
    sb_printf(b,
              "/*\n * The actuator named \"%s\" in %s_actuator.xml (dyntype, biastype \"user\", gain 0) gets\n"
              " * its force from %s_eval at the hinge's qpos and qvel and its activation, %s, from\n"
              " * its derivative. MuJoCo integrates act explicitly: with the stiff latch rates (k_set + k_reset = %.6g /s)\n"
              " * keep the time step below 2/(k_set + k_reset) or define %s_MJ_EXACT_STEP to return the\n"
              " * rate that makes an Euler step the exact latch step over opt.timestep (as kneebench does).\n"
              " * Other actuators are left to the callbacks installed before (chained).\n */\n",
              n, n, n, r->m.nstate ? r->in_q[3].sym : "none (stateless)",
              kb_export_switch(r->s).k_set + kb_export_switch(r->s).k_reset, U);
    if (r->m.nstate > 1) {
        char a1[96], a2[96];
        kb_mj_name(r, 1, a1, sizeof a1);
        kb_mj_name(r, r->m.nstate - 1, a2, sizeof a2);
        sb_printf(b, "/* The model's other states ride on the activations of the force-less actuators %s%s%s that\n"
                     " * follow it in the fragment (MuJoCo 2.2 gives an actuator one activation), integrated\n"
                     " * explicitly too: keep the time step well below the lag's tau, and the Dahl state's\n"
                     " * 1/(rho |xd|).\n */\n",
                  a1, r->m.nstate > 2 ? ", " : "", r->m.nstate > 2 ? a2 : "");
    }
    sb_printf(b, "#ifndef %s_MUJOCO_H\n#define %s_MUJOCO_H\n\n#include <mujoco/mujoco.h>\n\n", U, U);
    sb_printf(b, "/* Installs the callbacks, keeping the previous ones (in prev[2]: act_dyn, act_bias) for the\n"
                 " * other actuators. */\nvoid %s_mujoco_install(mjfAct prev[2]);\n", n);
    sb_printf(b, "mjtNum %s_mujoco_act_dyn(const mjModel *m, const mjData *d, int id);\n", n);
    sb_printf(b, "mjtNum %s_mujoco_act_bias(const mjModel *m, const mjData *d, int id);\n\n#endif\n", n);
}

static void kb_render_mujoco_c(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    char an[96];
    kb_provenance(b, r, "MuJoCo callbacks for the exported knee actuator", kb_esc_c_comment);
    sb_printf(b, "#include <string.h>\n\n#include \"%s.h\"\n#include \"%s_mujoco.h\"\n\n", n, n);
    /* The previous callbacks are MuJoCo's own process-wide state; chaining needs them
     * kept somewhere, and the caller owns that storage. */
    sb_printf(b,
              "/* MuJoCo's callbacks are process-wide; chaining to the previous ones needs this one\n"
              " * pointer to the caller's prev[2]. The C target itself keeps no state. */\n"
              "static mjfAct *%s_prev;\n\n", n);
    sb_printf(b, "/* The actuators of the states, in the order of the %s_S_* enum (the first is the knee's). */\n"
                 "static const char *const %s_actuators[] = {", n, n);
    for (int k = 0; k < (r->m.nstate ? r->m.nstate : 1); k++) {
        kb_mj_name(r, k, an, sizeof an);
        sb_printf(b, "%s\"", k ? ", " : "");
        sb_esc(b, kb_esc_c_string, an);
        sb_printf(b, "\"");
    }
    sb_printf(b, "};\n\n");
    sb_printf(b,
              "/* Which of ours actuator id is (its state's index), or -1. */\n"
              "static int %s_which(const mjModel *m, int id)\n{\n"
              "    const char *name = mj_id2name(m, mjOBJ_ACTUATOR, id);\n"
              "    int k;\n"
              "    if (!name || m->actuator_trntype[id] != mjTRN_JOINT)\n        return -1;\n"
              "    for (k = 0; k < (int)(sizeof %s_actuators / sizeof %s_actuators[0]); k++)\n"
              "        if (!strcmp(name, %s_actuators[k]))\n            return k;\n"
              "    return -1;\n}\n\n",
              n, n, n, n);
    sb_printf(b,
              "/* The activation of actuator id. */\n"
              "static mjtNum %s_act(const mjModel *m, const mjData *d, int id)\n{\n"
              "#if mjVERSION_HEADER >= 230\n"
              "    return d->act[m->actuator_actadr[id]];\n"
              "#else /* before 2.3 the activations are those of the last na actuators */\n"
              "    return d->act[id - (m->nu - m->na)];\n"
              "#endif\n}\n\n",
              n);
    sb_printf(b,
              "/* Joint inputs of the actuators' hinge: q, qd, qdd (the last step's), the states = the\n"
              " * activations of our actuators. */\n"
              "static void %s_inputs(const mjModel *m, const mjData *d, int id, double u[%s_NIN])\n{\n"
              "    int j = m->actuator_trnid[2 * id], k;\n"
              "    u[%s_IN_Q] = d->qpos[m->jnt_qposadr[j]];\n"
              "    u[%s_IN_QD] = d->qvel[m->jnt_dofadr[j]];\n"
              "    u[%s_IN_QDD] = d->qacc[m->jnt_dofadr[j]];\n"
              "    for (k = 3; k < %s_NIN; k++)\n"
              "        u[k] = %s_act(m, d, mj_name2id(m, mjOBJ_ACTUATOR, %s_actuators[k - 3]));\n}\n\n",
              n, U, U, U, U, U, n, n);
    sb_printf(b,
              "mjtNum %s_mujoco_act_dyn(const mjModel *m, const mjData *d, int id)\n{\n"
              "    double u[%s_NIN], y[%s_NOUT];\n"
              "    int k = %s_which(m, id);\n"
              "    if (k < 0)\n        return %s_prev && %s_prev[0] ? %s_prev[0](m, d, id) : 0;\n",
              n, U, U, n, n, n, n);
    if (!r->m.stateful) {
        sb_printf(b, "    (void)u, (void)y;\n    return 0; /* stateless: no activation */\n}\n\n");
        goto bias;
    }
    sb_printf(b, "    %s_inputs(m, d, id, u);\n", n);
    if (kb_has_latch(r))
        sb_printf(b,
                  "#ifdef %s_MJ_EXACT_STEP\n"
                  "    if (k == %s_S_L)\n"
                  "        return (%s_latch_step_q(u, m->opt.timestep) - u[%s_IN_L]) / m->opt.timestep;\n"
                  "#endif\n",
                  U, U, n, U);
    if (r->m.nstate == 1) /* k is 0: said so, or GCC sees y[1 + k] past y[] after the exact step */
        sb_printf(b, "    %s_eval(u, y, NULL);\n    (void)k;\n    return y[1];\n}\n\n", n);
    else
        sb_printf(b, "    %s_eval(u, y, NULL);\n    return y[1 + k];\n}\n\n", n);
bias:
    sb_printf(b,
              "mjtNum %s_mujoco_act_bias(const mjModel *m, const mjData *d, int id)\n{\n"
              "    double u[%s_NIN], y[%s_NOUT];\n"
              "    int k = %s_which(m, id);\n"
              "    if (k < 0)\n        return %s_prev && %s_prev[1] ? %s_prev[1](m, d, id) : 0;\n"
              "    if (k > 0)\n        return 0; /* a state's carrier: no force */\n"
              "    %s_inputs(m, d, id, u);\n"
              "    %s_eval(u, y, NULL);\n"
              "    return y[%s_OUT_M];\n}\n\n"
              "void %s_mujoco_install(mjfAct prev[2])\n{\n"
              "    prev[0] = mjcb_act_dyn;\n    prev[1] = mjcb_act_bias;\n"
              "    %s_prev = prev;\n"
              "    mjcb_act_dyn = %s_mujoco_act_dyn;\n    mjcb_act_bias = %s_mujoco_act_bias;\n}\n",
              n, U, U, n, n, n, n, n, n, U, n, n, n, n);
}

/* The provenance comment as an XML comment: built with the XML comment escaper, and
 * each line through it once more, so that not even our own text can hold a "--". */
static void kb_xml_comment(sbuf *b, kb_render *r, const char *what)
{
    sbuf t = {0};
    kb_provenance(&t, r, what, kb_esc_xml_comment);
    if (t.oom || !t.p) {
        b->oom = 1;
        return;
    }
    sb_printf(b, "<!--\n");
    char *save = NULL;
    for (char *line = strtok_r(t.p, "\n", &save); line; line = strtok_r(NULL, "\n", &save)) {
        while (*line == '/' || *line == '*' || *line == ' ')
            line++;
        if (*line) {
            sb_printf(b, "  ");
            sb_esc(b, kb_esc_xml_comment, line);
            sb_printf(b, "\n");
        }
    }
    sb_printf(b, "-->\n");
    free(t.p);
}

static void kb_render_mujoco_xml(sbuf *b, kb_render *r)
{
    char an[96];
    sb_printf(b, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    kb_xml_comment(b, r, "MJCF actuator fragment (include it in the model)");
    sb_printf(b, "<mujoco>\n  <actuator>\n    <!-- force = bias (the knee moment from %s_eval), activation = the ",
              r->s->name);
    sb_esc(b, kb_esc_xml_comment, r->m.nstate ? r->in_q[3].what : "none (stateless)");
    sb_printf(b, ";\n         the callbacks come from %s_mujoco.c -->\n    <general name=\"", r->s->name);
    sb_esc(b, kb_esc_xml_attr, r->s->name);
    sb_printf(b, "\" joint=\"");
    sb_esc(b, kb_esc_xml_attr, r->s->joint);
    sb_printf(b,
              "\" dyntype=\"%s\" gaintype=\"fixed\" gainprm=\"0\"\n"
              "             biastype=\"user\" ctrllimited=\"false\" forcelimited=\"false\"/>\n",
              r->m.stateful ? "user" : "none");
    for (int k = 1; k < r->m.nstate; k++) {
        kb_mj_name(r, k, an, sizeof an);
        sb_printf(b,
                  "    <!-- no force: its activation carries the state %s [%s] (MuJoCo 2.2: one per actuator);\n"
                  "         keep these right after the knee's, in this order -->\n    <general name=\"",
                  r->in_q[3 + k].sym, r->in_q[3 + k].units);
        sb_esc(b, kb_esc_xml_attr, an);
        sb_printf(b, "\" joint=\"");
        sb_esc(b, kb_esc_xml_attr, r->s->joint);
        sb_printf(b, "\" dyntype=\"user\" gaintype=\"fixed\" gainprm=\"0\"\n"
                     "             biastype=\"none\" ctrllimited=\"false\" forcelimited=\"false\"/>\n");
    }
    sb_printf(b, "  </actuator>\n</mujoco>\n");
}

/* What the model's states are, for the refusals: "the swing latch L (...), ...". */
static void kb_states_text(const xmodel *m, char *out, size_t len)
{
    out[0] = 0;
    for (int k = 0; k < m->nstate; k++) {
        size_t u = strlen(out);
        int v = m->svar[k];
        snprintf(out + u, len - u, "%s%s", k ? (k + 1 == m->nstate ? " and " : ", ") : "",
                 v >= V_FX0 ? kb_effect_ext((kb_effect)(v - V_FX0))->state_text
                            : "the swing latch L (the balance wheel, dL/dt = k_set H (1 - L) - k_reset R (1 - S1) L)");
    }
}

/* The stateful refusal names the states, their equations and the ways out. */
static int kb_opensim_refuse(const kb_export_spec *s, const xmodel *m)
{
    char st[512];
    int others = m->nstate - (!s->latch_fixed);
    kb_states_text(m, st, sizeof st);
    return kb_error(KB_ESTATE,
                    "model %s%s (%s) is stateful: %s carr%s the history, and an OpenSim "
                    "ExpressionBasedCoordinateForce sees only q and qdot. %s%stake the c target into an OpenSim "
                    "plugin (a Force with the state%s as state variable%s)%s",
                    s->extended ? "extended " : "", kb_model_name(s->kind), s->setting, st, m->nstate > 1 ? "y" : "ies",
                    s->latch_fixed ? "" : "Fix the latch with --latch 0 (stance: high flexion resistance) or --latch 1 "
                                          "(swing), or ",
                    others ? "(the force lag and the Dahl state cannot be fixed: they are what the effect is) " : "",
                    m->nstate > 1 ? "s" : "", m->nstate > 1 ? "s" : "", others ? ", or use --target c" : ", or use --target mujoco");
}

static void kb_render_opensim(sbuf *b, kb_render *r)
{
    sb_printf(b, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    kb_xml_comment(b, r, "OpenSim ForceSet: the knee cylinder as an ExpressionBasedCoordinateForce");
    sb_printf(b, "<OpenSimDocument Version=\"40000\">\n  <ForceSet name=\"");
    sb_esc(b, kb_esc_xml_attr, r->s->name);
    sb_printf(b, "\">\n    <objects>\n      <ExpressionBasedCoordinateForce name=\"");
    sb_esc(b, kb_esc_xml_attr, r->s->name);
    sb_printf(b, "\">\n        <!-- generalized force on the coordinate [N*m]: q [rad], qdot [rad/s] -->\n"
                 "        <coordinate>");
    sb_esc(b, kb_esc_xml_text, r->s->coordinate);
    sb_printf(b, "</coordinate>\n        <expression>");
    xe_lepton(b, &r->m.g, r->m.yq[0]);
    sb_printf(b, "</expression>\n      </ExpressionBasedCoordinateForce>\n    </objects>\n"
                 "    <groups/>\n  </ForceSet>\n</OpenSimDocument>\n");
}

/* ---- the sidecar ----------------------------------------------------------------- */

static json_t *kb_range(double lo, double hi) { return json_pack("[f, f]", lo, hi); }

static json_t *kb_ports_json(const kb_port *p, int n)
{
    json_t *a = json_array();
    for (int i = 0; i < n; i++)
        json_array_append_new(a, json_pack("{s:s, s:s, s:s}", "name", p[i].sym, "units", p[i].units, "meaning", p[i].what));
    return a;
}

/* One exported effect, named as in the file (kb_effect_name): its parameters (SI) and
 * how it enters the exported model. */
static void kb_fx_json(json_t *a, kb_effect e, const char *form, json_t *params)
{
    json_array_append_new(a, json_pack("{s:s, s:s, s:o}", "effect", kb_effect_name(e), "form", form, "parameters", params));
}

/* An effect's parameters in the sidecar: key unit-suffixed (json), per phase an object
 * by phase. */
static json_t *kb_fx_params_json(const kb_export_spec *s, const kb_ext_fx *x)
{
    json_t *o = json_object();
    for (int k = 0; k < kb_ext_nparams(x); k++) {
        const kb_ext_param *p = &x->param[k];
        const double *v = kb_ext_value((kb_ext_effects *)&s->fx, p);
        if (!p->per_phase) {
            json_object_set_new(o, p->json ? p->json : p->name, json_real(v[0]));
            continue;
        }
        for (int ph = 0; ph < kb_model_nphases(s->kind); ph++)
            json_object_set_new(o, kb_model_phase_name(s->kind, ph), json_real(v[ph]));
    }
    return o;
}

static json_t *kb_extended_json(const kb_export_spec *s)
{
    json_t *a = json_array();
    const kb_ext_fx *x;
    for (int i = 0, e; (e = kb_listed(s, i, &x)) >= 0; i++)
        kb_fx_json(a, (kb_effect)e, x->form ? x->form : "", kb_fx_params_json(s, x));
    return json_pack("{s:s, s:o, s:s, s:s}", "diagnosis", s->model_group, "effects", a, "left_out", s->left_out,
                     "abs_and_sign", s->smooth == 1 ? "exact |xd| (as diagnose)" : "|xd| ~ xd tanh(xd/v0), v0 as exported");
}

static json_t *kb_switch_json(const kb_switch_params *sw)
{
    return json_pack("{s:f, s:f, s:f, s:f, s:f, s:f}", "v0_m_per_s", sw->v0, "x0_m", sw->x0, "x_hy_m", sw->x_hy,
                     "x_r_m", sw->x_hy + 4.0 * sw->x0, "k_set_per_s", sw->k_set, "k_reset_per_s", sw->k_reset);
}

static char *kb_render_json(kb_render *r)
{
    const kb_export_spec *s = r->s;
    kb_switch_params sw = kb_export_switch(s);
    json_t *o = json_object(), *coef = json_object(), *phases = json_array(), *rows = json_array();
    double sg = s->angle_sign, q1 = (s->theta_min - s->angle_offset) * sg, q2 = (s->theta_max - s->angle_offset) * sg;
    for (int p = 0; p < kb_model_nphases(s->kind); p++) {
        json_array_append_new(phases, json_string(kb_model_phase_name(s->kind, p)));
        json_object_set_new(coef, kb_model_phase_name(s->kind, p),
                            json_pack("{s:f, s:f, s:f}", "c_Ns_per_m", s->coef[3 * p], "k_N_per_m", s->coef[3 * p + 1],
                                      "f_N", s->coef[3 * p + 2]));
    }
    for (size_t i = 0; i < s->nsmooth; i++) {
        const kb_export_smooth_row *w = &s->smooth_rows[i];
        json_array_append_new(rows, json_pack("{s:s, s:I, s:f, s:f, s:f, s:f, s:f, s:f, s:f}", "run", w->run, "n",
                                              (json_int_t)w->n, "rms_dM_Nm", w->rms_dM, "max_dM_Nm", w->max_dM,
                                              "rms_M_Nm", w->rms_M, "rms_dF_N", w->rms_dF, "max_dF_N", w->max_dF,
                                              "rmse_measured_as_saved_N", w->rmse_fit,
                                              "rmse_measured_as_exported_N", w->rmse_export));
    }
    json_object_set_new(o, "format", json_string("kneebench-export"));
    json_object_set_new(o, "format_version", json_integer(1));
    json_object_set_new(o, "name", json_string(s->name));
    char src[128];
    kb_source_text(s, src, sizeof src);
    json_object_set_new(o, "model", json_string(s->extended ? "extended" : kb_model_name(s->kind)));
    json_object_set_new(o, "base_model", json_string(kb_model_name(s->kind)));
    json_object_set_new(o, "model_group", json_string(src));
    json_object_set_new(o, "setting", json_string(s->setting));
    json_object_set_new(o, "phases", phases);
    json_object_set_new(o, "coefficients", coef);
    json_object_set_new(o, "switch", kb_switch_json(&sw));
    json_object_set_new(o, "switch_as_fitted", kb_switch_json(&s->sw_fit));
    json_object_set_new(o, "smoothing",
                        json_pack("{s:f, s:b, s:s, s:o}", "factor", s->smooth, "refitted", s->refit, "what",
                                  s->refit ? "v0 and x0 multiplied by factor; coefficients refitted on the fit runs"
                                           : "v0 and x0 multiplied by factor; coefficients as saved",
                                  "moment_change_on_campaign_data", rows));
    json_object_set_new(o, "latch", s->latch_fixed ? json_pack("{s:b, s:f}", "state", 0, "fixed_value", s->latch_value)
                                                   : json_pack("{s:b, s:s}", "state", 1, "initial", "0 at run start"));
    json_object_set_new(o, "geometry", json_pack("{s:f, s:f, s:f}", "ac_m", s->geom.ac, "ab_m", s->geom.ab, "bc0_m",
                                                 kb_geometry_bc(&s->geom, M_PI_2)));
    json_object_set_new(o, "angle_map", json_pack("{s:s, s:f, s:f, s:f}", "convention",
                                                  "knee flexion theta = sign * q + offset; moment on q = sign * M",
                                                  "sign", s->angle_sign, "offset_rad", s->angle_offset, "offset_deg",
                                                  s->angle_offset * 180 / M_PI));
    json_object_set_new(
        o, "valid_range",
        json_pack("{s:o, s:o, s:o, s:o, s:o, s:o, s:s}", "knee_flexion_deg",
                  kb_range(s->theta_min * 180 / M_PI, s->theta_max * 180 / M_PI), "knee_rate_deg_per_s",
                  kb_range(s->rate_min * 180 / M_PI, s->rate_max * 180 / M_PI), "q_rad", kb_range(fmin(q1, q2), fmax(q1, q2)),
                  "qd_rad_per_s", kb_range(fmin(sg * s->rate_min, sg * s->rate_max), fmax(sg * s->rate_min, sg * s->rate_max)),
                  "piston_position_m", kb_range(s->x_min, s->x_max), "piston_velocity_m_per_s", kb_range(s->v_min, s->v_max),
                  "from", "every sample of the runs listed in source.runs"));
    json_object_set_new(o, "inputs", kb_ports_json(r->in_q, r->nin));
    json_object_set_new(o, "outputs", kb_ports_json(r->out_q, r->nout));
    json_object_set_new(o, "piston_inputs", kb_ports_json(r->in_p, r->nin));
    json_object_set_new(o, "piston_outputs", kb_ports_json(r->out_p, r->nout));
    json_object_set_new(o, "states", kb_ports_json(r->in_q + 3, r->m.nstate));
    if (s->extended)
        json_object_set_new(o, "extended", kb_extended_json(s));
    json_object_set_new(
        o, "source",
        json_pack("{s:s, s:s, s:s, s:s, s:s}", "file", s->source, "runs", s->runs, "fit_runs", s->fit_runs,
                  "run_data_sha256", s->sha256, "hash_recipe",
                  "sha256 over the runs in source.runs, in that order, as for provenance_data_sha256 "
                  "(kneebench-file(5), PROVENANCE): for each, its id and a NUL byte, the sample count as "
                  "uint64 LE, then time, position_cmd, position, force as float64 LE, cycle as int32 LE, "
                  "flags as uint16 LE"));
    json_object_set_new(o, "toolkit", json_sprintf("kneebench %s", s->version));
    json_object_set_new(o, "toolkit_commit", json_string(s->commit));
    if (s->model_saved)
        json_object_set_new(o, "model_provenance",
                            json_pack("{s:s, s:s, s:s, s:s, s:b}", "created", s->model_created, "git_commit",
                                      s->model_commit, "command_line", s->model_command, "velocity_method",
                                      s->model_velocity, "data_still_matches", s->model_data_matches));
    char *text = json_dumps(o, JSON_INDENT(2) | JSON_REAL_PRECISION(17));
    json_decref(o);
    return text;
}

/* ---- rendering ------------------------------------------------------------------- */

static int kb_add_file(kb_export_file **files, size_t *n, const char *name, sbuf *b)
{
    kb_export_file *f = realloc(*files, sizeof **files * (*n + 1));
    if (!f || b->oom || !b->p) {
        free(b->p);
        if (f)
            *files = f;
        return kb_error(KB_ENOMEM, "export: out of memory writing %s", name);
    }
    *files = f;
    snprintf(f[*n].name, sizeof f[*n].name, "%s", name);
    f[*n].text = b->p;
    f[*n].len = b->len;
    (*n)++;
    memset(b, 0, sizeof *b);
    return KB_OK;
}

typedef void (*kb_renderer)(sbuf *b, kb_render *r);

static int kb_emit(kb_export_file **files, size_t *n, kb_render *r, const char *suffix, kb_renderer fn)
{
    sbuf b = {0};
    snprintf(r->file, sizeof r->file, "%s%s", r->s->name, suffix);
    fn(&b, r);
    return kb_add_file(files, n, r->file, &b);
}

int kb_export_render(const kb_export_spec *s, kb_export_target t, kb_export_file **files, size_t *nfiles)
{
    kb_render r;
    int rc;
    *files = NULL;
    *nfiles = 0;
    if ((rc = kb_export_spec_check(s)))
        return rc;
    memset(&r, 0, sizeof r);
    r.s = s;
    for (size_t i = 0; s->name[i] && i + 1 < sizeof r.up; i++)
        r.up[i] = (char)(s->name[i] >= 'a' && s->name[i] <= 'z' ? s->name[i] - 32 : s->name[i]);
    if ((rc = xmodel_build(s, &r.m)))
        return rc;
    kb_render_ports(&r);
    if (t == KB_EXPORT_OPENSIM && r.m.stateful)
        rc = kb_opensim_refuse(s, &r.m);
    else if (t == KB_EXPORT_OPENSIM && xg_uses(&r.m.g, r.m.yq[0], V_QDD))
        rc = kb_error(KB_ESTATE, "model %s depends on the knee acceleration, which an ExpressionBasedCoordinateForce "
                                 "does not see (%s)", kb_model_name(s->kind),
                      s->extended ? "the inertia m xdd: the coordinate's mass matrix in the OpenSim model can carry it" : "");
    if (!rc && (t == KB_EXPORT_C || t == KB_EXPORT_MEX || t == KB_EXPORT_MUJOCO))
        if (!(rc = kb_emit(files, nfiles, &r, ".h", kb_render_h)))
            rc = kb_emit(files, nfiles, &r, ".c", kb_render_c);
    if (!rc && t == KB_EXPORT_MEX)
        rc = kb_emit(files, nfiles, &r, "_mex.c", kb_render_mex);
    if (!rc && t == KB_EXPORT_MUJOCO && !(rc = kb_emit(files, nfiles, &r, "_mujoco.h", kb_render_mujoco_h)) &&
        !(rc = kb_emit(files, nfiles, &r, "_mujoco.c", kb_render_mujoco_c)))
        rc = kb_emit(files, nfiles, &r, "_actuator.xml", kb_render_mujoco_xml);
    if (!rc && t == KB_EXPORT_OPENSIM)
        rc = kb_emit(files, nfiles, &r, "_forceset.xml", kb_render_opensim);
    if (!rc && t == KB_EXPORT_C_COMPLEX)
        rc = kb_emit(files, nfiles, &r, "_cs.c", kb_render_cs);
    if (!rc && t != KB_EXPORT_C_COMPLEX) {
        char *js = kb_render_json(&r), name[128];
        sbuf b = {0};
        snprintf(name, sizeof name, "%s.json", s->name);
        if (js)
            sb_printf(&b, "%s\n", js);
        free(js);
        if (!js)
            b.oom = 1;
        rc = kb_add_file(files, nfiles, name, &b);
    }
    xmodel_free(&r.m);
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
