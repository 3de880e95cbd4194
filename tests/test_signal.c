/* Velocity and acceleration estimation (kb_signal.h) against analytic signals:
 * polynomials (exact up to the order, at the ends and across non-uniform spacing),
 * sinusoids over the gait and servo band (gain error as documented in kb_signal.h),
 * white position noise (velocity noise equal to the filter's noise gain), a gap in
 * the recording, and central differences with their known O(h²) error. */
#include <gsl/gsl_randist.h>
#include <gsl/gsl_rng.h>
#include <math.h>
#include <stdlib.h>

#include "kb_error.h"
#include "kb_signal.h"
#include "kb_test.h"

#define FS 361.4
#define N 3000

static double t[N], x[N], xs[N], v[N], a[N];

static void test_polynomial(void)
{
    /* A quartic is reproduced exactly by the default degree-8 fit: everything left is
     * rounding, ~1e-16 of x (1e-2 m) amplified by 1/h ~ 1e2 and 1/h² ~ 1e4. */
    kb_sg_params p = kb_sg_default();
    double worst_x = 0, worst_v = 0, worst_a = 0;
    for (int pass = 0; pass < 2; pass++) {
        for (int i = 0; i < N; i++) {
            /* pass 1: jittered, non-uniform times (every window solved on its own) */
            t[i] = i / FS + (pass ? 0.3 / FS * sin(1.7 * i) : 0);
            double s = t[i] - 4;
            x[i] = 0.01 + 0.002 * s - 0.003 * s * s + 4e-4 * s * s * s - 5e-5 * s * s * s * s;
        }
        int rc = kb_signal_sg(N, pass ? t : NULL, 1 / FS, x, &p, xs, v, a);
        KB_CHECK(rc == KB_OK, "sg on polynomial: %s", kb_strerror(rc));
        for (int i = 0; i < N; i++) {
            double s = t[i] - 4;
            double ve = 0.002 - 0.006 * s + 12e-4 * s * s - 20e-5 * s * s * s;
            double ae = -0.006 + 24e-4 * s - 60e-5 * s * s;
            worst_x = fmax(worst_x, fabs(xs[i] - x[i]));
            worst_v = fmax(worst_v, fabs(v[i] - ve));
            worst_a = fmax(worst_a, fabs(a[i] - ae));
        }
    }
    KB_CHECK_CLOSE(worst_x, 0, 1e-12, "quartic position reproduced [m]");
    KB_CHECK_CLOSE(worst_v, 0, 1e-9, "quartic velocity exact, ends included [m/s]");
    KB_CHECK_CLOSE(worst_a, 0, 1e-6, "quartic acceleration exact, ends included [m/s²]");
}

/* Worst relative error of the velocity amplitude in the interior (away from the ends,
 * where the one-sided windows differ) for a sinusoid of frequency f. */
static double sine_gain_error(const kb_sg_params *p, double f, double *acc_err)
{
    double w = 2 * M_PI * f, A = 0.01, worst = 0, worsta = 0;
    for (int i = 0; i < N; i++)
        x[i] = A * sin(w * i / FS + 0.3);
    kb_signal_sg(N, NULL, 1 / FS, x, p, NULL, v, a);
    for (int i = 50; i < N - 50; i++) {
        double tt = i / FS;
        worst = fmax(worst, fabs(v[i] - A * w * cos(w * tt + 0.3)) / (A * w));
        worsta = fmax(worsta, fabs(a[i] + A * w * w * sin(w * tt + 0.3)) / (A * w * w));
    }
    if (acc_err)
        *acc_err = worsta;
    return worst;
}

static void test_sinusoids(void)
{
    kb_sg_params p = kb_sg_default();
    double ea;
    /* Documented in kb_signal.h: 1e-8 at 5 Hz, 4e-7 at 10 Hz, 1e-4 at 20 Hz, 0.2 % at
     * 30 Hz (the bounds are those figures rounded up by < 2x). */
    double e1 = sine_gain_error(&p, 1, &ea);
    KB_CHECK(e1 < 1e-10, "1 Hz velocity error %.2e", e1);
    KB_CHECK(ea < 1e-6, "1 Hz acceleration error %.2e", ea);
    double e5 = sine_gain_error(&p, 5, &ea);
    KB_CHECK(e5 < 1e-8, "5 Hz velocity error %.2e", e5);
    KB_CHECK(ea < 1e-4, "5 Hz acceleration error %.2e", ea);
    double e10 = sine_gain_error(&p, 10, NULL);
    KB_CHECK(e10 < 5e-7, "10 Hz velocity error %.2e", e10);
    double e20 = sine_gain_error(&p, 20, NULL);
    KB_CHECK(e20 < 1.2e-4, "20 Hz velocity error %.2e", e20);
    double e30 = sine_gain_error(&p, 30, NULL);
    KB_CHECK(e30 < 2.5e-3, "30 Hz velocity error %.2e", e30);
    printf("sg(8,7) velocity gain error: 1 Hz %.1e, 5 Hz %.1e, 10 Hz %.1e, 20 Hz %.1e, 30 Hz %.1e\n", e1, e5, e10,
           e20, e30);

    /* Central differences: v error at the sample is A w (1 - sin(w h)/(w h)) ≈ A w (w h)²/6. */
    double w = 2 * M_PI * 5, h = 1 / FS, worst = 0;
    for (int i = 0; i < N; i++)
        x[i] = 0.01 * sin(w * i / FS);
    kb_signal_central(N, NULL, h, x, v, a);
    for (int i = 1; i < N - 1; i++)
        worst = fmax(worst, fabs(v[i] - 0.01 * w * cos(w * i / FS)) / (0.01 * w));
    KB_CHECK_REL(worst, 1 - sin(w * h) / (w * h), 0.01, "central difference error at 5 Hz matches (wh)²/6");
    double e5sg = sine_gain_error(&p, 5, NULL);
    KB_CHECK(e5sg < worst / 100, "SG (%.1e) far better than central differences (%.1e) at 5 Hz", e5sg, worst);
}

