# bench/: `make bench` (bench/run-bench) runs each KB_BENCH script and prints its figures
# (docs/BENCHMARKS.md); `make soak` below. Timing targets live here, never in `make check`.
EXTRA_DIST += bench/run-bench
KB_BENCH += bench/identify.sh
EXTRA_DIST += bench/identify.sh
KB_BENCH += bench/frame.sh
EXTRA_DIST += bench/frame.sh
KB_BENCH += bench/diagnose.sh
EXTRA_DIST += bench/diagnose.sh
# ---- acquisition, lockstep, HDF5, numpy reference, soak ----
check_PROGRAMS += bench/bench_record
bench_bench_record_SOURCES = bench/bench_record.c
bench_bench_record_LDADD = $(KB_LIBS)
KB_BENCH += bench/hdf5.sh
EXTRA_DIST += bench/hdf5.sh
check_PROGRAMS += bench/dump_design
bench_dump_design_SOURCES = bench/dump_design.c
bench_dump_design_LDADD = $(KB_LIBS)
check_PROGRAMS += bench/bench_floor
bench_bench_floor_SOURCES = bench/bench_floor.c
bench_bench_floor_LDADD = -lm
KB_BENCH += bench/acquisition.sh bench/floor.sh bench/lockstep.sh bench/reference.sh
EXTRA_DIST += bench/floor.sh bench/acq.py bench/acquisition.sh bench/lockstep.sh bench/reference.sh bench/numpy_ref.py

# `make soak` (not in check or CI): real-time acquisition for KB_SOAK_SECONDS (default
# one hour) against the emulator, reporting lost (missed) and late samples.
soak: all
	@KB_SRCDIR="$(abs_top_srcdir)" KB_BUILDDIR="$(abs_top_builddir)" \
	  /usr/bin/python3 $(top_srcdir)/bench/acq.py soak $${KB_SOAK_SECONDS:-3600}
.PHONY: soak
KB_BENCH += bench/programs.sh
EXTRA_DIST += bench/programs.sh
