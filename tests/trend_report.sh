#!/bin/sh
# The report's trend section and compare --start/--end (issue 23 item 6), from the
# user's side, on 1500-cycle runs recorded through the emulated frame (kneebench frame
# --generate, a one-run plan of kb-plan-long) with sensor noise:
#  - a run whose world wears: a step of -20 % in one phase's damping at a cycle in
#    720..780 (phase, cycle and noise drawn from the seed; the world file is never
#    shown to report or compare). Wanted: the trend section, its one change on that
#    coefficient at the right cycle (+-3 blocks), every trend number of the HTML
#    (data-v) equal to kneebench trend --json's on the same file (1e-9 relative), its
#    figure a PNG; compare --start 300 --end 300 flags that coefficient alone, with
#    the seeded size within 3 %;
#  - its stationary twin (another noise seed): the section says no change, no change
#    table, compare flags nothing;
#  - a third run drifts instead (that damping -10 % over 1200 cycles from a cycle in
#    250..350): the report marks one drift with its slope, equal to trend --json's;
#  - short runs: 29 cycles (under 3 blocks of 10) get no section, no heading and no
#    link; 30 cycles get it;
#  - bad options: a part longer than half the run, an unknown run, two files with
#    --start, --end without --start: a clear error and a non-zero exit.
# compare's flags are Bonferroni at family-wise alpha: at its default 0.01 one stationary
# run in a hundred flags an unchanged coefficient by design (seed 114: stance_flexion k;
# over 201 stationary records the coefficients' z have sd 0.95 and 1 record flagged, so
# the standard errors times kappa are honest). The exact-flag checks run at alpha 1e-4
# (|z| > 4.46 over the 12 coefficients; compare_campaigns.sh does the same); the step's
# z is 250 or more.
set -eu
. "${KB_SRCDIR:-..}/tests/seed_lib.sh"
. "${KB_SRCDIR:-..}/tests/trend_lib.sh"
printf 'seed = %s;\nnoise = { position = 1e-6; force = 2.0; };\n' "$SEED" >"$T/stat.world"
printf 'seed = %s;\nnoise = { position = 1e-6; force = 2.0; };\neffects = { wear = { dc = %s; phases = ["%s"]; t0 = %s; }; };\n' \
    "$((SEED + 1))" "$($PY -c "print(-0.2 * $C)")" "$PHASE" "$T0" >"$T/step.world"
D0=$((250 + SEED % 101))
printf 'seed = %s;\nnoise = { position = 1e-6; force = 2.0; };\neffects = { wear = { dc = %s; phases = ["%s"]; t0 = %s; ramp = %s; }; };\n' \
    "$((SEED + 2))" "$($PY -c "print(-0.1 * $C)")" "$PHASE" "$($PY -c "print((181 + $D0 * 412) / 361.4)")" \
    "$($PY -c "print(1200 * 412 / 361.4)")" >"$T/drift.world"
for w in stat step drift; do
    ./kneebench-frame --generate "$T/$w.h5" --plan "$T/long.h5" --world "$T/$w.world" 2>/dev/null
    ./kneebench-report -q --no-diagnose "$T/$w.h5" -o "$T/$w.html"
    ./kneebench-trend --json "$T/$w.h5" >"$T/$w.trend.json"
    ./kneebench-compare --json --alpha 1e-4 --start 300 --end 300 "$T/$w.h5" >"$T/$w.cmp.json"
done
for n in 29 30; do
    ./tests/kb-plan-long "$T/p/profiles.h5" "$T/short$n.plan.h5" F090E090_normal $n
    ./kneebench-frame --generate "$T/short$n.h5" --plan "$T/short$n.plan.h5" --world "$T/stat.world" 2>/dev/null
    ./kneebench-report -q --no-diagnose "$T/short$n.h5" -o "$T/short$n.html"
done
# bad options: exit status and message (one row each: legend = name|exit|want in stderr|args)
bad=0
while IFS='|' read -r name code want args; do
    [ -n "$name" ] || continue
    rc=0
    eval ./kneebench-compare $args >/dev/null 2>"$T/err" || rc=$?
    if [ "$rc" != "$code" ]; then
        echo "FAIL: compare $args ($name) exited $rc, want $code"
        bad=1
    elif ! grep -q -- "$want" "$T/err"; then
        echo "FAIL: compare $args ($name) did not say '$want': $(cat "$T/err")"
        bad=1
    else
        echo "bad options ($name): $(cat "$T/err")"
    fi
done <<ROWS
part over half the run|2|at most half|--start 751 "$T/step.h5"
end over half the run|2|at most half|--start 300 --end 800 "$T/step.h5"
unknown run|2|no run 'F000E000_slow'|--start 300 --run F000E000_slow "$T/step.h5"
two files|2|give one campaign file|--start 300 "$T/step.h5" "$T/stat.h5"
end without start|2|--end needs --start|--end 300 "$T/step.h5" "$T/stat.h5"
too short for the scatter|2|at least 2 blocks|--start 15 "$T/step.h5"
not a number|2|not a number of cycles|--start 3x "$T/step.h5"
ROWS
$PY - "$T" "$PHASE" "$AT" "$bad" <<'PY'
import base64, json, re, sys
from html.parser import HTMLParser
T, phase, at, fails = sys.argv[1], sys.argv[2], int(sys.argv[3]), []
if sys.argv[4] != "0":
    fails.append("a bad option was not refused clearly (above)")

