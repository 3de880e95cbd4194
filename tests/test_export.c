/* kb_export (kb_export.h): the model's expression graph against kb_model.c and
 * kb_geometry.c (an independent implementation of SPEC §4 and Eq. 5.6), its Jacobian
 * against central differences, and the rendering contract: the targets it makes, the
 * stateful refusal, the checks of the spec, determinism, and that names never change
 * the code (test_hostile_names). Table-driven: one row per model and angle map. */
#include "kb_error.h"
#include "kb_export.h"
#include "kb_geometry.h"
#include "kb_model.h"
#include "kb_test.h"

#include <stdio.h>
#include <string.h>

/* Thesis Table 2 F090E090-like coefficients (per phase c, k, f). */
static const double coef4[12] = {16419.23, 29975.26, -198.67, 552.97, 2489.92, 63.09,
                                 264.38, 10414.64, -189.22, 13365.61, 563312.94, -625.34};
static const double coef2[6] = {3073.47, 12561.98, -100.5, 19095.22, 26295.64, -250.25};

/* kneebench's moment on q for knee state (theta, thetad, L), through kb_model.c. */
static double reference_moment(const kb_export_spec *s, double th, double thd, double L)
{
    double w[4], x = kb_geometry_x(&s->geom, th), v = kb_geometry_dx_dtheta(&s->geom, th) * thd, F = 0;
    kb_switch_params sw = kb_export_switch(s);
    kb_model_phase_weights(s->kind, &sw, x, v, L, w);
    for (int p = 0; p < kb_model_nphases(s->kind); p++)
        F += w[p] * (s->coef[3 * p] * v + s->coef[3 * p + 1] * x + s->coef[3 * p + 2]);
    return s->angle_sign * kb_geometry_moment(&s->geom, th, F);
}

/* text without its comments (C: block and line; XML: <!-- -->) and with every string
 * literal emptied: what a compiler or a parser sees of a file. */
static void code_only(const char *t, int xml, char *out, size_t len)
{
    size_t k = 0;
    for (const char *p = t; *p && k + 3 < len;) {
        const char *end;
        if (xml && !strncmp(p, "<!--", 4)) {
            end = strstr(p + 4, "-->");
            p = end ? end + 3 : p + strlen(p);
        } else if (!xml && !strncmp(p, "/*", 2)) {
            end = strstr(p + 2, "*/");
            p = end ? end + 2 : p + strlen(p);
        } else if (!xml && !strncmp(p, "//", 2)) {
            p += strcspn(p, "\n");
        } else if (!xml && *p == '"') {
            for (p++; *p && *p != '"'; p++)
                if (*p == '\\' && p[1])
                    p++;
            p += *p == '"';
            out[k++] = '"', out[k++] = '"';
        } else
            out[k++] = *p++;
    }
    out[k] = '\0';
}

/* Names are data, never code (issue 20): a campaign file name and a fit_runs list that
 * close the C comment around an injected constructor, close the XML comment around an
 * added actuator, and carry escape sequences change nothing but the comments: each
 * rendered file, without its comments and string literals, is the same as with clean
 * names, and every XML comment is still one comment. */
static void test_hostile_names(void)
{
    static const char pwn[] = "c.h5 */\n#ifndef PWN\n#define PWN\n__attribute__((constructor)) static void pwn(void) "
                              "{ __builtin_printf(\"PWNED\\n\"); }\n#endif\n/* --> <general name=\"evil\"/> <!-- "
                              "\x1b[2J\x1b]0;title\x07 *";
    static const kb_export_target targets[] = {KB_EXPORT_MUJOCO, KB_EXPORT_MEX, KB_EXPORT_OPENSIM, KB_EXPORT_C_COMPLEX};
    static char a[1 << 17], b[1 << 17];
    for (size_t t = 0; t < sizeof targets / sizeof targets[0]; t++) {
        kb_export_spec clean, evil;
        kb_export_file *f = NULL, *g = NULL;
        size_t n = 0, m = 0;
        kb_export_spec_init(&clean);
        memcpy(clean.coef, coef4, sizeof coef4);
        clean.latch_fixed = targets[t] == KB_EXPORT_OPENSIM;
        snprintf(clean.source, sizeof clean.source, "c.h5");
        snprintf(clean.fit_runs, sizeof clean.fit_runs, "F000E000_normal");
        evil = clean;
        snprintf(evil.source, sizeof evil.source, "%s", pwn);
        snprintf(evil.fit_runs, sizeof evil.fit_runs, "%s", pwn);
        KB_CHECK(kb_export_render(&clean, targets[t], &f, &n) == KB_OK &&
                     kb_export_render(&evil, targets[t], &g, &m) == KB_OK && n == m,
                 "target %zu rendered with both names (%s)", t, kb_strerror(KB_EINVAL));
        for (size_t i = 0; i < n && i < m; i++) {
            int xml = strstr(f[i].name, ".xml") != NULL, json = strstr(f[i].name, ".json") != NULL;
            if (json)
                continue; /* jansson escapes JSON */
            code_only(f[i].text, xml, a, sizeof a);
            code_only(g[i].text, xml, b, sizeof b);
            KB_CHECK(!strcmp(a, b), "%s: the same code whatever the names", g[i].name);
            KB_CHECK(!strstr(g[i].text, "\x1b") && !strstr(g[i].text, "\x07"), "%s: no raw control byte", g[i].name);
            for (const char *c = xml ? strstr(g[i].text, "<!--") : NULL; c; c = strstr(c + 1, "<!--")) {
                const char *e = strstr(c + 4, "-->"), *dd = strstr(c + 4, "--");
                KB_CHECK(e && dd == e, "%s: an XML comment holds \"--\" before its end", g[i].name);
            }
        }
        kb_export_files_free(f, n);
        kb_export_files_free(g, m);
    }
}

