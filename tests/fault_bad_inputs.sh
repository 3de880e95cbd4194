#!/bin/bash
# fault_bad_inputs — damaged files handed to the programs (docs/RELIABILITY.md): a
# truncated and a non-HDF5 plan to kneebenchd, a truncated campaign to identify and to
# diagnose, a binary angle table to profile, a binary config to kneebenchd. Each must be
# refused with a message naming the file, never a crash, and the daemon must not get as
# far as the frame (none runs). Exit codes as the programs document them: 3 for a file
# that is not what it should be, a truncated HDF5 file included (HDF5 reports it as an
# open failure; the message hints at kneebench recover).
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

# expect WANT FILE_IN_MESSAGE CMD...: exit code WANT and the file named on stderr.
expect() {
    local want=$1 name=$2 rc
    shift 2
    "$@" >"$T/out.txt" 2>"$T/err.txt"
    rc=$?
    [ "$rc" -eq "$want" ] || fail "$* exited $rc, want $want: $(head -c 400 "$T/err.txt")"
    grep -q -- "$name" "$T/err.txt" || fail "$*: the message does not name $name: $(head -c 400 "$T/err.txt")"
    ok "exit $rc: $(grep -m1 -- "$name" "$T/err.txt" | cut -c1-160)"
}

# random_bytes N SALT: N bytes drawn from the seed (printed: KB_SEED=N reproduces a failure)
SEED=${KB_SEED:-$(od -An -N2 -tu2 /dev/urandom | tr -d ' ')}
echo "seed $SEED"
random_bytes() {
    "$PY" -c 'import random, sys
r = random.Random(int(sys.argv[1]) * 7 + int(sys.argv[3]))
sys.stdout.buffer.write(r.randbytes(int(sys.argv[2])))' "$SEED" "$1" "$2"
}

make_plan "$T/plan"
PLAN="$T/plan/profiles.h5"
size=$(stat -c %s "$PLAN")
head -c $((size / 2)) "$PLAN" >"$T/half-plan.h5"
printf 'percent,deg\n0,1\n' >"$T/text-plan.h5"
random_bytes 4096 1 >"$T/random.conf"
# A closed port: if the daemon got past the plan it would fail to connect (exit 4), not 3.
expect 3 half-plan.h5 "$B/kneebenchd" --foreground --frame 127.0.0.1:9 --plan "$T/half-plan.h5" -o "$T/o1.h5"
expect 3 text-plan.h5 "$B/kneebenchd" --foreground --frame 127.0.0.1:9 --plan "$T/text-plan.h5" -o "$T/o2.h5"
expect 2 random.conf "$B/kneebenchd" --foreground --config "$T/random.conf"
[ ! -e "$T/o1.h5" ] && [ ! -e "$T/o2.h5" ] || fail "a refused plan left an output file"

"$B/kneebench-frame" --generate "$T/c.h5" --plan "$PLAN" >/dev/null 2>&1 || fail "generate"
size=$(stat -c %s "$T/c.h5")
head -c $((size * 2 / 3)) "$T/c.h5" >"$T/cut.h5"
expect 3 cut.h5 "$B/kneebench-identify" "$T/cut.h5"
if [ -x "$B/kneebench-diagnose" ]; then
    expect 3 cut.h5 "$B/kneebench-diagnose" "$T/cut.h5"
fi
random_bytes 5000 2 >"$T/noise.h5"
expect 3 noise.h5 "$B/kneebench-identify" "$T/noise.h5"
random_bytes 3000 3 >"$T/noise.csv"
expect 3 noise.csv "$B/kneebench-profile" --angles "normal=$T/noise.csv" --out "$T/p2"
echo PASS
