#!/bin/sh
# kneebench export --target mex: the gateway builds with GNU Octave's mkoctfile --mex and
# its outputs (moment, latch derivative, Jacobians at the knee and at the piston, the
# latch step) equal the C target's on a grid of knee states (max relative difference
# 1e-14 per row; they are the same compiled functions, so 0 is expected).
# Needs octave and liboctave-dev (debian-packages); skips only when mkoctfile is absent.
set -eu
command -v mkoctfile >/dev/null 2>&1 || { echo "skip: mkoctfile not found (Debian: octave liboctave-dev)"; exit 77; }
command -v octave-cli >/dev/null 2>&1 || { echo "skip: octave-cli not found (Debian: octave)"; exit 77; }
. "${KB_SRCDIR:-..}/tests/export_lib.sh"
campaign
d=$T/mex
./kneebench-export "$T/c.h5" -q --model 4phase --dial F090E090 --target mex --out "$d" >/dev/null
./kneebench-export "$T/c.h5" -q --model 4phase --dial F090E090 --target c-complex --out "$d" >/dev/null
$CC $STRICT -I"$d" -o "$d/h" "$SRC/tests/export_harness.c" "$d/knee.c" "$d/knee_cs.c" -lm
"$d/h" grid "$d"
(cd "$d" && nice mkoctfile --mex -o knee_mex.mex knee_mex.c knee.c >"$d/build.log" 2>&1) || { cat "$d/build.log"; echo "FAIL: mkoctfile"; exit 1; }
mex_check "$d" 4 2 step