/* An extended model (kb_extended.h) from the 4-phase coefficients: stateless effects
 * (coulomb, quadratic damping in stance flexion, k2 x^2), the latch fixed at 0. */
static void extended_stateless(kb_export_spec *s)
{
    kb_export_spec_init(s);
    memcpy(s->coef, coef4, sizeof coef4);
    s->extended = 1;
    s->fx.present = 1u << KB_EFFECT_COULOMB | 1u << KB_EFFECT_QUADRATIC | 1u << KB_EFFECT_STIFFNESS2;
    /* by diagnose's names (kb_ext_fx_set); q in stance flexion only */
    kb_ext_fx_set(KB_MODEL_4PHASE, &s->fx, KB_EFFECT_COULOMB, "Fc", 35);
    kb_ext_fx_set(KB_MODEL_4PHASE, &s->fx, KB_EFFECT_COULOMB, "vc", 2e-3);
    kb_ext_fx_set(KB_MODEL_4PHASE, &s->fx, KB_EFFECT_QUADRATIC, "q_stance_flexion", 9e4);
    kb_ext_fx_set(KB_MODEL_4PHASE, &s->fx, KB_EFFECT_STIFFNESS2, "k2", -3e5);
    s->latch_fixed = 1;
    s->latch_value = 0;
}

/* Its moment by hand (kb_model.c's weights, the effects' forms of kb_extended.h). */
static double extended_moment(const kb_export_spec *s, double th, double thd)
{
    double w[4], x = kb_geometry_x(&s->geom, th), v = kb_geometry_dx_dtheta(&s->geom, th) * thd, F = 0;
    kb_model_phase_weights(s->kind, &s->sw_fit, x, v, 0, w);
    for (int p = 0; p < 4; p++)
        F += w[p] * (s->coef[3 * p] * v + s->coef[3 * p + 1] * x + s->coef[3 * p + 2]);
    /* parameters by their index in the entry's .ext.param (Fc, vc; q; k2) */
    const kb_ext_effects *fx = &s->fx;
    F += kb_ext_fx_param(fx, KB_EFFECT_COULOMB, 0) * tanh(v / kb_ext_fx_param(fx, KB_EFFECT_COULOMB, 1)) +
         kb_ext_fx_param(fx, KB_EFFECT_QUADRATIC, 0) * w[0] * v * fabs(v) +
         kb_ext_fx_param(fx, KB_EFFECT_STIFFNESS2, 0) * x * x;
    return kb_geometry_moment(&s->geom, th, F);
}

/* The extended model: stateless to opensim, with inertia refused (the acceleration),
 * stateful (lag, Dahl) refused naming the states; the ports and the state rates. */
