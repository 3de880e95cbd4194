#!/bin/sh
# kneebench-identify refuses bad campaign files with exit status 3 and a message that
# names the run and the dataset (SPEC §5): missing dataset, mistyped dataset, unequal
# lengths, NaN, an empty run, a dial setting without a normal run to fit, a run without
# the fit cycle. The bad files are made from a good one with h5py (python3-h5py).
# Then files whose datasets claim more than they store (refused before allocating), a
# recovered run without samples (left out with a warning), runs too short to use, for
# identify and diagnose alike (kneebench-file(5) READERS).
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

# ---- Files that lie about what they hold, and runs a crash left short (issue 16) ----
# Drawn from a seed (printed: KB_SEED=N reproduces a failure): which run and dataset
# lie, and by how much. The files stay small on disk: the lie is the extent.
SEED=${KB_SEED:-$(od -An -N2 -tu2 /dev/urandom | tr -d ' ')}
echo "seed $SEED (KB_SEED=$SEED reproduces)"
$PY - "$T" "$SEED" <<'PY'
import sys, shutil, random, h5py, numpy as np
T, seed = sys.argv[1], int(sys.argv[2])
rnd = random.Random(seed)
RUNS = ["runs/F090E000_slow", "runs/F090E000_normal", "runs/F090E000_fast"]
DSETS = ["time", "position_cmd", "position", "force", "phase", "cycle", "flags"]
def make(case, fn):
    p = f"{T}/{case}.h5"
    shutil.copy(f"{T}/good.h5", p)
    with h5py.File(p, "r+") as f:
        fn(f)
def replace(g, name, **kw):
    u = g[name].attrs["units"]; del g[name]
    g.create_dataset(name, **kw); g[name].attrs["units"] = u
# A claim the file cannot back: a chunked, deflated dataset resized far beyond what was
# written (HDF5 would read the unwritten chunks as fill values), or a contiguous one
# never written at all. Between 100x the run and the reader's 1e8 limit.
R, D = rnd.choice(RUNS), rnd.choice(DSETS)
claim = rnd.randrange(300000, 99999999)
with open(f"{T}/claim.txt", "w") as o:
    print(R.split("/")[1], D, claim, file=o)
def claimed_chunked(f):
    x = f[R][D][:]
    replace(f[R], D, data=x, maxshape=(None,), chunks=(4096,), compression="gzip", shuffle=True)
    f[R][D].resize((claim,))
def claimed_contiguous(f):
    replace(f[R], D, shape=(claim,), dtype=f[R][D].dtype)
# What a crash before the first flush leaves after kneebench recover: the recorder's
# layout (chunked, unlimited, length 0), status "incomplete".
def empty_run(g):
    for name in DSETS:
        replace(g, name, shape=(0,), maxshape=(None,), chunks=(4096,), dtype=g[name].dtype)
    g.attrs["status"] = "incomplete"; g.attrs["recovered"] = "2026-12-16T00:00:00Z"
E = rnd.choice(["runs/F090E000_slow", "runs/F090E000_fast"])
with open(f"{T}/empty.txt", "w") as o:
    print(E.split("/")[1], file=o)
def recovered(f): empty_run(f[E])
def allempty(f):
    for r in RUNS: empty_run(f[r])
# Runs too short for the velocity estimate: one sample (complete: bad data), and a
# few samples of an aborted run (left out).
S = rnd.choice(RUNS)
with open(f"{T}/short.txt", "w") as o:
    print(S.split("/")[1], file=o)
def cut(g, n):
    for name in DSETS:
        x = g[name][:n]; replace(g, name, data=x)
def onesample(f): cut(f[S], 1)
def shortaborted(f):
    cut(f["runs/F090E000_fast"], rnd.randrange(2, 9)); f["runs/F090E000_fast"].attrs["status"] = "aborted"
# diagnose: a short first run and a NaN in the last: the first bad run is named.
def firstbad(f):
    cut(f["runs/F090E000_slow"], 1); f["runs/F090E000_fast"]["force"][10] = np.nan
