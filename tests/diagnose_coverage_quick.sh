#!/bin/sh
# A short, seeded version of tests/diagnose_coverage.py for make check (issue 12,
# item 5): 6 seeds, campaigns of one dial setting (three cadences), a hidden inertia
# m in [5, 20] kg beside a hidden force lag tau in [2, 8] ms drawn per seed and never
# shown to diagnose. Fails when a seed's causes are not exactly inertia and force_lag,
# when the mean relative error of m over the 6 seeds exceeds 1.5 %, or when the stated
# 95 % interval covers the true m in fewer than 4 of the 6.
#   Why 1.5 %: on these 6 seeds the mean is -0.4 % and the seeds spread by 1.4 % (sd),
#   so the mean's sd is about 0.6 %: 1.5 % is nearly two of those beyond the measured
#   mean, and half the bias this check is to catch (main before issue 12 item 5: -3.2 %
#   on the 20 seeds of the full check, -3.0 % on these 6: it fails there). The seeds
#   are fixed, so a pass or a failure is repeatable.
#   Why 4 of 6: with a 95 % interval, 3 or fewer covered happens with p = 0.002.
set -u
B=${KB_BUILDDIR:-.}
S=${KB_SRCDIR:-.}
KB_BUILDDIR=$B KB_COVERAGE_SEEDS=6 KB_COVERAGE_DIALS=1 KB_COVERAGE_SEED=20261217 \
    KB_COVERAGE_BIAS_TOL=0.015 KB_COVERAGE_MIN_COVER=0.66 python3 "$S/tests/diagnose_coverage.py"
