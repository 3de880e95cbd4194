#!/bin/sh
# kneebench-import end to end: the EMPS benchmark CSVs (24841 rows each, 1 kHz) into a
# new campaign file, checked with h5py (row count, rate, attributes, values, units);
# appending; run metadata and cycle boundaries from the command line; column mapping;
# malformed CSVs refused with exit 3 and a message naming file, line and column.
set -eu
T=${TMPDIR:-/tmp}
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
S=${KB_SRCDIR:-..}
EMPS=${KB_EMPS_DIR:-$S/../shared/datasets/emps}
fail=0

if [ -f "$EMPS/emps_train.csv" ]; then
    ./kneebench-import -q -o "$T/emps.h5" --replace "$EMPS/emps_train.csv" --cadence pulses --column position_cmd_m=reference_m \
        "$EMPS/emps_pulses.csv"
    $PY - "$T/emps.h5" "$EMPS" <<'PY'
import sys, h5py, numpy as np
path, emps = sys.argv[1:]
with h5py.File(path, "r") as f:
    assert f.attrs["format"] == "kneebench" and int(f.attrs["format_version"]) == 2
    assert list(f["runs"]) == ["emps_pulses", "emps_train"] or sorted(f["runs"]) == ["emps_pulses", "emps_train"]
    for run, cad, src in (("emps_train", "normal", "emps_train.csv"), ("emps_pulses", "pulses", "emps_pulses.csv")):
        g = f["runs"][run]
        raw = np.loadtxt(f"{emps}/{src}", delimiter=",", comments="#", skiprows=3)
        assert raw.shape[0] == 24841, raw.shape
        assert g["time"].shape == (24841,), (run, g["time"].shape)
        assert abs(g.attrs["rate_hz"] - 1000.0) < 1e-6, g.attrs["rate_hz"]
        assert g.attrs["cadence"] == cad and int(g.attrs["cycles"]) == 1 and g.attrs["status"] == "complete"
        assert int(g.attrs["dial_flexion"]) == 0 and int(g.attrs["dial_extension"]) == 0
        assert abs(g.attrs["cycle_period_s"] - 24.84) < 1e-9
        assert g.attrs["imported_from"].endswith(src)
        assert (g["cycle"][:] == 0).all() and g["cycle"].dtype == np.int32
        assert np.array_equal(g["time"][:], raw[:, 0] - raw[0, 0])
        assert np.array_equal(g["position"][:], raw[:, 1]) and np.array_equal(g["force"][:], raw[:, 3])
        want_cmd = raw[:, 2] if run == "emps_pulses" else raw[:, 1]
        assert np.array_equal(g["position_cmd"][:], want_cmd), run
        for name, u in (("time", "s"), ("position", "m"), ("force", "N"), ("position_cmd", "m")):
            assert g[name].attrs["units"] == u
print("emps ok")
PY
    # identify takes the imported runs whole (cycles = 1): n = 24841 on both.
    ./kneebench-identify --model linear --format json "$T/emps.h5" >"$T/emps.json"
    $PY -c "
import json,sys
J=json.load(open('$T/emps.json'))
acc=J['models'][0]['settings'][0]['accuracy']
assert sorted(a['n'] for a in acc)==[24841,24841], acc
assert [a['fitted_on'] for a in acc if a['cadence']=='normal']==[True]
print('identify on EMPS ok')"
else
    echo "EMPS CSVs not found in $EMPS: that part skipped"
fi

# Append to an existing file, metadata and cycle boundaries from the command line.
printf '# measured elsewhere\ntime_s,extra,position_m,force_N\n' >"$T/a.csv"
$PY -c "
import math
for i in range(400):
    t=0.5+i/200; print(f'{t:.6f},x{i},{0.01*math.sin(t):.9f},{100*math.cos(t):.6f}')" >>"$T/a.csv"
rm -f "$T/c.h5"
./kneebench-import -q -o "$T/c.h5" --dial-flexion 90 --dial-extension 180 --cadence slow --run knee1 \
    --cycle-starts 0.5,1.0,1.5,2.0 "$T/a.csv"
./kneebench-import -q -o "$T/c.h5" --run knee2 "$T/a.csv"
$PY - "$T/c.h5" <<'PY'
import sys, h5py, numpy as np
with h5py.File(sys.argv[1], "r") as f:
    g = f["runs/knee1"]
    assert int(g.attrs["dial_flexion"]) == 90 and int(g.attrs["dial_extension"]) == 180 and g.attrs["cadence"] == "slow"
    assert int(g.attrs["cycles"]) == 3 and abs(g.attrs["cycle_period_s"] - 0.5) < 1e-12
    c = g["cycle"][:]
    assert (c[:100] == 0).all() and (c[100:200] == 1).all() and (c[200:300] == 2).all() and (c[300:] == -1).all(), c
    assert abs(g["phase"][50] - 0.5) < 1e-9 and abs(g.attrs["rate_hz"] - 200) < 1e-9
    assert g["time"][0] == 0.0
    assert sorted(f["runs"]) == ["knee1", "knee2"] and int(f["runs/knee2"].attrs["cycles"]) == 1
print("append ok")
PY
# The same run id twice is refused, naming the run.
set +e
./kneebench-import -q -o "$T/c.h5" --run knee1 "$T/a.csv" 2>"$T/dup.err"; rc=$?
set -e
if [ $rc -eq 0 ] || ! grep -q knee1 "$T/dup.err"; then echo "FAIL duplicate run: exit $rc"; cat "$T/dup.err"; fail=1; fi

# Malformed CSVs: exit 3, message "FILE:LINE: column N (name) ...".
. "$S/tests/import_lib.sh"
bad notnum '# c\ntime_s,position_m,force_N\n0,0.1,1\n0.001,abc,2\n' "notnum.csv:4:" "column 2 (position_m)" "'abc'"
bad fields 'time_s,position_m,force_N\n0,0.1,1\n0.001,0.2\n' "fields.csv:3:" "2 fields" "3 columns"
bad nocol 'time_s,pos,force_N\n0,0.1,1\n' "nocol.csv:1:" "position_m"
bad notime 'time_s,position_m,force_N\n0,0.1,1\n0.002,0.1,1\n0.001,0.1,1\n' "notime.csv:4:" "column 1 (time_s)" "does not increase"
bad nan 'time_s,position_m,force_N\n0,0.1,1\n0.001,0.1,nan\n' "nan.csv:3:" "column 3 (force_N)"
bad empty '# nothing\n' "empty.csv" "no header"
bad onerow 'time_s,position_m,force_N\n0,0.1,1\n' "onerow.csv" "1 data rows"
set +e
./kneebench-import -q -o "$T/bad.h5" "$T/nosuch.csv" 2>"$T/nosuch.err"; rc=$?
./kneebench-import -q "$T/a.csv" 2>/dev/null; rc2=$?
set -e
[ $rc -eq 3 ] && grep -qF nosuch.csv "$T/nosuch.err" || { echo "FAIL missing csv: exit $rc"; fail=1; }
[ $rc2 -eq 2 ] || { echo "FAIL no -o: exit $rc2, want 2"; fail=1; }
exit $fail
