#!/bin/sh
# identify (both models, 27 runs) against a reference with Debian's numpy: the same
# design matrices solved by numpy.linalg.lstsq; times, peak memory and ratios.
# Targets to compare with: identify <= 100 ms, < 50 MB. Figures only.
set -u
B=${KB_BUILDDIR:-.}
S=${KB_SRCDIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
PY=/usr/bin/python3
"$B/kneebench-profile" --out "$T/p" >/dev/null 2>&1 &&
    "$B/kneebench-frame" --generate "$T/c.h5" --plan "$T/p/profiles.h5" >/dev/null 2>&1 ||
    { echo "cannot make the campaign"; exit 1; }
best=""; mem=""
for rep in 1 2 3 4 5; do
    /usr/bin/time -f "%e %M" -o "$T/t" "$B/kneebench-identify" --model both "$T/c.h5" >/dev/null 2>&1 ||
        { echo "kneebench identify failed"; exit 1; }
    set -- $(cat "$T/t")
    if [ -z "$best" ] || [ "$(echo "$1 < $best" | bc)" = 1 ]; then best=$1; fi
    mem=$2
done
echo "kneebench identify --model both (27 runs): best of 5 ${best} s wall, peak RSS $((mem / 1024)) MB"
"$B/bench/dump_design" "$T/c.h5" "$T/design.h5" | tee "$T/c.txt"
"$PY" "$S/bench/numpy_ref.py" "$T/design.h5" | tee "$T/np.txt"
/usr/bin/time -f "%e %M" -o "$T/t" "$PY" "$S/bench/numpy_ref.py" "$T/design.h5" >/dev/null 2>&1
set -- $(cat "$T/t")
echo "numpy reference process: ${1} s wall (with interpreter start and imports), peak RSS $(($2 / 1024)) MB"
csolve=$(sed -n 's/.*: \([0-9.]*\) s$/\1/p' "$T/c.txt")
nptotal=$(sed -n 's/.*total \([0-9.]*\) s;.*/\1/p' "$T/np.txt")
npsolve=$(sed -n 's/.*solve \([0-9.]*\) s,.*/\1/p' "$T/np.txt")
echo "ratio identify (whole program: read, velocity, latch, design, solve, metrics) / numpy (read + lstsq): $(echo "scale=2; $best / $nptotal" | bc)"
echo "ratio C solve / numpy solve (same matrices): $(echo "scale=2; $csolve / $npsolve" | bc)"
