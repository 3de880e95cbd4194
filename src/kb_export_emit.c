/* kb_export_emit.c — text out for every target: the growing buffer, literals that read
 * back exactly, a part of the graph as C statements (one temporary per shared node), and
 * the generated file appended to the caller's list (kb_export_graph.h). */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"
#include "kb_export_graph.h"

/* Grows by doubling. A failure marks oom rather than returning: the renderers append
 * hundreds of times, and kb_add_file refuses the file once at the end. */
void kbx_printf(sbuf *b, const char *fmt, ...)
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
void kbx_esc(sbuf *b, kb_escaper esc, const char *src)
{
    char *t = kb_esc_dup(esc, src);
    if (!t) {
        b->oom = 1;
        return;
    }
    kbx_printf(b, "%s", t);
    free(t);
}

/* A literal that reads back to the same double (%.17g) and is never an int in C. */
void kbx_num(double v, char *out, size_t len)
{
    char t[40];
    snprintf(t, sizeof t, "%.17g", v);
    if (!strpbrk(t, ".eEni"))
        strcat(t, ".0");
    snprintf(out, len, v < 0 ? "(%s)" : "%s", t);
}

/* The functions of each flavour, by operation. */
const xflavour kbx_c_double = {"double",
                               {[X_TANH] = "tanh",
                                [X_SQRT] = "sqrt",
                                [X_SIN] = "sin",
                                [X_COS] = "cos",
                                [X_EXP] = "exp",
                                [X_COSH] = "cosh",
                                [X_SINH] = "sinh",
                                [X_ABS] = "fabs",
                                [X_SGN] = "kb_sgn"}};
const xflavour kbx_c_complex = {"double complex",
                                {[X_TANH] = "ctanh",
                                 [X_SQRT] = "csqrt",
                                 [X_SIN] = "csin",
                                 [X_COS] = "ccos",
                                 [X_EXP] = "cexp",
                                 [X_COSH] = "ccosh",
                                 [X_SINH] = "csinh",
                                 [X_ABS] = "kb_cabs",
                                 [X_SGN] = "kb_csgn"}};

typedef struct xemit {
    const xg *g;
    int *tmp; /* node -> temporary number, -1 none */
    int ntmp;
    unsigned char *mark;
} xemit;

static void xe_ref(const xemit *e, int i, char *out, size_t len)
{
    const xnode *n = &e->g->n[i];
    if (n->op == X_CONST && n->name[0])
        snprintf(out, len, "%s", n->name);
    else if (n->op == X_CONST)
        kbx_num(n->val, out, len);
    else if (n->op == X_VAR)
        snprintf(out, len, "%s", kbx_cname(n->var));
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
            kbx_printf(b, "%sconst %s t%d = -%s;\n", indent, fl->type, e->tmp[i], ra);
        else if (n->b >= 0)
            kbx_printf(b, "%sconst %s t%d = %s %c %s;\n", indent, fl->type, e->tmp[i], ra, opc[n->op], rb);
        else
            kbx_printf(b, "%sconst %s t%d = %s(%s);\n", indent, fl->type, e->tmp[i], fl->fn[n->op], ra);
    }
}

/* One function body: the named parameters and inputs it uses, the temporaries of the
 * outputs (roots[0..nval-1], assigned to lhs), then — only when the caller passes a
 * Jacobian — the temporaries the Jacobian entries need and the entries. */
void kbx_body(sbuf *b, const xg *g, const xflavour *fl, const char *inarr, const char *const *inidx, const int *invar,
              int nin, const int *roots, const char *const *lhs, int nval, int njac, const char *jacname)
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
            kbx_num(g->n[i].val, lit, sizeof lit);
            kbx_printf(b, "    const double %s = %s;\n", g->n[i].name, lit);
        }
    for (int k = 0; k < nin; k++)
        for (int i = 0; i < g->nn; i++)
            if (e.mark[i] && g->n[i].op == X_VAR && g->n[i].var == invar[k]) {
                kbx_printf(b, "    const %s %s = %s[%s];\n", fl->type, kbx_cname(invar[k]), inarr, inidx[k]);
                break;
            }
    xe_temps(b, &e, fl, 1, "    ");
    for (int r = 0; r < nval; r++) {
        char ref[48];
        xe_ref(&e, roots[r], ref, sizeof ref);
        kbx_printf(b, "    %s = %s;\n", lhs[r], ref);
    }
    if (njac) {
        kbx_printf(b, "    if (!%s)\n        return;\n    {\n", jacname);
        xe_temps(b, &e, fl, 2, "        ");
        for (int r = nval; r < nval + njac; r++) {
            char ref[48];
            xe_ref(&e, roots[r], ref, sizeof ref);
            kbx_printf(b, "        %s = %s;\n", lhs[r], ref);
        }
        kbx_printf(b, "    }\n");
    }
    free(e.tmp);
    free(e.mark);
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
int kbx_needs_op(const xmodel *m, xop op, int with_jac)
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

/* kbx_printf for the table's c_step (kb_xprintf): formatted once, then appended */
void kbx_xprintf(void *b, const char *fmt, ...)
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
    kbx_printf(b, "%s", text);
    free(text);
}

/* The buffer's text becomes the file's (b emptied); out of memory frees it. */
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

/* The file's name is set in r before fn runs, so that its provenance comment names
 * the file it is in. */
int kbx_emit(kb_export_file **files, size_t *n, kb_render *r, const char *suffix, kb_renderer fn)
{
    sbuf b = {0};
    snprintf(r->file, sizeof r->file, "%s%s", r->s->name, suffix);
    fn(&b, r);
    return kb_add_file(files, n, r->file, &b);
}
