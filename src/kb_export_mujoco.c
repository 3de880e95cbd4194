/* kb_export_mujoco.c — target mujoco: NAME_mujoco.{h,c}, the actuator callbacks, and
 * NAME_actuator.xml, the MJCF fragment declaring the actuators. Glue that only calls
 * the C target; the model's states ride on actuator activations. */
#include <stdio.h>

#include "kb_export_graph.h"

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

void kbx_render_mujoco_h(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kbx_provenance(b, r, "MuJoCo callbacks for the exported knee actuator", kb_esc_c_comment);
    kbx_printf(
        b,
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
        kbx_printf(b,
                   "/* The model's other states ride on the activations of the force-less actuators %s%s%s that\n"
                   " * follow it in the fragment (MuJoCo 2.2 gives an actuator one activation), integrated\n"
                   " * explicitly too: keep the time step well below the lag's tau, and the Dahl state's\n"
                   " * 1/(rho |xd|).\n */\n",
                   a1, r->m.nstate > 2 ? ", " : "", r->m.nstate > 2 ? a2 : "");
    }
    kbx_printf(b, "#ifndef %s_MUJOCO_H\n#define %s_MUJOCO_H\n\n#include <mujoco/mujoco.h>\n\n", U, U);
    kbx_printf(b,
               "/* Installs the callbacks, keeping the previous ones (in prev[2]: act_dyn, act_bias) for the\n"
               " * other actuators. */\nvoid %s_mujoco_install(mjfAct prev[2]);\n",
               n);
    kbx_printf(b, "mjtNum %s_mujoco_act_dyn(const mjModel *m, const mjData *d, int id);\n", n);
    kbx_printf(b, "mjtNum %s_mujoco_act_bias(const mjModel *m, const mjData *d, int id);\n\n#endif\n", n);
}

/* The generated file's private part: the chained callbacks, which actuators are ours,
 * their activations and the hinge's joint inputs. */
