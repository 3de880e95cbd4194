#!/bin/sh
# kneebench export --model extended (kneebench-export(1), EXTENDED MODEL) on a campaign
# with hidden effects: the emulator's world hides a force lag, a Dahl hysteresis and
# mains hum, their sizes drawn from a seed (the world file is gone before diagnose
# runs); kneebench diagnose --save identifies the extended model, export exports it:
# - every run of both dial settings: the exported force and moment reproduce
#   kneebench's own prediction of the extended model (export --reference, kb_ext_predict,
#   which test_extended checks against diagnose's own) with the latch, the lagged force
#   and the Dahl state stepped as kneebench steps them (knee_step), to 1e-12 relative;
# - Jacobians, the new state rows included, against the complex-step twin (1e-10) and
#   central differences (1e-6); -std=c99 -Wall -Wextra -pedantic -Werror, ASan+UBSan;
# - the checks can fail: a Dahl rate or a lag derivative perturbed is caught;
# - the sidecar lists the effects with their parameters, the states, what is left out
#   (mains hum: the sensor's) and why; byte-identical files when exported twice;
# - a stateless extended model (latch fixed, friction, quadratic damping) to opensim: its
#   Lepton expression, evaluated independently (export_opensim.py --check), equals C;
# - MEX (GNU Octave) equals C; MuJoCo after mj_forward equals C (the latch on the knee
#   actuator's activation, the lag and the Dahl state on force-less actuators' activations);
#   opensim refuses the stateful model naming its states; bad input: no /diagnoses, a diagnosis without causes, an unknown dial.
set -eu
. "${KB_SRCDIR:-..}/tests/export_lib.sh"
fail=0
secret=$T/secret
mkdir "$secret" "$T/p"
# hidden sizes from the seed: tau 3-8 ms, Fh 30-60 N, 1/rho 0.25-0.7 mm, hum 5-10 N
awk -v seed="${KB_EXTENDED_SEED:-20261217}" 'BEGIN { srand(seed);
    printf "seed = %d;\nnoise = { position = 1.0e-6; force = 2; };\n", seed % 1000;
    printf "effects = { force_lag = { tau = %.6f; }; hysteresis = { fh = %.3f; rho = %.1f; };\n",
        0.003 + 0.005 * rand(), 30 + 30 * rand(), 1 / (0.00025 + 0.00045 * rand());
    printf "  mains_hum = { a = %.3f; f = 50.0; phi = %.3f; }; };\n", 5 + 5 * rand(), 6 * rand() - 3 }' \
    >"$secret/hidden.world"
./kneebench-profile --out "$T/p" >/dev/null 2>&1
./tests/kb-plan-subset "$T/p/profiles.h5" "$T/plan.h5" F090E090 F000E180
./kneebench-frame --generate "$T/c.h5" --plan "$T/plan.h5" --world "$secret/hidden.world" 2>/dev/null
rm -rf "$secret"
cp "$T/c.h5" "$T/nodiag.h5"
./kneebench-diagnose -q --save "$T/c.h5" >"$T/diagnose.txt"
grep -A4 "^3. The extended model" "$T/diagnose.txt"

# the harness's states: from the generated header
flags() {
    f=
    grep -q "KNEE_IN_Y = " "$1/knee.h" && f="$f -DEXT_LAG"
    grep -q "KNEE_IN_W = " "$1/knee.h" && f="$f -DEXT_DAHL"
    echo "$f"
}
for s in F090E090 F000E180; do
    d=$T/$s
    export_to "$d" extended $s
    fl=$(flags "$d")
    echo "== extended $s (states:$fl)"
    [ -n "$fl" ] || { echo "FAIL: no lag or Dahl state exported"; fail=1; }
    $CC $STRICT $fl -I"$d" -o "$d/h" "$SRC/tests/export_harness.c" "$d/knee.c" "$d/knee_cs.c" -lm
    "$d/h" ref "$d/ref.csv" 1 0 || fail=1
    "$d/h" jac "$d/ref.csv" 1 0 || fail=1
done

d=$T/F090E090
fl=$(flags "$d")
echo "== ASan + UBSan"
$CC $STRICT $fl -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -I"$d" -o "$d/hs" \
    "$SRC/tests/export_harness.c" "$d/knee.c" "$d/knee_cs.c" -lm
