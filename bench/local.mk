EXTRA_DIST += bench/run-bench
KB_BENCH += bench/identify.sh
EXTRA_DIST += bench/identify.sh
