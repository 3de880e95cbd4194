/* internal.h — the diagnosis engine's working state, shared by the files of
 * src/diagnose/ (never installed; the API is kb_diagnose.h).
 *
 * Structure of every fit. Runs are grouped by dial setting g. The model force is
 *     F = A_g(theta) beta_g + Z(theta) gamma
 * with A_g the base design (kb_model_design on the phase weights), beta_g the base
 * coefficients of group g, Z the regressors of the effects in the model (shared by all
 * groups: one friction level, one mass, one lag for the whole campaign) and theta the
 * parameters inside the effects (time constants, friction velocity, hum frequency,
 * switch constants). For fixed theta this is linear; gamma is found after projecting
 * Z and F on the orthogonal complement of each group's base design (Frisch–Waugh–
 * Lovell, fit.c), which is exact and keeps every problem small. theta is found by a
 * 1-D search of the fit-set residual sum of squares (search.c).
 *
 * Files: effects.c (the table of effects: one const struct of operations each),
 * fit.c (design, projection, fit, prediction), search.c (theta), bootstrap.c (the
 * held-out test), candidate.c (one candidate fitted and measured), select.c (the
 * greedy rounds and the named tests of a verdict), setup.c (roles, velocity, buffers),
 * where.c ("where wrong"), report.c (final parameters, per-run series), save.c,
 * memo.c (objective values remembered by spec), diagnose.c (the outline of one
 * diagnosis), folds.c (one per held-out fold), entry.c (the public entry: one or
 * folds), progress.c (messages to the caller), hum.c (the mains peak the hum's search
 * starts from: a leaf, so the table never calls back into search.c), sanity.c (the
 * scale checks of kb_sanity.h, import's too, and the report's findings),
 * checks.c (what the data determine: identifiable, invariant, physical, for every
 * estimate of the final model; SPEC §8 "Honest answers"), loro.c (a single split's
 * named causes measured with every test left out in turn, the model fixed).
 */
#ifndef KB_DIAG_INTERNAL_H
#define KB_DIAG_INTERNAL_H

#include <gsl/gsl_rng.h>
#include <lapacke.h>
#include <stddef.h>

#include "kb_diagnose.h"
#include "kb_ext_fx.h"
#include "kb_world_fx.h"

#define KZ_MAX 16
#define TS_ROWS 2048 /* rows of the joint fit's columns factored at a time (fit.c) */
#define NB_MAX (3 * KB_MODEL_MAX_PHASES)
#define QR_LD (NB_MAX + KZ_MAX + 1) /* leading dimension of a group's R (fit.c) */
#define ROLE_UNUSED 0
#define ROLE_FIT 1
#define ROLE_HELDOUT 2
#define ROLE_OTHER 3

typedef struct ctx ctx;

/* Workspace of the LAPACK factorizations of the base designs (QR: dgeqrf, dorgqr;
 * thin SVD: dgesdd) of up to m_max x nb_max matrices, allocated once (LAPACKE_dgesdd
 * allocates and transposes on every call, which was a fifth of diagnose's time). */
typedef struct kbd_svd {
    size_t m_max;
    int nb_max;
    double *a, *work;     /* column-major copy of the scaled matrix; LAPACK's work */
    size_t lwork;
    lapack_int *iwork;
    double *tau, *r;      /* QR: the reflectors' scalars, a copy of R (nb_max^2) */
} kbd_svd;
typedef struct cand_eval cand_eval;
typedef struct kbd_memo kbd_memo;

/* What the effects of a spec change in the base model (derive operation). */
typedef struct derived {
    kb_switch_params sw; /* switch constants (latch rates, switch positions) */
    double lag;          /* force_lag tau [s] (0: none) */
    double visc;         /* viscosity_drift beta [1/s] (0: none) */
} derived;

