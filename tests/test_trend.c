/* test_trend.c — the change detector of kneebench-trend (src/kb_trend.h): its
 * threshold against Siegmund's approximation, its false-alarm rate MEASURED by Monte
 * Carlo against the rate it states, and seeded block series with a known change
 * (a step, a drift, none) that it must report once, at its place, with its size.
 * The block fits end to end: tests/trend_step.sh. */
#include <gsl/gsl_randist.h>
#include <gsl/gsl_rng.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_test.h"
#include "kb_trend.h"

/* Siegmund's ARL at the h found, both sides: the rate it was asked for. */
static void test_threshold(void)
{
    static const struct { double arl, k; } rows[] = {{1.2e6, 1.0}, {1e4, 0.5}, {1e8, 1.5}};
    for (size_t r = 0; r < sizeof rows / sizeof rows[0]; r++) {
        double h = kb_trend_cusum_h(rows[r].arl, rows[r].k), k = rows[r].k, b = h + 1.166, x = 2 * k * b;
        double arl1 = (exp(x) - x - 1) / (2 * k * k);
        KB_CHECK_REL(arl1 / 2, rows[r].arl, 1e-9, "two-sided ARL at h");
    }
    /* 12 coefficients, blocks of 10, 1 per 1e6 cycles: h = 6.53 (the man page says so) */
    KB_CHECK_CLOSE(kb_trend_cusum_h(12 * 1e6 / 10, 1.0), 6.526, 5e-3, "h of the default detector");
}

/* The rate measured on stationary series against the rate stated: 4e7 cycles of 12
 * coefficients (standard errors varying block to block, as measured ones do), at a
 * stated 1 and 10 per 1e6 cycles. The union bound over the coefficients and
 * Siegmund's approximation make the detector conservative: measured <= stated; and not
 * absurdly so (more than a fifth of it), or the detector would be deaf. */
static void test_false_alarms(void)
{
    double se[12 * 7];
    for (int i = 0; i < 12 * 7; i++)
        se[i] = 1.0 + 0.5 * sin(i * 0.7);
    static const double stated[] = {10.0, 1.0};
    for (int r = 0; r < 2; r++) {
        double rate = 0, cycles = 0;
        /* 1e7 cycles at 10 per 1e6, 4e7 at 1: about 100 and 40 alarms expected */
        int rc = kb_trend_false_alarm_mc(se, 12 * 7, 20000, 12, 10, stated[r], 1.0, 20261222 + r, r ? 200 : 50, &rate,
                                         &cycles);
        KB_CHECK(rc == 0, "Monte Carlo ran");
        printf("false alarms: stated %g per 1e6 cycles, measured %.3g over %.3g cycles\n", stated[r], rate, cycles);
        KB_CHECK(rate <= stated[r] * 1.3, "measured %.3g per 1e6 cycles against %g stated: within Poisson spread above",
                 rate, stated[r]);
        KB_CHECK(rate >= stated[r] * 0.2, "measured %.3g per 1e6 cycles against %g stated: not deaf", rate,
                 stated[r]);
    }
}

/* One series of nb blocks (seed), its other coefficients flat, fed to a detector:
 * one row per case. shape: 0 none, 1 step of `size` standard errors at block at,
 * 2 drift of `size` standard errors per block from block at. */
static const struct scase {
    const char *name;
    int shape;
    double size;
    long at, nb;
    int want_changes;      /* on series 0; none on the others */
    kb_trend_kind kind;
} scases[] = {
    {"stationary", 0, 0, 0, 300, 0, 0},
    {"step -20 se at 150", 1, -20, 150, 300, 1, KB_TREND_STEP},
    {"step +4 se at 100", 1, 4, 100, 300, 1, KB_TREND_STEP},
    {"drift 0.3 se/block from 100", 2, 0.3, 100, 300, 1, KB_TREND_DRIFT},
};

