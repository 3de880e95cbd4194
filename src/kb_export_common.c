/* kb_export_common.c — what the generated files share, so that the targets cannot say
 * different things: the names, units and meanings of the interface's inputs and outputs,
 * the provenance comment every file starts with, the effects listed in it, and one
 * function of the model as C (kb_export_graph.h). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_export_graph.h"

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
static const kb_port kb_out_m = {
    "M", "moment", "N*m", "knee moment as the generalized force on q: sign*M, M = -F dbc/dalpha (thesis Eq. 5.6)"};
static const kb_port kb_out_f = {"F", "force", "N", "cylinder force, positive when it resists increasing x"};
static const kb_port kb_out_fy = {
    "F", "force", "N", "cylinder force the knee feels (the lagged y), positive when it resists increasing x"};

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
        if (kbx_has_at(s, e, KB_EXT_LAG))
            return 1;
    return 0;
}

/* The ports of the model: the kinematic inputs, the states it has. */
void kbx_render_ports(kb_render *r)
{
    int acc = kbx_uses(&r->m.g, r->m.yp[0], V_XDD);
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

void kbx_ports_enum(sbuf *b, const kb_render *r, const char *prefix, const kb_port *p, int n, const char *count,
                    const char *doc)
{
    kbx_printf(b, "/* %s */\nenum {\n", doc);
    for (int i = 0; i < n; i++)
        kbx_printf(b, "    %s_%s%s = %d, /* %s [%s]: %s */\n", r->up, prefix, p[i].id, i, p[i].sym, p[i].units,
                   p[i].what);
    kbx_printf(b, "    %s_%s = %d\n};\n\n", r->up, count, n);
}

/* The order the export lists the effects in: the cylinder's terms, the lag, what is in
 * the switch constants (the signal path's order, then the table's). */
const kb_ext_stage kbx_list_order[KBX_NLIST] = {KB_EXT_CYLINDER, KB_EXT_LAG, KB_EXT_SWITCH};

/* The i-th effect exported with parameters of its own, in list order (-1: no more). */
int kbx_listed(const kb_export_spec *s, int i, const kb_ext_fx **x)
{
    for (size_t o = 0; o < KBX_NLIST; o++)
        for (int e = 0; e < KB_EFFECT_COUNT; e++)
            if ((*x = kbx_has_at(s, e, kbx_list_order[o])) && !(*x)->sw_only && i-- == 0)
                return e;
    return -1;
}

/* "coulomb_friction Fc = ... N, vc = ... m/s; ..." of the effects exported */
static void kb_effects_text(sbuf *b, const kb_export_spec *s, const char *sep)
{
    const kb_ext_fx *x;
    for (int i = 0, e; (e = kbx_listed(s, i, &x)) >= 0; i++) {
        int n = 0;
        kbx_printf(b, "%s%s", sep, x->label ? x->label : kb_effect_name((kb_effect)e));
        for (int k = 0; k < kb_ext_nparams(x); k++) {
            const kb_ext_param *p = &x->param[k];
            const double *v = s->fx.v[e][k];
            for (int ph = 0; ph < (p->per_phase ? kb_model_nphases(s->kind) : 1); ph++, n++) {
                kbx_printf(b, "%s %s", n ? "," : "", p->text ? p->text : p->name);
                if (p->per_phase)
                    kbx_printf(b, "_%s", kb_model_phase_name(s->kind, ph));
                kbx_printf(b, " = %.17g %s", v[ph], p->unit);
            }
        }
        kbx_printf(b, "%s", x->note ? x->note : "");
    }
}

/* Where the model came from in the campaign file (the sidecar's model_group). */
void kbx_source_text(const kb_export_spec *s, char *out, size_t len)
{
    snprintf(out, len, s->extended ? "/diagnoses/%s/extended" : "/models/%s", s->model_group);
}

/* The same in a comment, the group escaped by esc. */
static void kb_source_path(sbuf *b, const kb_export_spec *s, kb_escaper esc)
{
    kbx_printf(b, "%s", s->extended ? "/diagnoses/" : "/models/");
    kbx_esc(b, esc, s->model_group);
    kbx_printf(b, "%s", s->extended ? "/extended" : "");
}

/* The block comment every generated file starts with: what, from where, how. Every
 * text not our own goes through esc: kb_esc_c_comment here, kb_esc_xml_comment when
 * kbx_xml_comment turns it into an XML comment. */
void kbx_provenance(sbuf *b, const kb_render *r, const char *what, kb_escaper esc)
{
    const kb_export_spec *s = r->s;
    kb_switch_params sw = kb_export_switch(s);
    kbx_printf(b, "/* ");
    kbx_esc(b, esc, r->file);
    kbx_printf(b, " — %s\n *\n * Generated by kneebench ", what);
    kbx_esc(b, esc, s->version);
    kbx_printf(b, " (kneebench export): do not edit, export again.\n * Model: %s%s, dial setting ",
               s->extended ? "extended " : "", kb_model_name(s->kind));
    kbx_esc(b, esc, s->setting);
    kbx_printf(b, ", from ");
    kb_source_path(b, s, esc);
    kbx_printf(b, " of ");
    kbx_esc(b, esc, s->source);
    kbx_printf(b, "\n");
    if (s->extended) {
        kbx_printf(b, " * Effects:");
        kb_effects_text(b, s, "\n *   ");
        kbx_printf(b, "%s\n", s->fx.present ? "" : " none");
        if (s->left_out[0]) {
            kbx_printf(b, " * Left out (not the knee's): ");
            kbx_esc(b, esc, s->left_out);
            kbx_printf(b, ".\n");
        }
    }
    kbx_printf(b, " * (fit runs ");
    kbx_esc(b, esc, s->fit_runs);
    kbx_printf(b, "; run data sha256 ");
    kbx_esc(b, esc, s->sha256);
    kbx_printf(b, ").\n");
    kbx_printf(b,
               " * Switch constants: v0 = %.17g m/s, x0 = %.17g m, x_hy = %.17g m, k_set = %.17g /s,\n"
               " * k_reset = %.17g /s",
               sw.v0, sw.x0, sw.x_hy, sw.k_set, sw.k_reset);
    if (s->smooth != 1)
        kbx_printf(b, " (v0 and x0 widened %.17g x from the fit's: an explicit --smooth%s)", s->smooth,
                   s->refit ? " --refit, coefficients refitted" : "");
    kbx_printf(b, ".\n * Geometry: ac = %.17g m, ab = %.17g m. Angle map: theta = %s*q%s%.17g rad.\n", s->geom.ac,
               s->geom.ab, s->angle_sign < 0 ? "-1" : "+1", s->angle_offset < 0 ? " - " : " + ", fabs(s->angle_offset));
    if (s->latch_fixed)
        kbx_printf(b, " * Latch fixed at L = %.17g (stateless).\n", s->latch_value);
    kbx_printf(b, " * Valid range (the recorded data): knee flexion %.3f .. %.3f deg, rate %.1f .. %.1f deg/s.\n */\n",
               s->theta_min * 180 / M_PI, s->theta_max * 180 / M_PI, s->rate_min * 180 / M_PI,
               s->rate_max * 180 / M_PI);
}

void kbx_idx(char out[6][96], const char *U, const char *prefix, const kb_port *p, int n)
{
    for (int i = 0; i < n; i++)
        snprintf(out[i], 96, "%s_%s%s", U, prefix, p[i].id);
}

/* One function from the graph: inputs arr[idx], outputs y[] and (njac) the Jacobian. */
void kbx_function(sbuf *b, kb_render *r, const xflavour *fl, const char *arr, int piston, int with_jac,
                  const char *yname)
{
    char idx[6][96], lhs_s[28][200], oidx[6][96];
    const char *inidx[6], *lhs[28];
    int roots[28], nv = r->nout, nj = with_jac ? r->nout * r->nin : 0;
    const int *vals = piston ? r->m.yp : r->m.yq;
    kbx_idx(idx, r->up, piston ? "P_" : "IN_", piston ? r->in_p : r->in_q, r->nin);
    kbx_idx(oidx, r->up, piston ? "PO_" : "OUT_", piston ? r->out_p : r->out_q, r->nout);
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
    kbx_body(b, &r->m.g, fl, arr, inidx, piston ? r->vars_p : r->vars_q, r->nin, roots, lhs, nv, nj, "jac");
}

/* The provenance comment as an XML comment: built with the XML comment escaper, and
 * each line through it once more, so that not even our own text can hold a "--". */
void kbx_xml_comment(sbuf *b, kb_render *r, const char *what)
{
    sbuf t = {0};
    kbx_provenance(&t, r, what, kb_esc_xml_comment);
    if (t.oom || !t.p) {
        b->oom = 1;
        return;
    }
    kbx_printf(b, "<!--\n");
    char *save = NULL;
    for (char *line = strtok_r(t.p, "\n", &save); line; line = strtok_r(NULL, "\n", &save)) {
        while (*line == '/' || *line == '*' || *line == ' ')
            line++;
        if (*line) {
            kbx_printf(b, "  ");
            kbx_esc(b, kb_esc_xml_comment, line);
            kbx_printf(b, "\n");
        }
    }
    kbx_printf(b, "-->\n");
    free(t.p);
}
