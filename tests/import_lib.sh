# Shared by the kneebench-import tests (sourced, POSIX sh; T and fail set by the test).
# bad NAME CONTENT PATTERN...: CONTENT (printf format) as $T/NAME.csv must be refused
# with exit 3 and a message holding every PATTERN; a miss sets fail=1.
bad() {
    name=$1 content=$2
    shift 2
    printf "$content" >"$T/$name.csv"
    set +e
    ./kneebench-import -q -o "$T/bad.h5" --replace "$T/$name.csv" 2>"$T/$name.err"
    rc=$?
    set -e
    if [ $rc -ne 3 ]; then echo "FAIL $name: exit $rc, want 3"; cat "$T/$name.err"; fail=1; return; fi
    for p in "$@"; do
        grep -qF -- "$p" "$T/$name.err" || { echo "FAIL $name: no '$p' in:"; cat "$T/$name.err"; fail=1; return; }
    done
    echo "ok   $name: $(cat "$T/$name.err")"
}