static void test_series(void)
{
    gsl_rng *g = gsl_rng_alloc(gsl_rng_mt19937);
    for (size_t c = 0; c < sizeof scases / sizeof scases[0]; c++) {
        const struct scase *C = &scases[c];
        kb_trend_detector *d = NULL;
        kb_trend_change *ch = NULL;
        size_t n = 0;
        gsl_rng_set(g, 1000 + c);
        kb_trend_detector_new(3, 10, 1.0, 1.0, &d);
        for (long i = 0; i < C->nb; i++) {
            kb_trend_block b;
            memset(&b, 0, sizeof b);
            b.ok = 1, b.index = i, b.first_cycle = 10 * i, b.last_cycle = 10 * i + 9;
            for (int j = 0; j < 3; j++) {
                double se = 2.0 + (i % 3), mean = 1000;
                if (j == 0 && C->shape == 1 && i >= C->at)
                    mean += C->size * 2.0;
                if (j == 0 && C->shape == 2 && i >= C->at)
                    mean += C->size * 2.0 * (double)(i - C->at);
                b.se[j] = se, b.coef[j] = mean + gsl_ran_gaussian_ziggurat(g, se);
            }
            kb_trend_detector_push(d, &b);
        }
        kb_trend_detector_finish(d, &ch, &n);
        printf("%-30s %zu changes", C->name, n);
        for (size_t i = 0; i < n; i++)
            printf("; series %d kind %d at cycle %ld, %.5g -> %.5g, slope %.4g +- %.2g", ch[i].series, ch[i].kind,
                   ch[i].cycle, ch[i].before, ch[i].after, ch[i].slope, ch[i].se_slope);
        printf("\n");
        KB_CHECK((int)n == C->want_changes, "%s: %zu changes, want %d", C->name, n, C->want_changes);
        if (n == 1 && C->want_changes == 1) {
            KB_CHECK(ch[0].series == 0 && ch[0].kind == C->kind, "%s: series %d kind %d", C->name, ch[0].series,
                     ch[0].kind);
            /* a drift's start: the hinge's best knee, uncertain by several blocks for a
             * slow drift; with it taken as known, the slope's standard error is too small
             * (here 5 blocks late, the slope 2.6 % high, 6 standard errors) */
            long tol = C->kind == KB_TREND_STEP ? 30 : 100;
            KB_CHECK(labs(ch[0].cycle - 10 * C->at) <= tol, "%s: change point at cycle %ld, want %ld +- %ld",
                     C->name, ch[0].cycle, 10 * C->at, tol);
            if (C->kind == KB_TREND_STEP)
                KB_CHECK_CLOSE(ch[0].after - ch[0].before, 2.0 * C->size, 4 * (ch[0].se_after + ch[0].se_before),
                               "step size");
            else
                KB_CHECK_REL(ch[0].slope, 2.0 * C->size / 10, 0.05, "drift slope per cycle");
        }
        free(ch);
        kb_trend_detector_free(d);
    }
    gsl_rng_free(g);
}

/* A step inside a block, as wear shows in a record (trend_step.sh, trend_report.sh):
 * the straddled block holds a share of the new level, and noise may have lifted the
 * CUSUM off 0 some blocks before (CI, trend_report.sh: a step at cycle 743 reported as
 * two, with change points at 680 and 750; here about 1 seed in 170 before the fix).
 * Over many seeds, the changes within 6 blocks of it must be one step, at its cycle
 * within 3 blocks, its size within 4 standard errors. Changes farther are false
 * alarms, at the rate test_false_alarms measures (at 1 per 1e6 cycles, about 2 in
 * 40 000 such runs fall within 15 blocks of the step). */
static void test_step_seeds(void)
{
    gsl_rng *g = gsl_rng_alloc(gsl_rng_mt19937);
    int bad = 0, seeds = 5000;
    for (int seed = 0; seed < seeds; seed++) {
        kb_trend_detector *d = NULL;
        kb_trend_change *ch = NULL, *near = NULL;
        size_t n = 0, nn = 0;
        gsl_rng_set(g, 5000 + (unsigned long)seed);
        long at = 720 + (long)gsl_rng_uniform_int(g, 61);  /* the step's cycle */
        double size = -200.0 * (1.0 + gsl_rng_uniform(g)); /* standard errors */
        kb_trend_detector_new(3, 10, 1.0, 1.0, &d);
        for (long i = 0; i < 150; i++) {
            kb_trend_block b;
            memset(&b, 0, sizeof b);
            b.ok = 1, b.index = i, b.first_cycle = 10 * i, b.last_cycle = 10 * i + 9;
            double share = fmin(1.0, fmax(0.0, (double)(b.last_cycle + 1 - at) / 10.0));
            for (int j = 0; j < 3; j++)
                b.se[j] = 1.0, b.coef[j] = 1000 + (j == 0 ? share * size : 0) + gsl_ran_gaussian_ziggurat(g, 1.0);
            kb_trend_detector_push(d, &b);
        }
        kb_trend_detector_finish(d, &ch, &n);
        for (size_t i = 0; i < n; i++)
            if (ch[i].series == 0 && labs(ch[i].cycle - at) <= 60)
                near = &ch[i], nn++;
        int ok = nn == 1 && near->kind == KB_TREND_STEP && labs(near->cycle - at) <= 30 &&
                 fabs(near->after - near->before - size) <= 4 * (near->se_after + near->se_before);
        if (!ok && bad++ < 5) {
            printf("seed %d: step %.1f at cycle %ld: %zu changes", seed, size, at, n);
            for (size_t i = 0; i < n; i++)
                printf("; series %d kind %d at cycle %ld (change point block %ld), %.5g -> %.5g", ch[i].series,
                       ch[i].kind, ch[i].cycle, ch[i].block, ch[i].before, ch[i].after);
            printf("\n");
        }
        free(ch);
        kb_trend_detector_free(d);
    }
    printf("steps inside a block: %d of %d seeds misreported\n", bad, seeds);
    KB_CHECK(bad == 0, "steps inside a block: %d of %d seeds not one step at its cycle", bad, seeds);
    gsl_rng_free(g);
}

int main(void)
{
    test_threshold();
    test_false_alarms();
    test_series();
    test_step_seeds();
    return kb_test_done("test_trend");
}
