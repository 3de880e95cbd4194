/* kb_export_opensim.c — target opensim: NAME_forceset.xml, the moment as one Lepton
 * expression of q and qdot in an ExpressionBasedCoordinateForce. That force sees no
 * state and no acceleration, so the target is stateless-only: the refusal here names
 * what is stateful and the ways out. */
#include <stdio.h>
#include <string.h>

#include "kb_error.h"
#include "kb_export_graph.h"

/* Lepton (OpenSim) text of node i, fully parenthesised and inlined. */
static void xe_lepton(sbuf *b, const xg *g, int i)
{
    static const char *const fn[] = {[X_TANH] = "tanh", [X_SQRT] = "sqrt", [X_SIN] = "sin",   [X_COS] = "cos",
                                     [X_EXP] = "exp",   [X_COSH] = "cosh", [X_SINH] = "sinh", [X_ABS] = "abs"};
    static const char opc[] = {[X_ADD] = '+', [X_SUB] = '-', [X_MUL] = '*', [X_DIV] = '/'};
    const xnode *n = &g->n[i];
    char lit[48];
    switch (n->op) {
    case X_CONST:
        kbx_num(n->val, lit, sizeof lit);
        kbx_printf(b, "%s", lit);
        break;
    case X_VAR: kbx_printf(b, "%s", n->var == V_Q ? "q" : n->var == V_QD ? "qdot" : "UNSUPPORTED"); break;
    case X_NEG:
        kbx_printf(b, "(-");
        xe_lepton(b, g, n->a);
        kbx_printf(b, ")");
        break;
    case X_ADD:
    case X_SUB:
    case X_MUL:
    case X_DIV:
        kbx_printf(b, "(");
        xe_lepton(b, g, n->a);
        kbx_printf(b, "%c", opc[n->op]);
        xe_lepton(b, g, n->b);
        kbx_printf(b, ")");
        break;
    default:
        kbx_printf(b, "%s(", fn[n->op]);
        xe_lepton(b, g, n->a);
        kbx_printf(b, ")");
        break;
    }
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
static int kb_stateful(const kb_export_spec *s, const xmodel *m)
{
    char st[512];
    int others = m->nstate - (!s->latch_fixed);
    kb_states_text(m, st, sizeof st);
    return kb_error(KB_ESTATE,
                    "model %s%s (%s) is stateful: %s carr%s the history, and an OpenSim "
                    "ExpressionBasedCoordinateForce sees only q and qdot. %s%stake the c target into an OpenSim "
                    "plugin (a Force with the state%s as state variable%s)%s",
                    s->extended ? "extended " : "", kb_model_name(s->kind), s->setting, st, m->nstate > 1 ? "y" : "ies",
                    s->latch_fixed ? ""
                                   : "Fix the latch with --latch 0 (stance: high flexion resistance) or --latch 1 "
                                     "(swing), or ",
                    others ? "(the force lag and the Dahl state cannot be fixed: they are what the effect is) " : "",
                    m->nstate > 1 ? "s" : "", m->nstate > 1 ? "s" : "",
                    others ? ", or use --target c" : ", or use --target mujoco");
}

/* The backend table's refusal for this stateless-only target (kb_export_target.c calls it when
 * the model has a state or uses the acceleration): a state first, since fixing the
 * latch is the likelier way out. */
int kbx_opensim_refuse(const kb_render *r)
{
    const kb_export_spec *s = r->s;
    if (r->m.stateful)
        return kb_stateful(s, &r->m);
    return kb_error(KB_ESTATE,
                    "model %s depends on the knee acceleration, which an ExpressionBasedCoordinateForce "
                    "does not see (%s)",
                    kb_model_name(s->kind),
                    s->extended ? "the inertia m xdd: the coordinate's mass matrix in the OpenSim model can carry it"
                                : "");
}

void kbx_render_opensim(sbuf *b, kb_render *r)
{
    kbx_printf(b, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    kbx_xml_comment(b, r, "OpenSim ForceSet: the knee cylinder as an ExpressionBasedCoordinateForce");
    kbx_printf(b, "<OpenSimDocument Version=\"40000\">\n  <ForceSet name=\"");
    kbx_esc(b, kb_esc_xml_attr, r->s->name);
    kbx_printf(b, "\">\n    <objects>\n      <ExpressionBasedCoordinateForce name=\"");
    kbx_esc(b, kb_esc_xml_attr, r->s->name);
    kbx_printf(b, "\">\n        <!-- generalized force on the coordinate [N*m]: q [rad], qdot [rad/s] -->\n"
                  "        <coordinate>");
    kbx_esc(b, kb_esc_xml_text, r->s->coordinate);
    kbx_printf(b, "</coordinate>\n        <expression>");
    xe_lepton(b, &r->m.g, r->m.yq[0]);
    kbx_printf(b, "</expression>\n      </ExpressionBasedCoordinateForce>\n    </objects>\n"
                  "    <groups/>\n  </ForceSet>\n</OpenSimDocument>\n");
}
