#!/bin/sh
# Each program's wall time, CPU time and peak resident memory (ru_maxrss, /usr/bin/time)
# on the 27-run campaign: profile, frame --generate, import, identify (both models),
# diagnose (every SPEC §7 effect), moment. Targets to compare with: identify <= 100 ms,
# diagnose <= 10 s, every program < 50 MB (daemon and emulator: bench/acquisition.sh).
# Figures only; CPU time is the figure to compare on a loaded machine.
set -u
B=${KB_BUILDDIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
m() {
    label=$1
    shift
    /usr/bin/time -f "%e %U %S %M" -o "$T/t" "$@" >"$T/out" 2>&1 || { echo "$label: failed: $(tail -n 2 "$T/out")"; return; }
    read -r e u s k <"$T/t"
    printf '%-34s %7.2f s wall %7.2f s CPU %6.1f MB peak\n' "$label" "$e" "$(echo "$u + $s" | bc)" "$(echo "scale=1; $k / 1024" | bc)"
}
m "kneebench profile" "$B/kneebench-profile" --out "$T/p"
m "kneebench frame --generate (27)" "$B/kneebench-frame" --generate "$T/c.h5" --plan "$T/p/profiles.h5"
/usr/bin/python3 - "$T/c.h5" "$T/run.csv" <<'PY'
import sys, h5py
g = h5py.File(sys.argv[1], "r")["runs/F090E000_normal"]
with open(sys.argv[2], "w") as f:
    f.write("time_s,position_m,force_N\n")
    for t, x, F in zip(g["time"][:], g["position"][:], g["force"][:]):
        f.write("%.9g,%.9g,%.9g\n" % (t, x, F))
PY
m "kneebench import (1 run CSV)" "$B/kneebench-import" -o "$T/i.h5" "$T/run.csv"
for rep in 1 2 3; do m "kneebench identify --model both" "$B/kneebench-identify" --model both "$T/c.h5"; done
m "kneebench identify --save" "$B/kneebench-identify" --save "$T/c.h5"
m "kneebench moment" "$B/kneebench-moment" "$T/c.h5"
m "kneebench diagnose (all effects)" "$B/kneebench-diagnose" "$T/c.h5"
echo "(BLAS: $(readlink -f /usr/lib/x86_64-linux-gnu/libblas.so.3 2>/dev/null))"
