#!/bin/bash
# daemon_crash — faults during a real-time run, through the real daemon and emulator:
#  A. the emulator is killed mid-swing and restarted (at its home, far from the last
#     command): the daemon reconnects, sees the actuator is not where the last command
#     put it and does not drive it back (issue 20): SAFE, run aborted, exit 5, every sample
#     before the kill kept (a link drop with the frame up resumes: fault_link_drop.sh);
#  B. the daemon is killed (SIGKILL): the file needs recovery, and after
#     `kneebench recover` every sample the daemon had reported flushed is there, the run
#     marked incomplete;
#  C. SIGTERM: exit 6, the file readable without recovery, the run marked aborted, the
#     frame at its safe position (read back from the emulator by another client).
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

RUN=F090E090_fast
make_plan "$T/plan" --cycles 2 --hold 0.2
PLAN=$T/plan/profiles.h5
# The interlocks are daemon_errors' subject. Here, on a shared machine, a scheduling
# stall of tens of ms makes the emulated servo jump after it (a force spike against the
# damper), and a frame process starved for a while answers late: wide limits and a
# long response timeout keep such a stall from stopping the run under test.
printf 'limits = { force_max_n = 100000.0; tracking_error_max_m = 0.02; };\nframe = { timeout_s = 3.0; };\n' >"$T/wide.conf"

# ---- A: emulator killed and restarted ----
# The restarted frame is at its home, its clock restarted: whatever the last command was
# (killed in swing, samples 280..375 lie 11-23 mm out; later on a slow build), it must
# not be driven back there (issue 20): its clock going back names the restart.
start_frame frameA --listen 127.0.0.1:0 --clock realtime
PORT=$FRAME_PORT
start_daemon daemonA -c "$T/wide.conf" --frame "127.0.0.1:$PORT" --plan "$PLAN" -o "$T/gap.h5" \
    --run-dir "$T/runA" --runs "$RUN" || fail "daemon A did not start ($DAEMON_RC)"
wait_status "$T/runA/kneebenchd.sock" samples 280
BEFORE=$(status_value "$T/runA/kneebenchd.sock" samples)
kill -KILL "$FRAME_PID"
wait "$FRAME_PID" 2>/dev/null
forget_pid "$FRAME_PID"
start_frame frameA2 --listen "127.0.0.1:$PORT" --clock realtime
wait_daemon
[ "$DAEMON_RC" -eq 5 ] || fail "daemon A exit $DAEMON_RC after the frame came back at home, want 5"
grep -q "link back after" "$T/daemonA.log" || fail "no reconnect in the log"
grep -qE "not where the last command|clock went from .* not driving it" "$T/daemonA.log" ||
    fail "A: the refusal to drive it back is not logged"
grep -q "frame at the safe position" "$T/daemonA.log" || fail "A: the restarted frame not sent to SAFE"
stop_pid "$FRAME_PID"
"$PY" - "$T/gap.h5" "$PLAN" "$RUN" "$BEFORE" <<'EOF' || fail "A: gap run"
import sys, h5py, numpy as np
g = h5py.File(sys.argv[1], "r")["runs/" + sys.argv[3]]
before = int(sys.argv[4])
n = g["time"].shape[0]
assert g.attrs["status"] == "aborted", g.attrs["status"]
assert "after a gap" in g.attrs["stop_reason"], g.attrs["stop_reason"]
assert n >= before, ("samples before the kill lost", n, before)
cmd = g["position_cmd"][:]
assert np.all(np.diff(g["time"][:]) > 0)
print("ok: A frame restarted at home: not driven back (last command %.4f m), %d samples kept (%d before the kill)"
      % (cmd[-1], n, before))
EOF

# ---- B: daemon SIGKILL ----
start_frame frameB --listen 127.0.0.1:0 --clock realtime
start_daemon daemonB -c "$T/wide.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/kill.h5" \
    --run-dir "$T/runB" --runs "$RUN" || fail "daemon B did not start ($DAEMON_RC)"
wait_status "$T/runB/kneebenchd.sock" flushed 300
FLUSHED=$(status_value "$T/runB/kneebenchd.sock" flushed)
kill -KILL "$DAEMON_PID"
wait "$DAEMON_PID" 2>/dev/null
forget_pid "$DAEMON_PID"
stop_pid "$FRAME_PID"
if "$PY" -c "import h5py,sys; h5py.File(sys.argv[1],'r')" "$T/kill.h5" 2>/dev/null; then
    echo "note: the killed file opened without recovery"
fi
"$B/kneebench" recover "$T/kill.h5" >"$T/recover.out" 2>&1 || fail "recover: $(cat "$T/recover.out")"
grep -q "1 marked incomplete" "$T/recover.out" || fail "recover said: $(cat "$T/recover.out")"
"$PY" - "$T/kill.h5" "$PLAN" "$RUN" "$FLUSHED" <<'EOF' || fail "B: recovered run"
import sys, h5py, numpy as np
g = h5py.File(sys.argv[1], "r")["runs/" + sys.argv[3]]
plan = h5py.File(sys.argv[2], "r")["runs/%s/position_cmd" % sys.argv[3]][:]
flushed = int(sys.argv[4])
n = g["time"].shape[0]
assert g.attrs["status"] == "incomplete", g.attrs["status"]
assert n >= flushed, ("flushed samples lost", n, flushed)
for d in ("position_cmd", "position", "force", "cycle", "phase", "flags"):
    assert g[d].shape == (n,), d
slots = np.floor(g["host_time"][:] * 361.4).astype(int)
ok = (g["flags"][:] & 1) == 0   # late samples may still be catching up after an overrun
assert np.array_equal(g["position_cmd"][:][ok], plan[slots][ok]), "recovered commands differ from the plan"
print("ok: B after SIGKILL and recover: %d samples, %d were reported flushed" % (n, flushed))
EOF

# ---- C: SIGTERM ----
start_frame frameC --listen 127.0.0.1:0 --clock realtime
start_daemon daemonC -c "$T/wide.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/term.h5" \
    --run-dir "$T/runC" --runs "$RUN" || fail "daemon C did not start ($DAEMON_RC)"
wait_status "$T/runC/kneebenchd.sock" samples 300
SEEN=$(status_value "$T/runC/kneebenchd.sock" samples)
kill -TERM "$DAEMON_PID"
wait_daemon
[ "$DAEMON_RC" -eq 6 ] || fail "SIGTERM: exit $DAEMON_RC, want 6"
read -r ST POS RUNNO <<<"$(read_frame "$FRAME_PORT")"
[ $((ST & 4)) -ne 0 ] || fail "frame not at the safe position after SIGTERM (status $ST, position $POS)"
stop_pid "$FRAME_PID"
"$PY" - "$T/term.h5" "$RUN" "$SEEN" <<'EOF' || fail "C: aborted run"
import sys, h5py
f = h5py.File(sys.argv[1], "r")   # no recovery needed
g = f["runs/" + sys.argv[2]]
n = g["time"].shape[0]
assert g.attrs["status"] == "aborted", g.attrs["status"]
assert g.attrs["stop_reason"] == "SIGTERM", g.attrs["stop_reason"]
assert n >= int(sys.argv[3]), (n, sys.argv[3])
print("ok: C SIGTERM: run aborted with %d samples, file readable" % n)
EOF
ok "C frame at the safe position (status $ST, position $POS m)"
echo PASS