static void test_noise(void)
{
    /* Pure white position noise: the velocity noise is sigma·sqrt(sum w_j²)/h, which
     * for a delta input is just the RMS of the response; compare empirical to that. */
    kb_sg_params p = kb_sg_default();
    gsl_rng *r = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(r, 42);
    double sigma = 1e-6;
    for (int i = 0; i < N; i++)
        x[i] = 0;
    x[N / 2] = 1;
    kb_signal_sg(N, NULL, 1 / FS, x, &p, NULL, v, NULL);
    double g2 = 0;
    for (int i = 0; i < N; i++)
        g2 += v[i] * v[i];
    double want = sigma * sqrt(g2);
    for (int i = 0; i < N; i++)
        x[i] = 0.01 * sin(2 * M_PI * 0.9 * i / FS) + gsl_ran_gaussian(r, sigma);
    kb_signal_sg(N, NULL, 1 / FS, x, &p, NULL, v, NULL);
    double ss = 0;
    int cnt = 0;
    for (int i = 20; i < N - 20; i++, cnt++) {
        double e = v[i] - 0.01 * 2 * M_PI * 0.9 * cos(2 * M_PI * 0.9 * i / FS);
        ss += e * e;
    }
    double got = sqrt(ss / cnt);
    /* ~3000 correlated samples over a 15-sample window: ~200 independent ones, so the
     * RMS estimate scatters by ~5 %; 15 % is the tolerance. */
    KB_CHECK_REL(got, want, 0.15, "velocity noise equals the filter's noise gain");
    KB_CHECK(got < 2e-4, "1 um noise -> %.2e m/s, well below v0 = 2e-3", got);
    kb_signal_central(N, NULL, 1 / FS, x, v, NULL);
    double ssc = 0;
    for (int i = 20; i < N - 20; i++) {
        double e = v[i] - 0.01 * 2 * M_PI * 0.9 * cos(2 * M_PI * 0.9 * i / FS);
        ssc += e * e;
    }
    /* Central differences: sigma/(sqrt 2 h) of noise. */
    KB_CHECK_REL(sqrt(ssc / cnt), sigma * FS / sqrt(2), 0.15, "central difference noise sigma/(sqrt2 h)");
    printf("1 um noise: velocity noise sg %.2e m/s (theory %.2e), central %.2e m/s\n", got, want, sqrt(ssc / cnt));
    gsl_rng_free(r);
}

static void test_gap(void)
{
    /* Five samples lost in the middle (a dropped link, SPEC §6): the windows around the
     * gap are fitted in the actual times and stay as accurate as elsewhere. */
    kb_sg_params p = kb_sg_default();
    double w = 2 * M_PI * 2, worst = 0;
    int m = 0;
    for (int i = 0; i < N; i++) {
        int k = i < N / 2 ? i : i + 5;
        t[m] = k / FS;
        x[m] = 0.01 * sin(w * t[m]);
        m++;
    }
    int rc = kb_signal_sg(N, t, 0, x, &p, NULL, v, NULL);
    KB_CHECK(rc == KB_OK, "sg across a gap");
    for (int i = N / 2 - 20; i < N / 2 + 20; i++)
        worst = fmax(worst, fabs(v[i] - 0.01 * w * cos(w * t[i])) / (0.01 * w));
    KB_CHECK(worst < 1e-4, "velocity error next to the gap %.2e", worst);
}

static void test_errors(void)
{
    kb_sg_params p = kb_sg_default(), bad = {4, 1};
    double tt[5] = {0, 1, 1, 2, 3}, xx[5] = {0, 1, 2, 3, 4};
    KB_CHECK(kb_signal_sg(5, tt, 0, xx, &p, NULL, v, NULL) == KB_ENUMERIC, "non-increasing time refused");
    KB_CHECK(kb_sg_check(&bad) == KB_EINVAL, "window not larger than order refused");
    xx[2] = NAN;
    KB_CHECK(kb_signal_sg(5, NULL, 0.1, xx, &p, NULL, v, NULL) == KB_ENUMERIC, "NaN sample refused");
    xx[2] = 2;
    KB_CHECK(kb_signal_sg(5, NULL, 0.1, xx, &p, NULL, v, NULL) == KB_EINVAL, "too few samples refused");
    kb_sg_params lin = {1, 3};
    KB_CHECK(kb_signal_sg(5, NULL, 0.1, xx, &lin, NULL, v, a) == KB_EINVAL, "acceleration needs order 2");
    /* A run shorter than the window: the window shrinks to the run. */
    double yy[9] = {0, 1, 2, 3, 4, 5, 6, 7, 8};
    KB_CHECK(kb_signal_sg(9, NULL, 0.1, yy, &p, NULL, v, NULL) == KB_OK && fabs(v[2] - 10) < 1e-9,
             "short run: v = %g, want 10", v[2]);
}

int main(void)
{
    test_polynomial();
    test_sinusoids();
    test_noise();
    test_gap();
    test_errors();
    return kb_test_done("test_signal");
}
