/* kb_export_diff.c — symbolic differentiation of the expression graph: the chain rule
 * node by node, the derivative a node of the same graph, so that a Jacobian entry is
 * emitted, evaluated and simplified like any other expression (kb_export_graph.h). */
#include <math.h>
#include <stdlib.h>

#include "kb_export_graph.h"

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

int kbx_diff(xg *g, int i, int var)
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
