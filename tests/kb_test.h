/* kb_test.h — the few checks every unit test uses. Each check prints what it compared
 * and the tolerance, counts failures, and the test exits non-zero if any failed. */
#ifndef KB_TEST_H
#define KB_TEST_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

static int kb_test_failures;
static int kb_test_checks;

#define KB_CHECK(cond, ...)                                                            \
    do {                                                                               \
        kb_test_checks++;                                                              \
        if (!(cond)) {                                                                 \
            kb_test_failures++;                                                        \
            printf("FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);                     \
            printf(__VA_ARGS__);                                                       \
            printf("\n");                                                              \
        }                                                                              \
    } while (0)

/* |got - want| <= tol (absolute). NaN never passes. */
#define KB_CHECK_CLOSE(got, want, tol, what)                                           \
    do {                                                                               \
        double g_ = (got), w_ = (want), t_ = (tol);                                    \
        kb_test_checks++;                                                              \
        if (!(fabs(g_ - w_) <= t_)) {                                                  \
            kb_test_failures++;                                                        \
            printf("FAIL %s:%d: %s: got %.12g, want %.12g, tol %.3g (diff %.3g)\n",     \
                   __FILE__, __LINE__, what, g_, w_, t_, fabs(g_ - w_));               \
        }                                                                              \
    } while (0)

/* |got - want| <= rel * |want| */
#define KB_CHECK_REL(got, want, rel, what) KB_CHECK_CLOSE(got, want, fabs(want) * (rel), what)

static inline int kb_test_done(const char *name)
{
    printf("%s: %d checks, %d failed\n", name, kb_test_checks, kb_test_failures);
    if (kb_test_checks == 0)
        return 1; /* a test that checked nothing is a failed test */
    return kb_test_failures ? 1 : 0;
}

#endif
