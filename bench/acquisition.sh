#!/bin/sh
# Real-time acquisition against the emulator: KB_BENCH_RT_SECONDS (default 60) seconds
# of samples at 361.4 Hz. Targets to compare with: daemon CPU <= 2 % of a core,
# each program < 50 MB. Figures only.
exec /usr/bin/python3 "${KB_SRCDIR:-.}/bench/acq.py" realtime "${KB_BENCH_RT_SECONDS:-60}"
