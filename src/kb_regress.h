/* kb_regress.h — linear least squares through LAPACK, with rank, condition and
 * standard errors; and the thesis's accuracy metrics ME, RMSE, R² (SPEC §4,
 * thesis Eq. 4.17–4.22 with the Eq. 4.18 erratum). */
#ifndef KB_REGRESS_H
#define KB_REGRESS_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Workspace, allocated once for problems up to max_rows x max_cols (GSL style). */
typedef struct kb_lsq kb_lsq;
kb_lsq *kb_lsq_new(size_t max_rows, size_t max_cols);
void kb_lsq_free(kb_lsq *w);

/* The columns are equilibrated (each scaled to unit 2-norm) before the SVD, so rank
 * and condition do not depend on the units of the columns (m against m/s against 1);
 * coef and se are returned in the original units. An all-zero column has no scale
 * and always counts as rank deficient. */
typedef struct kb_lsq_info {
    int rank;      /* numerical rank (singular values above rcond * s_max) */
    double cond;   /* s_max / s_min over all singular values of the equilibrated
                    * matrix (inf when s_min = 0) */
    double rss;    /* residual sum of squares */
    double sigma;  /* residual standard deviation sqrt(rss / (n - rank)) */
    size_t n, p;
} kb_lsq_info;

/* Minimise |A coef - y|² for A n x p row-major (not modified). coef[p] receives the
 * minimum-norm solution, se[p] (may be NULL) the standard errors (NaN for directions
 * outside the numerical rank). rcond <= 0 selects the default (1e-10).
 * Returns KB_OK, or KB_ERANK when rank < p (coef still the minimum-norm solution;
 * kb_strerror says which columns are involved), KB_EINVAL/KB_ENUMERIC otherwise. */
int kb_lsq_solve(kb_lsq *w, size_t n, size_t p, const double *A, const double *y, double rcond,
                 double *coef, double *se, kb_lsq_info *info);

/* Optional column names (p strings, kept by pointer until the next call) used in the
 * rank-deficiency message; NULL: columns are named by 0-based index. */
void kb_lsq_set_names(kb_lsq *w, const char *const *names);

/* After a KB_ERANK solve: deficient[j] (j < p) is 1 for each column with a component
 * of more than 1e-6 (in squared norm) in the numerical null space, i.e. a column that
 * takes part in a linear dependence; NULL before any solve. */
const unsigned char *kb_lsq_deficient(const kb_lsq *w);

/* The singular values of the equilibrated matrix from the last solve, largest first
 * (min(n, p) of them). */
const double *kb_lsq_singular_values(const kb_lsq *w);

typedef struct kb_metrics {
    double me;     /* max |e| [N] */
    double rmse;   /* sqrt(sum e² / n) [N] */
    double r2_pct; /* 100 (1 - SS_res / SS_tot) [%] */
    size_t n;
} kb_metrics;

/* Metrics of predicted against measured over the samples where mask is non-zero
 * (mask NULL: all samples). KB_EINVAL when no sample is selected. */
int kb_metrics_compute(size_t n, const double *measured, const double *predicted,
                       const unsigned char *mask, kb_metrics *out);

#ifdef __cplusplus
}
#endif
#endif
