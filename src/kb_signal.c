/* kb_signal.c — Savitzky–Golay derivatives on uniform or non-uniform time (kb_signal.h).
 *
 * GSL has Gaussian and median filters but no Savitzky–Golay filter; a Gaussian
 * derivative filter biases peaks (it preserves only linear trends), which is exactly
 * where the cylinder switches. The local polynomial is a small least-squares problem
 * per window, solved with LAPACK: on the uniform grid once per window position
 * (interior and each end offset), and per sample only where the spacing is not uniform.
 */
#include "kb_signal.h"

#include <lapacke.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"

#define KB_SG_MAX_ORDER 8
/* Relative tolerance for calling a window's spacing uniform: 1e-6 of a sample
 * interval is far below any clock jitter that matters for a derivative. */
#define KB_SG_UNIFORM_TOL 1e-6

kb_sg_params kb_sg_default(void)
{
    kb_sg_params p = {KB_SG_ORDER_DEFAULT, KB_SG_HALF_WINDOW_DEFAULT};
    return p;
}

int kb_sg_check(const kb_sg_params *p)
{
    if (!p || p->order < 1 || p->order > KB_SG_MAX_ORDER)
        return kb_error(KB_EINVAL, "Savitzky-Golay order must be 1..%d", KB_SG_MAX_ORDER);
    if (p->half_window < 1 || p->half_window > 1000)
        return kb_error(KB_EINVAL, "Savitzky-Golay half window must be 1..1000 samples");
    if (2 * p->half_window + 1 <= p->order)
        return kb_error(KB_EINVAL, "Savitzky-Golay window (%d samples) must exceed the order %d",
                        2 * p->half_window + 1, p->order);
    return KB_OK;
}

/* Weights of the local polynomial: for offsets u[0..nw-1] (times relative to the
 * evaluation point, in units of the scale h), W[d*nw + j] (d = 0, 1, 2) is the weight
 * of sample j in the d-th derivative (times h^d) of the least-squares polynomial of
 * degree `order` at u = 0. pinv(V) comes from dgels with the identity as right-hand
 * side; work holds nw*(order+1) + nw*nw doubles. */
static int kb_sg_weights(int order, int nw, const double *u, double *W, double *work)
{
    int np = order + 1;
    double *V = work, *B = work + (size_t)nw * np;
    lapack_int info;

    for (int j = 0; j < nw; j++) {
        double pw = 1;
        for (int k = 0; k < np; k++) {
            V[(size_t)k * nw + j] = pw;
            pw *= u[j];
        }
    }
    memset(B, 0, sizeof(double) * (size_t)nw * nw);
    for (int j = 0; j < nw; j++)
        B[(size_t)j * nw + j] = 1;
    info = LAPACKE_dgels(LAPACK_COL_MAJOR, 'N', nw, np, nw, V, nw, B, nw);
    if (info != 0)
        return kb_error(KB_ENUMERIC, "Savitzky-Golay weights: dgels info %d (window degenerate)", (int)info);
    for (int d = 0; d < 3; d++)
        for (int j = 0; j < nw; j++)
            W[(size_t)d * nw + j] = d < np ? B[(size_t)j * nw + d] * (d == 2 ? 2.0 : 1.0) : 0.0;
    return KB_OK;
}

static int kb_signal_times_ok(size_t n, const double *t, double dt, const double *x)
{
    if (!x || n == 0)
        return kb_error(KB_EINVAL, "derivative: no samples");
    if (!t && !(dt > 0 && isfinite(dt)))
        return kb_error(KB_EINVAL, "derivative: sample interval must be positive");
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(x[i]))
            return kb_error(KB_ENUMERIC, "derivative: sample %zu is not finite", i);
        if (t && (!isfinite(t[i]) || (i > 0 && !(t[i] > t[i - 1]))))
            return kb_error(KB_ENUMERIC, "derivative: time is not finite and strictly increasing at sample %zu", i);
    }
    return KB_OK;
}

static int kb_cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* The nominal interval of a recording with gaps is the median spacing (the mean is
 * biased by the gaps, which would make every window look non-uniform). */
static int kb_signal_median_dt(size_t n, const double *t, double *dt)
{
    if (n < 2) {
        *dt = 1;
        return KB_OK;
    }
    double *d = malloc(sizeof(double) * (n - 1));
    if (!d)
        return kb_error(KB_ENOMEM, "derivative: no memory");
    for (size_t i = 0; i + 1 < n; i++)
        d[i] = t[i + 1] - t[i];
    qsort(d, n - 1, sizeof *d, kb_cmp_double);
    *dt = d[(n - 1) / 2];
    free(d);
    return KB_OK;
}