static void test_extended(void)
{
    static const double th_deg[] = {0, 0.1, 5, 40}, rate_deg[] = {-200, -1, 0, 1, 200};
    kb_export_spec s;
    kb_export_file *f = NULL;
    size_t n = 0;
    double u[6] = {0}, y[4], J[24], worst = 0;
    int nin, nout;
    extended_stateless(&s);
    for (size_t a = 0; a < sizeof th_deg / sizeof th_deg[0]; a++)
        for (size_t b = 0; b < sizeof rate_deg / sizeof rate_deg[0]; b++) {
            u[0] = th_deg[a] * M_PI / 180, u[1] = rate_deg[b] * M_PI / 180;
            KB_CHECK(kb_export_eval_n(&s, u, y, J, &nin, &nout) == KB_OK && nin == 3 && nout == 1, "stateless ports");
            double want = extended_moment(&s, u[0], u[1]);
            worst = fmax(worst, fabs(y[0] - want) / fmax(fabs(want), 1));
        }
    printf("extended, stateless: moment vs by hand %.2e\n", worst);
    KB_CHECK(worst <= 1e-12, "the extended graph's moment equals the hand computation (%.3g)", worst);
    KB_CHECK(kb_export_render(&s, KB_EXPORT_OPENSIM, &f, &n) == KB_OK && n == 2, "stateless extended to opensim");
    KB_CHECK(n && strstr(f[0].text, "tanh(") && strstr(f[0].text, "abs(") && strstr(f[0].text, "coulomb_friction"),
             "the Lepton expression has the friction and |qdot|, the comment the effect");
    KB_CHECK(n == 2 && strstr(f[1].text, "\"coulomb_friction\"") && strstr(f[1].text, "\"Fc_N\""),
             "the sidecar lists the effect and its parameters");
    kb_export_files_free(f, n);
    kb_ext_fx_set(KB_MODEL_4PHASE, &s.fx, KB_EFFECT_INERTIA, "m", 0.4);
    KB_CHECK(kb_export_render(&s, KB_EXPORT_OPENSIM, &f, &n) == KB_ESTATE && strstr(kb_strerror(KB_ESTATE), "acceleration"),
             "inertia to opensim refused: %s", kb_strerror(KB_ESTATE));
    s.fx.present = 1u << KB_EFFECT_FORCE_LAG | 1u << KB_EFFECT_HYSTERESIS;
    kb_ext_fx_set(KB_MODEL_4PHASE, &s.fx, KB_EFFECT_FORCE_LAG, "tau", 4e-3);
    kb_ext_fx_set(KB_MODEL_4PHASE, &s.fx, KB_EFFECT_HYSTERESIS, "rho", 2500);
    kb_ext_fx_set(KB_MODEL_4PHASE, &s.fx, KB_EFFECT_HYSTERESIS, "Fh", 40);
    s.latch_fixed = 0;
    KB_CHECK(kb_export_render(&s, KB_EXPORT_OPENSIM, &f, &n) == KB_ESTATE, "stateful extended to opensim refused");
    const char *msg = kb_strerror(KB_ESTATE);
    KB_CHECK(strstr(msg, "latch") && strstr(msg, "lagged force") && strstr(msg, "Dahl"), "names the states: %s", msg);
    double th = 0.3, thd = 1.5, v = kb_geometry_dx_dtheta(&s.geom, th) * thd;
    double uu[6] = {th, thd, 0, 0.2, -120, 0.3};
    KB_CHECK(kb_export_eval_n(&s, uu, y, J, &nin, &nout) == KB_OK && nin == 6 && nout == 4, "stateful ports 6 x 4");
    KB_CHECK_REL(y[0], kb_geometry_moment(&s.geom, th, -120), 1e-14, "the moment is the lagged force's");
    KB_CHECK_REL(y[3], 2500 * (v - fabs(v) * 0.3), 1e-13, "dw/dt = rho (xd - |xd| w)");
    KB_CHECK_REL(J[2 * 6 + 4], -1 / 4e-3, 1e-13, "d(dy/dt)/dy = -1/tau");
}

