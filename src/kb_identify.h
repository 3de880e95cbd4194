/* kb_identify.h — identification of the cylinder models from a campaign (SPEC §4,
 * thesis §4.4): per dial setting one joint least-squares problem over the fit set,
 * validation on the other cadences, ME/RMSE/R² per run; and the saved-model layout
 * /models/<name> (kneebench-identify(1), kneebench-file(5)).
 *
 * Pipeline per run (kb_prep_run): velocity and acceleration from the measured
 * position (kb_signal.h, Savitzky–Golay), the latch over the whole run (kb_model.h),
 * and the selection of samples that count: one gait cycle (index 2, heel strike to the
 * next heel strike, the thesis method) or all cycles; a run that is not gait cycles
 * (cycles = 1, e.g. imported data) is used whole. Samples flagged with an interlock
 * are never selected.
 */
#ifndef KB_IDENTIFY_H
#define KB_IDENTIFY_H

#include <stddef.h>

#include "kb_file.h"
#include "kb_model.h"
#include "kb_regress.h"
#include "kb_signal.h"

#ifdef __cplusplus
extern "C" {
#endif

#define KB_IDENT_MAX_COEF (KB_COEF_PER_PHASE * KB_MODEL_MAX_PHASES)
#define KB_IDENT_MAX_MODELS 3

typedef struct kb_identify_opts {
    kb_switch_params sw;    /* switch constants (default: kb_switch_default()) */
    char sw_preset[32];     /* the preset name they came from ("+custom" when changed) */
    kb_sg_params sg;        /* velocity estimation (default: kb_sg_default()) */
    char fit_cadence[16];   /* "normal" */
    int cycles_all;         /* 0: one cycle (fit_cycle), 1: all cycles */
    int fit_cycle;          /* 2 */
    double rcond;           /* <= 0: kb_lsq default */
} kb_identify_opts;

kb_identify_opts kb_identify_default(void);

/* One run prepared for fitting and prediction. Arrays have n entries. */
typedef struct kb_prep_run {
    kb_run_info info;
    size_t n;
    double *t;     /* s */
    double *x;     /* smoothed measured position, m */
    double *v;     /* estimated velocity, m/s */
    double *a;     /* estimated acceleration, m/s² */
    double *F;     /* measured force, N */
    double *L;     /* latch along the whole run */
    unsigned char *sel; /* 1 for the samples that count (fit set or evaluation set) */
    size_t nsel;
} kb_prep_run;

/* Prepare a run read by kb_file_read_run. Errors name the run. */
int kb_prep_run_new(const kb_run *run, const kb_identify_opts *o, kb_prep_run **out);
void kb_prep_run_free(kb_prep_run *p);

/* A fitted model for one dial setting. */
typedef struct kb_fit {
    kb_model_kind kind;
    int ncoef;
    double coef[KB_IDENT_MAX_COEF]; /* per phase [c, k, f]: N·s/m, N/m, N */
    double se[KB_IDENT_MAX_COEF];   /* standard errors (NaN outside the numerical rank) */
    kb_lsq_info info;               /* rank, condition, residual SD over the fit set */
    int rank_deficient;
    char note[512];                 /* the rank-deficiency message, or "" */
} kb_fit;

/* Latch and phase weights for one prepared run, with the switch constants of the fit. */
int kb_fit_predict(const kb_fit *fit, const kb_switch_params *sw, const kb_prep_run *run, double *F);

/* One joint least-squares fit of `kind` over the selected samples of runs[0..nruns-1]
 * (the latch of each run taken over its whole length). KB_OK or KB_ERANK (the fit is
 * still the minimum-norm solution; fit->note says which columns) or another error. */
int kb_fit_runs(kb_model_kind kind, const kb_switch_params *sw, double rcond, kb_prep_run *const *runs,
                size_t nruns, kb_fit *fit);

/* Campaign identification. */
typedef struct kb_ident_eval {
    size_t run;          /* index into the campaign's prepared runs */
    int fitted_on;       /* this run is in the fit set */
    kb_metrics m[KB_IDENT_MAX_MODELS];
} kb_ident_eval;

typedef struct kb_ident_setting {
    int dial_flexion, dial_extension;
    char name[16];                     /* F%03dE%03d */
    kb_fit fit[KB_IDENT_MAX_MODELS];   /* in the order of the models asked for */
    size_t neval;
    kb_ident_eval *eval;               /* every run of this setting, cadence order as recorded */
} kb_ident_setting;

typedef struct kb_identify kb_identify;

/* Identify `models` (nmodels <= KB_IDENT_MAX_MODELS) on every dial setting of the open
 * campaign. Every run is read and checked first (a bad run fails the whole job with
 * the message naming run and dataset; an aborted or incomplete run without the
 * selected cycle is left out, see kb_identify_note); a dial setting without a run of the fit cadence
 * fails with KB_ENOENT naming the setting and its runs. Rank deficiency does not fail:
 * it is reported in kb_fit.rank_deficient / note. */
int kb_identify_campaign(kb_file *f, const kb_identify_opts *o, const kb_model_kind *models, int nmodels,
                         kb_identify **out);
void kb_identify_free(kb_identify *id);

int kb_identify_nmodels(const kb_identify *id);
kb_model_kind kb_identify_model(const kb_identify *id, int k);
size_t kb_identify_nsettings(const kb_identify *id);
const kb_ident_setting *kb_identify_setting(const kb_identify *id, size_t i);
size_t kb_identify_nruns(const kb_identify *id);
const kb_prep_run *kb_identify_run(const kb_identify *id, size_t i);
const kb_identify_opts *kb_identify_options(const kb_identify *id);
/* Cadences present, in the thesis's table order (fast, normal, slow), then any others
 * in order of appearance. */
size_t kb_identify_ncadences(const kb_identify *id);
const char *kb_identify_cadence(const kb_identify *id, size_t i);

/* Runs left out, one message each: aborted or incomplete runs that stopped before the
 * selected cycle (a complete run without it fails the job instead). */
#define KB_IDENT_MAX_NOTES 64
size_t kb_identify_nnotes(const kb_identify *id);
const char *kb_identify_note(const kb_identify *id, size_t i);

/* Save every fitted model as /models/<prefix><model name> (prefix may be NULL or "");
 * an existing group of that name is replaced. Layout: kneebench-identify(1). */
int kb_identify_save(kb_file *f, const kb_identify *id, const char *prefix);

/* A model read back from /models/<name>/<setting>. */
typedef struct kb_saved_model {
    kb_model_kind kind;
    kb_switch_params sw;
    int dial_flexion, dial_extension;
    double coef[KB_IDENT_MAX_COEF];
    double se[KB_IDENT_MAX_COEF];
} kb_saved_model;

/* setting "F090E000"; NULL or "" picks the only setting (KB_EINVAL if there are
 * several, naming them). Errors name the group and attribute/dataset. */
int kb_saved_model_read(kb_file *f, const char *name, const char *setting, kb_saved_model *out);

#ifdef __cplusplus
}
#endif
#endif
