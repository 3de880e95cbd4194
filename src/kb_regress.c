/* kb_regress.c — linear least squares by the SVD (LAPACK dgesdd), with rank, condition
 * and standard errors; accuracy metrics of thesis Eq. 4.17–4.22 (SPEC §4).
 *
 * Why an SVD we compute ourselves rather than dgelsd: dgelsd returns the solution and
 * the singular values but not V, and the standard errors need V
 * (se_j = sigma sqrt(sum_k V_jk² / s_k²) over the retained singular values), and the
 * rank-deficiency report needs the null-space directions to name the columns.
 */
#include "kb_regress.h"

#include <dlfcn.h>
#include <lapacke.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"

#define KB_LSQ_RCOND_DEFAULT 1e-10
#define KB_LSQ_NULL_TOL 1e-6

struct kb_lsq {
    size_t max_rows, max_cols;
    double *a;      /* column-major copy of the equilibrated A, max_rows x max_cols */
    double *u;      /* left singular vectors, max_rows x min */
    double *vt;     /* right singular vectors (transposed), min x max_cols */
    double *s;      /* singular values */
    double *scale;  /* column 2-norms */
    double *tmp;    /* U^T y, then scratch */
    double *work;
    size_t lwork;
    lapack_int *iwork;
    unsigned char *deficient;
    const char *const *names;
    int solved;
};

static lapack_int kb_lsq_query(size_t m, size_t n)
{
    double q = 0;
    lapack_int mn = (lapack_int)(m < n ? m : n);
    lapack_int info = LAPACKE_dgesdd_work(LAPACK_COL_MAJOR, 'S', (lapack_int)m, (lapack_int)n, NULL,
                                          (lapack_int)m, NULL, NULL, (lapack_int)m, NULL, mn > 0 ? mn : 1,
                                          &q, -1, NULL);
    if (info != 0)
        return -1;
    return (lapack_int)q + 1;
}

/* Our least-squares problems are small (at most tens of thousands of rows by a few
 * dozen columns) and many. Debian's default LAPACK/BLAS is OpenBLAS with pthreads,
 * whose worker threads spin-wait between calls: on a shared 2-core machine that made
 * kneebench-diagnose spend 62.8 s wall, 13.9 s of it in the kernel, instead of 12.9 s
 * single-threaded (make bench, docs/BENCHMARKS.md). So unless the user chose a thread
 * count (OPENBLAS_NUM_THREADS, OMP_NUM_THREADS), OpenBLAS gets one thread, for the whole
 * process (kb_diagnose and kb_signal call LAPACKE directly too): a constructor, run at
 * start-up in every program that links this module. Looked up at run time: other BLAS
 * implementations (reference, ATLAS, BLIS) have no such call. */
__attribute__((constructor)) static void kb_blas_one_thread(void)
{
    if (getenv("OPENBLAS_NUM_THREADS") || getenv("OMP_NUM_THREADS"))
        return;
    void (*set)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "openblas_set_num_threads");
    if (set)
        set(1);
}

kb_lsq *kb_lsq_new(size_t max_rows, size_t max_cols)
{
    kb_lsq *w;
    size_t mn;
    lapack_int lw;

    if (max_rows == 0 || max_cols == 0 || max_rows > (size_t)INT32_MAX / max_cols)
        return NULL;
    w = calloc(1, sizeof *w);
    if (!w)
        return NULL;
    mn = max_rows < max_cols ? max_rows : max_cols;
    w->max_rows = max_rows;
    w->max_cols = max_cols;
    lw = kb_lsq_query(max_rows, max_cols);
    w->lwork = lw > 0 ? (size_t)lw : 1;
    w->a = malloc(sizeof(double) * max_rows * max_cols);
    w->u = malloc(sizeof(double) * max_rows * mn);
    w->vt = malloc(sizeof(double) * mn * max_cols);
    w->s = malloc(sizeof(double) * mn);
    w->scale = malloc(sizeof(double) * max_cols);
    w->tmp = malloc(sizeof(double) * (max_rows > max_cols ? max_rows : max_cols));
    w->work = malloc(sizeof(double) * w->lwork);
    w->iwork = malloc(sizeof(lapack_int) * 8 * mn);
    w->deficient = calloc(max_cols, 1);
    if (lw <= 0 || !w->a || !w->u || !w->vt || !w->s || !w->scale || !w->tmp || !w->work || !w->iwork ||
        !w->deficient) {
        kb_lsq_free(w);
        return NULL;
    }
    return w;
}

void kb_lsq_free(kb_lsq *w)
{
    if (!w)
        return;
    free(w->a);
    free(w->u);
    free(w->vt);
    free(w->s);
    free(w->scale);
    free(w->tmp);
    free(w->work);
    free(w->iwork);
    free(w->deficient);
    free(w);
}

void kb_lsq_set_names(kb_lsq *w, const char *const *names)
{
    if (w)
        w->names = names;
}

