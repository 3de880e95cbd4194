#!/bin/sh
# Every bad input of `kneebench profile`: the documented exit code (kneebench(1):
# 1 cannot write, 2 bad command line or setting, 3 bad table), a message that says
# what is wrong, and no output files written.
set -u
B=${KB_BUILDDIR:-.}
S=${KB_SRCDIR:-.}
T=${TMPDIR:-/tmp}
P="$B/kneebench-profile"
fail=0
n=0

# expect CODE PATTERN ARGS...: run, compare exit code, grep stderr for PATTERN.
expect() {
    want=$1 pat=$2
    shift 2
    n=$((n + 1))
    rm -rf "$T/o"
    "$P" "$@" >"$T/stdout" 2>"$T/stderr"
    rc=$?
    if [ $rc -ne "$want" ]; then
        echo "FAIL: '$*' exited $rc, want $want"; cat "$T/stderr"; fail=1; return
    fi
    if ! grep -q -- "$pat" "$T/stderr"; then
        echo "FAIL: '$*': stderr lacks '$pat':"; cat "$T/stderr"; fail=1; return
    fi
    if [ "$want" -ne 0 ] && [ -e "$T/o/profiles.h5" ]; then
        echo "FAIL: '$*' failed but wrote profiles.h5"; fail=1; return
    fi
    echo "ok: $* -> $rc: $(head -n 1 "$T/stderr")"
}

expect 2 "rate 0 Hz: must be positive" --out "$T/o" --rate 0
expect 2 "rate -5 Hz: must be positive" --out "$T/o" --rate -5
expect 2 "--rate 'fast': not a number" --out "$T/o" --rate fast
expect 2 "must be shorter than ab" --out "$T/o" --ac 0.2 --ab 0.15
expect 2 "must be shorter than ab" --out "$T/o" --ac 0.15
expect 2 "lengths must be positive" --out "$T/o" --ac 0
expect 2 "lengths must be positive" --out "$T/o" --ab -0.1
expect 2 "cycles 0" --out "$T/o" --cycles 0
expect 2 "hold -1 s" --out "$T/o" --hold -1
expect 2 "unknown option" --out "$T/o" --bogus
expect 2 "missing value" --out "$T/o" --rate
expect 2 "unexpected argument 'extra'" --out "$T/o" extra
expect 2 "is not CADENCE=FILE" --out "$T/o" --angles brisk=x.csv
expect 2 "is not CADENCE=FILE" --out "$T/o" --angles "$T/x.csv"

# Tables: missing file, and a NaN cell (file and line named).
expect 3 "$T/none.csv: cannot open" --out "$T/o" --angles "slow=$T/none.csv"
sed 's/^40,7.72,/40,nan,/' "$S/profiles/data/winter-natural-knee.csv" >"$T/nan.csv"
line=$(grep -n '^40,nan' "$T/nan.csv" | cut -d: -f1)
expect 3 "$T/nan.csv:$line: knee angle is NaN" --out "$T/o" --angles "fast=$T/nan.csv"
sed 's/^64,52.05,/64,152.05,/' "$S/profiles/data/winter-natural-knee.csv" >"$T/big.csv"
expect 3 "big.csv:[0-9]*: knee angle 152.05 deg is outside" --out "$T/o" --angles "normal=$T/big.csv"
grep -v '^100,' "$S/profiles/data/winter-natural-knee.csv" >"$T/short.csv"
expect 3 "must cover 0...100" --out "$T/o" --angles "normal=$T/short.csv"

# Unwritable output folder: below a regular file (works as root too), a regular file,
# and (not as root, who may write anywhere) a read-only folder.
: >"$T/plain"
expect 1 "cannot create the output folder" --out "$T/plain/sub"
expect 1 "not a folder" --out "$T/plain"
if [ "$(id -u)" -ne 0 ]; then
    mkdir -p "$T/ro" && chmod 555 "$T/ro"
    expect 1 "not writable" --out "$T/ro"
    chmod 755 "$T/ro"
fi

# --help and --version succeed and print to stdout.
"$P" --help >"$T/help" 2>&1 && grep -q "usage: kneebench profile" "$T/help" || { echo "FAIL: --help"; fail=1; }
"$P" --version | grep -q "^kneebench-profile (kneebench) " || { echo "FAIL: --version"; fail=1; }

[ $fail -eq 0 ] && echo "profile_errors: $n cases ok"
exit $fail