static void kb_mj_helpers(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    char an[96];
    /* The previous callbacks are MuJoCo's own process-wide state; chaining needs them
     * kept somewhere, and the caller owns that storage. */
    kbx_printf(b,
               "/* MuJoCo's callbacks are process-wide; chaining to the previous ones needs this one\n"
               " * pointer to the caller's prev[2]. The C target itself keeps no state. */\n"
               "static mjfAct *%s_prev;\n\n",
               n);
    kbx_printf(b,
               "/* The actuators of the states, in the order of the %s_S_* enum (the first is the knee's). */\n"
               "static const char *const %s_actuators[] = {",
               n, n);
    for (int k = 0; k < (r->m.nstate ? r->m.nstate : 1); k++) {
        kb_mj_name(r, k, an, sizeof an);
        kbx_printf(b, "%s\"", k ? ", " : "");
        kbx_esc(b, kb_esc_c_string, an);
        kbx_printf(b, "\"");
    }
    kbx_printf(b, "};\n\n");
    kbx_printf(b,
               "/* Which of ours actuator id is (its state's index), or -1. */\n"
               "static int %s_which(const mjModel *m, int id)\n{\n"
               "    const char *name = mj_id2name(m, mjOBJ_ACTUATOR, id);\n"
               "    int k;\n"
               "    if (!name || m->actuator_trntype[id] != mjTRN_JOINT)\n        return -1;\n"
               "    for (k = 0; k < (int)(sizeof %s_actuators / sizeof %s_actuators[0]); k++)\n"
               "        if (!strcmp(name, %s_actuators[k]))\n            return k;\n"
               "    return -1;\n}\n\n",
               n, n, n, n);
    kbx_printf(b,
               "/* The activation of actuator id. */\n"
               "static mjtNum %s_act(const mjModel *m, const mjData *d, int id)\n{\n"
               "#if mjVERSION_HEADER >= 230\n"
               "    return d->act[m->actuator_actadr[id]];\n"
               "#else /* before 2.3 the activations are those of the last na actuators */\n"
               "    return d->act[id - (m->nu - m->na)];\n"
               "#endif\n}\n\n",
               n);
    kbx_printf(b,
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
}

/* act_dyn: the derivative of the activation, the state actuator id carries (none when
 * the model is stateless). */
static void kb_mj_act_dyn(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kbx_printf(b,
               "mjtNum %s_mujoco_act_dyn(const mjModel *m, const mjData *d, int id)\n{\n"
               "    double u[%s_NIN], y[%s_NOUT];\n"
               "    int k = %s_which(m, id);\n"
               "    if (k < 0)\n        return %s_prev && %s_prev[0] ? %s_prev[0](m, d, id) : 0;\n",
               n, U, U, n, n, n, n);
    if (!r->m.stateful) {
        kbx_printf(b, "    (void)u, (void)y;\n    return 0; /* stateless: no activation */\n}\n\n");
        return;
    }
    kbx_printf(b, "    %s_inputs(m, d, id, u);\n", n);
    if (kbx_has_latch(r))
        kbx_printf(b,
                   "#ifdef %s_MJ_EXACT_STEP\n"
                   "    if (k == %s_S_L)\n"
                   "        return (%s_latch_step_q(u, m->opt.timestep) - u[%s_IN_L]) / m->opt.timestep;\n"
                   "#endif\n",
                   U, U, n, U);
    if (r->m.nstate == 1) /* k is 0: said so, or GCC sees y[1 + k] past y[] after the exact step */
        kbx_printf(b, "    %s_eval(u, y, NULL);\n    (void)k;\n    return y[1];\n}\n\n", n);
    else
        kbx_printf(b, "    %s_eval(u, y, NULL);\n    return y[1 + k];\n}\n\n", n);
}

/* act_bias: the knee moment as the force of the knee's actuator, and the installer. */
static void kb_mj_act_bias(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kbx_printf(b,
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

void kbx_render_mujoco_c(sbuf *b, kb_render *r)
{
    const char *n = r->s->name;
    kbx_provenance(b, r, "MuJoCo callbacks for the exported knee actuator", kb_esc_c_comment);
    kbx_printf(b, "#include <string.h>\n\n#include \"%s.h\"\n#include \"%s_mujoco.h\"\n\n", n, n);
    kb_mj_helpers(b, r);
    kb_mj_act_dyn(b, r);
    kb_mj_act_bias(b, r);
}

void kbx_render_mujoco_xml(sbuf *b, kb_render *r)
{
    char an[96];
    kbx_printf(b, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    kbx_xml_comment(b, r, "MJCF actuator fragment (include it in the model)");
    kbx_printf(b, "<mujoco>\n  <actuator>\n    <!-- force = bias (the knee moment from %s_eval), activation = the ",
               r->s->name);
    kbx_esc(b, kb_esc_xml_comment, r->m.nstate ? r->in_q[3].what : "none (stateless)");
    kbx_printf(b, ";\n         the callbacks come from %s_mujoco.c -->\n    <general name=\"", r->s->name);
    kbx_esc(b, kb_esc_xml_attr, r->s->name);
    kbx_printf(b, "\" joint=\"");
    kbx_esc(b, kb_esc_xml_attr, r->s->joint);
    kbx_printf(b,
               "\" dyntype=\"%s\" gaintype=\"fixed\" gainprm=\"0\"\n"
               "             biastype=\"user\" ctrllimited=\"false\" forcelimited=\"false\"/>\n",
               r->m.stateful ? "user" : "none");
    for (int k = 1; k < r->m.nstate; k++) {
        kb_mj_name(r, k, an, sizeof an);
        kbx_printf(b,
                   "    <!-- no force: its activation carries the state %s [%s] (MuJoCo 2.2: one per actuator);\n"
                   "         keep these right after the knee's, in this order -->\n    <general name=\"",
                   r->in_q[3 + k].sym, r->in_q[3 + k].units);
        kbx_esc(b, kb_esc_xml_attr, an);
        kbx_printf(b, "\" joint=\"");
        kbx_esc(b, kb_esc_xml_attr, r->s->joint);
        kbx_printf(b, "\" dyntype=\"user\" gaintype=\"fixed\" gainprm=\"0\"\n"
                      "             biastype=\"none\" ctrllimited=\"false\" forcelimited=\"false\"/>\n");
    }
    kbx_printf(b, "  </actuator>\n</mujoco>\n");
}