const unsigned char *kb_lsq_deficient(const kb_lsq *w)
{
    return w && w->solved ? w->deficient : NULL;
}

const double *kb_lsq_singular_values(const kb_lsq *w)
{
    return w && w->solved ? w->s : NULL;
}

/* Appends a column's name to buf (for the rank-deficiency message). */
static void kb_lsq_name(const kb_lsq *w, size_t j, char *buf, size_t len)
{
    size_t used = strlen(buf);
    if (used + 1 >= len)
        return;
    if (w->names && w->names[j])
        snprintf(buf + used, len - used, "%s%s", used ? ", " : "", w->names[j]);
    else
        snprintf(buf + used, len - used, "%scolumn %zu", used ? ", " : "", j);
}

/* Copies A into the workspace column-major with each column divided by its norm (the
 * equilibration D, kept in w->scale; an all-zero column keeps scale 1), refusing a
 * non-finite entry of A or y: LAPACK would otherwise return garbage without an error. */
static int lsq_load(kb_lsq *w, size_t n, size_t p, const double *A, const double *y)
{
    size_t i, j;

    for (j = 0; j < p; j++) {
        double ss = 0;
        for (i = 0; i < n; i++) {
            double v = A[i * p + j];
            if (!isfinite(v))
                return kb_error(KB_ENUMERIC, "least squares: row %zu of column %zu is not finite", i, j);
            ss += v * v;
        }
        w->scale[j] = ss > 0 ? sqrt(ss) : 1.0;
        for (i = 0; i < n; i++)
            w->a[j * n + i] = A[i * p + j] / w->scale[j];
    }
    for (i = 0; i < n; i++)
        if (!isfinite(y[i]))
            return kb_error(KB_ENUMERIC, "least squares: observation %zu is not finite", i);
    return KB_OK;
}

/* The thin SVD of the loaded matrix into w->u, w->s, w->vt; sets w->solved on success. */
static int lsq_svd(kb_lsq *w, size_t n, size_t p)
{
    size_t mn = n < p ? n : p;
    lapack_int lw, rc;

    /* The workspace need of dgesdd is not monotone in every path, so ask again and grow
     * in the (rare) case the first allocation is short. */
    lw = kb_lsq_query(n, p);
    if (lw <= 0)
        return kb_error(KB_ENUMERIC, "least squares: dgesdd workspace query failed");
    if ((size_t)lw > w->lwork) {
        double *nw = realloc(w->work, sizeof(double) * (size_t)lw);
        if (!nw)
            return kb_error(KB_ENOMEM, "least squares: no memory for the SVD workspace");
        w->work = nw;
        w->lwork = (size_t)lw;
    }
    rc = LAPACKE_dgesdd_work(LAPACK_COL_MAJOR, 'S', (lapack_int)n, (lapack_int)p, w->a, (lapack_int)n, w->s,
                             w->u, (lapack_int)n, w->vt, (lapack_int)mn, w->work, (lapack_int)w->lwork,
                             w->iwork);
    if (rc != 0)
        return kb_error(KB_ENUMERIC, "least squares: the SVD did not converge (dgesdd info %d)", (int)rc);
    w->solved = 1;
    return KB_OK;
}

/* The minimum-norm coefficients over the first RANK singular directions, and the
 * residual sum of squares they leave (against the original, unscaled A). */
static double lsq_coefficients(kb_lsq *w, size_t n, size_t p, int rank, const double *A, const double *y, double *coef)
{
    size_t mn = n < p ? n : p, i, j, k;
    double rss = 0;

    /* tmp = U^T y for the retained directions, then coef = D^-1 V S^-1 tmp. */
    for (k = 0; k < (size_t)rank; k++) {
        double d = 0;
        for (i = 0; i < n; i++)
            d += w->u[k * n + i] * y[i];
        w->tmp[k] = d / w->s[k];
    }
    for (j = 0; j < p; j++) {
        double c = 0;
        for (k = 0; k < (size_t)rank; k++)
            c += w->vt[j * mn + k] * w->tmp[k];
        coef[j] = c / w->scale[j];
    }
    for (i = 0; i < n; i++) {
        double f = 0;
        for (j = 0; j < p; j++)
            f += A[i * p + j] * coef[j];
        rss += (y[i] - f) * (y[i] - f);
    }
    return rss;
}

/* Marks in w->deficient the columns that take part in a dependence and gives the
 * standard errors (NaN for those) into se when se is not NULL. */
