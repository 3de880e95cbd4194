#!/bin/sh
# The README's worked example: identify a campaign, export the 4-phase knee of every dial
# setting as C, simulate the swing phase with each (swing.c, GSL), print the table of peak
# swing flexion and draw the figure (swing_plot.c, PLplot).
#
#   docs/examples/swing.sh OUTDIR [CAMPAIGN.h5]
#
# Without a campaign it makes one with the frame emulator (27 runs). Run from the build
# tree (the kneebench-* programs are found there) or with them on PATH.
set -eu
OUT=$1
H5=${2:-}
EX=$(cd "$(dirname "$0")" && pwd)
CC=${CC:-cc}
mkdir -p "$OUT"
kb() { if [ -x "./kneebench-$1" ]; then p=./kneebench-$1; else p=kneebench-$1; fi; shift; "$p" "$@"; }
if [ -z "$H5" ]; then
    H5=$OUT/campaign.h5
    kb profile --out "$OUT/profiles" >/dev/null 2>&1
    kb frame --generate "$H5" --plan "$OUT/profiles/profiles.h5" 2>/dev/null
    kb identify -q --save "$H5" >/dev/null
fi
GSL="$(pkg-config --cflags --libs gsl)"
$CC -O2 $(pkg-config --cflags plplot) -o "$OUT/swing_plot" "$EX/swing_plot.c" $(pkg-config --libs plplot)
printf '| dial | peak flexion, latch set | at | peak flexion, latch not set | at |\n|---|---|---|---|---|\n' >"$OUT/table.md"
for f in 000 090 180; do
    for e in 000 090 180; do
        s=F${f}E${e} d=$OUT/$s
        kb export "$H5" -q --model 4phase --dial $s --target c --out "$d" >/dev/null
        $CC -std=c99 -O2 -I"$d" -o "$d/swing" "$EX/swing.c" "$d/knee.c" $GSL -lm
        "$d/swing" --latch 1 >"$d/latch1.csv" 2>"$d/latch1.txt"
        "$d/swing" --latch 0 >"$d/latch0.csv" 2>"$d/latch0.txt"
        set -- $(head -1 "$d/latch1.txt") && p1=$4 t1=$7
        set -- $(head -1 "$d/latch0.txt") && p0=$4 t0=$7
        printf '| %s | %s deg | %s s | %s deg | %s s |\n' $s $p1 $t1 $p0 $t0 >>"$OUT/table.md"
    done
done
"$OUT/swing_plot" "$OUT/swing.png" "F000E090" "$OUT/F000E090/latch1.csv" "F090E090" "$OUT/F090E090/latch1.csv" \
    "F180E090" "$OUT/F180E090/latch1.csv" "F090E090, latch not set" "$OUT/F090E090/latch0.csv"
cat "$OUT/table.md"