"$d/hs" ref "$d/ref.csv" 1 0 >/dev/null || { echo "FAIL: sanitizer run"; fail=1; }

echo "== the checks catch a wrong Dahl rate and a wrong lag derivative"
for m in rho tau; do
    mkdir "$T/mut-$m"
    cp "$d/knee.h" "$d/knee_cs.c" "$d/ref.csv" "$T/mut-$m/"
done
sed 's/^\(        const double rho = \)\([^,]*\),/\1\2 * (1 + 1e-9),/' "$d/knee.c" >"$T/mut-rho/knee.c"
sed 's/^\(    const double tau_lag = \)\(.*\);/\1\2 * (1 + 1e-9);/' "$d/knee.c" >"$T/mut-tau/knee.c"
for m in rho tau; do
    cmp -s "$d/knee.c" "$T/mut-$m/knee.c" && { echo "FAIL: mutation $m not applied"; fail=1; }
    $CC $STRICT $fl -I"$T/mut-$m" -o "$T/mut-$m/h" "$SRC/tests/export_harness.c" "$T/mut-$m/knee.c" "$T/mut-$m/knee_cs.c" -lm
    if "$T/mut-$m/h" ref "$T/mut-$m/ref.csv" 1 0 >/dev/null && "$T/mut-$m/h" jac "$T/mut-$m/ref.csv" 1 0 >/dev/null; then
        echo "FAIL: a perturbed $m passed"
        fail=1
    fi
done

echo "== the sidecar"
$PY - "$d/knee.json" <<'PY' || fail=1
import json, sys
j = json.load(open(sys.argv[1]))
ext = j["extended"]
names = [e["effect"] for e in ext["effects"]]
states = [s["name"] for s in j["states"]]
print("model", j["model"], j["base_model"], "effects", names, "states", states)
print("left out:", ext["left_out"])
ok = j["model"] == "extended" and "force_lag" in names and "hysteresis" in names and states == ["L", "y", "w"]
ok = ok and all(e["parameters"] for e in ext["effects"]) and j["model_group"].startswith("/diagnoses/")
ok = ok and "mains_hum" in ext["left_out"] and "not the knee" in ext["left_out"]
sys.exit(0 if ok else 1)
PY

echo "== --smooth 2: recorded, the moment change reported on every run of the setting"
./kneebench-export "$T/c.h5" --model extended --dial F090E090 --target c --out "$T/smooth" --smooth 2 >"$T/smooth.txt"
grep "RMS M)" "$T/smooth.txt"
[ "$(grep -c "RMS M)" "$T/smooth.txt")" = 3 ] || { echo "FAIL: no moment change per run"; fail=1; }
grep -q '"factor": 2.0' "$T/smooth/knee.json" && grep -q "xd tanh(xd/v0)" "$T/smooth/knee.json" ||
    { echo "FAIL: the smoothing is not in the sidecar"; fail=1; }

echo "== exporting twice gives byte-identical files"
for t in c c-complex mex mujoco; do
    ./kneebench-export "$T/c.h5" -q --model extended --dial F090E090 --target $t --out "$T/twice1" >/dev/null
    ./kneebench-export "$T/c.h5" -q --model extended --dial F090E090 --target $t --out "$T/twice2" >/dev/null
done
diff -r "$T/twice1" "$T/twice2" >/dev/null || { echo "FAIL: two exports differ"; fail=1; }
echo "$(ls "$T/twice1" | wc -l) files identical"

if command -v mkoctfile >/dev/null 2>&1 && command -v octave-cli >/dev/null 2>&1; then
    echo "== MEX (GNU Octave) equals C"
    m=$T/mex
    ./kneebench-export "$T/c.h5" -q --model extended --dial F090E090 --target mex --out "$m" >/dev/null
    $CC $STRICT $fl -I"$m" -o "$m/h" "$SRC/tests/export_harness.c" "$m/knee.c" "$d/knee_cs.c" -lm
    "$m/h" grid "$m"
    (cd "$m" && nice mkoctfile --mex -o knee_mex.mex knee_mex.c knee.c >"$m/build.log" 2>&1) ||
        { cat "$m/build.log"; echo "FAIL: mkoctfile"; fail=1; }
    mex_check "$m" 6 4 nostep || fail=1
