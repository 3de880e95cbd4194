/* kb_export_cs.c — target c-complex: NAME_cs.c, the C target's functions in complex
 * arithmetic, so that a test can check the analytic Jacobian against the complex step
 * (no Jacobian of its own: that is what it verifies). */
#include "kb_export_graph.h"

void kbx_render_cs(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kbx_provenance(b, r, "complex-step twin of the C target, for verification only", kb_esc_c_comment);
    kbx_printf(b, "#include <complex.h>\n#include <math.h>\n\n#include \"%s.h\"\n\n", n);
    kbx_printf(b, "void %s_cs_eval(const double complex u[%s_NIN], double complex y[%s_NOUT]);\n", n, U, U);
    kbx_printf(b, "void %s_cs_force(const double complex p[%s_NP], double complex y[%s_NPO]);\n\n", n, U, U);
    if (kbx_needs_op(&r->m, X_ABS, 0)) /* |z| continued analytically: its derivative, not the modulus; at 0
                                          the subgradient 0 the C target's sgn(0) takes */
        kbx_printf(b, "static double complex kb_cabs(double complex a)\n{\n"
                      "    return creal(a) < 0 ? -a : creal(a) > 0 ? a : (double complex)creal(a);\n}\n\n");
    kbx_printf(b, "void %s_cs_eval(const double complex u[%s_NIN], double complex y[%s_NOUT])\n{\n", n, U, U);
    kbx_function(b, r, &kbx_c_complex, "u", 0, 0, "y");
    kbx_printf(b, "}\n\nvoid %s_cs_force(const double complex p[%s_NP], double complex y[%s_NPO])\n{\n", n, U, U);
    kbx_function(b, r, &kbx_c_complex, "p", 1, 0, "y");
    kbx_printf(b, "}\n");
}
