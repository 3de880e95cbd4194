#!/bin/sh
# Lockstep: daemon + emulator as fast as they go, KB_BENCH_LOCKSTEP_SAMPLES (default
# 60000) samples. Target to compare with: >= 10 000 samples/s. Figures only.
exec /usr/bin/python3 "${KB_SRCDIR:-.}/bench/acq.py" lockstep "${KB_BENCH_LOCKSTEP_SAMPLES:-60000}"
