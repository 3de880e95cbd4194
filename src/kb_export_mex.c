/* kb_export_mex.c — target mex: NAME_mex.c, the MATLAB / GNU Octave gateway. Glue that
 * only calls the C target (NAME.c), so it holds no formula of its own. */
#include "kb_export_graph.h"

void kbx_render_mex(sbuf *b, kb_render *r)
{
    const char *n = r->s->name, *U = r->up;
    kbx_provenance(b, r, "MATLAB / GNU Octave gateway to the C target", kb_esc_c_comment);
    kbx_printf(b,
               "/*\n * Build:  mkoctfile --mex %s_mex.c %s.c   (GNU Octave)\n"
               " *         mex %s_mex.c %s.c               (MATLAB)\n"
               " * Use:    [y, J] = %s_mex(u)            joint level: u is %s_NIN x N (rows in the order of the\n"
               " *                                          %s_IN_* enum), y is NOUT x N, J is NOUT x NIN x N\n"
               " *         [y, J] = %s_mex(p, 'piston')  piston level (rows %s_P_*, outputs %s_PO_*)\n"
               " *         Lnext = %s_mex(u, 'step', dt)  the latch after dt, inputs held (stateful models)\n */\n",
               n, n, n, n, n, U, U, n, U, U, n);
    kbx_printf(b, "#include <string.h>\n\n#include \"mex.h\"\n#include \"%s.h\"\n\n", n);
    kbx_printf(
        b,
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
    if (kbx_has_latch(r) && r->m.nstate == 1)
        kbx_printf(b,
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
        kbx_printf(b, "    if (step)\n        mexErrMsgIdAndTxt(\"%s:usage\", \"%s\");\n", n,
                   r->m.stateful ? "'step' steps a latch that is the only state; this model has more: call the C "
                                   "target's _step"
                                 : "the model is stateless: no latch to step");
    kbx_printf(b,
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
