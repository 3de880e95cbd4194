#!/bin/sh
# Cross-check with the frame emulator (another implementation of the SPEC §4 model):
# the 27 thesis profiles recorded through the clean world (thesis Table 2, servo, no
# effect, no noise) and identified. Every run must fit with R² >= 99.9 % and RMSE < 10 N,
# and every dominant-phase coefficient must come back within 4 % of Table 2.
# Why not exact: the emulator holds each command for a sample period (zero-order hold),
# so its servo velocity at the sample instants is 2.3 % below the velocity of the
# sampled motion (measured: 0.977 on a 1 Hz sine; 0.9997 with the command interpolated
# over the period) — every damping coefficient comes out ~2 % low, and in stance
# flexion k and f trade off against c by up to ~3.3 %. The residual (2-6 N RMSE) is the
# same ripple at the switch transitions.
set -eu
T=${TMPDIR:-/tmp}
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
./kneebench-profile --out "$T/p" >/dev/null 2>&1
./kneebench-frame --generate "$T/clean.h5" --plan "$T/p/profiles.h5" --clean 2>/dev/null
./kneebench-identify --model 4phase --format json "$T/clean.h5" >"$T/c.json"
$PY - "$T/c.json" "${KB_SRCDIR:-..}/src/data/thesis-table2-4phase.csv" <<'PY'
import json, sys, csv
J = json.load(open(sys.argv[1]))
truth = {}
for r in csv.DictReader(l for l in open(sys.argv[2]) if not l.startswith("#")):
    truth[(f"F{int(r['dial_flexion']):03d}E{int(r['dial_extension']):03d}", r["phase"])] = \
        (float(r["c_Ns_per_m"]), float(r["k_N_per_m"]), float(r["f_N"]))
M = J["models"][0]
fails, worst, n = [], 0.0, 0
for S in M["settings"]:
    for a in S["accuracy"]:
        n += 1
        if not (a["R2_pct"] >= 99.9 and a["RMSE_N"] < 10):
            fails.append(f"{a['run']}: R2 {a['R2_pct']:.3f} RMSE {a['RMSE_N']:.2f}")
    for ph in M["phases"][:3]:
        for j, k in enumerate(("c_Ns_per_m", "k_N_per_m", "f_N")):
            e, t = S["coefficients"][ph][k], truth[(S["setting"], ph)][j]
            rel = abs(e - t) / abs(t); worst = max(worst, rel)
            if rel > 0.04:
                fails.append(f"{S['setting']} {ph} {k}: {e:.2f} vs Table 2 {t:.2f} ({100 * rel:.1f} %)")
print(f"{n} runs; worst dominant-phase coefficient error {100 * worst:.2f} % (tolerance 4 %)")
for f in fails:
    print("FAIL", f)
sys.exit(1 if fails or n != 27 else 0)
PY
