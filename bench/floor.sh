#!/bin/sh
# The floor under kneebenchd's CPU figure: the acquisition loop's system calls and
# nothing else (bench_floor.c), for KB_BENCH_FLOOR_SECONDS (default 20) at each of
# SCHED_FIFO and normal priority. Figures only.
exec "${KB_BUILDDIR:-.}/bench/bench_floor" "${KB_BENCH_FLOOR_SECONDS:-20}"
