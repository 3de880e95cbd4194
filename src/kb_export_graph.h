/* kb_export_graph.h — library-internal: what the files of the exporter share (never
 * installed; the API is kb_export.h). Each file has one job, so that a new target is a
 * renderer file and a row of the backend table, not an edit of the graph:
 *
 *   kb_export_graph.c    the expression graph: hash-consed nodes, folding, evaluation
 *   kb_export_diff.c     its symbolic differentiation (the Jacobians)
 *   kb_export_model.c    the knee model built as a graph from a spec (joint and piston)
 *   kb_export_emit.c     text out: the buffer, literals, a graph as C statements, files
 *   kb_export_common.c   what every generated file shares: ports, provenance comment
 *   kb_export_c.c        target c: NAME.h, NAME.c
 *   kb_export_cs.c       target c-complex: NAME_cs.c
 *   kb_export_mex.c      target mex: NAME_mex.c
 *   kb_export_mujoco.c   target mujoco: NAME_mujoco.{h,c}, NAME_actuator.xml
 *   kb_export_opensim.c  target opensim: NAME_forceset.xml (Lepton), the refusals
 *   kb_export_json.c     the sidecar NAME.json
 *   kb_export_target.c   the spec, the evaluator, the backend table and the driver
 *
 * Cross-file functions are prefixed kbx_; the graph's small builders (xc, xadd, ...)
 * are inline here so the model reads as the formulas it builds. */
#ifndef KB_EXPORT_INTERNAL_H
#define KB_EXPORT_INTERNAL_H

#include <stddef.h>

#include "kb_export.h"
#include "kb_ext_fx.h"
#include "kb_names.h"

/* ---- expression graph (kb_export_graph.c, kb_export_diff.c) ----------------------- */

typedef enum xop {
    X_CONST,
    X_VAR,
    X_ADD,
    X_SUB,
    X_MUL,
    X_DIV,
    X_NEG,
    X_TANH,
    X_SQRT,
    X_SIN,
    X_COS,
    X_EXP,
    X_COSH,
    X_SINH,
    X_ABS,
    X_SGN
} xop;

typedef struct xnode {
    xop op;
    int a, b;      /* operands (node indices), -1 when unused */
    double val;    /* X_CONST */
    int var;       /* X_VAR: input index */
    char name[40]; /* X_CONST: a named parameter (kept symbolic, emitted by name) */
} xnode;

#define XG_MAX 8192
/* the inputs; an effect e's state (kb_ext_fx.h) is V_FX0 + e */
enum { V_Q, V_QD, V_QDD, V_L, V_X, V_XD, V_XDD, V_FX0, V_COUNT = V_FX0 + KB_EFFECT_COUNT };

typedef struct xg {
    xnode *n;
    int nn;
    int full; /* XG_MAX reached: every later node is 0, the build fails at its end */
} xg;

/* The node (op, a, b, val, var, name), an existing one when it is already there. */
int kbx_node(xg *g, xop op, int a, int b, double val, int var, const char *name);
/* Nodes with the identities that keep derivatives small (x+0, x*1, --x, literals folded). */
int kbx_neg(xg *g, int a);
int kbx_bin(xg *g, xop op, int a, int b);
int kbx_fn(xg *g, xop op, int a);
/* Whether node i depends on input var. */
int kbx_uses(const xg *g, int i, int var);
/* Numeric value of every node for the given inputs (in[V_COUNT], vals[nn]). */
void kbx_eval(const xg *g, const double *in, double *vals);
/* The graph's operations as the effects table sees them (kb_ext_fx.h). */
kb_xb kbx_ops(xg *g);
/* d(node i)/d(input var), a node of the same graph (kb_export_diff.c). */
int kbx_diff(xg *g, int i, int var);

static inline int xc(xg *g, double v) { return kbx_node(g, X_CONST, -1, -1, v, -1, NULL); }
static inline int xk(xg *g, const char *name, double v) { return kbx_node(g, X_CONST, -1, -1, v, -1, name); }
static inline int xvar(xg *g, int var) { return kbx_node(g, X_VAR, -1, -1, 0, var, NULL); }
static inline int xneg(xg *g, int a) { return kbx_neg(g, a); }
static inline int xadd(xg *g, int a, int b) { return kbx_bin(g, X_ADD, a, b); }
static inline int xsub(xg *g, int a, int b) { return kbx_bin(g, X_SUB, a, b); }
static inline int xmul(xg *g, int a, int b) { return kbx_bin(g, X_MUL, a, b); }
static inline int xdiv(xg *g, int a, int b) { return kbx_bin(g, X_DIV, a, b); }
static inline int xfn(xg *g, xop op, int a) { return kbx_fn(g, op, a); }

/* ---- the model (kb_export_model.c) ------------------------------------------------ */

/* Everything the targets take from the graph. Joint level: inputs q, qd, qdd and the
 * states; piston level: x, xd, xdd and the states. States, those the model has, in
 * this order: the latch L, the lagged force y (force_lag), the Dahl state w
 * (hysteresis). Outputs: the moment (piston: the force the knee feels) and the
 * states' derivatives. */
