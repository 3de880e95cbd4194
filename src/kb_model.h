/* kb_model.h — switch variables and the linear, 2-phase and 4-phase cylinder models
 * (thesis §4.3, made exact by SPEC §4).
 *
 * Each model is F = sum_p W_p (c_p xdot + k_p x + f_p): linear in its coefficients
 * once the phase weights W_p are known, so identification is one least-squares
 * problem. Coefficients are stored per phase as [c, k, f] (SI: N·s/m, N/m, N).
 */
#ifndef KB_MODEL_H
#define KB_MODEL_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct kb_switch_params {
    double v0;      /* flexion switch velocity scale [m/s] */
    double x0;      /* hyperextension zone width [m] */
    double x_hy;    /* hyperextension position [m] */
    double k_set;   /* latch set rate [1/s] */
    double k_reset; /* latch reset rate [1/s] */
} kb_switch_params;

/* SPEC §4 defaults: v0 = 2e-3 m/s, x0 = 2e-5 m, x_hy = 5e-5 m, k_set = k_reset = 1e4 /s. */
kb_switch_params kb_switch_default(void);

/* Named presets: "spec" (the defaults) and "thesis" (thesis §4.3 read literally,
 * see kb_model.c). KB_EINVAL for an unknown name. */
int kb_switch_preset(const char *name, kb_switch_params *out);
int kb_switch_check(const kb_switch_params *sp);

typedef enum kb_model_kind {
    KB_MODEL_LINEAR = 1, /* one phase: F = c xdot + k x + f (data that is not a knee) */
    KB_MODEL_2PHASE = 2, /* phases: low_force, high_force */
    KB_MODEL_4PHASE = 4  /* phases: stance_flexion, swing_flexion, extension, hyperextension */
} kb_model_kind;

#define KB_MODEL_MAX_PHASES 4
enum { KB_COEF_C = 0, KB_COEF_K = 1, KB_COEF_F = 2, KB_COEF_PER_PHASE = 3 };

/* "linear", "2phase", "4phase" <-> kind. */
int kb_model_parse(const char *name, kb_model_kind *kind);
const char *kb_model_name(kb_model_kind kind);
int kb_model_nphases(kb_model_kind kind);
int kb_model_ncoef(kb_model_kind kind); /* 3 * phases */
/* Phase names as in thesis Tables 1 and 2 (and the CSV copies of them in shared/data). */
const char *kb_model_phase_name(kb_model_kind kind, int phase);

/* Switches at one sample. */
double kb_switch_s1(const kb_switch_params *sp, double v); /* flexion: ½(1+tanh(v/v0)) */
double kb_switch_h(const kb_switch_params *sp, double x);  /* in hyperextension zone */

/* Latch (balance wheel; thesis S2) over one sample interval dt with x, v held:
 * dL/dt = k_set H (1-L) - k_reset R (1-S1) L, integrated exactly (SPEC §4). */
double kb_latch_step(const kb_switch_params *sp, double L, double x, double v, double dt);

/* Phase weights at one sample for latch value L: w[0..nphases-1], summing to 1. */
void kb_model_phase_weights(kb_model_kind kind, const kb_switch_params *sp, double x, double v,
                            double L, double *w);

/* Latch and phase weights along a whole run (L = 0 at its start), t/x/v of length n.
 * W is n x nphases, row-major; L_out (n, may be NULL) receives the latch. */
int kb_model_weights(kb_model_kind kind, const kb_switch_params *sp, size_t n, const double *t,
                     const double *x, const double *v, double *W, double *L_out);

/* The same from the switches S1(v), H(x), R(x) of each sample, computed once
 * (kb_model_switches: S is n x 3, row-major) for a caller that integrates the latch
 * many times with other latch rates k_set, k_reset and the same v0, x0, x_hy: the
 * weights are those of kb_model_weights, bit for bit. */
int kb_model_switches(const kb_switch_params *sp, size_t n, const double *x, const double *v, double *S);
int kb_model_weights_sw(kb_model_kind kind, const kb_switch_params *sp, size_t n, const double *t,
                        const double *S, double *W, double *L_out);

/* Design matrix A (n x ncoef, row-major): columns 3p+{0,1,2} = W_p·{v, x, 1}. */
void kb_model_design(kb_model_kind kind, size_t n, const double *W, const double *x,
                     const double *v, double *A);

/* Model force for coefficients coef[ncoef]. */
void kb_model_force(kb_model_kind kind, size_t n, const double *W, const double *x,
                    const double *v, const double *coef, double *F);

#ifdef __cplusplus
}
#endif
#endif
