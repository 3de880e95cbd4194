#!/bin/sh
# A 4-phase fit on motion that never enters the hyperextension zone (and so never sets
# the swing latch) is rank deficient: identify says so plainly, naming the columns of the
# phases never visited, prints n/a for them, still fits the rest (the linear model
# recovers the generating coefficients exactly), and exits 0.
set -eu
T=${TMPDIR:-/tmp}
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
$PY - >"$T/sine.csv" <<'PY'
import math
print("time_s,position_m,force_N")
for i in range(2000):
    t = i / 500; x = 0.01 + 0.005 * math.sin(2 * math.pi * t); v = 0.005 * 2 * math.pi * math.cos(2 * math.pi * t)
    print(f"{t:.6f},{x:.12f},{800 * v + 2000 * x - 30:.9f}")
PY
./kneebench-import -q -o "$T/s.h5" "$T/sine.csv"
./kneebench-identify --model 4phase "$T/s.h5" >"$T/out.txt" 2>"$T/err.txt"
cat "$T/err.txt"
grep -q "rank 6 of 12" "$T/err.txt"
for c in swing_flexion.c swing_flexion.k swing_flexion.f hyperextension.c hyperextension.k hyperextension.f; do
    grep -q "$c" "$T/err.txt" || { echo "FAIL: $c not named"; exit 1; }
done
if grep -Eq "(: |, )(stance_flexion|extension)\." "$T/err.txt"; then echo "FAIL: a visited phase named"; exit 1; fi
grep -q "RANK DEFICIENT" "$T/out.txt" && grep -q "n/a" "$T/out.txt"
./kneebench-identify --model linear --format json "$T/s.h5" >"$T/lin.json"
$PY - "$T/lin.json" <<'PY'
import json, sys
S = json.load(open(sys.argv[1]))["models"][0]["settings"][0]
c = S["coefficients"]["all"]
# Exact data, velocity from the Savitzky-Golay filter: the fit is exact up to the
# filter's error on a 1 Hz sine (< 1e-8 relative) and rounding of the CSV (1e-12 m).
assert abs(c["c_Ns_per_m"] - 800) < 1e-3 and abs(c["k_N_per_m"] - 2000) < 1e-2 and abs(c["f_N"] + 30) < 1e-3, c
assert S["rank"] == 3 and not S["rank_deficient"]
print("linear exact:", c["c_Ns_per_m"], c["k_N_per_m"], c["f_N"])
PY
