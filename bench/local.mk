EXTRA_DIST += bench/run-bench
KB_BENCH += bench/identify.sh
EXTRA_DIST += bench/identify.sh
KB_BENCH += bench/frame.sh
EXTRA_DIST += bench/frame.sh
KB_BENCH += bench/diagnose.sh
EXTRA_DIST += bench/diagnose.sh
