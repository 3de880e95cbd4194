/* kb_export.h — the identified knee handed to simulators (kneebench-export(1)).
 *
 * One description of the model, built once as an expression graph from the saved
 * model (SPEC §4 switches and latch, §2 geometry, thesis Eq. 5.2–5.6), is what every
 * target is generated from: the C99 functions (value and analytic Jacobian by symbolic
 * differentiation of the same graph), their test-only complex twin, the OpenSim Lepton
 * expression, and the numeric evaluator kb_export_eval. MEX and MuJoCo glue only call
 * the C target, so the targets cannot drift apart.
 *
 * Angles: the simulator's coordinate q maps to knee flexion theta = sign·q + offset
 * (rad); the exported moment is the generalized force on q, sign·M with M = −F dbc/dα.
 */
#ifndef KB_EXPORT_H
#define KB_EXPORT_H

#include <stddef.h>

#include "kb_extended.h"
#include "kb_geometry.h"
#include "kb_model.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef enum kb_export_target {
    KB_EXPORT_C = 1,       /* NAME.h, NAME.c */
    KB_EXPORT_MEX,         /* + NAME_mex.c (MATLAB / Octave gateway) */
    KB_EXPORT_OPENSIM,     /* NAME_forceset.xml (stateless only) */
    KB_EXPORT_MUJOCO,      /* + NAME_mujoco.{c,h}, NAME_actuator.xml */
    KB_EXPORT_C_COMPLEX    /* NAME_cs.c: the complex-step twin, for verification */
} kb_export_target;

/* "c", "mex", "opensim", "mujoco", "c-complex" <-> target. */
int kb_export_target_parse(const char *name, kb_export_target *t);

/* Moment change on one run when the switch constants are widened. */
typedef struct kb_export_smooth_row {
    char run[64];
    size_t n;
    double rms_dM, max_dM, rms_M; /* N·m */
    double rms_dF, max_dF;        /* N */
    double rmse_fit, rmse_export; /* N: against the measured force, model as saved / as exported */
} kb_export_smooth_row;

#define KB_EXPORT_MAX_ROWS 64

typedef struct kb_export_spec {
    char name[64];              /* C identifier prefix of everything generated */
    kb_model_kind kind;         /* 2phase or 4phase (the base model when extended) */
    int extended;               /* 1: the extended model of a diagnosis (fx) */
    kb_ext_effects fx;          /* its effects in the knee (kb_ext_in_knee); the others are
                                   left out, named in left_out */
    char left_out[256];         /* "mains_hum (sensor), ..." */
    char model_group[64];       /* /models/<group> it came from */
    char setting[16];           /* F090E090 */
    kb_switch_params sw_fit;    /* switch constants of the fit */
    double smooth;              /* v0 and x0 multiplied by this (1: as fitted) */
    int refit;                  /* coefficients refitted with the widened constants */
    double coef[3 * KB_MODEL_MAX_PHASES]; /* per phase [c, k, f] */
    kb_geometry geom;
    double angle_sign;          /* +1 or -1 */
    double angle_offset;        /* rad: theta = sign·q + offset */
    int latch_fixed;            /* 1: the latch is a constant (stateless model) */
    double latch_value;
    char coordinate[64];        /* OpenSim coordinate name */
    char joint[64];             /* MuJoCo hinge joint name */
    /* provenance, written to comments and the sidecar */
    char source[256];           /* campaign file name (no directory) */
    char sha256[65];            /* of the run data used (kneebench-export(1)) */
    char runs[512];             /* the runs hashed and checked, comma separated */
    char fit_runs[256];
    char version[32];
    char commit[64];            /* the toolkit's git commit (kb_prov_commit) */
    /* the saved model's own provenance (/models/<group> provenance_*, kb_prov.h), so
     * that an export says which identify run made its coefficients and whether the
     * data still matches; model_saved = 0 when the model carries none (older files) */
    int model_saved, model_data_matches;
    char model_created[40], model_commit[64], model_command[4096], model_velocity[128];
    double theta_min, theta_max, rate_min, rate_max; /* valid range: knee flexion, rad, rad/s */
    double x_min, x_max, v_min, v_max;               /* the same at the piston, m, m/s */
    size_t nsmooth;
    kb_export_smooth_row smooth_rows[KB_EXPORT_MAX_ROWS];
} kb_export_spec;

/* Defaults: name "knee", sign +1, offset 0, smooth 1, latch free, coordinate
 * "knee_angle_r", joint "knee". */
void kb_export_spec_init(kb_export_spec *s);
/* The switch constants as exported (sw_fit with v0, x0 widened by smooth). */
kb_switch_params kb_export_switch(const kb_export_spec *s);
/* KB_EINVAL naming the problem: bad name, sign, smoothing, model kind. */
int kb_export_spec_check(const kb_export_spec *s);

/* One generated file. */
typedef struct kb_export_file {
    char name[128];
    char *text;
    size_t len;
} kb_export_file;

/* Render a target (and the sidecar NAME.json with it, except for c-complex). A
 * stateful model asked for as opensim fails with KB_ESTATE saying what is stateful. */
int kb_export_render(const kb_export_spec *s, kb_export_target t, kb_export_file **files, size_t *nfiles);
void kb_export_files_free(kb_export_file *files, size_t nfiles);

/* Joint-level interface (the C target's NAME_eval): inputs u = [q, qd, qdd, L]
 * (L ignored when the latch is fixed), outputs y = [moment on q, dL/dt], jac (may be
 * NULL) 2x4 row-major dy_i/du_j. Evaluated from the same graph the code is generated
 * from. Base models only (an extended one: kb_export_eval_n). */
enum { KB_EXPORT_NIN = 4, KB_EXPORT_NOUT = 2 };
int kb_export_eval(const kb_export_spec *s, const double *u, double *y, double *jac);

/* Any model: inputs u = [q, qd, qdd, states...] (*nin of them), outputs y = [moment,
 * the states' derivatives...] (*nout), jac *nout x *nin row-major; states in the order
 * latch L, lagged force y, Dahl state w, those the model has. */
enum { KB_EXPORT_MAX_NIN = 6, KB_EXPORT_MAX_NOUT = 4 };
int kb_export_eval_n(const kb_export_spec *s, const double *u, double *y, double *jac, int *nin, int *nout);

#ifdef __cplusplus
}
#endif
#endif
