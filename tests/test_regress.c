/* Least squares and metrics (kb_regress.h) against NIST StRD certified values
 * (https://www.itl.nist.gov/div898/strd/lls/): Norris (lower difficulty) and Longley
 * (higher difficulty, notoriously collinear). Data and certified values typed from the
 * NIST .dat files. Also: a rank-deficient problem, the condition number of an
 * orthogonal design, and ME/RMSE/R² against a hand computation. */
#include <math.h>
#include <string.h>

#include "kb_error.h"
#include "kb_regress.h"
#include "kb_test.h"

static const double norris_x[36] = {
    0.2,   337.4, 118.2, 884.6, 10.1,  226.5, 666.3, 996.3, 448.6, 777.0, 558.2, 0.4,
    0.6,   775.5, 666.9, 338.0, 447.5, 11.6,  556.0, 228.1, 995.8, 887.6, 120.2, 0.3,
    0.3,   556.8, 339.1, 887.2, 999.0, 779.0, 11.1,  118.3, 229.2, 669.1, 448.9, 0.5};
static const double norris_y[36] = {
    0.1,   338.8, 118.1, 888.0, 9.2,   228.1, 668.5, 998.5, 449.1, 778.9, 559.2, 0.3,
    0.1,   778.1, 668.8, 339.3, 448.9, 10.8,  557.7, 228.3, 998.0, 888.8, 119.6, 0.3,
    0.6,   557.6, 339.3, 888.0, 998.5, 778.9, 10.2,  117.6, 228.9, 668.4, 449.2, 0.2};

/* Longley: y, then x1..x6. */
static const double longley[16][7] = {
    {60323, 83.0, 234289, 2356, 1590, 107608, 1947},  {61122, 88.5, 259426, 2325, 1456, 108632, 1948},
    {60171, 88.2, 258054, 3682, 1616, 109773, 1949},  {61187, 89.5, 284599, 3351, 1650, 110929, 1950},
    {63221, 96.2, 328975, 2099, 3099, 112075, 1951},  {63639, 98.1, 346999, 1932, 3594, 113270, 1952},
    {64989, 99.0, 365385, 1870, 3547, 115094, 1953},  {63761, 100.0, 363112, 3578, 3350, 116219, 1954},
    {66019, 101.2, 397469, 2904, 3048, 117388, 1955}, {67857, 104.6, 419180, 2822, 2857, 118734, 1956},
    {68169, 108.4, 442769, 2936, 2798, 120445, 1957}, {66513, 110.8, 444546, 4681, 2637, 121950, 1958},
    {68655, 112.6, 482704, 3813, 2552, 123366, 1959}, {69564, 114.2, 502601, 3931, 2514, 125368, 1960},
    {69331, 115.7, 518173, 4806, 2572, 127852, 1961}, {70551, 116.9, 554894, 4007, 2827, 130081, 1962}};

static void test_norris(kb_lsq *w)
{
    double A[36 * 2], coef[2], se[2];
    kb_lsq_info info;
    for (int i = 0; i < 36; i++) {
        A[2 * i] = 1;
        A[2 * i + 1] = norris_x[i];
    }
    int rc = kb_lsq_solve(w, 36, 2, A, norris_y, 0, coef, se, &info);
    KB_CHECK(rc == KB_OK, "Norris solves: %s", kb_strerror(rc));
    /* Norris is well conditioned (cond ~ 1e3 unscaled): the SVD should give every
     * certified digit but the last couple; 1e-12 relative leaves room for rounding. */
    KB_CHECK_REL(coef[0], -0.262323073774029, 1e-11, "Norris B0");
    KB_CHECK_REL(coef[1], 1.00211681802045, 1e-12, "Norris B1");
    KB_CHECK_REL(se[0], 0.232818234301152, 1e-11, "Norris sd(B0)");
    KB_CHECK_REL(se[1], 0.429796848199937E-03, 1e-11, "Norris sd(B1)");
    KB_CHECK_REL(info.sigma, 0.884796396144373, 1e-11, "Norris residual SD");
    KB_CHECK_REL(info.rss, 26.6173985294224, 1e-10, "Norris residual SS");
    KB_CHECK(info.rank == 2, "Norris rank %d", info.rank);
    KB_CHECK(info.cond > 1 && isfinite(info.cond), "Norris cond %g", info.cond);
}

