/* kb_trend.h — the base model tracked through a long record: fitted on every block of
 * N gait cycles in one streaming pass, and a sequential change detector on each
 * coefficient's block series (kneebench-trend(1)).
 *
 * Block fits. The record is read in chunks (HDF5 hyperslabs of `chunk` samples), so
 * memory does not grow with its length. Per chunk, as identify does for a whole run
 * (kb_identify.h): Savitzky–Golay position and velocity (kb_signal.h; the chunks
 * overlap by the filter's half window so every sample gets the window it would get in
 * one piece), the latch carried from sample to sample over the whole run (kb_model.h:
 * L = 0 at the run's start only), the phase weights and the design rows
 * (kb_model_design's columns W_p·{v, x, 1}) of the samples inside a gait cycle and not
 * interlock-flagged. A block's rows are never kept: each goes into the block's normal
 * equations [A y]ᵀ[A y] (only the phases present in it), and a block is solved when its
 * last cycle ends (LAPACK: Cholesky of the column-equilibrated augmented matrix, so
 * the residual sum of squares comes out of the factor, not from a difference of large
 * sums; the inverse for the standard errors). Normal equations square the condition
 * number; the equilibrated 4-phase design of a block of cycles has a condition below
 * 1e5, so the coefficients keep ~6 significant digits more than their standard errors
 * need, and a block whose equilibrated Gram matrix has a reciprocal condition below
 * 1e-14 is reported rank deficient (coefficients NaN) rather than solved.
 *
 * Cycles. A block is cycles [b·N, b·N + N − 1] of the run's `cycle` dataset (heel
 * strike to heel strike as the plan marks it, SPEC §5; −1 in the holds: left out of
 * the fits, kept for the filter and the latch). A run that is not gait cycles
 * (attribute cycles <= 1, e.g. imported data) is cut from its first sample into periods
 * of its cycle_period_s attribute.
 *
 * Several files (a rotated recording) are read one after the other as one run: the
 * filter's window, the latch and the block in progress carry over, so the blocks are
 * those of the one record (tests/trend_step.sh).
 */
#ifndef KB_TREND_H
#define KB_TREND_H

#include <stddef.h>

#include "kb_file.h"
#include "kb_model.h"
#include "kb_signal.h"

