#!/bin/sh
# identify's time and peak memory on a 27-run campaign (9 dial settings x 3 cadences,
# five gait cycles each, 361.4 Hz; made by the emulated frame when the profile plan can
# be built, else by tests/kb-gen-identify). Prints figures, never pass/fail: the machine
# is shared, so compare runs on the same machine only.
set -u
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
B=${KB_BUILDDIR:-.}
if "$B/kneebench-profile" --out "$T/prof" >/dev/null 2>&1 &&
   "$B/kneebench-frame" --generate "$T/c.h5" --plan "$T/prof/profiles.h5" >/dev/null 2>&1; then
    src="kneebench frame --generate (default world, thesis profiles)"
else
    "$B/tests/kb-gen-identify" --out "$T/c.h5" >/dev/null || { echo "cannot make the campaign"; exit 1; }
    src="tests/kb-gen-identify (Table 2 truth)"
fi
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
echo "campaign: $src, $(du -k "$T/c.h5" | cut -f1) kB"

# One measurement: wall time [s] and peak resident memory [kB] of one identify run.
measure() {
    if [ -x /usr/bin/time ]; then
        /usr/bin/time -f "%e %M" -o "$T/time.txt" "$@" >/dev/null 2>&1
        cat "$T/time.txt"
    else
        $PY -c '
import resource, subprocess, sys, time
t = time.monotonic(); subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print(f"{time.monotonic() - t:.2f}", resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)' "$@"
    fi
}

for args in "" "--cycles all" "--save" "--plot $T/plots"; do
    best= mem=
    for rep in 1 2 3 4 5; do
        set -- $(measure "$B/kneebench-identify" $args "$T/c.h5")
        case $best in "") best=$1 ;; *) best=$(echo "$best $1" | awk '{print ($2 < $1) ? $2 : $1}') ;; esac
        mem=$2
    done
    label=$(echo "${args:-(tables only)}" | sed "s|$T/plots|DIR|")
    printf 'identify %-16s best of 5: %6s s wall, peak RSS %6s kB\n' "$label" "$best" "$mem"
done
