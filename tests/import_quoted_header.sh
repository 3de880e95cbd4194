#!/bin/sh
# kneebench-import: a header whose first and last cells are quoted ("time_s",...,"force_N",
# as spreadsheets export it) is read; the line-level trim used to take those two quotes
# for a pair around the whole line and then miss the time_s column.
B=${KB_BUILDDIR:-.}
T=${TMPDIR:-/tmp}
printf '# exported\n"time_s", "position_m", "force_N"\n0.0,0.001,10\n0.0025,0.0011,11\n0.005,0.0012,12\n' >"$T/q.csv"
"$B/kneebench-import" -q -o "$T/q.h5" "$T/q.csv" || { echo "FAIL: quoted header refused"; exit 1; }
n=$(python3 -c 'import h5py,sys; print(h5py.File(sys.argv[1])["runs/q/force"].shape[0])' "$T/q.h5") || exit 1
[ "$n" = 3 ] || { echo "FAIL: $n samples, want 3"; exit 1; }
echo "ok: quoted header imported, $n samples"
