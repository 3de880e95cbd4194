/* kb_ext_fx.h — library-internal: the extended model's and the exporter's part of each
 * effect's entry in the effects table (src/diagnose/effects.c), beside how diagnose
 * fits it and how the world applies it, so that kb_extended.c and the exporter only
 * loop over the table. An effect a diagnosis can name without this part is an error
 * there (KB_EINVAL naming it), never dropped.
 *
 * The export's terms are built through kb_xb, a const struct of the expression graph's
 * operations (kb_export_graph.c owns the graph), so the table needs no graph internals.
 */
#ifndef KB_EXT_FX_H
#define KB_EXT_FX_H

#include <stddef.h>

#include "kb_effects.h"
#include "kb_extended.h"

/* Where in the extended model's signal path an effect acts (kb_extended.h), the order
 * kb_ext_predict applies them and the order the export lists them in (CYLINDER, LAG,
 * SWITCH). NONE: the effect has no extended part (an error if a diagnosis names it). */
typedef enum kb_ext_stage {
    KB_EXT_NONE = 0,
    KB_EXT_SWITCH,   /* in the switch constants (kb_ext_model.sw): no force of its own */
    KB_EXT_DAMPING,  /* a factor on every damping c_p (KB_EXT_ALL only) */
    KB_EXT_CYLINDER, /* added to the cylinder force before the lag */
    KB_EXT_LAG,      /* filters the cylinder force on its way to the load cell */
    KB_EXT_SENSOR    /* added at the load cell after the lag (KB_EXT_ALL only) */
} kb_ext_stage;

#define KB_EXT_MAX_PARAMS KB_EFFECT_MAX_PARAMS

/* One parameter as diagnose names it (kb_diag_param.name; per_phase: "q" with one
 * phase, "q_<phase>" with several; its index in param[] is where its values are in
 * kb_ext_effects, kb_ext_value), and how the export names it: sym (the generated
 * code's constant; NULL: name), text (the provenance comment; NULL: name), json (the
 * sidecar's key; per_phase: the phases). */
typedef struct kb_ext_param {
    const char *name, *unit;
    int per_phase;
    int positive; /* the export refuses a value not > 0 (a scale) */
    const char *sym, *text, *json;
} kb_ext_param;

/* The state of the model at one sample, for an effect's force. */
typedef struct kb_ext_at {
    double t, x, v, a; /* s since the run's start, m, m/s, m/s^2 */
    double av;         /* |v|, or v tanh(v/abs_v0) when smoothed (kb_ext_model.abs_v0) */
    int smooth;        /* av is smoothed */
    const double *W;   /* phase weights */
    int np;
    const double *z;   /* the effects' internal states, by kb_effect */
} kb_ext_at;

/* The export's expression graph, as operations on node indices. */
typedef struct kb_xb {
    void *g;
    int (*c)(void *g, double v);                  /* an unnamed constant */
    int (*k)(void *g, const char *name, double v); /* a named parameter */
    int (*add)(void *g, int a, int b);
    int (*sub)(void *g, int a, int b);
    int (*mul)(void *g, int a, int b);
    int (*div)(void *g, int a, int b);
    int (*tanh)(void *g, int a);
} kb_xb;

/* The nodes an effect's export term sees. */
typedef struct kb_xin {
    int X, V, A;  /* piston position, velocity, acceleration */
    int av;       /* |V| as exported (exact, or smoothed on v0) */
    const int *W; /* phase weights */
    int np;
    kb_model_kind kind;
    int F;        /* LAG: the cylinder force before the lag */
    int state;    /* its own state's node (-1: none) */
} kb_xin;

/* A state the exported model carries for an effect: its input and output ports. */
typedef struct kb_ext_port {
    const char *id, *sym, *units, *what;
} kb_ext_port;

typedef void (*kb_xprintf)(void *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

typedef struct kb_ext_fx {
    kb_ext_stage stage;
    int sw_only;   /* SWITCH: its parameters are the switch constants themselves */
    int in_knee;   /* 0: not the knee's (warm-up drift, the sensor chain): left out of
                      the export, why_not saying why */
    kb_ext_param param[KB_EXT_MAX_PARAMS];
    int nparams; /* how many (the table's X_PARAMS counts them) */
    /* extended model: CYLINDER, SENSOR: F with its force added (the caller's order of
     * operations kept); DAMPING: the factor on c_p; LAG: the filter's output after dt
     * from y, the input going from u0 to u1; advance: its state over a move dx */
    double (*add)(const kb_ext_effects *fx, const kb_ext_at *s, double F);
    double (*factor)(const kb_ext_effects *fx, double t);
    double (*filter)(const kb_ext_effects *fx, double y, double u0, double u1, double dt);
    double (*advance)(const kb_ext_effects *fx, double z, double dx);
    /* export: xterm, the force f with its term (CYLINDER: f + its force; LAG: f is the
     * force before the lag, the result what the knee feels) and its state's derivative
     * (a state: LAG, CYLINDER with advance); the state's ports, C name and what it is;
     * the C of its exact step over an interval (n the model's name, U in capitals) */
    int (*xterm)(const kb_xb *b, const kb_ext_effects *fx, const kb_xin *in, int f, int *state_dot);
    kb_ext_port state_in, state_out;
    const char *state_cname, *state_text;
    void (*c_step)(kb_xprintf pr, void *b, const char *n, const char *U, const char *lit);
    int step_param; /* the parameter whose literal c_step is given */
    /* export text: label (NULL: the name), a note after the parameters, the sidecar's
     * form; why_not: why it is left out (in_knee 0) */
    const char *label, *note, *form;
    void (*why_not)(const kb_ext_effects *fx, char *out, size_t len);
} kb_ext_fx;

/* The extended part of effect e; NULL when it has none. */
const kb_ext_fx *kb_effect_ext(kb_effect e);

/* The values of effect e's parameter k (per_phase: one per phase). */
static inline double *kb_ext_value(kb_ext_effects *fx, kb_effect e, int k) { return fx->v[e][k]; }

static inline int kb_ext_nparams(const kb_ext_fx *x) { return x->nparams; }

#endif
