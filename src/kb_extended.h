/* kb_extended.h — the extended model a diagnosis identifies (kneebench-diagnose(1)):
 * the base model with its coefficients refitted per dial setting together with the
 * effects named as causes, as saved under /diagnoses/<name>/extended
 * (kneebench-file(5)), and its force predicted along a run the way diagnose predicts
 * it (the same discretisation of every state), so that kneebench export and its tests
 * have one reference.
 *
 * Force at the piston (SPEC §4, §7): F = lag_tau( sum_p W_p (c_p (1 + beta t) xd +
 * k_p x + f_p) + effects ) + sensor, where the effects are coulomb Fc tanh(xd/vc),
 * asymmetric Fc+ max(T, 0) + Fc- min(T, 0) with T = tanh(xd/vc), quadratic
 * sum_p q_p W_p xd|xd|, inertia m xdd, stiffness_nonlinear k2 x^2, hysteresis Fh w
 * (Dahl, dw/dt = rho (xd - |xd| w)); latch_delay, latch_reset and the switch effects
 * are in the switch constants; sensor = offset drift d t + mains hum A sin(2 pi f t +
 * phi), after the lag (the load cell's, not the cylinder's).
 */
#ifndef KB_EXTENDED_H
#define KB_EXTENDED_H

#include <stddef.h>

#include "kb_diagnose.h"
#include "kb_file.h"
#include "kb_model.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Parameters of the effects, SI; an effect absent has its bit clear in `present`
 * (bit e for kb_effect e) and zero parameters. Stored by effect and by the
 * parameter's index in its entry of the effects table (src/diagnose/effects.c,
 * .ext.param[], which names them and gives their units): an effect adds no field
 * here. v[e][k][0] is parameter k; a per-phase one has a value per phase in
 * v[e][k][p]. */
typedef struct kb_ext_effects {
    kb_effect_mask present;
    double v[KB_EFFECT_COUNT][KB_EFFECT_MAX_PARAMS][KB_EFFECT_MAX_PHASES];
} kb_ext_effects;
#ifndef __cplusplus
_Static_assert(KB_MODEL_MAX_PHASES <= KB_EFFECT_MAX_PHASES,
               "a per-phase parameter has more phases than KB_EFFECT_MAX_PHASES");
#endif

/* Parameter k of effect e, by index (the model's per-sample force reads it). */
static inline double kb_ext_fx_param(const kb_ext_effects *fx, kb_effect e, int k) { return fx->v[e][k][0]; }

/* Set effect e's parameter by diagnose's name (per phase: "q" with one phase of kind,
 * "q_<phase>" with several) and mark e present; KB_EINVAL naming a parameter the
 * effect's extended model does not list. */
int kb_ext_fx_set(kb_model_kind kind, kb_ext_effects *fx, kb_effect e, const char *name, double v);

#define KB_EXT_MAX_GROUPS 16

typedef struct kb_ext_group {
    int dial_flexion, dial_extension;
    double coef[3 * KB_MODEL_MAX_PHASES];        /* refitted with the effects ("after") */
    double coef_before[3 * KB_MODEL_MAX_PHASES]; /* the base model alone */
} kb_ext_group;

typedef struct kb_ext_model {
    kb_model_kind kind;
    kb_switch_params sw;   /* switch constants of the extended model */
    kb_ext_effects fx;
    int sg_order, sg_half_window; /* diagnose's velocity estimate (0: not recorded) */
    int sg_order_linear;   /* its degree for the damping and inertia regressors */
    int nfolds;            /* > 0: a --folds diagnosis: the model is its representative
                              fold's (kb_diag_report.model_causes), parameters and
                              coefficients as that fold estimated them */
    double abs_v0;         /* > 0: |v| in the stateless terms smoothed as v tanh(v/abs_v0),
                              as kneebench export --smooth exports it; 0 (as saved): exact */
    size_t ngroups;
    kb_ext_group group[KB_EXT_MAX_GROUPS];
} kb_ext_model;

/* The extended model of a report (kb_diagnose). */
int kb_ext_from_report(const kb_diag_report *rep, kb_ext_model *m);
/* Written by kb_diag_save under /diagnoses/<name>/extended; read back. KB_ENOENT
 * naming the problem when the file has no /diagnoses, no such diagnosis, or one saved
 * before the extended model was (kneebench diagnose --save again). */
int kb_ext_read(kb_file *f, const char *name, kb_ext_model *m);
int kb_ext_write(kb_file *f, const char *name, const kb_ext_model *m);
/* The name of the only diagnosis in the file; KB_ENOENT when there is none, KB_EINVAL
 * naming them when there are several. */
int kb_ext_only_name(kb_file *f, char *name, size_t len);
/* The group of a dial setting; KB_ENOENT naming the settings there are. */
int kb_ext_find_group(const kb_ext_model *m, int dial_flexion, int dial_extension, const kb_ext_group **g);
/* Which effects a knee model in a gait simulator keeps: the cylinder's own (not the
 * sensor chain's, not the warm-up drift over a test). */
int kb_ext_in_knee(kb_effect e);
/* Why effect e is not in the knee (kb_ext_in_knee 0), with its parameters from fx:
 * "mains_hum (A = ... N at ... Hz: pickup in the force signal, not the knee's)". */
void kb_ext_why_not(kb_effect e, const kb_ext_effects *fx, char *out, size_t len);

enum {
    KB_EXT_KNEE = 0,  /* the knee's effects only (what kneebench export exports) */
    KB_EXT_ALL = 1    /* also viscosity drift and the sensor chain (diagnose's prediction) */
};

/* Force along a run of n samples at times t (from the run's start), position x,
 * velocity v, acceleration a (diagnose's Savitzky-Golay estimates), coefficients coef:
 * the latch and the Dahl state integrated from sample 0 (L = w = 0 there; the latch
 * exactly with the inputs of the sample ending each interval held, kb_model_weights;
 * w exactly in position, kb_dahl_step), the force lag from sample i0, where it starts
 * settled (y = F), with the input linear between samples (kbd_lag_filter: the exact
 * solution of dy/dt = (F - y)/tau for a piecewise linear F); before i0 F is unlagged.
 * Out (each n long, may be NULL but F): F, latch L, Dahl state w, lagged force y (= F
 * without the sensor terms). vd: the velocity of the damping terms c_p v (NULL: v);
 * diagnose estimates it, and a, with degree sg_order_linear (kneebench-diagnose(1)),
 * a simulator has one velocity and passes NULL. */
int kb_ext_predict(const kb_ext_model *m, const double *coef, int what, size_t n, size_t i0, const double *t,
                   const double *x, const double *v, const double *vd, const double *a, double *F, double *L,
                   double *w, double *y);

#ifdef __cplusplus
}
#endif
#endif
