/* kb_export_c.c — target c: NAME.h (the interface: enums of the ports, prototypes) and
 * NAME.c (value and analytic Jacobian from the graph, the kinematics, the states' exact
 * steps). MEX and MuJoCo only call these, so the targets cannot drift apart. */
#include <stdio.h>

#include "kb_export_graph.h"

void kbx_render_h(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kbx_provenance(b, r, "Mauch S-N-S knee cylinder model, C99, <math.h> only", kb_esc_c_comment);
    kbx_printf(b, "/*\n * Every function is pure: no globals, no allocation, reentrant. Arrays are indexed by the\n"
                  " * enums below; a Jacobian is row-major, jac[i * NIN + j] = d y[i] / d u[j], and may be NULL.\n");
    if (r->m.nstate == 1 && kbx_has_latch(r))
        kbx_printf(b,
                   " * The latch L is the model's state: integrate dL/dt with the simulator, or step it exactly\n"
                   " * over a sample interval as kneebench does (%s_latch_step, inputs held).\n",
                   n);
    else if (r->m.stateful)
        kbx_printf(b,
                   " * The states (the inputs after the kinematic ones) are the model's: integrate their\n"
                   " * derivatives (the outputs after the first) with the simulator, or step them over a\n"
                   " * sample interval exactly as kneebench predicts them (%s_step).\n",
                   n);
    kbx_printf(b, " */\n#ifndef %s_H\n#define %s_H\n\n#ifdef __cplusplus\nextern \"C\" {\n#endif\n\n", U, U);
    kbx_ports_enum(b, r, "IN_", r->in_q, r->nin, "NIN", "joint-level inputs u[]");
    kbx_ports_enum(b, r, "OUT_", r->out_q, r->nout, "NOUT", "joint-level outputs y[]");
    kbx_ports_enum(b, r, "P_", r->in_p, r->nin, "NP", "piston-level inputs p[]");
    kbx_ports_enum(b, r, "PO_", r->out_p, r->nout, "NPO", "piston-level outputs y[]");
    if (r->m.stateful)
        kbx_ports_enum(b, r, "S_", r->in_q + 3, r->m.nstate, "NSTATE",
                       "states s[] (the inputs after the kinematic ones)");
    else
        kbx_printf(b, "enum { %s_NSTATE = 0 };\n\n", U);
    kbx_printf(b, "/* Knee moment%s and the full Jacobian, from the knee angle. */\n",
               r->m.stateful ? ", the states' derivatives" : "");
    kbx_printf(b, "void %s_eval(const double u[%s_NIN], double y[%s_NOUT], double jac[%s_NOUT * %s_NIN]);\n\n", n, U, U,
               U, U);
    kbx_printf(b, "/* Cylinder force F(x, xd, xdd%s)%s and the full Jacobian, at the piston. */\n",
               r->m.stateful ? ", states" : "", r->m.stateful ? ", the states' derivatives" : "");
    kbx_printf(b, "void %s_force(const double p[%s_NP], double y[%s_NPO], double jac[%s_NPO * %s_NP]);\n\n", n, U, U, U,
               U);
    kbx_printf(b,
               "/* Piston inputs from joint inputs: x = bc(theta + pi/2) - bc(pi/2), xd, xdd by the chain rule. */\n");
    kbx_printf(b, "void %s_kinematics(const double u[%s_NIN], double p[%s_NP]);\n\n", n, U, U);
    if (kbx_has_latch(r)) {
        kbx_printf(b, "/* The latch after an interval dt with x and xd held (the exact solution of the linear\n"
                      " * latch ODE, SPEC 4; bounded in [0, 1] however stiff the rates). */\n");
        kbx_printf(b, "double %s_latch_step(const double p[%s_NP], double dt);\n", n, U);
        kbx_printf(b, "double %s_latch_step_q(const double u[%s_NIN], double dt);\n\n", n, U);
    }
    if (r->m.stateful) {
        kbx_printf(b, "/* The states s1 at the end of an interval dt from inputs p0 (with the states at its start)\n"
                      " * to p1 (its states ignored), as kneebench predicts them: the latch exactly with p1's x, xd\n"
                      " * held, the Dahl state exactly for x linear over the interval, the lag exactly for a force\n"
                      " * linear over it (first-order hold). */\n");
        kbx_printf(b,
                   "void %s_step(const double p0[%s_NP], const double p1[%s_NP], double dt, double s1[%s_NSTATE]);\n",
                   n, U, U, U);
        kbx_printf(
            b, "void %s_step_q(const double u0[%s_NIN], const double u1[%s_NIN], double dt, double s1[%s_NSTATE]);\n\n",
            n, U, U, U);
    }
    kbx_printf(b, "#ifdef __cplusplus\n}\n#endif\n#endif\n");
}

