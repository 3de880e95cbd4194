#!/bin/bash
# meta_campaign — what was tested travels with the data (kneebench-file(5), /metadata):
#  A. kneebenchd with a config holding specimen = {...}; test = {...}; and --meta on
#     the command line records a campaign whose /metadata h5py reads: config values,
#     --meta overriding the config, numbers as numbers (moving_mass_kg, stroke_m);
#  B. a bad metadata value in the config stops the daemon with exit 2 naming file and
#     line before the frame is touched;
#  C. a version-1 file (no /metadata, format_version 1, as older kneebench and users'
#     scripts wrote) still identifies and diagnoses, with the same numbers as the
#     version-2 file it came from.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

make_plan "$T/plan" --cycles 1 --hold 0.2
PLAN=$T/plan/profiles.h5
cat >"$T/meta.conf" <<CONF
plan = "$PLAN";
specimen = {
  model = "Mauch S-N-S";
  serial = "SNS-0042";
  moving_mass_kg = 0.35;
  stroke_m = 0.023;
  oil_temperature_C = 22;
  dials_as_set = "F90 E0 as marked";
};
test = {
  operator = "from the config";
  lab = "Gait lab 2";
  load_cell_calibrated = "2026-06-01";
  humidity_pct = 40;
};
CONF
start_frame frameA --listen 127.0.0.1:0 --clock lockstep
start_daemon metaA --lockstep -c "$T/meta.conf" --frame "127.0.0.1:$FRAME_PORT" -o "$T/m.h5" \
    --runs F000E000_normal,F000E000_fast --run-dir "$T/runA" --meta operator="J. Doe" --meta specimen.condition=new ||
    fail "daemon did not start ($DAEMON_RC)"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "daemon exit $DAEMON_RC"
"$PY" - "$T/m.h5" <<'PY' || fail "metadata in the recorded campaign"
import sys, h5py, numpy as np
with h5py.File(sys.argv[1], "r") as f:
    assert int(f.attrs["format_version"]) == 2
    sp, te = dict(f["metadata/specimen"].attrs), dict(f["metadata/test"].attrs)
    assert sp["model"] == "Mauch S-N-S" and sp["serial"] == "SNS-0042", sp
    assert sp["moving_mass_kg"] == 0.35 and sp["stroke_m"] == 0.023 and sp["oil_temperature_C"] == 22.0, sp
    assert isinstance(sp["stroke_m"], (float, np.floating)), type(sp["stroke_m"])
    assert sp["condition"] == "new" and sp["dials_as_set"] == "F90 E0 as marked", sp
    assert te["operator"] == "J. Doe", te          # --meta over the config
    assert te["lab"] == "Gait lab 2" and te["humidity_pct"] == "40", te   # a free key: kept as a string
    assert sorted(f["runs"]) == ["F000E000_fast", "F000E000_normal"]
print("campaign metadata ok")
PY
ok "A: config specimen/test and --meta in the campaign, read by h5py"

printf 'plan = "%s";\nspecimen = {\n  moving_mass_kg = "heavy";\n};\n' "$PLAN" >"$T/bad.conf"
"$B/kneebenchd" -f --lockstep -c "$T/bad.conf" --frame "127.0.0.1:$FRAME_PORT" -o "$T/bad.h5" \
    --run-dir "$T/runA" >"$T/bad.out" 2>&1
rc=$?
[ $rc -eq 2 ] || fail "bad metadata: exit $rc, want 2 ($(cat "$T/bad.out"))"
grep -q "bad.conf:3:" "$T/bad.out" && grep -q "moving_mass_kg" "$T/bad.out" ||
    fail "bad metadata message: $(cat "$T/bad.out")"
[ ! -e "$T/bad.h5" ] || fail "bad metadata: a campaign file was created"
ok "B: $(head -1 "$T/bad.out")"

# C: version 1. A whole emulated campaign (fast: --generate), then made version 1.
"$B/kneebench-frame" --generate "$T/v2.h5" --plan "$PLAN" --seed 7 >"$T/gen.log" 2>&1 || fail "frame --generate"
cp "$T/v2.h5" "$T/v1.h5"
"$PY" - "$T/v1.h5" <<'PY' || fail "making a version-1 file"
import sys, h5py
with h5py.File(sys.argv[1], "r+") as f:
    f.attrs["format_version"] = 1
    if "metadata" in f:
        del f["metadata"]
PY
for v in v1 v2; do
    "$B/kneebench-identify" --format json "$T/$v.h5" >"$T/$v.ident.json" || fail "identify on the $v file"
    "$B/kneebench-diagnose" --json "$T/$v.h5" >"$T/$v.diag.json" || fail "diagnose on the $v file"
done
"$PY" - "$T" <<'PY' || fail "version-1 results differ"
import sys, json
d = sys.argv[1]
a, b = json.load(open(f"{d}/v1.ident.json")), json.load(open(f"{d}/v2.ident.json"))
strip = lambda j: {k: v for k, v in j.items() if k not in ("file", "created")}
assert strip(a) == strip(b), "identify differs between version 1 and 2"
a, b = json.load(open(f"{d}/v1.diag.json")), json.load(open(f"{d}/v2.diag.json"))
assert strip(a) == strip(b), "diagnose differs between version 1 and 2"
print("version 1 identifies and diagnoses like version 2")
PY
ok "C: a version-1 file identifies and diagnoses"
