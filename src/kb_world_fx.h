/* kb_world_fx.h — library-internal (no program includes it): how the emulator's world
 * applies each effect of the one list (kb_effects.h). These operations are the world's
 * part of each effect's entry in the effects table (src/diagnose/effects.c), beside how
 * diagnose fits the same effect, so that an effect is added in one place and the
 * world (src/kb_world.c) only loops over the table: it parses each effect's world-file
 * group from `key`, checks it from the keys' rules, and applies it at its `stage`.
 *
 * Layering: the table depends on the world's types (kb_world_params.h) only, never on
 * kb_world.c; kb_world.c calls kb_effect_world(). No cycle.
 */
#ifndef KB_WORLD_FX_H
#define KB_WORLD_FX_H

#include <stddef.h>

#include "kb_effects.h"
#include "kb_model.h"
#include "kb_world_params.h"

/* Where in the world's signal path an effect acts (the order kb_world.c applies them):
 *  SWITCH   changes the cylinder's switch constants (once, when the world is made)
 *  DAMPING  scales every damping coefficient c_p with the run time (factor)
 *  PHASE    adds to each phase's force before the phase weights sum them
 *  PISTON   adds to the cylinder force
 *  LAG      filters the cylinder force on its way to the load cell
 *  SENSOR   adds at the load cell and its cable, after the lag */
typedef enum kb_fx_stage {
    KB_FX_NONE = 0,
    KB_FX_SWITCH,
    KB_FX_DAMPING,
    KB_FX_PHASE,
    KB_FX_PISTON,
    KB_FX_LAG,
    KB_FX_SENSOR
} kb_fx_stage;

/* Admissible values of a setting, checked by kb_world_params_check. */
enum { KB_FX_ANY = 0, KB_FX_POSITIVE, KB_FX_NONNEG };
/* A setting's form in the world file: one number, or one per phase (a list of
 * KB_WORLD_NPHASES numbers in Table 2 order, or one number for the phases listed in
 * the group's `phases`, all four without it). */
enum { KB_FX_SCALAR = 0, KB_FX_PER_PHASE };

typedef struct kb_fx_key {
    const char *name; /* world-file key: the SPEC §7 parameter, lower case ASCII */
    const char *unit; /* SI unit (for messages and the man page's table) */
    int required;     /* else def when absent */
    double def;
    int rule;         /* KB_FX_ANY, KB_FX_POSITIVE, KB_FX_NONNEG */
    int form;         /* KB_FX_SCALAR, KB_FX_PER_PHASE */
} kb_fx_key;

/* its index in key[] is where its values are in kb_world_effects (kb_fx_value) */
#define KB_FX_MAX_KEYS KB_EFFECT_MAX_PARAMS

/* The world's state an effect's contribution depends on. */
typedef struct kb_fx_state {
    double x, v, a;  /* piston displacement [m], velocity [m/s], acceleration [m/s^2] */
    double t_run;    /* s since the run started; for the drifts, the drift clock's (kb_world.h) */
    const double *W; /* KB_WORLD_NPHASES phase weights */
    const double *z; /* internal states of the effects, indexed by kb_effect (Dahl w) */
} kb_fx_state;

/* The world's part of an effect; the operation of its stage is set, the others NULL. */
typedef struct kb_fx_world {
    kb_fx_stage stage;          /* KB_FX_NONE: the world cannot hide it */
    kb_fx_key key[KB_FX_MAX_KEYS]; /* its world-file settings */
    int nkeys;                     /* how many (the table's FX_KEYS counts them) */
    /* PISTON, SENSOR: the force added [N]; DAMPING: the factor on every c_p */
    double (*force)(const kb_world_effects *fx, const kb_fx_state *s);
    /* PHASE: the force added to phase p's force [N] */
    double (*phase_force)(const kb_world_effects *fx, const kb_fx_state *s, int p);
    /* SWITCH: changes the cylinder's own switch constants */
    void (*switches)(const kb_world_effects *fx, kb_switch_params *sw);
    /* LAG: the filter's output after dt from output y, the input going from u0 to u1 */
    double (*lag)(const kb_world_effects *fx, double y, double u0, double u1, double dt);
    /* an internal state z (0 at each run start) over a piston move dx (NULL: none) */
    double (*advance)(const kb_world_effects *fx, double z, double dx);
} kb_fx_world;

/* The world's part of effect e; NULL when the world cannot hide it (in_world 0). */
const kb_fx_world *kb_effect_world(kb_effect e);

static inline int kb_fx_is_on(const kb_world_effects *fx, kb_effect e) { return fx->of[e].on; }

static inline int *kb_fx_on_flag(kb_world_effects *fx, kb_effect e) { return &fx->of[e].on; }

/* How many settings the effect has. */
static inline int kb_fx_nkeys(const kb_fx_world *o) { return o->nkeys; }

/* The values of effect e's setting k (PER_PHASE: KB_WORLD_NPHASES of them). */
static inline double *kb_fx_value(kb_world_effects *fx, kb_effect e, int k) { return fx->of[e].v[k]; }

#endif
