#!/bin/sh
# kneebench compare (kneebench-compare(1)): two emulated campaigns (kneebench frame
# --generate) from worlds that differ in one coefficient of the 4-phase table — which
# dial setting, which coefficient (stance-flexion c or hyperextension f: both well
# determined) and by how much (+-20..35 %) drawn from a seed the program never sees —
# and independent noise. compare must flag exactly that coefficient and none of the
# 35 unchanged 4-phase coefficients of its setting nor any of the other settings';
# the report's --compare section shows the same flags as compare at its default level.
#
# The level: compare's flags are Bonferroni at family-wise alpha, so at the default 0.01
# one run in a hundred flags an unchanged coefficient by design (seen: seed 24383,
# swing-flexion k at z = 4.1 against a threshold of 3.9; the z of unchanged
# coefficients over 13 seeds have sd 0.99, so the standard errors are honest). The
# exact-flag check runs at alpha 1e-4 (threshold 4.9): a false flag in about one run
# in 10 000, while the smallest change drawn (20 %) is still at z >= 9.
set -eu
S=${KB_SRCDIR:-..}
. "$S/tests/seed_lib.sh"
./kneebench-profile --out "$T/plan" --cycles 3 --hold 0.2 >/dev/null 2>&1
$PY - "$S/src/data/thesis-table2-4phase.csv" "$T" "$SEED" <<'PY'
import sys, random, csv
src, d, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
rnd = random.Random(seed)
lines = open(src).read().splitlines()
head = [l for l in lines if l.startswith("#") or l.startswith("dial_flexion")]
rows = [l.split(",") for l in lines if l and not l.startswith("#") and not l.startswith("dial_flexion")]
cols = lines[[i for i, l in enumerate(lines) if l.startswith("dial_flexion")][0]].split(",")
df, de = rnd.choice([0, 90, 180]), rnd.choice([0, 90, 180])
phase, coef = rnd.choice([("stance_flexion", "c_Ns_per_m"), ("hyperextension", "f_N")])
factor = 1 + rnd.choice([-1, 1]) * rnd.uniform(0.20, 0.35)
j = cols.index(coef)
for r in rows:
    if int(r[0]) == df and int(r[1]) == de and r[2] == phase:
        r[j] = "%.6f" % (float(r[j]) * factor)
open(f"{d}/changed.csv", "w").write("\n".join(head + [",".join(r) for r in rows]) + "\n")
world = "noise = { position = 1.0e-6; force = 45.0; };\n"
open(f"{d}/a.world", "w").write(world)
open(f"{d}/b.world", "w").write(world + 'coefficients = "changed.csv";\n')
open(f"{d}/truth", "w").write(f"F{df:03d}E{de:03d} {phase} {coef} {factor:.4f}\n")
PY
read -r SET PHASE COEF FACTOR <"$T/truth"
./kneebench-frame --generate "$T/a.h5" --plan "$T/plan/profiles.h5" --world "$T/a.world" --seed $((SEED + 1)) >/dev/null 2>&1
./kneebench-frame --generate "$T/b.h5" --plan "$T/plan/profiles.h5" --world "$T/b.world" --seed $((SEED + 2)) >/dev/null 2>&1
./kneebench-compare -q --model 4phase --alpha 1e-4 --json "$T/a.h5" "$T/b.h5" >"$T/cmp.json"
./kneebench-compare -q --model 4phase --alpha 1e-4 "$T/a.h5" "$T/b.h5" >"$T/cmp.txt"
./kneebench-compare -q --json "$T/a.h5" "$T/b.h5" >"$T/cmp-default.json"
$PY - "$T/cmp.json" "$SET" "$PHASE" "$COEF" "$FACTOR" <<'PY'
import sys, json
J = json.load(open(sys.argv[1]))
st, ph, co, fac = sys.argv[2], sys.argv[3], sys.argv[4], float(sys.argv[5])
rows = J["coefficients"]
assert len(rows) == 9 * 12, len(rows)
flagged = [(r["setting"], r["phase"], r["coefficient"]) for r in rows if r["significant"]]
assert flagged == [(st, ph, co)], f"flagged {flagged}, changed {st} {ph} {co} x{fac}"
r = [r for r in rows if (r["setting"], r["phase"], r["coefficient"]) == (st, ph, co)][0]
# the ratio within 5 % or three of its standard errors (the delta method on the two
# coefficients' se), whichever is larger: a hyperextension f of -469 N +- 2 % each side
# (seed 62225) measured the 1.25 change as 1.30, 3 % off and within its noise
q = r["b"] / r["a"]
se_q = abs(q) * ((r["se_a"] / r["a"]) ** 2 + (r["se_b"] / r["b"]) ** 2) ** 0.5
assert abs(q - fac) < max(0.05, 3 * se_q), (r["a"], r["se_a"], r["b"], r["se_b"], fac, se_q)
cross = [c for c in J["cross_accuracy"] if c["setting"] == st]
assert len(cross) == 4 and all(c["n"] > 0 for c in cross)
aa = [c for c in cross if c["fitted_on"] == "A" and c["evaluated_on"] == "A"][0]
ab = [c for c in cross if c["fitted_on"] == "A" and c["evaluated_on"] == "B"][0]
assert ab["RMSE_N"] > aa["RMSE_N"], "A's model should fit B's data worse at the changed setting"
print(f"flagged exactly {st} {ph} {co} (x{fac:.3f}: A {r['a']:.5g}, B {r['b']:.5g}, z {r['z']:.1f}); "
      f"threshold {J['z_threshold']:.2f}; A on B RMSE {ab['RMSE_N']:.1f} N vs {aa['RMSE_N']:.1f} N")
PY
[ "$(grep -c DIFFERS "$T/cmp.txt")" -eq 1 ] || { echo "FAIL: text output flags $(grep -c DIFFERS "$T/cmp.txt")"; exit 1; }
./kneebench-report -q --no-diagnose "$T/a.h5" -o "$T/r.html" --compare "$T/b.h5"
# The report runs compare at its default level: its 4-phase rows flagged "differs" must
# be exactly compare's flags at that level (the changed coefficient among them).
$PY - "$T/cmp-default.json" "$T/r.html" "$SET" "$PHASE" "$COEF" <<'PY'
import sys, json, re
J = json.load(open(sys.argv[1]))
want = sorted((r["setting"], r["phase"], r["coefficient"]) for r in J["coefficients"]
              if r["significant"] and r["model"] == "4phase")
assert tuple(sys.argv[3:6]) in want, f"compare at the default level misses the change: {want}"
got = sorted(tuple(m) for m in re.findall(
    r'^<tr><td>4phase</td><td>([^<]*)</td><td>([^<]*)</td><td>([^<]*)</td>.*class="bad">differs',
    open(sys.argv[2]).read(), re.M))
assert got == want, f"the report flags {got}, compare flags {want}"
print(f"the report flags the {len(got)} 4-phase row(s) compare flags at its default level")
PY
echo "ok: compare flags the changed coefficient only (alpha 1e-4); the report shows compare's flags"
