#!/bin/sh
# kneebench export --target c (kneebench-export(1)) against kneebench itself, on every
# run of a campaign (27 runs, 9 dial settings, 2phase and 4phase):
# - the exported force and moment reproduce kneebench's own prediction (kneebench
#   export --reference: kb_model.c and kb_geometry.c, an independent code path) with the
#   latch stepped the same way, to 1e-12 relative to the run's largest value;
# - the analytic Jacobians agree with the complex-step twin to 1e-10 and with central
#   differences to 1e-6 (tests/export_harness.c says how each is scaled);
# - the code builds with -std=c99 -Wall -Wextra -pedantic -Werror, and under ASan+UBSan;
# - the checks can fail: a Jacobian entry or a coefficient perturbed is caught;
# - the angle map (--angle-sign -1 --angle-offset 5) is honoured.
set -eu
. "${KB_SRCDIR:-..}/tests/export_lib.sh"
campaign
fail=0
# the harness is compiled once (against the first export's header: the enums are the
# same for every 2- and 4-phase export), the generated code per export
HARNESS=
build() { # DIR [CFLAGS...]
    d=$1
    shift
    if [ -z "$HARNESS" ] || [ $# -gt 0 ]; then
        $CC $STRICT "$@" -I"$d" -c -o "$d/harness.o" "$SRC/tests/export_harness.c"
        [ $# -gt 0 ] || HARNESS=$d/harness.o
    fi
    h=${HARNESS:-$d/harness.o}
    [ $# -gt 0 ] && h=$d/harness.o
    $CC $STRICT "$@" -I"$d" -o "$d/h" "$h" "$d/knee.c" "$d/knee_cs.c" -lm
}
for m in 4phase 2phase; do
    for f in 000 090 180; do
        for e in 000 090 180; do
            s=F${f}E${e} d=$T/$m-$s
            export_to "$d" $m $s
            build "$d"
            echo "== $m $s"
            "$d/h" ref "$d/ref.csv" 1 0 || fail=1
            "$d/h" jac "$d/ref.csv" 1 0 || fail=1
        done
    done
done

echo "== angle map: sign -1, offset 5 deg"
d=$T/signed
export_to "$d" 4phase F090E090 --angle-sign -1 --angle-offset 5
build "$d"
"$d/h" ref "$d/ref.csv" -1 0.087266462599716474 || fail=1
"$d/h" jac "$d/ref.csv" -1 0.087266462599716474 || fail=1
grep -q "theta = -1\*q + 0.0872664625997164" "$d/knee.h" || { echo "FAIL: the header does not state the angle map"; fail=1; }

echo "== ASan + UBSan"
d=$T/4phase-F090E090
build "$d" -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
"$d/h" ref "$d/ref.csv" 1 0 >/dev/null || { echo "FAIL: sanitizer run"; fail=1; }
"$d/h" jac "$d/ref.csv" 1 0 >/dev/null || { echo "FAIL: sanitizer run"; fail=1; }

echo "== the checks catch a wrong Jacobian entry and a wrong coefficient"
mkdir "$T/mut1" "$T/mut2"
cp "$d"/knee.h "$d"/knee_cs.c "$d/ref.csv" "$T/mut1/"
cp "$d"/knee.h "$d"/knee_cs.c "$d/ref.csv" "$T/mut2/"
sed 's/^\(        jac\[1\] = \)/\11.000001 * /' "$d/knee.c" >"$T/mut1/knee.c"
sed 's/^\(    const double stance_flexion_c = \)\(.*\);/\1\2 * (1 + 1e-11);/' "$d/knee.c" >"$T/mut2/knee.c"
cmp -s "$d/knee.c" "$T/mut1/knee.c" && { echo "FAIL: mutation 1 not applied"; fail=1; }
cmp -s "$d/knee.c" "$T/mut2/knee.c" && { echo "FAIL: mutation 2 not applied"; fail=1; }
build "$T/mut1"
build "$T/mut2"
if "$T/mut1/h" jac "$T/mut1/ref.csv" 1 0 >/dev/null; then echo "FAIL: a wrong Jacobian entry passed"; fail=1; fi
if "$T/mut2/h" ref "$T/mut2/ref.csv" 1 0 >/dev/null; then echo "FAIL: a wrong coefficient passed"; fail=1; fi

echo "== exporting twice gives byte-identical files"
for t in c c-complex mex mujoco; do
    ./kneebench-export "$T/c.h5" -q --model 4phase --dial F090E090 --target $t --out "$T/twice1" >/dev/null
    ./kneebench-export "$T/c.h5" -q --model 4phase --dial F090E090 --target $t --out "$T/twice2" >/dev/null
done
./kneebench-export "$T/c.h5" -q --model 2phase --dial F090E090 --latch 0 --target opensim --out "$T/twice1" >/dev/null
./kneebench-export "$T/c.h5" -q --model 2phase --dial F090E090 --latch 0 --target opensim --out "$T/twice2" >/dev/null
n=$(ls "$T/twice1" | wc -l)
diff -r "$T/twice1" "$T/twice2" >/dev/null || { echo "FAIL: two exports differ"; fail=1; }
[ "$n" -ge 8 ] || { echo "FAIL: only $n files exported"; fail=1; }
echo "$n files identical"
exit $fail
