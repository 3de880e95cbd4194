#!/bin/sh
# kneebench-diagnose at its command line: --help/--version, exit codes for bad usage
# and bad data, the SPEC §8 JSON keys, --save read back with h5dump, --plot files.
set -u
B=${KB_BUILDDIR:-.}
T=${TMPDIR:-/tmp}/diagcli.$$
mkdir -p "$T"
trap 'rm -rf "$T"' EXIT
fail=0
expect() { # expect CODE WHAT CMD...
    want=$1 what=$2
    shift 2
    "$@" >"$T/out" 2>"$T/err"
    rc=$?
    if [ $rc -ne "$want" ]; then
        echo "FAIL $what: exit $rc, want $want"; sed 's/^/   | /' "$T/err" | head -5; fail=1
    else
        echo "ok   $what (exit $rc)"
    fi
}
D="$B/kneebench-diagnose"
expect 0 "--help" "$D" --help
grep -q "usage: kneebench diagnose" "$T/out" || { echo "FAIL --help text"; fail=1; }
expect 0 "--version" "$D" --version
expect 2 "no file" "$D"
expect 2 "unknown model" "$D" --model 3phase x.h5
expect 2 "unknown effect" "$D" --effects warp_drive x.h5
expect 3 "missing file" "$D" "$T/none.h5"
grep -q "none.h5" "$T/err" || { echo "FAIL missing-file message names the file"; fail=1; }

# a small campaign: two dial settings of the profile plan, the clean world with noise
"$B/kneebench-profile" --out "$T/prof" >/dev/null 2>&1 || { echo "FAIL profile"; exit 1; }
"$B/tests/kb-plan-subset" "$T/prof/profiles.h5" "$T/plan.h5" F000E000 F090E090 || exit 1
printf 'seed = 9;\nnoise = { position = 1.0e-6; force = 4.0; };\n' >"$T/w.world"
"$B/kneebench-frame" --generate "$T/c.h5" --plan "$T/plan.h5" --world "$T/w.world" >/dev/null 2>&1 ||
    { echo "FAIL generate"; exit 1; }
expect 3 "unknown --validate run" "$D" -q --validate F000E000_brisk "$T/c.h5"
grep -q "F000E000_brisk" "$T/err" || { echo "FAIL message names the run"; fail=1; }
expect 0 "json" "$D" -q --json --save --plot "$T/plots" "$T/c.h5"
python3 - "$T/out" <<'PY' || fail=1
import json, sys
d = json.load(open(sys.argv[1]))
for k in ("base_model", "causes", "runs", "confounded", "tested", "extended_model", "where_wrong"):
    assert k in d, k
assert d["base_model"] == "4phase"
assert d["causes"] == [], d["causes"]          # nothing hidden
assert len(d["runs"]) == 6
for r in d["runs"]:
    for w in ("before", "after"):
        for m in ("ME", "RMSE", "R2"):
            assert isinstance(r[w][m], float), (r["id"], w, m)
print("ok   JSON contract: base_model, causes (empty), runs with before/after ME, RMSE, R2")
PY
n=$(h5dump -a /diagnoses/4phase/n_causes "$T/c.h5" 2>/dev/null | sed -n 's/^ *(0): *//p')
[ "$n" = "0" ] && echo "ok   --save: /diagnoses/4phase/n_causes = 0" || { echo "FAIL --save n_causes '$n'"; fail=1; }
h5dump -d /diagnoses/4phase/after_RMSE "$T/c.h5" >/dev/null 2>&1 || { echo "FAIL --save after_RMSE"; fail=1; }
[ "$(ls "$T/plots"/*.png 2>/dev/null | wc -l)" -eq 6 ] && echo "ok   --plot: 6 figures" || { echo "FAIL --plot"; fail=1; }
expect 0 "text report" "$D" -q "$T/c.h5"
grep -q "none: nothing the model gets wrong" "$T/out" || { echo "FAIL text says none"; fail=1; }

# the demo's world (the built-in default: 13 ms force lag, 50 ms latch delay, beta
# -0.08 /s, 45 N of 50 Hz hum) on the same two dial settings: exactly those four, the
# hum where it is (a refinement once moved it to a noise peak at 60 Hz)
"$B/kneebench-frame" --generate "$T/d.h5" --plan "$T/plan.h5" >/dev/null 2>&1 || { echo "FAIL generate default"; exit 1; }
expect 0 "default world" "$D" -q --json "$T/d.h5"
python3 - "$T/out" <<'PY' || fail=1
import json, sys
d = json.load(open(sys.argv[1]))
c = {x["effect"]: x["parameters"] for x in d["causes"]}
assert sorted(c) == ["force_lag", "latch_delay", "mains_hum", "viscosity_drift"], sorted(c)
assert abs(c["mains_hum"]["f"] - 50) < 0.05 and abs(c["mains_hum"]["A"] - 45) < 0.15 * 45, c["mains_hum"]
assert abs(c["force_lag"]["tau"] - 0.013) < 0.1 * 0.013, c["force_lag"]
assert abs(c["viscosity_drift"]["beta"] + 0.08) < 0.15 * 0.08, c["viscosity_drift"]
print("ok   default world: force_lag, latch_delay, viscosity_drift, mains_hum at 50 Hz")
PY
# the specimen bound (kneebench-diagnose(1), Specimen bounds): a hidden inertia drawn
# from a seed is named on the campaign as generated; with /metadata/specimen saying the
# moving parts weigh a tenth of it, the same data may not name it (2 x mass + 1 kg)
seed=${KB_SEED:-$(od -An -N2 -tu2 /dev/urandom | tr -d ' ')}
m=$(python3 -c "import random; print(round(random.Random($seed).uniform(8, 20), 3))")
echo "     inertia seed $seed: m = $m kg (KB_SEED=$seed reproduces)"
printf 'seed = %s;\nnoise = { position = 1.0e-6; force = 4.0; };\neffects = { inertia = { m = %s; }; };\n' \
    "$seed" "$m" >"$T/m.world"
"$B/kneebench-frame" --generate "$T/m.h5" --plan "$T/plan.h5" --world "$T/m.world" >/dev/null 2>&1 ||
    { echo "FAIL generate inertia"; exit 1; }
cp "$T/m.h5" "$T/light.h5"
python3 - "$T/light.h5" "$m" <<'PY' || fail=1
import h5py, sys
with h5py.File(sys.argv[1], "r+") as f:
    f.require_group("metadata/specimen").attrs["moving_mass_kg"] = float(sys.argv[2]) / 10
PY
for f in m light; do
    expect 0 "hidden inertia, $f" "$D" -q --json "$T/$f.h5"
    cp "$T/out" "$T/$f.json"
done
python3 - "$T/m.json" "$T/light.json" "$m" <<'PY' || fail=1
import json, sys
heavy, light, m = json.load(open(sys.argv[1])), json.load(open(sys.argv[2])), float(sys.argv[3])
named = lambda d: {x["effect"]: x["parameters"] for x in d["causes"]}
h, l = named(heavy), named(light)
assert "inertia" in h and abs(h["inertia"]["m"] - m) < 0.1 * m, h
assert "inertia" not in l, l
print(f"ok   specimen bound: inertia {h['inertia']['m']:.2f} kg named without it, refused with moving_mass_kg {m/10:.2f}")
PY

exit $fail