/* One run window's inputs to an effect's columns. */
typedef struct colin {
    size_t nw, w0;               /* window length, its start in the run */
    const double *t, *x, *v, *a; /* time, smoothed position, velocity, acceleration over
                                    the window (x[-w0] is the run's first sample) */
    const double *W;             /* nw x np phase weights */
    int np;
    double t0;                   /* the run's start on the drifts' clock (timebase.c) */
} colin;

enum { SEARCH_NONE = 0, SEARCH_LOG = 1, SEARCH_LIN = 2 };

/* The families of effects: alternative forms of one physics (select.c's block before
 * KBD_FAMILIES says what they are for; FAM_NONE: the switch constants, of none). */
enum { FAM_NONE = 0, FAM_FRICTION, FAM_VELOCITY, FAM_DYNAMICS, FAM_SPRING, FAM_SIGNAL, FAM_END };

/* An effect: how it enters the model (effects.c has the table and the recipe). */
typedef struct effect_ops {
    kb_effect id;
    int family;                  /* FAM_*: the physics it is a form of */
    const char *axis;            /* what a test must vary to tell it from another: the
                                    variable its force grows with ("speed", "frequency",
                                    "cadence", "time", "amplitude") */
    int search;                  /* SEARCH_*: how theta is searched */
    double lo, hi;               /* admissible range of theta (search range) */
    const char *theta_name, *theta_unit;
    int needs_latch;             /* only for models with a latch (2- and 4-phase) */
    int xfit;                    /* theta by cross-fitting on the held-out halves */
    int theta_defines;           /* theta is what tells it from a simpler effect: named
                                    only when theta is determined (2 se < theta) */
    int lo_is_limit;             /* the low end of the range is the resolution limit
                                    (vc: "at most lo", a sharp friction), not a stand-in */
    int on_request;              /* tested only when asked (--switches: the cylinder's own
                                    switch constants, kneebench-diagnose(1)); else by default */
    int world_only;              /* in the emulator's world only, never tested (wear: a change
                                    over a long record, kneebench-trend(1)); no extended part */
    int refines;                 /* 1 + the effect it refines (0: none): tested once that one
                                    is in the model or confounded, and replacing it */
    int above;                   /* 1 + the effect it sits on (0: none): tested once that one,
                                    or its refinement, is in the model or confounded, beside
                                    it (the Stribeck peak above the Coulomb level) */
    int offsets_absorb;          /* the 4-phase model's per-phase offsets span its force
                                    whatever its size: structurally confounded there */
    double min_theta_samples;    /* theta below this many sample periods cannot be told
                                    from timing error at the switch transitions (0: any) */
    int params_detail;           /* params writes the cause's detail itself */
    /* the search grid in u where the physics narrows the admissible range (NULL: the
     * range, 14 points); around: a linear search again within +- around of theta
     * (kbd_search_around; 0: none); tol: Brent's tolerance in grid steps (0: 1e-2) */
    void (*grid)(ctx *c, double *lo, double *hi, int *ng);
    double around, tol;
    /* regressor columns (NULL: none); col points at the effect's first column of a
     * row-major nw x kz block */
    int (*ncols)(const ctx *c);
    void (*columns)(const ctx *c, const colin *in, double theta, double *col, int kz);
    /* changes to the base model (NULL: none) */
    void (*derive)(double theta, derived *dv);
    /* parameters in SI from its coefficients gm (standard errors se, already
     * inflated) and theta (th_se) */
    void (*params)(const ctx *c, const double *gm, const double *se, int ncol, double theta, double th_se,
                   kb_diag_effect *out);
    /* the sign (and size) its physics allows (NULL: any); why: a reason when not */
    int (*admissible)(const ctx *c, const kb_diag_effect *e, char *why, size_t len);
    /* how the emulator's world applies it (kb_world_fx.h; stage KB_FX_NONE: it cannot).
     * Its stage also tells diagnose where it enters: KB_FX_SENSOR effects (the load
     * cell's own drift, mains pickup) join the signal chain after force_lag. */
    kb_fx_world world;
    /* the extended model's and the exporter's part (kb_ext_fx.h; stage KB_EXT_NONE: none,
     * an error there) */
    kb_ext_fx ext;
} effect_ops;