#ifdef __cplusplus
extern "C" {
#endif

#define KB_TREND_MAX_COEF (KB_COEF_PER_PHASE * KB_MODEL_MAX_PHASES)

typedef struct kb_trend_opts {
    kb_model_kind kind;  /* default KB_MODEL_4PHASE */
    int every;           /* cycles per block (default 10) */
    kb_switch_params sw; /* default kb_switch_default() */
    kb_sg_params sg;     /* default kb_sg_default() */
    size_t chunk;        /* samples per read (default 65536) */
    /* the detector: family-wise false alarms per 1e6 cycles on a stationary record
     * (default 1), split evenly over the model's coefficients; k the CUSUM's
     * reference value in standard deviations (default 1: tuned to shifts of 2). */
    double false_alarms;
    double cusum_k;
    /* the cycle block 0 starts at (default 0): block b holds cycles
     * origin + b·every ... origin + b·every + every − 1, the cycles before origin
     * block −1 (kneebench compare --end: the last N cycles as one block) */
    long origin;
} kb_trend_opts;

kb_trend_opts kb_trend_default(void);
int kb_trend_check(const kb_trend_opts *o);

/* One block's fit. coef/se per phase [c, k, f] (N·s/m, N/m, N), NaN when rank
 * deficient (ok 0). */
typedef struct kb_trend_block {
    long index;                /* block number b: cycles b·every ... */
    long first_cycle, last_cycle; /* cycles present in the block */
    double t0_s;               /* time of its first fitted sample */
    size_t n;                  /* samples fitted */
    int ok;
    double coef[KB_TREND_MAX_COEF], se[KB_TREND_MAX_COEF];
    double rmse_N;             /* sqrt(RSS / n) */
    double rcond;              /* reciprocal condition of the equilibrated Gram matrix */
} kb_trend_block;

/* What was read. */
typedef struct kb_trend_info {
    kb_run_info run;      /* attributes of the run (first file) */
    size_t samples;       /* samples read over all files */
    long blocks;          /* blocks reported */
    int by_period;        /* cycles cut from cycle_period_s (not gait cycles) */
} kb_trend_info;

/* Called once per block, in order; a non-zero return stops the pass and is returned. */
typedef int (*kb_trend_block_fn)(const kb_trend_block *b, void *data);

/* Fit the blocks of run `run` (NULL: the file's only run; KB_EINVAL naming the runs
 * when there are several) over files paths[0..npaths-1], in one pass. Errors name the
 * file, run and dataset (missing, not 1-D, mistyped, unequal lengths, non-finite,
 * time not increasing). */
int kb_trend_fit(const char *const *paths, size_t npaths, const char *run, const kb_trend_opts *o,
                 kb_trend_block_fn fn, void *data, kb_trend_info *info);

/* The same fits fed sample by sample (a recording in progress: kneebenchd's live
 * tracking): the blocks handed to fn are those kb_trend_fit gives on the file these
 * samples are stored in (the filter's grid decision aside: equal when both see the
 * times on the run's grid, as a lockstep or frame-clocked run's are). run: rate_hz,
 * cycles, cycle_period_s, id. A block is handed over once a sample of a later block
 * has its whole filter window (half a window plus up to 256 samples after it ends);
 * the last at kb_trend_stream_end. */
typedef struct kb_trend_stream kb_trend_stream;

int kb_trend_stream_new(const kb_trend_opts *o, const kb_run_info *run, kb_trend_block_fn fn, void *data,
                        kb_trend_stream **out);
void kb_trend_stream_free(kb_trend_stream *s);
/* n samples in record order (flg may be NULL: none flagged). Non-finite values are
 * refused (KB_EFORMAT), as kb_trend_fit refuses them in a file. */
int kb_trend_stream_push(kb_trend_stream *s, const double *t, const double *x, const double *F, const int32_t *cyc,
                         const uint16_t *flg, size_t n);
/* The record ended: its last samples and block; what was read into *info (may be NULL). */
int kb_trend_stream_end(kb_trend_stream *s, kb_trend_info *info);

/* ---- the change detector ----
 *
 * Per coefficient, a self-starting two-sided CUSUM (Page 1954; self-starting as in
 * Hawkins 1987) on the block estimates standardized with their standard errors:
 * z_i = (b_i − m) / sqrt(κ² s_i² + V), m the weighted mean (weights 1/s²) of the
 * blocks since the last change, V its variance, κ² ≥ 1 the scatter of the blocks about
 * their segment means beyond what their standard errors say (pooled χ²/dof, once 10
 * degrees of freedom are in; 1 before). S⁺ = max(0, S⁺ + z − k),
 * S⁻ = max(0, S⁻ − z − k); an alarm when either exceeds h. The change point: the
 * block after the one where that sum was last 0 (the CUSUM's own estimate), moved later
 * to where one step fits the segment's blocks best (least χ², the step's maximum-
 * likelihood place; noise can lift the sum off 0 blocks ahead of a step); the detector
 * restarts there, the blocks since taken as the new segment. Why this and not Page–Hinkley or Bayesian online change-point detection:
 * each block comes with its own standard error, the CUSUM is optimal for a step of the
 * size k is tuned to (Lorden/Moustakides), needs O(1) state per coefficient, and its
 * false-alarm rate has a closed-form approximation (Siegmund) to set h by, which the
 * Monte Carlo of kb_trend_false_alarm_mc then measures; BOCPD needs a hazard prior and
 * a run-length posterior, and its false alarms have no such handle.
 *
 * h: the average run length to a false alarm of each coefficient's two-sided CUSUM is
 * set to ncoef·1e6 / (every·false_alarms) blocks, so that the rates of the ncoef
 * series sum (a union bound over the correlated coefficients: conservative) to
 * false_alarms per 1e6 cycles. Siegmund's approximation of a one-sided CUSUM of
 * N(0, 1) steps, ARL = (exp(2kb) − 2kb − 1) / (2k²), b = h + 1.166, two sides at half
 * the rate each.
 *
 * Steps or drift. At the end the changes of one coefficient in the same direction one
 * after the other (a drift trips the restarted CUSUM again and again) are compared as
 * steps (a mean per segment) against a hinge (flat, then a straight line from the
 * first change point on) by BIC on the χ² (in κ² units), the knee moved back from the
 * CUSUM's change point (a slow drift leaves the CUSUM's 0 several blocks late) to
 * where the hinge's χ² is least, over the 64 blocks before the first alarm: the hinge
 * wins → one change of kind drift, from its knee, with its slope per cycle and
 * standard error (the knee taken as known: the slope's standard error leaves out the
 * knee's uncertainty); else each is a step with the means of the segments either
 * side (standard errors from the blocks' weights, times κ). A step inside a block
 * shows as two alarms, into the block it straddles and out of it, that one block
 * between: one step, its cycle from the share of the new level in that block. */
typedef enum kb_trend_kind { KB_TREND_STEP = 1, KB_TREND_DRIFT = 2 } kb_trend_kind;

typedef struct kb_trend_change {
    int series;          /* coefficient index 3·phase + KB_COEF_* */
    kb_trend_kind kind;
    long block;          /* first block after the change point */
    long cycle;          /* its first cycle: the estimated change point */
    long detected_cycle; /* last cycle of the block at which the detector fired */
    double before, se_before; /* mean before (a drift: the level before it starts) */
    double after, se_after;   /* mean after (a drift: the level at its last block) */
    double slope, se_slope;   /* drift: per cycle; step: 0 */
    long end_cycle;      /* drift: last cycle of the span it was fitted over */
} kb_trend_change;

typedef struct kb_trend_detector kb_trend_detector;

/* nseries coefficients; every: cycles per block (for the rate and the cycles). */
int kb_trend_detector_new(int nseries, int every, double false_alarms, double k, kb_trend_detector **out);
void kb_trend_detector_free(kb_trend_detector *d);
double kb_trend_detector_h(const kb_trend_detector *d);
/* Feed one block (ok 0: skipped). Returns the number of alarms raised so far. */
long kb_trend_detector_push(kb_trend_detector *d, const kb_trend_block *b);
/* Feed one series value alone (Monte Carlo, tests): block index, first cycle, estimate
 * and standard error of series s. */
void kb_trend_detector_push1(kb_trend_detector *d, int s, long block, long first_cycle, long last_cycle,
                             double est, double se);
long kb_trend_detector_alarms(const kb_trend_detector *d);
/* What series s's next block is tested against (call before pushing it): *m the
 * weighted mean of its segment since the last change, *V the variance of m, *k2 its
 * κ²; a block of standard error se is in control while |b − m| <= z·sqrt(κ²(se² + V))
 * (kneebench-report(1) draws z = 2, the shift k = 1 tunes the CUSUM to). Returns 1
 * when the series is tested (past its warm-up), 0 while warming up or before its
 * first block (m NaN then). */
int kb_trend_detector_level(const kb_trend_detector *d, int s, double *m, double *V, double *k2);
/* Classify and report the changes (kind, sizes; see above), ordered by series then
 * block; *out (free()) may be NULL when n is 0. */
int kb_trend_detector_finish(kb_trend_detector *d, kb_trend_change **out, size_t *n);

/* h for a per-series two-sided average run length (blocks) and k (Siegmund). */
double kb_trend_cusum_h(double arl_blocks, double k);

/* Monte Carlo of the detector on stationary series: `reps` series of the standard
 * errors se[0..nblocks-1] (the measured ones, cycled when longer), N(0, se²) draws from
 * GSL's MT19937 seeded with `seed`, nseries coefficients at once (independent); the
 * false alarms per 1e6 cycles found, and the cycles simulated. */
int kb_trend_false_alarm_mc(const double *se, size_t nse, size_t nblocks, int nseries, int every,
                            double false_alarms, double k, unsigned long seed, size_t reps, double *rate,
                            double *cycles);

#ifdef __cplusplus
}
#endif
#endif
