#!/bin/bash
# daemon_envelope — the command envelope of issue 20 through the real daemon, each part
# a fault the daemon trusted before:
#  A. speeds in the config against the speed limit: an approach_velocity_m_s of 5 m/s
#     beside a 0.5 m/s velocity_max_m_s, and one above the frame's own limit: refused,
#     exit 2, the frame never enabled;
#  A2. an actuator that starts outside the stroke (plausible, 31 mm beside a 28 mm
#     stroke): no start is made up by clamping it in (a 3 mm step): refused, exit 5;
#  B. plans checked for dynamics before motion: a zigzag at 345 m/s^2 and a bang-bang
#     start (rest to 0.3 m/s in one sample), both inside the stroke and the speed limit:
#     refused, exit 3, naming the run, the sample and the acceleration;
#  C. a stall of the host (the daemon stopped for 0.1 s mid-run, real time): the catch-up
#     toward the plan stays inside a 0.25 m/s envelope (the emulator counts every command
#     outside it from its side; before: 2 x the plan's own speed, 0.4 m/s);
#  D. the force a saved model predicts along a plan above the load cell's range: refused,
#     exit 3, naming the sample and the force; inside it, the campaign runs.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
"$PY" -c "import h5py" 2>/dev/null || { echo "SKIP: python3-h5py missing"; exit 77; }
RUN=F000E000_normal
make_plan "$T/plan" --cycles 1 --hold 0.2
PLAN=$T/plan/profiles.h5

# refused NAME WANT_EXIT REGEX CONF PLAN: the daemon refuses before the frame is enabled.
refused() {
    local name=$1 want=$2 re=$3 conf=$4 plan=$5 rc
    "$B/kneebenchd" -f -c "$conf" --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$plan" \
        -o "$T/$name.campaign.h5" --run-dir "$T/run-$name" --runs "$RUN" >"$T/$name.out" 2>&1
    rc=$?
    [ "$rc" -eq "$want" ] || fail "$name: exit $rc, want $want: $(cat "$T/$name.out")"
    grep -qE -- "$re" "$T/$name.out" || fail "$name: no '$re' in: $(cat "$T/$name.out")"
    read -r ST POS RUNNO <<<"$(read_frame "$FRAME_PORT")"
    [ $((ST & 1)) -eq 0 ] && [ "$RUNNO" -eq 0 ] ||
        fail "$name: the frame was enabled or a run started (status $ST run $RUNNO)"
    ok "$name: $(grep -oE -- "$re.*" "$T/$name.out" | head -1 | cut -c 1-160)"
}

start_frame envelope --listen 127.0.0.1:0 --clock lockstep

# ---- A: speeds in the config ----
printf 'limits = { approach_velocity_m_s = 5.0; };\n' >"$T/a1.conf"
refused approach_above_vmax 2 "approach_velocity_m_s 5 is above velocity_max_m_s 0.5" "$T/a1.conf" "$PLAN"
printf 'limits = { velocity_max_m_s = 2.0; approach_velocity_m_s = 0.8; };\n' >"$T/a2.conf"
refused approach_above_frame 2 "approach_velocity_m_s 0.8 m/s is above the velocity limit 0.5 m/s \(the frame's velocity limit\)" "$T/a2.conf" "$PLAN"

# ---- A2: the first start, outside the stroke ----
stop_pid "$FRAME_PID"
printf 'servo = { safe_position = 0.031; };\n' >"$T/outside.world"
start_frame outside --listen 127.0.0.1:0 --clock lockstep --world "$T/outside.world"
printf '\n' >"$T/a3.conf"
"$B/kneebenchd" -f -c "$T/a3.conf" --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" \
    -o "$T/outside.campaign.h5" --run-dir "$T/run-outside" --runs "$RUN" >"$T/outside.out" 2>&1
rc=$?
[ "$rc" -eq 5 ] || fail "A2: exit $rc, want 5: $(cat "$T/outside.out")"
grep -q "the actuator is at 0.031 m, outside the stroke \[-0.001000, 0.028000\] m (config limits): no start inside it" "$T/outside.out" ||
    fail "A2: $(cat "$T/outside.out")"
ok "A2: $(grep -o 'the actuator is at.*' "$T/outside.out" | head -1)"
stop_pid "$FRAME_PID"
start_frame envelope2 --listen 127.0.0.1:0 --clock lockstep

