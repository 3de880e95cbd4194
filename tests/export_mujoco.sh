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
# Winter-like shank and foot of a 75 kg, 1.75 m subject: shank 0.0465 M = 3.5 kg, length
# 0.246 H = 0.43 m, centre of mass 0.433 from the knee; foot 0.0145 M = 1.1 kg.
cat >"$d/model.xml" <<'XML'
<mujoco model="shank pendulum">
  <option timestep="0.00005" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="thigh" pos="0 0 1">
      <body name="shank">
        <joint name="knee" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.43" size="0.035" mass="3.5"/>
        <body name="foot" pos="0 0 -0.43">
          <geom type="box" pos="0.05 0 -0.04" size="0.1 0.04 0.03" mass="1.1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <include file="knee_actuator.xml"/>
</mujoco>
XML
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