static void lsq_deficient(kb_lsq *w, size_t n, size_t p, int rank, double sigma, double *se)
{
    size_t mn = n < p ? n : p, j, k;

    /* A column takes part in a dependence when it has weight in the null space: the
     * rows of V beyond the rank (and every direction when n < p). Its squared weight
     * there is 1 - sum over retained k of V_jk² since each row of a full V has unit
     * norm; for n < p the thin V lacks the other rows, which the same formula covers. */
    memset(w->deficient, 0, p);
    for (j = 0; j < p; j++) {
        double kept = 0, var = 0;
        for (k = 0; k < (size_t)rank; k++) {
            double v = w->vt[j * mn + k];
            kept += v * v;
            var += v * v / (w->s[k] * w->s[k]);
        }
        if (1.0 - kept > KB_LSQ_NULL_TOL)
            w->deficient[j] = 1;
        if (se)
            se[j] = w->deficient[j] ? NAN : sigma * sqrt(var) / w->scale[j];
    }
}

/* The KB_ERANK error naming the deficient columns marked by lsq_deficient. */
static int lsq_rank_error(const kb_lsq *w, size_t n, size_t p, int rank)
{
    char cols[768] = "";
    size_t j;

    for (j = 0; j < p; j++)
        if (w->deficient[j])
            kb_lsq_name(w, j, cols, sizeof cols);
    return kb_error(KB_ERANK,
                    "least squares is rank deficient: rank %d of %zu columns (%zu samples); "
                    "linearly dependent or unexcited: %s",
                    rank, p, n, cols[0] ? cols : "(not attributable to single columns)");
}

/* Least squares by the thin SVD of the column-equilibrated matrix A D^-1 = U S V^T:
 * coef = D^-1 V S+ U^T y over the singular values above rcond * s_max (the
 * minimum-norm solution), se_j = sigma sqrt(sum_k V_jk² / s_k²) / d_j. */
int kb_lsq_solve(kb_lsq *w, size_t n, size_t p, const double *A, const double *y, double rcond, double *coef,
                 double *se, kb_lsq_info *info)
{
    size_t mn, k;
    int rank = 0, rc;
    double smax, rss, sigma;

    if (!w || !A || !y || !coef || n == 0 || p == 0)
        return kb_error(KB_EINVAL, "least squares: empty problem or missing arrays");
    if (n > w->max_rows || p > w->max_cols)
        return kb_error(KB_EINVAL, "least squares: %zu x %zu exceeds the workspace (%zu x %zu)", n, p, w->max_rows,
                        w->max_cols);
    if (rcond <= 0)
        rcond = KB_LSQ_RCOND_DEFAULT;
    w->solved = 0;
    mn = n < p ? n : p;

    if ((rc = lsq_load(w, n, p, A, y)) != KB_OK || (rc = lsq_svd(w, n, p)) != KB_OK)
        return rc;
    smax = w->s[0];
    for (k = 0; k < mn; k++)
        if (w->s[k] > rcond * smax && w->s[k] > 0)
            rank++;
    rss = lsq_coefficients(w, n, p, rank, A, y, coef);
    sigma = n > (size_t)rank ? sqrt(rss / (double)(n - (size_t)rank)) : NAN;
    lsq_deficient(w, n, p, rank, sigma, se);

    if (info) {
        info->rank = rank;
        info->cond = (mn < p || w->s[mn - 1] == 0) ? INFINITY : smax / w->s[mn - 1];
        info->rss = rss;
        info->sigma = sigma;
        info->n = n;
        info->p = p;
    }
    if ((size_t)rank < p)
        return lsq_rank_error(w, n, p, rank);
    return KB_OK;
}

/* ME = max|e| (Eq. 4.17), RMSE = sqrt(sum e² / n) (Eq. 4.18 corrected),
 * R² = 100 (1 - SS_res / SS_tot) (Eq. 4.19–4.22) over the selected samples.
 * R² is NaN when the measured force is constant (SS_tot = 0). */
int kb_metrics_compute(size_t n, const double *measured, const double *predicted,
                       const unsigned char *mask, kb_metrics *out)
{
    size_t i, cnt = 0;
    double me = 0, ssr = 0, mean = 0, sst = 0;

    if (!measured || !predicted || !out)
        return kb_error(KB_EINVAL, "metrics: missing arrays");
    for (i = 0; i < n; i++) {
        if (mask && !mask[i])
            continue;
        double e = measured[i] - predicted[i];
        if (!isfinite(e))
            return kb_error(KB_ENUMERIC, "metrics: sample %zu is not finite", i);
        if (fabs(e) > me)
            me = fabs(e);
        ssr += e * e;
        mean += measured[i];
        cnt++;
    }
    if (cnt == 0)
        return kb_error(KB_EINVAL, "metrics: no sample selected");
    mean /= (double)cnt;
    for (i = 0; i < n; i++) {
        if (mask && !mask[i])
            continue;
        sst += (measured[i] - mean) * (measured[i] - mean);
    }
    out->me = me;
    out->rmse = sqrt(ssr / (double)cnt);
    out->r2_pct = sst > 0 ? 100.0 * (1.0 - ssr / sst) : NAN;
    out->n = cnt;
    return KB_OK;
}