const effect_ops *kbd_effect(kb_effect e);
/* the effect e refines (-1: none) */
static inline int kbd_refined(kb_effect e) { return kbd_effect(e)->refines - 1; }
void kbd_add_param(kb_diag_effect *e, const char *name, const char *unit, double value, double se);

typedef struct act {
    kb_effect e;
    double theta;
} act;

/* A model: the effects in it, in order (their columns in this order). */
typedef struct spec {
    int n;
    act a[KB_EFFECT_COUNT];
} spec;

typedef struct drun {
    const kb_run *r;
    int group, role;
    int gait;             /* 1: gait cycles; 0: one record (imported) */
    int last_cycle;       /* the run's highest cycle number (-1: none) */
    size_t n;             /* whole run */
    double *xs[2], *v[2], *acc[2]; /* smoothed position, velocity, acceleration per estimate */
    double *vf[2], *af[2]; /* the same, faithful (degree 8) where the window allows: for
                              the regressors linear in them (setup.c) */
    size_t w0, nw;        /* work window [w0, w0 + nw) */
    size_t m0, m1;        /* a record (not gait cycles): the span in motion, rest at
                             its start and end left out of fit and evaluation */
    unsigned char *sel;   /* nw: sample is in the fit or evaluation selection */
    double *Wdef[1];      /* nw x np: weights with the default switch constants (first
                             velocity estimate) */
    double *S;            /* n x 3: the switches S1, H, R of each sample for the v0, x0,
                             x_hy of S_sw and velocity estimate S_alt (NULL: none yet) */
    kb_switch_params S_sw;
    int S_alt;
    double *A, *Z;        /* scratch shared by all runs (ctx), used right after building:
                             base design, effect columns */
    double *e_cur, *e_new, *p_base, *p_ext; /* the base's errors are measured - p_base
                             (p_base: NULL until kbd_base_again) */
    int *block;           /* nw: bootstrap block of held-out samples (-1 otherwise) */
    int half;             /* held-out half for cross-fitting (0 or 1) */
    double t0;            /* its start on the drifts' clock [s] (timebase.c; 0: its own) */
} drun;

typedef struct dgroup {
    int df, de;
    size_t nfit;          /* fit rows (of the last fit) */
    /* the last fit's rows (fit.c, stream_fit_rows) as R of the QR of [A | Z | y]: have x q
     * (q = nb + kz + 1), column-major, leading dimension QR_LD; no fit row is kept */
    double R[QR_LD * QR_LD];
    size_t have;          /* rows of R: min(nfit, q) */
    int kz;               /* effect columns in R */
    double colsum[NB_MAX + KZ_MAX]; /* the fit rows' column sums of [A | Z] */
    double zmean[KZ_MAX], zc[KZ_MAX * KZ_MAX]; /* the effect columns' mean and centred
                             cross-products (lower triangle, row j at zc + j KZ_MAX) */
    double U[QR_LD * NB_MAX]; /* have x nb, column-major: an orthonormal basis of R_A D^-1,
                             Q of its QR (qr) or its left singular vectors */
    double s[NB_MAX], vt[NB_MAX * NB_MAX], scale[NB_MAX]; /* the rest of that SVD (vt
                             column-major nb x nb) and D, the column norms of A */
    double Rinv[NB_MAX * NB_MAX]; /* qr: R^-1, column-major upper triangular */
    int rank, qr;
    double yt[QR_LD];     /* the force's column of R projected off the base (have) */
    double beta[3 * KB_MODEL_MAX_PHASES], se[3 * KB_MODEL_MAX_PHASES];
} dgroup;