typedef struct xmodel {
    xg g;
    int stateful, nstate, svar[3]; /* svar: V_L, then the effects' V_FX0 + e */
    int nin, nout;
    int yq[4], yp[4]; /* joint outputs, piston outputs */
    int xq, vq, aq;   /* kinematics x(q), xd(q, qd), xdd(q, qd, qdd) */
    int ra, rb, fcyl; /* piston: latch set and reset rates, force before the lag */
    int jac_q[4][6], jac_p[4][6];
} xmodel;

/* The model of a checked spec, its outputs and Jacobians; KB_ENOMEM, KB_EINVAL. */
int kbx_model_build(const kb_export_spec *s, xmodel *m);
void kbx_model_free(xmodel *m);
/* The C name of input var ("q", ..., an effect's state name). */
const char *kbx_cname(int var);
/* The extended part of effect e when the model exports it (the knee's effects), and
 * the same at stage st; NULL otherwise. */
const kb_ext_fx *kbx_has(const kb_export_spec *s, int e);
const kb_ext_fx *kbx_has_at(const kb_export_spec *s, int e, kb_ext_stage st);
/* 1 when the effect carries a state in the exported model */
static inline int kbx_fx_state(const kb_ext_fx *x)
{
    return x->stage == KB_EXT_LAG || (x->stage == KB_EXT_CYLINDER && x->advance);
}

/* ---- text out (kb_export_emit.c) -------------------------------------------------- */

/* A growing text; oom set once an allocation failed (then every append is a no-op and
 * the file is refused as out of memory). */
typedef struct sbuf {
    char *p;
    size_t len, cap;
    int oom;
} sbuf;

void kbx_printf(sbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* kbx_printf as the effects table's kb_xprintf (void *b) */
void kbx_xprintf(void *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Append src escaped by esc (kb_names.h). */
void kbx_esc(sbuf *b, kb_escaper esc, const char *src);
/* A literal that reads back to the same double (%.17g) and is never an int in C. */
void kbx_num(double v, char *out, size_t len);

/* Emission flavours: C double, C complex (the twin), reached through names. */
typedef struct xflavour {
    const char *type;
    const char *fn[X_SGN + 1];
} xflavour;
extern const xflavour kbx_c_double, kbx_c_complex;

/* One function body from the graph (kb_export_emit.c says what it writes). */
void kbx_body(sbuf *b, const xg *g, const xflavour *fl, const char *inarr, const char *const *inidx, const int *invar,
              int nin, const int *roots, const char *const *lhs, int nval, int njac, const char *jacname);
/* Whether the outputs (with_jac: and their Jacobians) use operation op. */
int kbx_needs_op(const xmodel *m, xop op, int with_jac);

/* ---- what every generated file shares (kb_export_common.c) ------------------------ */

typedef struct kb_port {
    const char *id, *sym, *units, *what;
} kb_port;

/* The render of one target: the spec, its model, the generated interface. */
typedef struct kb_render {
    const kb_export_spec *s;
    xmodel m;
    char up[64]; /* NAME in capitals, for the enums */
    int nin, nout;
    kb_port in_q[6], in_p[6], out_q[4], out_p[4];
    int vars_q[6], vars_p[6];
    char file[128]; /* the file being rendered, named once by kbx_emit */
} kb_render;

/* The order the export lists the effects in (kb_export_common.c). */
#define KBX_NLIST 3
extern const kb_ext_stage kbx_list_order[KBX_NLIST];

void kbx_render_ports(kb_render *r);
void kbx_ports_enum(sbuf *b, const kb_render *r, const char *prefix, const kb_port *p, int n, const char *count,
                    const char *doc);
int kbx_listed(const kb_export_spec *s, int i, const kb_ext_fx **x);
void kbx_source_text(const kb_export_spec *s, char *out, size_t len);
void kbx_provenance(sbuf *b, const kb_render *r, const char *what, kb_escaper esc);
void kbx_xml_comment(sbuf *b, kb_render *r, const char *what);
void kbx_idx(char out[6][96], const char *U, const char *prefix, const kb_port *p, int n);
void kbx_function(sbuf *b, kb_render *r, const xflavour *fl, const char *arr, int piston, int with_jac,
                  const char *yname);
static inline int kbx_has_latch(const kb_render *r) { return r->m.nstate > 0 && r->m.svar[0] == V_L; }

/* ---- the targets (one file each) and the backend table (kb_export_target.c) --------------- */

/* Writes one generated file into b. */
typedef void (*kb_renderer)(sbuf *b, kb_render *r);

void kbx_render_h(sbuf *b, kb_render *r);
void kbx_render_c(sbuf *b, kb_render *r);
void kbx_render_cs(sbuf *b, kb_render *r);
void kbx_render_mex(sbuf *b, kb_render *r);
void kbx_render_mujoco_h(sbuf *b, kb_render *r);
void kbx_render_mujoco_c(sbuf *b, kb_render *r);
void kbx_render_mujoco_xml(sbuf *b, kb_render *r);
void kbx_render_opensim(sbuf *b, kb_render *r);
void kbx_render_json(sbuf *b, kb_render *r);
/* Why a stateless-only target cannot take this model (KB_ESTATE naming it). */
int kbx_opensim_refuse(const kb_render *r);

/* Render NAME<suffix> with fn and append it to files (KB_ENOMEM). */
int kbx_emit(kb_export_file **files, size_t *n, kb_render *r, const char *suffix, kb_renderer fn);

#endif
