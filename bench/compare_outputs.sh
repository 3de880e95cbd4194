#!/bin/bash
# compare_outputs.sh OLD_BUILD NEW_BUILD [SRCDIR]: the outputs of two builds on the same
# inputs — the demo campaign (default world), EMPS and the MR damper (identify,
# diagnose, export, report) — must be identical apart from provenance (commit, time,
# command line, version string, the temporary directory). Used to show a refactor
# changes no behaviour (issue 22, item 6). Exit 0: identical; 1: they differ (diff
# printed); 77: inputs missing. Campaign and CSV inputs are made once, by OLD, so both
# builds read the same bytes.
set -u
OLD=$(cd "$1" && pwd) NEW=$(cd "$2" && pwd)
S=$(cd "${3:-$(dirname "$0")/..}" && pwd)
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
mkdir -p "$T/in" "$T/old" "$T/new"

# inputs, made once
"$OLD/kneebench-profile" --out "$T/in/prof" >/dev/null 2>&1 &&
    "$OLD/kneebench-frame" --generate "$T/in/c.h5" --plan "$T/in/prof/profiles.h5" >/dev/null 2>&1 ||
    { echo "cannot make the demo campaign"; exit 1; }
E=${KB_EMPS_DIR:-$S/../shared/datasets/emps}
M=${KB_MR_DIR:-$S/../shared/datasets/mr-damper}
[ -f "$E/emps_train.csv" ] && [ -f "$M/v0_e1_1.csv" ] || { echo "EMPS or MR damper data missing"; exit 77; }

# provenance out: commits, times, command lines, versions, the temporary paths
scrub() {
    sed -E -e "s#$T/(old|new)#DIR#g" -e "s#$OLD|$NEW#BUILD#g" \
        -e 's/\b[0-9a-f]{40}(-dirty)?\b/COMMIT/g' -e 's/\b[0-9a-f]{12}(-dirty)?\b/COMMIT/g' -e 's/[0-9]{4}-[0-9]{2}-[0-9]{2}[T ][0-9:.]+Z?/TIME/g' \
        -e 's/(kneebench|version)[ "=:]+[0-9][0-9A-Za-z.+~-]*/\1 VERSION/g' \
        -e 's/("?command_line"?[^"]*")[^"]*"/\1CMD"/g' \
        -e 's/(in|took) [0-9.]+ ?(s|ms)\b/\1 N s/g'
}

run_all() { # BUILD OUT
    local B=$1 O=$2
    cp "$T/in/c.h5" "$O/c.h5"
    "$B/kneebench-identify" -q --save "$O/c.h5" >"$O/identify.txt" 2>&1
    "$B/kneebench-identify" --format json "$O/c.h5" >"$O/identify.json" 2>&1
    "$B/kneebench-diagnose" -q --save "$O/c.h5" >"$O/diagnose.txt" 2>&1
    "$B/kneebench-diagnose" -q --json "$O/c.h5" >"$O/diagnose.json" 2>&1
    for m in 4phase extended; do
        for t in c mex mujoco c-complex; do
            "$B/kneebench-export" "$O/c.h5" -q --model $m --dial F090E090 --target $t --out "$O/exp-$m-$t" \
                >"$O/exp-$m-$t.log" 2>&1
        done
        "$B/kneebench-export" "$O/c.h5" -q --model $m --dial F090E090 --target opensim --latch 1 \
            --out "$O/exp-$m-opensim" >"$O/exp-$m-opensim.log" 2>&1
    done
    "$B/kneebench-report" -q "$O/c.h5" -o "$O/report.html" >"$O/report.log" 2>&1
    "$B/kneebench-import" -q -o "$O/emps.h5" "$E/emps_train.csv" "$E/emps_pulses.csv" >"$O/emps-import.log" 2>&1
    "$B/kneebench-diagnose" -q --model linear --validate emps_pulses "$O/emps.h5" >"$O/emps.txt" 2>&1
    "$B/kneebench-diagnose" -q --json --model linear --validate emps_pulses "$O/emps.h5" >"$O/emps.json" 2>&1
    "$B/kneebench-import" -q -o "$O/mr.h5" "$M"/v0_e*_1.csv >"$O/mr-import.log" 2>&1
    "$B/kneebench-diagnose" -q --model linear --validate v0_e5_1 "$O/mr.h5" >"$O/mr.txt" 2>&1
    "$B/kneebench-diagnose" -q --json --model linear "$O/mr.h5" >"$O/mr-folds.json" 2>&1
    "$B/kneebench-info" "$O/c.h5" >"$O/info.txt" 2>&1
    rm -f "$O"/*.h5
}
run_all "$OLD" "$T/old" &
run_all "$NEW" "$T/new"
wait
n=0 bad=0
for f in $(cd "$T/old" && find . -type f | sort); do
    n=$((n + 1))
    if [ ! -f "$T/new/$f" ]; then echo "only in the old build: $f"; bad=$((bad + 1)); continue; fi
    diff -u --label "old/$f" --label "new/$f" <(scrub <"$T/old/$f") <(scrub <"$T/new/$f") || bad=$((bad + 1))
done | head -300
bad=$(for f in $(cd "$T/old" && find . -type f); do
    cmp -s <(scrub <"$T/old/$f") <(scrub <"$T/new/$f" 2>/dev/null) || echo x; done | wc -l)
n=$(find "$T/old" -type f | wc -l)
[ "$(find "$T/new" -type f | wc -l)" = "$n" ] || { echo "compare_outputs: the builds wrote different files"; bad=$((bad + 1)); }
echo "compare_outputs: $n files, $bad differ (provenance aside)"
[ "$bad" = 0 ]