struct ctx {
    const kb_diag_options *opt;
    kb_model_kind kind;
    int np, nb;
    size_t nruns;
    drun *runs;
    size_t ngroups;
    dgroup *g;
    int alt;              /* which velocity estimate is in use */
    int one_estimate;     /* set before kbd_setup: the second estimate is not made (no
                             selection, so no stability test, will run) */
    kb_lsq *lsq, *lsq_wide; /* the joint fit's (kz + 1 rows) and a group's [A | Z] (q rows) */
    size_t nfit_total, nmax_run, maxg; /* fit rows; the longest run; the most fit rows of a group */
    double *Zt, *Zo, *yt; /* the groups' projected effect columns stacked (at most q rows a
                             group), zt_rows of them; contrib_r2's other columns; targets */
    size_t zt_rows;
    double *scratchW, *tmp; /* scratchW: n x np, the weights of run Wc_run for switch
                             constants Wc_sw and estimate Wc_alt (fit.c, weights_for) */
    const drun *Wc_run;
    kb_switch_params Wc_sw;
    int Wc_alt;
    kbd_svd svd;          /* dgesdd workspace for the groups' base designs */
    double *ts_a, *ts_tau, *ts_work; /* fit.c's streamed QR of [Z | y]: a block of rows
                             below the R so far, column-major; its reflectors, work */
    size_t ts_lwork;
    double *sA, *sZ;   /* per-run scratch, one window long */
    int cache_valid;      /* (set 0 where the fit set changes; every fit streams its rows
                             into the groups' R again, nothing is cached) */
    long only_run;        /* >= 0: fit on this fit run alone (invariance test) */
    double *beta_cur;     /* ngroups x nb: the current model's base coefficients */
    double max_mass;      /* admissible inertia [kg] (options or the default) */
    double stroke;        /* the specimen's stroke [m] (options or the recorded range) */
    /* bootstrap */
    int nblocks;
    double block_s;
    double *bs_cur, *bs_new; /* per block sums of squared errors */
    gsl_rng *rng;
    double ho_var;
    int halves;           /* held-out runs fall into two halves (cross-fitting) */
    double *xfit_e;       /* sum of nw over runs: scratch for cross-fitted errors */
    double dt_med;        /* typical sample period of the fit runs [s] */
    double t_max;         /* latest end of the evaluated runs on the drifts' clock [s] */
    int abs_time;         /* the drifts' clock is the bench's (timebase.c), else each run's */
    char time_why[240];
    kbd_memo *memo;       /* objective values by spec (memo.c; NULL: none) */
    spec cur_spec;        /* the model whose errors are e_cur (cur_ok), and its alt */
    int cur_ok, cur_alt;
    char msg[256];
    char vdesc[96];
    int sg_order, sg_half, sg_order_linear; /* the velocity estimate said in vdesc */
};

typedef struct fitres {
    int kz;
    double gamma[KZ_MAX], se[KZ_MAX];
    double rss;           /* fit set */
    double r2col[KZ_MAX]; /* R² of each effect column on everything else */
    int rank_ok;
} fitres;

/* One candidate effect fitted with the current model and measured on held-out data. */
struct cand_eval {
    int ok;
    act a;
    fitres fr;
    double rss_fit, curv;
    double gain, p, lo, hi, rmse_before, rmse_after;
    double r2max;
    int col0, ncol;
    int xfit;
    double xfit_se;
    int at_edge;          /* theta at the low (-1) / high (+1) end of its range */
    int base_ok;          /* every damping c_p that was > 0 stays > 0 with it */
};

/* diagnose.c */
/* kb_diagnose without folds, remembering objective values in memo (kept by the
 * caller across the folds; NULL: one of its own) */
int kbd_diagnose_one(kb_run *const *runs, size_t nruns, const kb_diag_options *opt, kbd_memo *memo,
                     spec *model_out, kb_diag_report **out);
/* The per-run series of a report of kbd_diagnose_one (opt, its final model) made
 * again: the base and the model refitted, as they were when it reported. */
int kbd_report_series(kb_run *const *runs, size_t nruns, const kb_diag_options *opt, const spec *model,
                      kb_diag_report *rep);