static void test_longley(kb_lsq *w)
{
    static const double cb[7] = {-3482258.63459582,      15.0618722713733,  -0.358191792925910E-01,
                                 -2.02022980381683,      -1.03322686717359, -0.511041056535807E-01,
                                 1829.15146461355};
    static const double cse[7] = {890420.383607373,  84.9149257747669,  0.334910077722432E-01,
                                  0.488399681651699, 0.214274163161675, 0.226073200069370,
                                  455.478499142212};
    double A[16 * 7], y[16], coef[7], se[7], pred[16];
    kb_lsq_info info;
    kb_metrics m;
    for (int i = 0; i < 16; i++) {
        y[i] = longley[i][0];
        A[7 * i] = 1;
        for (int j = 1; j < 7; j++)
            A[7 * i + j] = longley[i][j];
    }
    int rc = kb_lsq_solve(w, 16, 7, A, y, 0, coef, se, &info);
    KB_CHECK(rc == KB_OK, "Longley solves: %s", kb_strerror(rc));
    /* The equilibrated Longley matrix has cond ~ 4e4 (printed below; the raw one ~ 1e9
     * after the intercept): a backward-stable SVD loses about log10(cond) of 16
     * digits, and the certified digits themselves carry ~1e-15, so ~1e-11 relative is
     * what to expect; 1e-9 is the tolerance with a margin of 100. */
    for (int j = 0; j < 7; j++) {
        KB_CHECK_REL(coef[j], cb[j], 1e-9, "Longley coefficient");
        KB_CHECK_REL(se[j], cse[j], 1e-9, "Longley standard error");
    }
    KB_CHECK_REL(info.sigma, 304.854073561965, 1e-8, "Longley residual SD");
    KB_CHECK(info.rank == 7, "Longley rank %d", info.rank);
    KB_CHECK(info.cond > 1e3 && info.cond < 1e7, "Longley cond %g (collinear but full rank)", info.cond);
    printf("Longley: cond (equilibrated) = %.3g\n", info.cond);

    /* The certified R² (as a fraction) through kb_metrics on the fitted values. */
    for (int i = 0; i < 16; i++) {
        pred[i] = 0;
        for (int j = 0; j < 7; j++)
            pred[i] += A[7 * i + j] * coef[j];
    }
    rc = kb_metrics_compute(16, y, pred, NULL, &m);
    KB_CHECK(rc == KB_OK, "Longley metrics");
    KB_CHECK_REL(m.r2_pct, 100 * 0.995479004577296, 1e-9, "Longley R² [%]");
    KB_CHECK_REL(m.rmse, sqrt(836424.055505915 / 16), 1e-8, "Longley RMSE = sqrt(RSS/n)");
}

/* Column 2 = column 0 + column 1: rank 3 of 4, columns 0, 1, 2 dependent, column 3
 * independent. The minimum-norm solution of an exactly consistent problem is known. */
static void test_rank_deficient(kb_lsq *w)
{
    enum { N = 20 };
    double A[N * 4], y[N], coef[4], se[4];
    kb_lsq_info info;
    const char *names[4] = {"a", "b", "a+b", "d"};
    for (int i = 0; i < N; i++) {
        double t = i / (double)N;
        A[4 * i] = 1;
        A[4 * i + 1] = t;
        A[4 * i + 2] = 1 + t;
        A[4 * i + 3] = sin(7 * t);
        y[i] = 2 + 3 * t + 5 * sin(7 * t) + 0.01 * cos(31.0 * i);
    }
    kb_lsq_set_names(w, names);
    int rc = kb_lsq_solve(w, N, 4, A, y, 0, coef, se, &info);
    KB_CHECK(rc == KB_ERANK, "rank deficiency reported (rc %d)", rc);
    KB_CHECK(info.rank == 3, "rank %d, want 3", info.rank);
    KB_CHECK(isinf(info.cond) || info.cond > 1e12, "cond %g", info.cond);
    const unsigned char *def = kb_lsq_deficient(w);
    KB_CHECK(def && def[0] && def[1] && def[2] && !def[3], "deficient columns a, b, a+b, not d");
    const char *msg = kb_strerror(rc);
    size_t ml = strlen(msg);
    KB_CHECK(strstr(msg, "rank 3 of 4") && strstr(msg, ": a, b, a+b") && ml > 3 && !strcmp(msg + ml - 3, "a+b"),
             "message names a, b, a+b and not d: %s", msg);
    KB_CHECK(isnan(se[0]) && isnan(se[2]) && isfinite(se[3]), "se NaN in the null space only");
    /* The fit itself is still the least-squares fit: the predictions equal those of
     * the full-rank problem on columns 0, 1, 3. */
    double B[N * 3], c3[3];
    for (int i = 0; i < N; i++) {
        B[3 * i] = A[4 * i];
        B[3 * i + 1] = A[4 * i + 1];
        B[3 * i + 2] = A[4 * i + 3];
    }
    kb_lsq_set_names(w, NULL);
    rc = kb_lsq_solve(w, N, 3, B, y, 0, c3, NULL, NULL);
    KB_CHECK(rc == KB_OK, "reduced problem full rank");
    double worst = 0;
    for (int i = 0; i < N; i++) {
        double f4 = A[4 * i] * coef[0] + A[4 * i + 1] * coef[1] + A[4 * i + 2] * coef[2] + A[4 * i + 3] * coef[3];
        double f3 = B[3 * i] * c3[0] + B[3 * i + 1] * c3[1] + B[3 * i + 2] * c3[2];
        if (fabs(f4 - f3) > worst)
            worst = fabs(f4 - f3);
    }
    KB_CHECK_CLOSE(worst, 0, 1e-10, "rank-deficient fit predicts like the reduced fit");
    KB_CHECK_CLOSE(coef[3], c3[2], 1e-10, "independent column's coefficient unaffected");

    /* A column of zeros (a phase never visited) is named too. */
    for (int i = 0; i < N; i++)
        A[4 * i + 2] = 0;
    rc = kb_lsq_solve(w, N, 4, A, y, 0, coef, se, &info);
    def = kb_lsq_deficient(w);
    KB_CHECK(rc == KB_ERANK && info.rank == 3 && def && def[2] && !def[0] && !def[1] && !def[3],
             "zero column alone is deficient: %s", kb_strerror(rc));
}