class Keys(HTMLParser):
    """every data-key/data-v of a report, its h2 ids and its figures' src"""
    def __init__(self):
        super().__init__()
        self.v, self.h2, self.img = {}, [], {}
    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "data-key" in a:
            self.v[a["data-key"]] = float(a["data-v"])
        if tag == "h2":
            self.h2.append(a.get("id"))
        if tag == "img":
            self.img[a.get("id")] = a.get("src", "")

def parse(name):
    k = Keys()
    k.feed(open(f"{T}/{name}.html").read())
    return k

def close(a, b):
    return abs(a - b) <= 1e-9 * max(abs(b), 1e-300)

for w in ("stat", "step", "drift"):
    k, J = parse(w), json.load(open(f"{T}/{w}.trend.json"))
    run = J["run"]
    if "trend" not in k.h2:
        fails.append(f"{w}: 1500 cycles and no trend section")
        continue
    png = k.img.get("fig-trend-0", "")
    if not png.startswith("data:image/png;base64,") or base64.b64decode(png.split(",", 1)[1])[:8] != b"\x89PNG\r\n\x1a\n":
        fails.append(f"{w}: the trend figure is not a PNG")
    # every trend number of the HTML against trend --json
    want = {f"tr:{run}:h": J["cusum"]["h"]}
    for i, b in enumerate(J["blocks"]):
        want[f"tr:{run}:block:{i}:rmse_N"] = b["rmse_N"]
        for ph, c in b["coefficients"].items():
            for q, v in c.items():
                want[f"tr:{run}:block:{i}:{ph}:{q}"] = v
    for i, c in enumerate(J["changes"]):
        for q in ("cycle", "detected_cycle", "before", "se_before", "after", "se_after", "relative_change",
                  "slope_per_cycle", "se_slope_per_cycle", "end_cycle"):
            if q in c:
                want[f"tr:{run}:change:{i}:{q}"] = c[q]
    got = {q: v for q, v in k.v.items() if q.startswith("tr:")}
    missing = [q for q in want if q not in got]
    extra = [q for q in got if q not in want]
    worst = max(abs(got[q] - want[q]) / max(abs(want[q]), 1e-300) for q in want if q in got)
    print(f"{w}: {len(got)} trend numbers in the report, largest relative difference from trend --json {worst:.1e}")
    if missing or extra or any(not close(got[q], want[q]) for q in want if q in got):
        fails.append(f"{w}: report differs from trend --json (missing {missing[:3]}, extra {extra[:3]}, worst {worst:.2e})")
    changes = sorted({q.split(":")[3] for q in got if ":change:" in q})
    html = open(f"{T}/{w}.html").read()
    cmp = json.load(open(f"{T}/{w}.cmp.json"))
    sig = [(r["phase"], r["coefficient"]) for r in cmp["coefficients"] if r["significant"]]
    print(f"{w}: compare --start 300 --end 300: {cmp['significant']} significant (|z| > {cmp['z_threshold']:.3f}): {sig}")
    if w == "drift":
        kinds = [(c["phase"], c["coefficient"], c["kind"]) for c in J["changes"]]
        print(f"drift: -10 % in {phase} c over 1200 cycles; the report marks {kinds}, slope "
              f"{got.get(f'tr:{run}:change:0:slope_per_cycle', float('nan')):.4g} per cycle")
        if kinds != [(phase, "c", "drift")] or f"tr:{run}:change:0:slope_per_cycle" not in got or ">drift<" not in html:
            fails.append(f"drift: want one drift of {phase}.c with its slope in the report, have {kinds}")
        continue
    if w == "stat":
        if changes or "No change detected." not in html or "trend-changes" in html:
            fails.append(f"stat: the stationary run shows changes {changes}")
        if sig:
            fails.append(f"stat: compare flags {sig} on the stationary run")
        continue
    ch = J["changes"]
    print(f"step: -20 % in {phase} c at cycle {at}; the report marks {[(c['phase'], c['coefficient'], c['cycle'], round(c['relative_change'], 4)) for c in ch]}")
    if len(ch) != 1 or (ch[0]["phase"], ch[0]["coefficient"]) != (phase, "c") or abs(got[f"tr:{run}:change:0:cycle"] - at) > 30:
        fails.append(f"step: want one change of {phase}.c at cycle {at} +- 30 in the report, have {ch}")
    if sig != [(phase, "c_Ns_per_m")]:
        fails.append(f"step: compare flags {sig}, want {phase} c_Ns_per_m alone")
    row = [r for r in cmp["coefficients"] if (r["phase"], r["coefficient"]) == (phase, "c_Ns_per_m")][0]
    rel = row["relative_change"]
    print(f"step: compare: {phase} c {row['a']:.6g} -> {row['b']:.6g} ({100 * rel:+.2f} %, z {row['z']:.1f}, kappa {row['kappa']:.2f})")
    if abs(rel / -0.2 - 1) > 0.03:
        fails.append(f"step: compare's change {rel:.4f}, want -0.2 within 3 %")
for n, want in ((29, False), (30, True)):
    k, html = parse(f"short{n}"), open(f"{T}/short{n}.html").read()
    has = "trend" in k.h2 or 'href="#trend"' in html or any(q.startswith("tr:") for q in k.v)
    print(f"{n} cycles: trend section {'present' if has else 'absent'}")
    if has != want:
        fails.append(f"{n} cycles: trend section {'present' if has else 'absent'}, want {'present' if want else 'absent'}")
    if want and "Too few blocks for the detector" not in html:
        fails.append(f"{n} cycles: the section does not say the detector had too few blocks")
for f in fails:
    print("FAIL: " + f)
sys.exit(1 if fails else 0)
PY