/* progress.c */
/* A progress message to opt->progress, when the caller gave one. */
void kbd_progress(ctx *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* fit.c */
int kbd_fits(const ctx *c, size_t r); /* run r's rows are in the fit */
int kbd_ncols(const ctx *c, kb_effect e);
int kbd_spec_kz(const ctx *c, const spec *s);
void kbd_spec_derive(const ctx *c, const spec *s, derived *dv);
int kbd_spec_has(const spec *s, kb_effect e);
void kbd_spec_remove(spec *s, kb_effect e);
void kbd_lag_filter(size_t n, const double *t, double tau, double *col, int ncols, size_t stride);
int kbd_fit_spec(ctx *c, const spec *s, fitres *fr);
int kbd_predict(ctx *c, const spec *s, const fitres *fr, int heldout_only);
/* fit and predict the model, then its errors are the current ones (e_cur) */
int kbd_refit_current(ctx *c, const spec *s, fitres *fr);
void kbd_set_cur_from_new(ctx *c);
double kbd_contrib_r2(ctx *c, const fitres *fr, int col0, int ncol);
void kbd_residual_corr(ctx *c, int role, double *rho1, double *tdec);
int kbd_svd_init(kbd_svd *w, size_t m_max, int nb_max);
void kbd_svd_free(kbd_svd *w);
/* Orthonormal basis (thin SVD) of an m x nb row-major design A, columns scaled to unit
 * norm first: A D^-1 = U S V^T. U: m x nb column-major (column k at U + k m), s: nb,
 * vt: nb x nb column-major, scale: the nb column norms D. Directions below 1e-10 s_max
 * dropped: returns the rank, or -1 when LAPACK fails (or m, nb exceed w). */
int kbd_orth_basis(kbd_svd *w, size_t m, int nb, const double *A, double *U, double *s, double *vt,
                   double *scale);
/* The same basis by Householder QR (LAPACK dgeqrf, dorgqr) when A D^-1 has full rank
 * (every singular value of R above 1e-10 s_max): Q into U, R^-1 into Rinv (nb x nb
 * column-major), returns nb. Returns 0 when the rank is short (use kbd_orth_basis),
 * -1 when LAPACK fails. */
int kbd_qr_basis(kbd_svd *w, size_t m, int nb, const double *A, double *U, double *Rinv, double *s,
                 double *scale);
/* Least squares of group gi's force on its nb + kz columns of the last fit (checks.c's
 * fit of a piece), from its R: kb_lsq_solve's solution, rank and rss, sigma and standard
 * errors over its nfit rows. */
int kbd_group_lsq(ctx *c, size_t gi, double *coef, double *se, kb_lsq_info *info);
/* Gram matrix G (n x n, n = nb + kz, row-major) and column sums of group gi's [A | Z]
 * of the last fit. */
void kbd_group_gram(const ctx *c, size_t gi, double *G, double *sum);
/* The kz effect columns of spec s on group gi's fit rows, in their order, into Z
 * (row-major; c->maxg x kz at most). */
int kbd_group_columns(ctx *c, const spec *s, size_t gi, double *Z);
/* y - U_r U_r^T y (U: m x r or wider, column-major), into yt */
void kbd_project_off(size_t m, int r, const double *U, const double *y, double *yt);

/* search.c */
typedef struct search_win {
    double lo, hi;        /* lo < hi: search only theta in [lo, hi] (fewer grid points) */
} search_win;
/* mode 0: fit-set RSS; 1, 2: held-out squared error of half 0, 1; 3: both halves.
 * curv: RSS'' in theta at the minimum (mode 0; NaN otherwise). at_edge: -1 / +1 when
 * the minimum is at the low / high end of the admissible range (the data want a value
 * outside it), else 0. */
int kbd_search(ctx *c, spec *s, int mode, const search_win *win, double *theta, double *rss_out,
               double *curv, int *at_edge);
/* The window of a search again around th: within a factor f of it for a log search
 * (inside the admissible range), +-0.02 Hz for the hum (whose grid otherwise comes
 * from the residual's periodogram, which no longer has the hum once it is in); none
 * (hi = lo) for the other linear searches. */
search_win kbd_search_around(const effect_ops *ed, double th, double f);
/* hum.c: the frequency of the largest periodogram peak of the current residual in the
 * mains bands, remembered per model (the mains hum's grid is around it). */
double kbd_hum_peak(ctx *c);
/* Grid of ng points over [lo, hi], then Brent (GSL) around the best interior grid
 * point to tolerance tol; f(u, p) is minimised. Returns the minimiser, *fmin its
 * value, *bi the grid index of the best grid point. */
double kbd_grid_brent(double (*f)(double, void *), void *p, double lo, double hi, int ng, double tol,
                      double *fmin, int *bi);

/* bootstrap.c */
/* Block bootstrap of gain = 1 - sum(new) / sum(cur) over nb blocks: p = share of
 * B replicates with gain <= 0 (plus one), lo/hi: its 95 % interval. */
void kbd_block_bootstrap(gsl_rng *rng, unsigned long seed, int B, int nb, const double *cur,
                         const double *nw, double *gain, double *p, double *lo, double *hi);
void kbd_bootstrap(ctx *c, double *gain, double *p, double *lo, double *hi);
double kbd_heldout_rmse(ctx *c, int which_new);

/* candidate.c */
int kbd_eval_candidate(ctx *c, const spec *model, kb_effect e, cand_eval *ce);
void kbd_fill_effect(ctx *c, const cand_eval *ce, int round, double sigma2, double infl, kb_diag_effect *o);
void kbd_effect_params(ctx *c, const cand_eval *ce, double sigma2_fit, double infl, kb_diag_effect *out);

/* invariance.c */
#define KB_DIAG_MAX_RUNS_SHOWN 32
typedef struct kbd_spread {
    int n, sign_flips;              /* runs estimated; estimates of the other sign */
    double value[KB_DIAG_MAX_RUNS_SHOWN];
    double mean, sd, se_rms;        /* of the per-run estimates; their typical se */
} kbd_spread;
/* Parameter k of candidate ce (added to base) estimated on each fit run alone. */
int kbd_invariance(ctx *c, const spec *base, const cand_eval *ce, const kb_diag_effect *joint, int k,
                   kbd_spread *sp);

/* timebase.c: each run's t0 on the drifts' clock, abs_time, time_why, t_max */
int kbd_time_base(ctx *c);

/* memo.c */
kbd_memo *kbd_memo_new(void);
void kbd_memo_free(kbd_memo *m);
int kbd_memo_bind(kbd_memo *m, const ctx *c);
/* mode 0: the fit-set RSS of spec s; 1, 2, 3: held-out sum of squares of half 0, 1,
 * both (kbd_search's modes). Returns 1 when known. */
int kbd_memo_get(kbd_memo *m, const ctx *c, const spec *s, int mode, double *val);
void kbd_memo_put(kbd_memo *m, const ctx *c, const spec *s, double rss, const double *ho);
/* the mains hum's periodogram peak of the residual of model cur */
int kbd_memo_get_hum(kbd_memo *m, const ctx *c, const spec *cur, double *f0);
void kbd_memo_put_hum(kbd_memo *m, const ctx *c, const spec *cur, double f0);

/* folds.c */
/* K folds wanted (0: none) for these runs and options */
int kbd_folds_wanted(kb_run *const *runs, size_t nruns, const kb_diag_options *opt);
int kbd_diagnose_folds(kb_run *const *runs, size_t nruns, const kb_diag_options *opt, int K,
                       kb_diag_report **out);

/* refine.c */
/* search the last effect of s around *theta, the window following the minimum */
int kbd_search_follow(ctx *c, spec *s, int mode, double *theta);
/* entry i's theta searched again (kbd_search_follow) with the others in place */
int kbd_research_theta(ctx *c, spec *model, int i, int mode);
/* every searched, not cross-fitted theta of entries [0, n) of s again, in turn (only
 * those of family fam; FAM_NONE: every one) */
int kbd_retune(ctx *c, spec *s, int n, int fam);
/* se of each searched theta of the final model (NaN: none), from its RSS curvature */
int kbd_final_theta_se(ctx *c, const spec *model, double sigma2, double infl, double *se);

/* select.c */
int kbd_select_causes(ctx *c, kb_diag_report *rep, spec *model);
/* After the final report: the undecided causes out of causes, the model's in
 * model_causes (SPEC §8, Honest answers) */
int kbd_split_answers(kb_diag_report *rep);
int kbd_rival_answers(ctx *c, kb_diag_report *rep, const spec *model);
int kbd_backfit(ctx *c, spec *model);
/* The families of effects (select.c says which): a candidate is significant at
 * alpha / KBD_FAMILIES whatever the number of candidates. */
#define KBD_FAMILIES (FAM_END - 1)

/* loro.c */
/* With one held-out test (--validate): each named cause of the final model measured on
 * every test of the pool left out in turn, the model fixed; one significant on fewer
 * than two thirds of them moved from causes to undecided (its why names the tests). */
int kbd_loro_check(ctx *c, kb_diag_report *rep, const spec *model);

/* setup.c */
int kbd_setup(ctx *c, kb_run *const *runs, size_t nruns, const kb_diag_options *opt);
int kbd_make_blocks(ctx *c, double tdec);
/* The second velocity estimate freed: once the causes are selected (its one use is
 * their stability test), 24 bytes a sample of every run; a build with c->alt = 1 after
 * it is an error. */
void kbd_drop_second_estimate(ctx *c);
void kbd_ctx_free(ctx *c);

/* sanity.c */
/* The runs' scale (against opt->stroke_m) and the final base coefficients of every
 * dial setting against the rig class, into rep->sanity (kb_sanity.h). */
int kbd_sanity_report(kb_run *const *runs, size_t nruns, const kb_diag_options *opt, kb_diag_report *rep);

/* where.c */
void kbd_where_wrong(ctx *c, int use_ext, kb_diag_where *w);

/* checks.c */
/* The check of every base coefficient (before and after) and cause parameter of the
 * final model `model` into rep (kb_diag_check), after everything else is reported:
 * it refits the model on pieces of the fit runs and leaves the fits changed. */
int kbd_checks(ctx *c, kb_diag_report *rep, const spec *model);

/* report.c */
int kbd_report_base(ctx *c, kb_diag_report *rep);
int kbd_report_final(ctx *c, kb_diag_report *rep, const spec *model);
int kbd_report_runs(ctx *c, kb_diag_report *rep);
/* The base's prediction on every run window into p_base (made here: it is needed only
 * for the report, and was 8 bytes a sample held through the selection), the base fitted
 * again as kbd_report_base had it; then model fitted and predicted again, as
 * kbd_report_final left it (e_new, p_ext, the groups' coefficients). */
int kbd_base_again(ctx *c, const spec *model);
/* The per-run series of the report, made last (they are the peak of memory otherwise):
 * the buffers of the selection freed (the current errors, the bootstrap blocks, the
 * cross-fitting scratch, the cached switches), the model fitted and predicted again as
 * kbd_report_final had it (the checks refit it on pieces), each run's series made. */
int kbd_report_series_end(ctx *c, kb_diag_report *rep, const spec *model);
/* run d's series over its selected samples (measured, p_base, p_ext) into R */
int kbd_run_series(const drun *d, kb_diag_run *R);
/* ...and freed (the pointers NULL after: made again by kbd_run_series) */
void kbd_run_series_free(kb_diag_run *R);
void kbd_report_where(ctx *c, kb_diag_report *rep);
int kbd_push_effect(kb_diag_effect **arr, size_t *n, size_t *cap, const kb_diag_effect *e);

#endif