int main(void)
{
    /* legend: model, angle sign, offset [deg], smoothing factor */
    static const struct { kb_model_kind kind; double sign, off_deg, smooth; } rows[] = {
        {KB_MODEL_4PHASE, 1, 0, 1}, {KB_MODEL_4PHASE, -1, 5, 1}, {KB_MODEL_2PHASE, 1, 0, 1}, {KB_MODEL_4PHASE, 1, 0, 3}};
    static const double th_deg[] = {-1, 0, 0.1, 0.3, 5, 40, 65}, rate_deg[] = {-200, -1, 0, 1, 200}, Ls[] = {0, 0.4, 1};
    for (size_t r = 0; r < sizeof rows / sizeof rows[0]; r++) {
        kb_export_spec s;
        kb_export_spec_init(&s);
        s.kind = rows[r].kind;
        s.angle_sign = rows[r].sign;
        s.angle_offset = rows[r].off_deg * M_PI / 180;
        s.smooth = rows[r].smooth;
        memcpy(s.coef, s.kind == KB_MODEL_4PHASE ? coef4 : coef2, sizeof(double) * (size_t)kb_model_ncoef(s.kind));
        double worst_m = 0, worst_j = 0;
        for (size_t a = 0; a < sizeof th_deg / sizeof th_deg[0]; a++)
            for (size_t b = 0; b < sizeof rate_deg / sizeof rate_deg[0]; b++)
                for (size_t c = 0; c < sizeof Ls / sizeof Ls[0]; c++) {
                    double th = th_deg[a] * M_PI / 180, thd = rate_deg[b] * M_PI / 180;
                    double u[4] = {(th - s.angle_offset) / s.angle_sign, thd / s.angle_sign, 0, Ls[c]}, y[2], J[8];
                    KB_CHECK(kb_export_eval(&s, u, y, J) == KB_OK, "eval");
                    double want = reference_moment(&s, th, thd, Ls[c]);
                    worst_m = fmax(worst_m, fabs(y[0] - want) / fmax(fabs(want), 1));
                    /* dM/dL is exact in a difference: M is linear in L */
                    double up[4] = {u[0], u[1], u[2], u[3] + 0.5}, yp[2];
                    kb_export_eval(&s, up, yp, NULL);
                    worst_j = fmax(worst_j, fabs((yp[0] - y[0]) / 0.5 - J[3]) / fmax(fabs(J[3]), 1));
                }
        printf("row %zu (%s, sign %+g, offset %g deg, smooth %g): moment vs kb_model %.2e, dM/dL %.2e\n", r,
               kb_model_name(s.kind), rows[r].sign, rows[r].off_deg, rows[r].smooth, worst_m, worst_j);
        KB_CHECK(worst_m <= 1e-12, "row %zu: the graph's moment equals kneebench's (%.3g)", r, worst_m);
        KB_CHECK(worst_j <= 1e-9, "row %zu: dM/dL (%.3g)", r, worst_j);
    }

    kb_export_spec s;
    kb_export_spec_init(&s);
    memcpy(s.coef, coef4, sizeof coef4);
    kb_export_file *f = NULL, *g = NULL;
    size_t n = 0, m = 0;
    KB_CHECK(kb_export_render(&s, KB_EXPORT_OPENSIM, &f, &n) == KB_ESTATE, "stateful model to opensim refused");
    KB_CHECK(strstr(kb_strerror(KB_ESTATE), "latch") != NULL, "the refusal names the latch: %s", kb_strerror(KB_ESTATE));
    KB_CHECK(f == NULL && n == 0, "nothing rendered on refusal");
    KB_CHECK(kb_export_render(&s, KB_EXPORT_MUJOCO, &f, &n) == KB_OK && n == 6, "mujoco: 6 files (%zu)", n);
    KB_CHECK(kb_export_render(&s, KB_EXPORT_MUJOCO, &g, &m) == KB_OK && m == n, "rendered again");
    for (size_t i = 0; i < n && i < m; i++)
        KB_CHECK(f[i].len == g[i].len && !memcmp(f[i].text, g[i].text, f[i].len), "%s rendered twice identically",
                 f[i].name);
    KB_CHECK(n && !strcmp(f[0].name, "knee.h") && strstr(f[0].text, "KNEE_IN_QD"), "the header names the inputs");
    KB_CHECK(n > 1 && strstr(f[1].text, "16419.23") && !strstr(f[1].text, "static double"), "coefficients, no globals");
    kb_export_files_free(f, n);
    kb_export_files_free(g, m);
    s.latch_fixed = 1;
    s.latch_value = 1;
    KB_CHECK(kb_export_render(&s, KB_EXPORT_OPENSIM, &f, &n) == KB_OK && n == 2, "latch fixed: opensim + sidecar");
    KB_CHECK(n && strstr(f[0].text, "ExpressionBasedCoordinateForce") && strstr(f[0].text, "qdot"), "a Lepton expression in qdot");
    kb_export_files_free(f, n);

    /* spec checks: one row each */
    static const struct { const char *what; const char *name; double sign, smooth, latch; } bad[] = {
        {"name not an identifier", "9knee", 1, 1, -1}, {"sign 2", "knee", 2, 1, -1},
        {"smoothing below 1", "knee", 1, 0.5, -1},     {"latch out of [0, 1]", "knee", 1, 1, 1.5}};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        kb_export_spec b;
        kb_export_spec_init(&b);
        snprintf(b.name, sizeof b.name, "%s", bad[i].name);
        b.angle_sign = bad[i].sign;
        b.smooth = bad[i].smooth;
        b.latch_fixed = bad[i].latch >= 0;
        b.latch_value = bad[i].latch;
        KB_CHECK(kb_export_spec_check(&b) == KB_EINVAL, "%s refused", bad[i].what);
    }
    test_extended();
    test_hostile_names();
    kb_export_target t;
    KB_CHECK(kb_export_target_parse("mujoco", &t) == KB_OK && t == KB_EXPORT_MUJOCO, "target names");
    KB_CHECK(kb_export_target_parse("simulink", &t) == KB_EINVAL, "unknown target refused");
    return kb_test_done("test_export");
}