/* The static inner function a state step needs: latch rates and the force before the lag. */
static void kb_render_cyl(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    char idx[6][96];
    const char *inidx[6], *lhs[3] = {"r[0]", "r[1]", "r[2]"};
    int roots[3] = {r->m.ra, r->m.rb, r->m.fcyl};
    kbx_idx(idx, U, "P_", r->in_p, r->nin);
    for (int i = 0; i < r->nin; i++)
        inidx[i] = idx[i];
    kbx_printf(
        b, "\n/* Latch set rate a = k_set H, reset rate b = k_reset R (1 - S1), cylinder force before the lag. */\n");
    kbx_printf(b, "static void %s_cyl(const double p[%s_NP], double r[3])\n{\n", n, U);
    kbx_body(b, &r->m.g, &kbx_c_double, "p", inidx, r->vars_p, r->nin, roots, lhs, 3, 0, NULL);
    kbx_printf(b, "}\n");
}

static void kb_render_latch_step(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kbx_printf(b,
               "\n"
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

/* The states over one interval, the same steps as kb_ext_predict (kb_extended.h). */
static void kb_render_step(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    char lit[48];
    kbx_printf(b,
               "\nvoid %s_step(const double p0[%s_NP], const double p1[%s_NP], double dt, double s1[%s_NSTATE])\n{\n"
               "    double p[%s_NP];\n    int i;\n"
               "    for (i = 0; i < 3; i++)\n        p[i] = p1[i];\n"
               "    for (i = 3; i < %s_NP; i++)\n        p[i] = p0[i];\n",
               n, U, U, U, U, U);
    if (kbx_has_latch(r))
        kbx_printf(b, "    p[%s_P_L] = s1[%s_S_L] = %s_latch_step(p, dt);\n", U, U, n);
    /* the piston's states first: the lag's step sees the force with their new values */
    for (size_t o = 0; o < 2; o++)
        for (int e = 0; e < KB_EFFECT_COUNT; e++) {
            const kb_ext_fx *x = kbx_has_at(r->s, e, kbx_list_order[o]);
            if (!x || !kbx_fx_state(x))
                continue;
            kbx_num(r->s->fx.v[e][x->step_param][0], lit, sizeof lit);
            x->c_step(kbx_xprintf, b, n, U, lit);
        }
    kbx_printf(b,
               "}\n\n"
               "void %s_step_q(const double u0[%s_NIN], const double u1[%s_NIN], double dt, double s1[%s_NSTATE])\n{\n"
               "    double p0[%s_NP], p1[%s_NP];\n"
               "    %s_kinematics(u0, p0);\n    %s_kinematics(u1, p1);\n"
               "    %s_step(p0, p1, dt, s1);\n}\n",
               n, U, U, U, U, U, n, n, n);
}

void kbx_render_c(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kbx_provenance(b, r, "the knee model's functions (see the header)", kb_esc_c_comment);
    kbx_printf(b, "#include <math.h>\n\n#include \"%s.h\"\n\n", n);
    if (kbx_needs_op(&r->m, X_SGN, 1))
        kbx_printf(b, "static double kb_sgn(double a)\n{\n    return a > 0 ? 1.0 : a < 0 ? -1.0 : 0.0;\n}\n\n");
    kbx_printf(b, "void %s_eval(const double u[%s_NIN], double y[%s_NOUT], double jac[%s_NOUT * %s_NIN])\n{\n", n, U, U,
               U, U);
    kbx_function(b, r, &kbx_c_double, "u", 0, 1, "y");
    kbx_printf(b, "}\n\nvoid %s_force(const double p[%s_NP], double y[%s_NPO], double jac[%s_NPO * %s_NP])\n{\n", n, U,
               U, U, U);
    kbx_function(b, r, &kbx_c_double, "p", 1, 1, "y");
    kbx_printf(b, "}\n\nvoid %s_kinematics(const double u[%s_NIN], double p[%s_NP])\n{\n", n, U, U);
    {
        char idx[6][96], l[6][96];
        const char *inidx[6], *lhs[6];
        int roots[6] = {r->m.xq, r->m.vq, r->m.aq};
        kbx_idx(idx, U, "IN_", r->in_q, r->nin);
        for (int i = 0; i < r->nin; i++) {
            if (i >= 3)
                roots[i] = xvar(&r->m.g, r->vars_q[i]);
            snprintf(l[i], sizeof l[i], "p[%s_P_%s]", U, r->in_p[i].id);
            lhs[i] = l[i];
            inidx[i] = idx[i];
        }
        kbx_body(b, &r->m.g, &kbx_c_double, "u", inidx, r->vars_q, r->nin, roots, lhs, r->nin, 0, NULL);
    }
    kbx_printf(b, "}\n");
    if (!r->m.stateful)
        return;
    kb_render_cyl(b, r);
    if (kbx_has_latch(r))
        kb_render_latch_step(b, r);
    kb_render_step(b, r);
}
