#!/bin/sh
# kneebench export --target mujoco (MuJoCo 2.2.2, Debian libmujoco-dev): a shank-and-foot
# pendulum on a knee hinge driven by the exported actuator (the MJCF fragment included,
# the callbacks from knee_mujoco.c calling the C target). After mj_forward the actuator
# force and activation derivative equal knee_eval's to 1e-12 (export_mujoco_check.c),
# with the derivative as it is and with KNEE_MJ_EXACT_STEP (the rate that makes an
# Euler step the exact latch step). Skips only when the MuJoCo headers are absent.
set -eu
[ -f /usr/include/mujoco/mujoco.h ] || { echo "skip: MuJoCo not installed (Debian: libmujoco-dev)"; exit 77; }
. "${KB_SRCDIR:-..}/tests/export_lib.sh"
campaign
d=$T/mj
./kneebench-export "$T/c.h5" -q --model 4phase --dial F090E090 --target mujoco --out "$d" >/dev/null
xmllint --noout "$d/knee_actuator.xml"
shank_model "$d/model.xml"
fail=0
for variant in derivative exact-step; do
    def=
    [ $variant = exact-step ] && def=-DKNEE_MJ_EXACT_STEP
    $CC -std=gnu99 -Wall -Wextra -Werror -O2 $def -I"$d" -o "$d/check" "$SRC/tests/export_mujoco_check.c" "$d/knee.c" \
        "$d/knee_mujoco.c" -lmujoco -lm
    echo "== $variant"
    (cd "$d" && ./check model.xml) || fail=1
done
exit $fail