static void test_orthogonal_cond(kb_lsq *w)
{
    /* Orthogonal columns of very different norms: equilibration makes cond 1. */
    double A[8 * 2] = {1e-3, 0, -1e-3, 0, 0, 1e4, 0, -1e4, 1e-3, 0, -1e-3, 0, 0, 1e4, 0, -1e4};
    double y[8] = {1, -1, 2, -2, 1, -1, 2, -2}, coef[2];
    kb_lsq_info info;
    int rc = kb_lsq_solve(w, 8, 2, A, y, 0, coef, NULL, &info);
    KB_CHECK(rc == KB_OK, "orthogonal solves");
    KB_CHECK_CLOSE(info.cond, 1.0, 1e-12, "cond of equilibrated orthogonal design");
    KB_CHECK_REL(coef[0], 1000.0, 1e-12, "orthogonal coef 0");
    KB_CHECK_REL(coef[1], 2e-4, 1e-12, "orthogonal coef 1");
    KB_CHECK(kb_lsq_solve(w, 100, 2, A, y, 0, coef, NULL, &info) == KB_EINVAL, "too many rows refused");
    y[3] = NAN;
    KB_CHECK(kb_lsq_solve(w, 8, 2, A, y, 0, coef, NULL, &info) == KB_ENUMERIC, "NaN refused");
}

static void test_metrics(void)
{
    /* By hand: e = measured - predicted = {-0.5, 0, 1, 0}; ME = 1;
     * RMSE = sqrt(1.25 / 4); mean 2.5, SS_tot = 5, R² = 100 (1 - 1.25/5) = 75 %. */
    double meas[5] = {1, 2, 3, 4, 100}, pred[5] = {1.5, 2, 2, 4, -100};
    unsigned char mask[5] = {1, 1, 1, 1, 0};
    kb_metrics m;
    int rc = kb_metrics_compute(5, meas, pred, mask, &m);
    KB_CHECK(rc == KB_OK && m.n == 4, "metrics with mask");
    KB_CHECK_CLOSE(m.me, 1.0, 1e-15, "ME");
    KB_CHECK_CLOSE(m.rmse, sqrt(1.25 / 4), 1e-15, "RMSE = sqrt(sum e²/n), not sqrt((sum e)²/n)");
    KB_CHECK_CLOSE(m.r2_pct, 75.0, 1e-12, "R² [%]");
    rc = kb_metrics_compute(4, meas, pred, NULL, &m);
    KB_CHECK(rc == KB_OK && m.n == 4 && fabs(m.r2_pct - 75.0) < 1e-12, "metrics without mask");
    unsigned char none[5] = {0};
    KB_CHECK(kb_metrics_compute(5, meas, pred, none, &m) == KB_EINVAL, "no sample selected refused");
    double flat[3] = {2, 2, 2}, p3[3] = {1, 2, 3};
    KB_CHECK(kb_metrics_compute(3, flat, p3, NULL, &m) == KB_OK && isnan(m.r2_pct), "R² undefined for constant data");
}

int main(void)
{
    kb_lsq *w = kb_lsq_new(64, 8);
    KB_CHECK(w != NULL, "workspace");
    if (!w)
        return kb_test_done("test_regress");
    test_norris(w);
    test_longley(w);
    test_rank_deficient(w);
    test_orthogonal_cond(w);
    test_metrics();
    kb_lsq_free(w);
    KB_CHECK(kb_lsq_new(0, 3) == NULL, "empty workspace refused");
    return kb_test_done("test_regress");
}
