#!/bin/sh
# The README's worked example (docs/examples/swing.sh) still runs and still says what the
# README says: the 4-phase knee of every dial setting exported as C and used in a GSL
# swing-phase simulation. Checked: 9 dial settings simulated, the figure drawn; a
# stiffer flexion dial gives less peak swing flexion (F000 > F180 at every extension
# dial, latch set); an unset latch (stance resistance) gives less than a set one at every
# setting; and the implicit BDF solution with the exported Jacobian agrees with an
# explicit 8th-order Runge-Kutta one to 0.01 deg all along the swing.
set -eu
. "${KB_SRCDIR:-..}/tests/export_lib.sh"
campaign
sh "$SRC/docs/examples/swing.sh" "$T/swing" "$T/c.h5" >"$T/table.txt"
cat "$T/table.txt"
fail=0
[ "$(grep -c '^| F' "$T/table.txt")" = 9 ] || { echo "FAIL: not 9 dial settings"; fail=1; }
head -c 8 "$T/swing/swing.png" | od -An -c | grep -q 'P   N   G' || { echo "FAIL: no PNG figure"; fail=1; }
$PY - "$T/table.txt" <<'PY' || fail=1
import sys
rows = {l.split("|")[1].strip(): l.split("|") for l in open(sys.argv[1]) if l.startswith("| F")}
peak = {s: (float(r[2].split()[0]), float(r[4].split()[0])) for s, r in rows.items()}
bad = [f"F000E{e} {peak['F000E' + e][0]} <= F180E{e} {peak['F180E' + e][0]}" for e in ("000", "090", "180")
       if not peak["F000E" + e][0] > peak["F180E" + e][0]]
bad += [f"{s}: latch set {a} <= not set {b}" for s, (a, b) in peak.items() if not a > b]
for b in bad:
    print("FAIL", b)
print("peak swing flexion, latch set: F000 %.1f..%.1f deg, F180 %.1f..%.1f deg" % (
    min(peak["F000E" + e][0] for e in ("000", "090", "180")), max(peak["F000E" + e][0] for e in ("000", "090", "180")),
    min(peak["F180E" + e][0] for e in ("000", "090", "180")), max(peak["F180E" + e][0] for e in ("000", "090", "180"))))
sys.exit(1 if bad else 0)
PY
d=$T/swing/F090E090
"$d/swing" --latch 1 --method rk8pd >"$d/rk.csv" 2>/dev/null
$PY - "$d/latch1.csv" "$d/rk.csv" <<'PY' || fail=1
import csv, sys
a = [float(r["knee_deg"]) for r in csv.DictReader(open(sys.argv[1]))]
b = [float(r["knee_deg"]) for r in csv.DictReader(open(sys.argv[2]))]
e = max(abs(x - y) for x, y in zip(a, b))
print(f"BDF with the exported Jacobian vs RK8PD: {len(a)} samples, largest difference {e:.2e} deg (tolerance 0.01)")
sys.exit(0 if e <= 0.01 and len(a) == len(b) > 400 else 1)
PY
exit $fail