# ---- B: plans with dynamics no cylinder should see ----
"$PY" - "$PLAN" "$T" "$RUN" <<'EOF' || fail "making the plans"
import shutil, sys
import h5py, numpy as np
plan, d, run = sys.argv[1:]
for name in ("zigzag", "bangbang"):
    shutil.copy(plan, "%s/%s.h5" % (d, name))
    with h5py.File("%s/%s.h5" % (d, name), "r+") as f:
        x = f["runs/%s/position_cmd" % run]
        v = x[:]
        if name == "zigzag":   # +-0.66 mm every sample at rest: 0.48 m/s, 4 A r^2 = 345 m/s^2
            v[10:60] += 0.66e-3 * (-1.0) ** np.arange(50)
        else:                  # from rest to 0.3 m/s in one sample, then held
            v[20:40] = v[20] + 0.3 / 361.4 * np.arange(1, 21)
            v[40:] = v[39]
        x[:] = v
EOF
printf '\n' >"$T/b.conf"
refused zigzag 3 "run $RUN sample 10: acceleration 86\.[0-9]+ m/s\^2 is beyond 25\.000 m/s\^2" "$T/b.conf" "$T/zigzag.h5"
refused bangbang 3 "run $RUN sample 20: acceleration 108\.[0-9]+ m/s\^2 is beyond 25\.000" "$T/b.conf" "$T/bangbang.h5"

# ---- D: the force a saved model predicts ----
"$B/kneebench-frame" --generate "$T/model.h5" --plan "$PLAN" --clean >"$T/gen.out" 2>&1 ||
    fail "generate: $(cat "$T/gen.out")"
"$B/kneebench-identify" "$T/model.h5" --save -q >"$T/ident.out" 2>&1 || fail "identify --save: $(cat "$T/ident.out")"
printf 'limits = { model_file = "%s"; load_cell_range_n = 120.0; force_max_n = 100.0; };\n' "$T/model.h5" >"$T/d1.conf"
refused force_beyond_cell 3 "run $RUN sample [0-9]+: the saved model 4phase \(.*model.h5\) predicts a force of -?[0-9.]+ N, beyond the load-cell range 120.0 N" "$T/d1.conf" "$PLAN"
printf 'limits = { model_file = "%s"; };\n' "$T/model.h5" >"$T/d2.conf"
"$B/kneebenchd" -f -c "$T/d2.conf" --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" \
    -o "$T/d2.h5" --run-dir "$T/run-d2" --runs "$RUN" >"$T/d2.out" 2>&1 ||
    fail "a plan inside the load cell's range, by the model: exit $?: $(cat "$T/d2.out")"
ok "inside the range by the same model: the campaign runs"
stop_pid "$FRAME_PID"

# ---- C: a stall of the host, real time ----
start_frame stall --listen 127.0.0.1:0 --clock realtime --envelope-speed 0.25
STALL_COUNTS=$FRAME_COUNTS
printf 'limits = { velocity_max_m_s = 0.25; force_max_n = 100000.0; tracking_error_max_m = 0.02; };\nframe = { timeout_s = 3.0; };\n' >"$T/c.conf"
start_daemon stall -c "$T/c.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/c.h5" \
    --run-dir "$T/run-c" --runs "$RUN" || fail "C: daemon did not start ($DAEMON_RC)"
wait_status "$T/run-c/kneebenchd.sock" samples 230
kill -STOP "$DAEMON_PID"
sleep 0.1 # the stall itself: what is under test is what follows it
kill -CONT "$DAEMON_PID"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "C: exit $DAEMON_RC after a stall"
stop_pid "$FRAME_PID"
"$PY" - "$T/c.h5" "$RUN" "$STALL_COUNTS" <<'EOF' || fail "C: after the stall"
import sys, h5py
g = h5py.File(sys.argv[1], "r")["runs/" + sys.argv[2]]
c = dict(l.split() for l in open(sys.argv[3]))
missed = int(g.attrs["missed_slots"])
assert missed >= 20, "the stall skipped only %d slots: it proves nothing" % missed
assert c["envelope_violations"] == "0", c
assert float(c["max_command_speed_m_s"]) <= 0.25 + 1e-6, c
print("ok: C: %d slots skipped by the stall, the catch-up at most %s m/s (limit 0.25), %s m/s^2"
      % (missed, c["max_command_speed_m_s"], c["max_command_accel_m_s2"]))
EOF
echo PASS
