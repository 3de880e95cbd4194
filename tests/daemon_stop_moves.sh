#!/bin/bash
# daemon_stop_moves — a stop request while the frame moves or the link is down (issue 16):
#  A. SIGTERM during the ramp to the safe position after a complete campaign (real-time
#     emulator, a far safe position, a slow approach): the frame is still brought to its
#     safe position (SAFE, bounded), and the exit is 6, not 0.
#  B. SIGINT while the daemon reconnects (the hostile frame drops every exchange): the
#     run is aborted with stop_reason SIGINT (not "SIGTERM"), exit 6, and SAFE was
#     commanded after the fault.
#  C. An actuator that does not move at all (hostile frame, stuck from the first exchange,
#     echoing its position as the command in effect) on the approach to the first run:
#     the approach ends in an interlock as soon as the frame does not follow its commands
#     (issue 20: "did not follow", measurement and echo against the command sent; the
#     bound "did not reach" is the last resort), exit 5, nothing
#     recorded, no bad command.
# Readiness and the states come from the daemon's ready fd and status socket (bounded
# polling), never a sleep.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
"$PY" -c "import h5py" 2>/dev/null || { echo "SKIP: python3-h5py missing"; exit 77; }

make_plan "$T/plan" --cycles 1 --hold 0.1
PLAN=$T/plan/profiles.h5
RUN=F000E000_normal

# wait_state SOCKET STATE: until the daemon reports STATE (bounded: 30 s).
wait_state() {
    local i=0
    until "$B/kneebench-status" --socket "$1" 2>/dev/null | grep -q "^state: $2\$"; do
        kill -0 "$DAEMON_PID" 2>/dev/null || fail "daemon exited before state $2"
        i=$((i + 1))
        [ $i -lt 600 ] || fail "never in state $2"
        sleep 0.05 # bounded polling of the status socket
    done
}

# ---- A: SIGTERM during the ramp to the safe position ----
start_frame frameA --listen 127.0.0.1:0 --clock realtime
printf 'frame = { safe_position_m = 0.022; };\nlimits = { approach_velocity_m_s = 0.004; };\n' >"$T/a.conf"
start_daemon daemonA -c "$T/a.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/a.h5" \
    --run-dir "$T/runA" --runs "$RUN" || fail "A: daemon did not start ($DAEMON_RC)"
wait_state "$T/runA/kneebenchd.sock" safe
kill -TERM "$DAEMON_PID"
wait_daemon
[ "$DAEMON_RC" -eq 6 ] || fail "A: exit $DAEMON_RC after SIGTERM during the move to safety, want 6"
grep -q "stopped by SIGTERM during the move to the safe position" "$T/daemonA.log" || fail "A: no stop logged"
grep -q "frame at the safe position 0.022000 m" "$T/daemonA.log" || fail "A: the frame did not get to its safe position"
read -r ST POS RUNNO <<<"$(read_frame "$FRAME_PORT")"
[ $((ST & 4)) -ne 0 ] || fail "A: frame not at safe (status $ST, position $POS)"
"$PY" - "$T/a.h5" "$RUN" <<'PYEOF' || fail "A: file"
import sys, h5py
g = h5py.File(sys.argv[1], "r")["runs/" + sys.argv[2]]
assert g.attrs["status"] == "complete", g.attrs["status"]   # the run itself had completed
PYEOF
ok "A: SIGTERM during the ramp to safety: exit 6, frame at the safe position ($POS m)"
stop_pid "$FRAME_PID"

# ---- B: SIGINT while reconnecting ----
start_hostile_frame frameB --counts "$T/b.counts" --fault drop --in-run 1 --from 300 --seconds 60
printf 'reconnect = { give_up_s = 30.0; };\n' >"$T/b.conf"
start_daemon daemonB -c "$T/b.conf" --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" \
    -o "$T/b.h5" --run-dir "$T/runB" --runs "$RUN" || fail "B: daemon did not start ($DAEMON_RC)"
wait_state "$T/runB/kneebenchd.sock" reconnecting
kill -INT "$DAEMON_PID"
wait_daemon
stop_pid "$FRAME_PID"
[ "$DAEMON_RC" -eq 6 ] || fail "B: exit $DAEMON_RC after SIGINT while reconnecting, want 6"
grep -q "stopped by SIGINT" "$T/daemonB.log" || fail "B: the log does not say SIGINT: $(grep -i stopped "$T/daemonB.log")"
grep -q "^bad_commands 0$" "$T/b.counts" || fail "B: bad commands: $(cat "$T/b.counts")"
SAFECMD=$(sed -n 's/^safe_after_fault //p' "$T/b.counts")
[ "${SAFECMD:-0}" -gt 0 ] || fail "B: SAFE never commanded after the link went down"
"$PY" - "$T/b.h5" "$RUN" <<'PYEOF' || fail "B: file"
import sys, h5py
g = h5py.File(sys.argv[1], "r")["runs/" + sys.argv[2]]
assert g.attrs["status"] == "aborted", g.attrs["status"]
assert g.attrs["stop_reason"] == "SIGINT", g.attrs["stop_reason"]
print("ok: B: run aborted, stop_reason %s, %d samples" % (g.attrs["stop_reason"], g["time"].shape[0]))
PYEOF
ok "B: SIGINT while reconnecting: exit 6, stop_reason SIGINT, SAFE commanded ($SAFECMD)"
# ---- C: the approach does not get there ----
start_hostile_frame frameC --counts "$T/c.counts" --fault stuck-actuator --from 0
# The plan starts 0.26 mm from where the frame stands: beyond a 0.1 mm tracking limit.
printf 'limits = { tracking_error_max_m = 0.0001; };\n' >"$T/c.conf"
start_daemon daemonC -c "$T/c.conf" --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" \
    -o "$T/c.h5" --run-dir "$T/runC" --runs "$RUN" || fail "C: daemon did not start ($DAEMON_RC)"
wait_daemon
stop_pid "$FRAME_PID"
[ "$DAEMON_RC" -eq 5 ] || fail "C: exit $DAEMON_RC for an approach that never arrives, want 5"
grep -qE "before run $RUN: interlock: the frame did not (follow the move to|reach) 0.000256 m" "$T/daemonC.log" ||
    fail "C: no 'did not follow' in the log: $(grep -i error "$T/daemonC.log")"
grep -q "^bad_commands 0$" "$T/c.counts" || fail "C: bad commands: $(cat "$T/c.counts")"
"$PY" - "$T/c.h5" <<'PYEOF' || fail "C: file"
import sys, h5py
assert len(h5py.File(sys.argv[1], "r")["runs"]) == 0, "a run was recorded"
PYEOF
ok "C: $(grep -oE 'interlock: the frame did not (follow|reach).*' "$T/daemonC.log" | head -1)"
echo PASS