int kb_signal_sg(size_t n, const double *t, double dt, const double *x, const kb_sg_params *p,
                 double *xs, double *v, double *a)
{
    int rc, m, nw, order;
    double h, *Wall = NULL, *work = NULL, *u = NULL, *Wl = NULL;

    if ((rc = kb_sg_check(p)) != KB_OK)
        return rc;
    if ((rc = kb_signal_times_ok(n, t, dt, x)) != KB_OK)
        return rc;
    order = p->order;
    if (a && order < 2)
        return kb_error(KB_EINVAL, "Savitzky-Golay acceleration needs order >= 2 (have %d)", order);
    if (n < (size_t)order + 1)
        return kb_error(KB_EINVAL, "derivative: %zu samples are too few for a degree-%d polynomial", n, order);
    nw = 2 * p->half_window + 1;
    if ((size_t)nw > n)
        nw = (int)n;
    m = nw / 2; /* nw may be even after shrinking; then the window is [i-m, i-m+nw) */
    if (t && (rc = kb_signal_median_dt(n, t, &dt)) != KB_OK)
        return rc;
    h = dt * (nw > 1 ? (nw - 1) / 2.0 : 1.0);

    /* Uniform-grid weights for each position of the evaluation point in the window:
     * row `pos` (0..nw-1) is the evaluation at window sample pos. */
    Wall = malloc(sizeof(double) * 3 * (size_t)nw * nw);
    work = malloc(sizeof(double) * ((size_t)nw * (order + 1) + (size_t)nw * nw));
    u = malloc(sizeof(double) * nw);
    Wl = malloc(sizeof(double) * 3 * (size_t)nw);
    if (!Wall || !work || !u || !Wl) {
        rc = kb_error(KB_ENOMEM, "derivative: no memory for %d-sample windows", nw);
        goto out;
    }
    for (int pos = 0; pos < nw; pos++) {
        for (int j = 0; j < nw; j++)
            u[j] = (j - pos) * dt / h;
        if ((rc = kb_sg_weights(order, nw, u, Wall + (size_t)pos * 3 * nw, work)) != KB_OK)
            goto out;
    }

    for (size_t i = 0; i < n; i++) {
        size_t lo;
        int pos, uniform = 1;
        const double *W;

        if (i < (size_t)m)
            lo = 0;
        else if (i + (size_t)(nw - m) > n)
            lo = n - (size_t)nw;
        else
            lo = i - (size_t)m;
        pos = (int)(i - lo);
        if (t) {
            for (int j = 0; j < nw; j++)
                if (fabs(t[lo + j] - t[i] - (j - pos) * dt) > KB_SG_UNIFORM_TOL * dt) {
                    uniform = 0;
                    break;
                }
        }
        if (uniform) {
            W = Wall + (size_t)pos * 3 * nw;
        } else {
            for (int j = 0; j < nw; j++)
                u[j] = (t[lo + j] - t[i]) / h;
            if ((rc = kb_sg_weights(order, nw, u, Wl, work)) != KB_OK) {
                kb_error_prefix(rc, "sample %zu: ", i);
                goto out;
            }
            W = Wl;
        }
        double s0 = 0, s1 = 0, s2 = 0;
        for (int j = 0; j < nw; j++) {
            double xj = x[lo + j];
            s0 += W[j] * xj;
            s1 += W[nw + j] * xj;
            s2 += W[2 * nw + j] * xj;
        }
        if (xs)
            xs[i] = s0;
        if (v)
            v[i] = s1 / h;
        if (a)
            a[i] = s2 / (h * h);
    }
    rc = KB_OK;
out:
    free(Wall);
    free(work);
    free(u);
    free(Wl);
    return rc;
}

/* Three-point formulas on possibly non-uniform spacing (exact for parabolas). */
int kb_signal_central(size_t n, const double *t, double dt, const double *x, double *v, double *a)
{
    int rc;
    if ((rc = kb_signal_times_ok(n, t, dt, x)) != KB_OK)
        return rc;
    if (n < 3)
        return kb_error(KB_EINVAL, "central differences need at least 3 samples (have %zu)", n);
    for (size_t i = 0; i < n; i++) {
        size_t c = i == 0 ? 1 : (i == n - 1 ? n - 2 : i);
        double t0 = t ? t[c - 1] : (double)(c - 1) * dt, t1 = t ? t[c] : (double)c * dt,
               t2 = t ? t[c + 1] : (double)(c + 1) * dt, ti = t ? t[i] : (double)i * dt;
        double h0 = t1 - t0, h1 = t2 - t1;
        double d0 = (x[c] - x[c - 1]) / h0, d1 = (x[c + 1] - x[c]) / h1;
        double acc = 2 * (d1 - d0) / (h0 + h1);
        /* Derivative of the interpolating parabola through the three points at ti. */
        if (v)
            v[i] = (d0 * h1 + d1 * h0) / (h0 + h1) + acc * (ti - t1);
        if (a)
            a[i] = acc;
    }
    return KB_OK;
}
