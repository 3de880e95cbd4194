#!/bin/sh
# kneebench-identify refuses bad campaign files with exit status 3 and a message that
# names the run and the dataset (SPEC §5): missing dataset, mistyped dataset, unequal
# lengths, NaN, an empty run, a dial setting without a normal run to fit, a run without
# the fit cycle. The bad files are made from a good one with h5py (python3-h5py).
set -eu
T=${TMPDIR:-/tmp}
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
tests/kb-gen-identify --out "$T/good.h5" --settings F090E000 >/dev/null
fail=0

# expect CASE STATUS PATTERN...: the run of identify on $T/CASE.h5 exits STATUS and its
# stderr matches every PATTERN (fixed strings).
expect() {
    case=$1 want=$2
    shift 2
    set +e
    ./kneebench-identify "$T/$case.h5" >"$T/$case.out" 2>"$T/$case.err"
    rc=$?
    set -e
    if [ "$rc" != "$want" ]; then
        echo "FAIL $case: exit $rc, want $want"; cat "$T/$case.err"; fail=1; return
    fi
    for p in "$@"; do
        if ! grep -qF -- "$p" "$T/$case.err"; then
            echo "FAIL $case: stderr lacks '$p':"; cat "$T/$case.err"; fail=1; return
        fi
    done
    echo "ok   $case: $(head -c 300 "$T/$case.err")"
}

$PY - "$T" <<'PY'
import sys, shutil, h5py, numpy as np
T = sys.argv[1]
def make(case, fn):
    p = f"{T}/{case}.h5"
    shutil.copy(f"{T}/good.h5", p)
    with h5py.File(p, "r+") as f:
        fn(f)
R = "runs/F090E000_slow"
def missing(f): del f[R]["position"]
def mistyped(f):
    del f[R]["cycle"]; f[R]["cycle"] = np.array(["x"] * len(f[R]["time"]), dtype="S1")
def unequal(f):
    x = f[R]["force"][:-5]; del f[R]["force"]; f[R]["force"] = x; f[R]["force"].attrs["units"] = "N"
def nan(f):
    f[R]["force"][100] = np.nan
def empty(f):
    for name in ("time", "position_cmd", "position", "force", "phase"):
        d = f[R][name]; u = d.attrs["units"]; del f[R][name]
        f[R].create_dataset(name, shape=(0,), dtype="f8"); f[R][name].attrs["units"] = u
    for name, dt in (("cycle", "i4"), ("flags", "u2")):
        u = f[R][name].attrs["units"]; del f[R][name]
        f[R].create_dataset(name, shape=(0,), dtype=dt); f[R][name].attrs["units"] = u
def nonormal(f): del f["runs/F090E000_normal"]
def nocycle(f): f["runs/F090E000_fast"]["cycle"][:] = np.minimum(f["runs/F090E000_fast"]["cycle"][:], 1)
def aborted(f):
    nocycle(f); f["runs/F090E000_fast"].attrs["status"] = "aborted"
for case, fn in (("missing", missing), ("mistyped", mistyped), ("unequal", unequal), ("nan", nan),
                 ("empty", empty), ("nonormal", nonormal), ("nocycle", nocycle), ("aborted", aborted)):
    make(case, fn)
PY

expect missing 3 F090E000_slow position
expect mistyped 3 F090E000_slow cycle
expect unequal 3 F090E000_slow force
expect nan 3 F090E000_slow force
expect empty 3 F090E000_slow empty
expect nonormal 3 F090E000 "no normal run" F090E000_slow F090E000_fast
expect nocycle 3 F090E000_fast cycle "gait cycle 2"
# An aborted run that stopped before cycle 2 is left out with a warning, not an error.
expect aborted 0 "warning" F090E000_fast aborted "left out"
grep -q "Note: run F090E000_fast (aborted) left out" "$T/aborted.out" || { echo "FAIL aborted: no note in the tables"; fail=1; }
# Not a campaign file at all, and a missing file.
echo "time_s,position_m" >"$T/notes.h5"
expect notes 3 notes.h5
set +e
./kneebench-identify "$T/nosuch.h5" 2>"$T/nosuch.err"; rc=$?
set -e
[ "$rc" = 3 ] && grep -qF nosuch.h5 "$T/nosuch.err" && echo "ok   nosuch" || { echo "FAIL nosuch: $rc"; fail=1; }
# Usage errors exit 2.
set +e
./kneebench-identify --model 3phase "$T/good.h5" 2>/dev/null; rc=$?
set -e
[ "$rc" = 2 ] && echo "ok   usage" || { echo "FAIL usage: exit $rc"; fail=1; }
# The good file still works.
./kneebench-identify -q "$T/good.h5" >/dev/null || { echo "FAIL good file"; fail=1; }
exit $fail
