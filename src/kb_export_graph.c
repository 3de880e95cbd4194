/* kb_export_graph.c — the exporter's expression graph (kb_export_graph.h).
 *
 * Why a hand-written expression graph: the targets need the same formula as C code,
 * as its analytic Jacobian, as a complex-step twin and as a Lepton string, and no
 * C library in Debian does symbolic differentiation with code emission (GiNaC and
 * SymEngine are C++ and would bring a CAS for a dozen operators). The graph is
 * hash-consed (a shared subexpression is one node, emitted once as a temporary), and
 * unnamed literals are folded so that derivatives stay small. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "kb_export_graph.h"

/* Hash-consing by a linear search: the graphs are a few thousand nodes, built once per
 * export, and one node per subexpression is what lets the emitter write each shared
 * part once as a temporary. */
int kbx_node(xg *g, xop op, int a, int b, double val, int var, const char *name)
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

/* An unnamed constant: the only kind folded and simplified (parameters stay symbolic). */
static int xg_lit(const xg *g, int i, double *v)
{
    if (g->n[i].op != X_CONST || g->n[i].name[0])
        return 0;
    *v = g->n[i].val;
    return 1;
}

/* The one definition of each operation's value, shared by folding and kbx_eval so that
 * a folded literal is what evaluation would have computed. */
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

/* -a, folded on a literal and --a cancelled. */
int kbx_neg(xg *g, int a)
{
    double va;
    if (xg_lit(g, a, &va))
        return xc(g, -va);
    if (g->n[a].op == X_NEG)
        return g->n[a].a;
    return kbx_node(g, X_NEG, a, -1, 0, -1, NULL);
}

/* Binary node with the identities that keep derivatives small (x+0, x*1, x*0, ...). */
int kbx_bin(xg *g, xop op, int a, int b)
{
    double va = 0, vb = 0;
    int la = xg_lit(g, a, &va), lb = xg_lit(g, b, &vb);
    if (la && lb)
        return xc(g, xg_apply(op, va, vb));
    switch (op) {
    case X_ADD:
        if (la && va == 0)
            return b;
        if (lb && vb == 0)
            return a;
        break;
    case X_SUB:
        if (lb && vb == 0)
            return a;
        if (la && va == 0)
            return xneg(g, b);
        if (a == b)
            return xc(g, 0);
        break;
    case X_MUL:
        if ((la && va == 0) || (lb && vb == 0))
            return xc(g, 0);
        if (la && va == 1)
            return b;
        if (lb && vb == 1)
            return a;
        if (la && va == -1)
            return xneg(g, b);
        if (lb && vb == -1)
            return xneg(g, a);
        break;
    case X_DIV:
        if (la && va == 0)
            return xc(g, 0);
        if (lb && vb == 1)
            return a;
        break;
    default: break;
    }
    return kbx_node(g, op, a, b, 0, -1, NULL);
}
/* A function of one operand, folded on a literal. */
int kbx_fn(xg *g, xop op, int a)
{
    double va;
    if (xg_lit(g, a, &va))
        return xc(g, xg_apply(op, va, 0));
    return kbx_node(g, op, a, -1, 0, -1, NULL);
}

/* Whether node i depends on input var. */
int kbx_uses(const xg *g, int i, int var)
{
    const xnode *n = &g->n[i];
    if (n->op == X_VAR)
        return n->var == var;
    return (n->a >= 0 && kbx_uses(g, n->a, var)) || (n->b >= 0 && kbx_uses(g, n->b, var));
}

/* Numeric value of every node for the given inputs (vals[nn]). */
void kbx_eval(const xg *g, const double *in, double *vals)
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

/* The graph's operations for the effects' terms (kb_ext_fx.h). */
static int xb_c(void *g, double v) { return xc(g, v); }
static int xb_k(void *g, const char *name, double v) { return xk(g, name, v); }
static int xb_add(void *g, int a, int b) { return xadd(g, a, b); }
static int xb_sub(void *g, int a, int b) { return xsub(g, a, b); }
static int xb_mul(void *g, int a, int b) { return xmul(g, a, b); }
static int xb_div(void *g, int a, int b) { return xdiv(g, a, b); }
static int xb_tanh(void *g, int a) { return xfn(g, X_TANH, a); }

kb_xb kbx_ops(xg *g)
{
    kb_xb b = {g, xb_c, xb_k, xb_add, xb_sub, xb_mul, xb_div, xb_tanh};
    return b;
}
