/* kb_world_params.h — what a world is made of (kb_world.h): the servo, the noise, the
 * effects' settings and the coefficients, and the facts of the viscosity drift. A leaf
 * of its own so that the effects table (src/diagnose/effects.c), which describes how the
 * world applies each effect, depends on these types and never on kb_world.c, which
 * loops over the table: no circle between them. */
#ifndef KB_WORLD_PARAMS_H
#define KB_WORLD_PARAMS_H

#include <stddef.h>

#include "kb_effects.h"
#include "kb_model.h"

#ifdef __cplusplus
extern "C" {
#endif

enum { KB_WORLD_NPHASES = 4 }; /* stance_flexion, swing_flexion, extension, hyperextension */

typedef struct kb_servo_params {
    double bandwidth_hz;   /* natural frequency of the closed position loop (default 30) */
    double damping;        /* damping ratio zeta (default 0.7) */
    double velocity_max;   /* m/s (default 0.5) */
    double stroke_min, stroke_max; /* m (default -0.005, 0.045) */
    double force_max;      /* N: load cell range; beyond it the frame trips (default 5000) */
    double safe_position;  /* m: initial position and SAFE target (default 0.005) */
    double safe_velocity;  /* m/s: speed of the SAFE ramp (default 0.02; a step at the
                            * velocity limit would overload the load cell) */
} kb_servo_params;

/* Effects (SPEC §7; their names: the one list in kb_effects.h, in_world 1). Each is
 * off unless its `on` is set. Its settings are stored by effect and by the key's index
 * in its entry of the effects table (src/diagnose/effects.c, .world.key[]), which also
 * says how the world applies them and in which stage: an effect adds no field here.
 * v[k][0] is setting k; a per-phase one has its KB_WORLD_NPHASES values in v[k][p]. */
typedef struct kb_world_effects {
    struct {
        int on;
        double v[KB_EFFECT_MAX_PARAMS][KB_EFFECT_MAX_PHASES];
    } of[KB_EFFECT_COUNT];
} kb_world_effects;
#ifndef __cplusplus
_Static_assert(KB_WORLD_NPHASES <= KB_EFFECT_MAX_PHASES,
               "a per-phase setting has more phases than KB_EFFECT_MAX_PHASES");
#endif

/* Setting k of effect e (k: its index in the table entry's keys). Inline and by index:
 * the world reads it in every sample's force. */
static inline double kb_fx_param(const kb_world_effects *fx, kb_effect e, int k) { return fx->of[e].v[k][0]; }

/* By name, for programs and tests (a string lookup: not for a per-sample loop): the
 * values of effect e's world-file key (a per-phase key: its KB_WORLD_NPHASES), NULL
 * when e has no such key. kb_fx_set also turns e on and sets every phase of a
 * per-phase key; KB_EINVAL naming an unknown key. */
double *kb_fx_named(kb_world_effects *fx, kb_effect e, const char *key);
int kb_fx_set(kb_world_effects *fx, kb_effect e, const char *key, double v);

typedef struct kb_world_params {
    unsigned long seed;
    kb_switch_params sw;       /* the cylinder's own switches (SPEC §4 defaults) */
    kb_servo_params servo;
    double noise_position;     /* m, standard deviation of the position sensor noise */
    double noise_force;        /* N, standard deviation of the load cell noise */
    kb_world_effects fx;
    /* coefficients per dial setting [F/90][E/90][phase][c,k,f]; thesis Table 2 unless
     * the world file names another table */
    double coef[3][3][KB_WORLD_NPHASES][KB_COEF_PER_PHASE];
    /* the drifts' clock the world file asks for (drift_clock = "run" | "bench"):
     * 1 + kb_drift_clock (kb_world.h); 0, no key: the frame's clock mode chooses */
    int drift_clock;
} kb_world_params;

/* viscosity_drift multiplies the damping by 1 + beta t (SPEC section 7) while that stays
 * above KB_WORLD_VISC_FLOOR, and holds it there after: thinning oil still damps, and a
 * linear law continued would make the cylinder a pump (the default world's
 * beta = -0.08 /s reaches zero 12.5 s into a run, and a run of minutes then trips the
 * load-cell interlock). t is the drift clock's (kb_world.h, kb_drift_clock: the run's,
 * or in real time the campaign's). The drift time at which the floor is reached,
 * INFINITY if never. */
#define KB_WORLD_VISC_FLOOR 0.05
double kb_world_drift_floor_time(const kb_world_params *p);
/* beta of the world's viscosity drift [1/s], 0 when the effect is off. */
double kb_world_drift_beta(const kb_world_params *p);

#ifdef __cplusplus
}
#endif
#endif