else
    echo "(MEX not checked: no mkoctfile/octave-cli)"
fi

if [ -f /usr/include/mujoco/mujoco.h ]; then
    echo "== MuJoCo: the knee actuator and the states' carriers after mj_forward equal C"
    j=$T/mj
    ./kneebench-export "$T/c.h5" -q --model extended --dial F090E090 --target mujoco --out "$j" >/dev/null
    xmllint --noout "$j/knee_actuator.xml" || fail=1
    shank_model "$j/model.xml"
    for def in "" -DKNEE_MJ_EXACT_STEP; do
        $CC -std=gnu99 -Wall -Wextra -Werror -O2 $def -I"$j" -o "$j/check" "$SRC/tests/export_mujoco_check.c" \
            "$j/knee.c" "$j/knee_mujoco.c" -lmujoco -lm
        (cd "$j" && ./check model.xml) || fail=1
    done
else
    echo "(MuJoCo not checked: no libmujoco-dev)"
fi

echo "== a stateless extended model (the latch fixed, friction and quadratic damping) to opensim"
# made from the saved diagnosis: its stateful causes replaced by stateless ones
cp "$T/c.h5" "$T/stateless.h5"
$PY - "$T/stateless.h5" <<'PY'
import h5py, sys
with h5py.File(sys.argv[1], "r+") as f:
    x = f["diagnoses/4phase/extended"]
    x.attrs["effects"] = "coulomb_friction,quadratic_damping"
    del x["effects"]
    e = x.create_group("effects")
    e.create_group("coulomb_friction").attrs.update({"Fc": 30.0, "vc": 2.5e-3})
    e.create_group("quadratic_damping").attrs.update(
        {"q_stance_flexion": 8e4, "q_swing_flexion": 0.0, "q_extension": 2e4, "q_hyperextension": 0.0})
PY
o=$T/osim
for t in opensim c; do
    ./kneebench-export "$T/stateless.h5" -q --model extended --dial F090E090 --latch 0 --target $t --out "$o" || fail=1
done
$PY "$SRC/tests/export_opensim.py" --check "$o" 1 || fail=1

# refusals and bad input: expect STATUS WORDS... -- ARGS
expect() {
    want=$1 words=$2
    shift 2
    rc=0
    ./kneebench-export "$@" 2>"$T/err" >/dev/null || rc=$?
    msg=$(cat "$T/err")
    ok=1
    [ "$rc" = "$want" ] || ok=0
    for w in $words; do
        echo "$msg" | grep -q -- "$w" || ok=0
    done
    echo "exit $rc: $(echo "$msg" | cut -c1-150)"
    [ $ok = 1 ] || { echo "FAIL: want exit $want and the words '$words'"; fail=1; }
}
echo "== refusals and bad input"
expect 2 "stateful lagged Dahl latch" "$T/c.h5" --model extended --dial F090E090 --target opensim --out "$T/r1"
[ ! -e "$T/r1/knee_forceset.xml" ] || { echo "FAIL: a refused export wrote files"; fail=1; }
expect 3 "no./diagnoses" "$T/nodiag.h5" --model extended --dial F090E090 --target c --out "$T/r3"
expect 3 "F180E000 F090E090" "$T/c.h5" --model extended --dial F180E000 --target c --out "$T/r4"
expect 2 "refit" "$T/c.h5" --model extended --dial F090E090 --target c --out "$T/r5" --smooth 2 --refit
# a diagnosis that named no cause (its extended model is the base): made from the saved one
cp "$T/c.h5" "$T/nocause.h5"
$PY - "$T/nocause.h5" <<'PY'
import h5py, sys
with h5py.File(sys.argv[1], "r+") as f:
    x = f["diagnoses/4phase/extended"]
    x.attrs["effects"] = ""
    del x["effects"]
    x.create_group("effects")
PY
expect 3 "no.cause --model.4phase" "$T/nocause.h5" --model extended --dial F090E090 --target c --out "$T/r6"
exit $fail
