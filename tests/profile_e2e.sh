#!/bin/sh
# End-to-end: run `kneebench profile` as a user would (through the front program) and
# read every output back with Debian's python3-h5py (tests/read_profiles.py): the
# default campaign, then non-default settings and a user slow table, which must be
# recorded in the file.
set -u
B=${KB_BUILDDIR:-.}
S=${KB_SRCDIR:-.}
T=${TMPDIR:-/tmp}
# Debian's interpreter first: a pyenv or venv python3 on PATH may lack h5py.
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
$PY -c 'import h5py, numpy' 2>/dev/null || { echo "SKIP: python3-h5py not installed"; exit 77; }
fail=0

"$B/kneebench" profile --out "$T/out" >"$T/summary.txt" 2>"$T/stderr.txt"
rc=$?
cat "$T/summary.txt"
[ $rc -eq 0 ] || { echo "FAIL: default run exited $rc"; cat "$T/stderr.txt"; exit 1; }
grep -q "fast: only" "$T/stderr.txt" || { echo "FAIL: no dwell warning for fast on stderr"; fail=1; }
if grep -q "slow: only" "$T/stderr.txt"; then echo "FAIL: dwell warning for slow"; fail=1; fi
$PY "$S/tests/read_profiles.py" "$T/out" "$T/summary.txt" || fail=1

# Non-default settings, a user-supplied slow table (Winter's shape, 3 rows of comments
# removed: a different file that must be named in angles_source).
grep -v '^#' "$S/profiles/data/winter-natural-knee.csv" >"$T/slow.csv"
"$B/kneebench" profile --out "$T/out2" --ac 0.032 --ab 0.16 --rate 500 --cycles 3 --hold 0.25 \
    --floor 1 --angles "slow=$T/slow.csv" >"$T/summary2.txt" 2>&1
rc=$?
[ $rc -eq 0 ] || { echo "FAIL: settings run exited $rc"; cat "$T/summary2.txt"; exit 1; }
$PY "$S/tests/read_profiles.py" "$T/out2" "$T/summary2.txt" --ac 0.032 --ab 0.16 --rate 500 \
    --cycles 3 --hold 0.25 --floor 1 --slow-table "$T/slow.csv" || fail=1
grep -q "angles slow   $T/slow.csv" "$T/summary2.txt" || { echo "FAIL: summary does not name the slow table"; fail=1; }

[ $fail -eq 0 ] && echo "profile_e2e: ok"
exit $fail