for case, fn in (("claimed_chunked", claimed_chunked), ("claimed_contiguous", claimed_contiguous),
                 ("recovered", recovered), ("allempty", allempty), ("onesample", onesample),
                 ("shortaborted", shortaborted), ("firstbad", firstbad)):
    make(case, fn)
PY
read -r CR CD CN <"$T/claim.txt"
read -r ER <"$T/empty.txt"
read -r SR <"$T/short.txt"
ls -l "$T/claimed_chunked.h5" "$T/claimed_contiguous.h5" | awk '{print "     " $5 " bytes " $9}'
# Refused before allocating for the claim: the message says the claim is not stored
# (before: 4.6 GB and 33 s for a 99 999 999 claim, then "time does not increase").
expect claimed_chunked 3 "$CR" "'$CD' claims $CN entries" "chunks" "stored"
expect claimed_contiguous 3 "$CR" "'$CD' claims $CN entries" "more than the whole file holds"
# A recovered run without samples: left out with a warning, in the notes and in JSON.
expect recovered 0 "warning" "$ER (incomplete) left out" "empty"
grep -q "Note: run $ER (incomplete) left out" "$T/recovered.out" || { echo "FAIL recovered: no note in the tables"; fail=1; }
./kneebench-identify --format json "$T/recovered.h5" 2>/dev/null | $PY -c '
import json, sys
j = json.load(sys.stdin); lo = j["left_out"]
assert any(sys.argv[1] in m and "empty" in m for m in lo), lo
runs = {a["run"] for m in j["models"] for s in m["settings"] for a in s["accuracy"]}
assert sys.argv[1] not in runs and len(runs) == 2, runs' "$ER" && echo "ok   recovered: JSON left_out names it, 2 runs used" ||
    { echo "FAIL recovered: JSON"; fail=1; }
expect allempty 3 "no run" "left out"
# moment reads the saved models, not the runs: a recovered file serves it too.
cp "$T/recovered.h5" "$T/recmodel.h5"
if ./kneebench-identify -q --save "$T/recmodel.h5" >/dev/null 2>&1 &&
    ./kneebench-moment "$T/recmodel.h5" >"$T/moment.out" 2>"$T/moment.err"; then
    echo "ok   moment on a recovered file: $(grep -m1 moment "$T/moment.out")"
else
    echo "FAIL moment on a recovered file: $(cat "$T/moment.err")"; fail=1
fi
expect onesample 3 "$SR" "1 sample" "needs at least"
expect shortaborted 0 "warning" "F090E000_fast (aborted) left out" "needs at least"

# diagnose: the same rules (exit 3, or left out with a warning), and the first bad run
# is the one refused, before the others are read.
dexpect() {
    case=$1 want=$2
    shift 2
    set +e
    ./kneebench-diagnose --effects inertia "$T/$case.h5" >"$T/$case.dout" 2>"$T/$case.derr"
    rc=$?
    set -e
    if [ "$rc" != "$want" ]; then
        echo "FAIL diagnose $case: exit $rc, want $want"; tail -3 "$T/$case.derr"; fail=1; return
    fi
    for p in "$@"; do
        if ! grep -qF -- "$p" "$T/$case.derr"; then
            echo "FAIL diagnose $case: stderr lacks '$p':"; tail -3 "$T/$case.derr"; fail=1; return
        fi
    done
    echo "ok   diagnose $case: $(grep -E 'error|warning' "$T/$case.derr" | head -c 300)"
}
dexpect claimed_chunked 3 "'$CD' claims $CN entries"
dexpect onesample 3 "$SR" "1 sample"
dexpect firstbad 3 F090E000_slow "1 sample"
grep -q F090E000_fast "$T/firstbad.derr" && { echo "FAIL diagnose firstbad: read past the first bad run"; fail=1; }
dexpect recovered 0 "warning" "$ER (incomplete) left out"
dexpect allempty 3 "no runs"
exit $fail
