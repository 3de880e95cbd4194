#!/bin/bash
# daemon_errors — the daemon refuses or stops cleanly, with a clear message and its
# documented exit code:
#  - software interlocks (force, position, tracking error) in lockstep: exit 5, run
#    aborted, the tripping sample flagged (bit 2), the frame at the configured safe
#    position (read back from the emulator by another Modbus client);
#  - a config typo and a wrong type: exit 2, named with file and line;
#  - an unreachable frame: exit 4;
#  - profiles beyond the stroke or velocity limits: exit 3 before any motion (the frame
#    never saw an enabled command);
#  - a full disk (file size limit) during the campaign: exit 1, a message saying so,
#    every completed run kept (the daemon stops before a run that might not fit);
#  - pidfile: written while running, a second daemon refused, removed at exit;
#  - systemd readiness: READY=1 through sd_notify when NOTIFY_SOCKET is set;
#  - detached start (no --foreground): the starter returns once the daemon is ready.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

make_plan "$T/plan" --cycles 2 --hold 0.2
PLAN=$T/plan/profiles.h5
start_frame frame --listen 127.0.0.1:0 --clock lockstep
PORT=$FRAME_PORT

# ---- interlocks ----
trip() { # NAME LIMITS-BODY EXPECTED-TEXT
    local name=$1
    printf 'frame = { safe_position_m = 0.003; };\nlimits = { %s };\n' "$2" >"$T/$name.conf"
    start_daemon "$name" -c "$T/$name.conf" --frame "127.0.0.1:$PORT" --plan "$PLAN" \
        -o "$T/$name.h5" --run-dir "$T/run-$name" || fail "$name: daemon did not start ($DAEMON_RC)"
    wait_daemon
    [ "$DAEMON_RC" -eq 5 ] || fail "$name: exit $DAEMON_RC, want 5 (interlock)"
    grep -q "interlock: $3" "$T/$name.log" || fail "$name: no '$3' in the log"
    read -r ST POS RUNNO <<<"$(read_frame "$PORT")"
    [ $((ST & 4)) -ne 0 ] || fail "$name: frame not at safe (status $ST)"
    "$PY" -c "import sys; p=float(sys.argv[1]); sys.exit(0 if abs(p-0.003) < 1e-4 else 1)" "$POS" ||
        fail "$name: frame at $POS m, safe position is 0.003 m"
    "$PY" - "$T/$name.h5" "$3" <<'EOF' || fail "$name: file"
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
runs = list(f["runs"])
assert len(runs) == 1, runs          # the campaign stopped at the first trip
g = f["runs"][runs[0]]
fl = g["flags"][:]
assert g.attrs["status"] == "aborted", g.attrs["status"]
assert g.attrs["stop_reason"].startswith("interlock: " + sys.argv[2]), g.attrs["stop_reason"]
assert fl[-1] & 4 and np.count_nonzero(fl & 4) == 1, "the last sample, only it, flagged interlock"
print("ok: %s: %s after %d samples" % (runs[0], g.attrs["stop_reason"], len(fl)))
EOF
    ok "$name: frame sent to the safe position ($POS m)"
}
trip force "force_max_n = 300.0;" "force"
trip position "position_max_m = 0.010; stroke_max_m = 0.025;" "position"
trip tracking "tracking_error_max_m = 0.0002;" "tracking error"

# ---- config mistakes ----
printf 'rate_hz = 361.4;\nlimits = {\n  force_max = 3000.0;\n};\n' >"$T/typo.conf"
"$B/kneebenchd" -f -c "$T/typo.conf" --plan "$PLAN" -o "$T/x.h5" >"$T/typo.out" 2>&1
rc=$?
[ $rc -eq 2 ] || fail "config typo: exit $rc, want 2"
grep -q "typo.conf:3: unknown setting 'limits.force_max'" "$T/typo.out" || fail "typo message: $(cat "$T/typo.out")"
printf 'frame = { port = "1502"; };\n' >"$T/type.conf"
"$B/kneebenchd" -f -c "$T/type.conf" >"$T/type.out" 2>&1
rc=$?
[ $rc -eq 2 ] && grep -q "type.conf:1: frame.port must be an integer" "$T/type.out" ||
    fail "wrong type: exit $rc: $(cat "$T/type.out")"
ok "config mistakes named with their line: $(cat "$T/typo.out")"

# ---- unreachable frame ----
printf 'reconnect = { give_up_s = 0.3; };\n' >"$T/unreach.conf"
# a port nobody listens on: bind one, close it
DEAD=$("$PY" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1]); s.close()')
"$B/kneebenchd" -f -c "$T/unreach.conf" --frame "127.0.0.1:$DEAD" --plan "$PLAN" -o "$T/u.h5" \
    --run-dir "$T/run-u" >"$T/unreach.out" 2>&1
rc=$?
[ $rc -eq 4 ] || fail "unreachable: exit $rc, want 4: $(cat "$T/unreach.out")"
grep -q "frame unreachable" "$T/unreach.out" || fail "unreachable message: $(cat "$T/unreach.out")"
[ ! -e "$T/u.h5" ] || fail "a campaign file was created without a frame"
ok "unreachable: $(tail -1 "$T/unreach.out")"

# ---- profiles beyond the limits, refused before any motion ----
stop_pid "$FRAME_PID"
start_frame frame2 --listen 127.0.0.1:0 --clock lockstep
for lim in "stroke_max_m = 0.010;" "velocity_max_m_s = 0.1;"; do
    printf 'limits = { %s };\n' "$lim" >"$T/lim.conf"
    "$B/kneebenchd" -f -c "$T/lim.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" \
        -o "$T/l.h5" --run-dir "$T/run-l" >"$T/lim.out" 2>&1
    rc=$?
    [ $rc -eq 3 ] || fail "limit '$lim': exit $rc, want 3: $(cat "$T/lim.out")"
    grep -q "refused before any motion" "$T/lim.out" || fail "limit message: $(cat "$T/lim.out")"
    read -r ST POS RUNNO <<<"$(read_frame "$FRAME_PORT")"
    [ $((ST & 1)) -eq 0 ] && [ "$RUNNO" -eq 0 ] ||
        fail "limit '$lim': the frame was enabled or a run started (status $ST run $RUNNO)"
    ok "refused: $(grep -o 'run .*' "$T/lim.out" | head -1)"
done

# ---- the disk fills during the campaign (a file size limit stands in for it) ----
( ulimit -f 1000 # 1000 KiB: several runs' worth of the 2-cycle plan
  exec "$B/kneebenchd" -f --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/full.h5" \
      --run-dir "$T/run-full" ) >"$T/full.out" 2>&1
rc=$?
[ $rc -eq 1 ] || fail "full disk: exit $rc, want 1: $(tail -3 "$T/full.out")"
grep -q "disk full" "$T/full.out" || fail "full disk message: $(cat "$T/full.out")"
"$B/kneebench" recover "$T/full.h5" >"$T/full.rec" 2>&1 || fail "recover after full disk: $(cat "$T/full.rec")"
"$PY" - "$T/full.h5" <<'EOF' || fail "full disk: file"
import sys, h5py
f = h5py.File(sys.argv[1], "r")
runs = list(f["runs"])
done = [r for r in runs if f["runs"][r].attrs["status"] == "complete"]
last = f["runs"][runs[-1]]
# stopped before a run that might not fit (or, had the disk filled faster, in it)
assert len(done) >= 1 and len(done) >= len(runs) - 1, (len(runs), len(done))
assert last.attrs["status"] in ("complete", "incomplete", "aborted"), last.attrs["status"]
print("ok: disk full after %d runs: %d complete runs kept, the last one %s with %d samples"
      % (len(runs), len(done), last.attrs["status"], last["time"].shape[0]))
EOF
ok "full disk: $(grep -m1 'disk full' "$T/full.out" | cut -c1-160)"

# ---- systemd readiness: sd_notify READY=1 on $NOTIFY_SOCKET ----
"$PY" - "$T/notify.sock" >"$T/notify.out" 2>&1 <<'EOF' &
import socket, sys
s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
s.bind(sys.argv[1])
s.settimeout(30)
print("listening", flush=True)
try:
    while True:
        msg = s.recv(4096).decode()
        print(msg.replace("\n", " | "), flush=True)
        if "STOPPING=1" in msg:
            break
except socket.timeout:
    print("timeout", flush=True)
EOF
NPID=$!
MY_PIDS="$MY_PIDS $NPID"
for i in $(seq 200); do [ -S "$T/notify.sock" ] && break; sleep 0.05; done
NOTIFY_SOCKET=$T/notify.sock "$B/kneebenchd" -f --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" \
    -o "$T/n.h5" --run-dir "$T/run-n" --runs F000E000_fast >"$T/notifyd.log" 2>&1 ||
    fail "daemon under NOTIFY_SOCKET: exit $?"
wait "$NPID"
forget_pid "$NPID"
grep -q "READY=1" "$T/notify.out" || fail "no READY=1 from sd_notify: $(cat "$T/notify.out")"
ok "sd_notify: $(grep -c . "$T/notify.out") messages, READY=1 among them"

# ---- pidfile, second instance, detached start ----
stop_pid "$FRAME_PID"
start_frame frame3 --listen 127.0.0.1:0 --clock realtime
start_daemon pid1 --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/p.h5" --run-dir "$T/run-p" \
    --runs F000E000_slow --pidfile "$T/kneebenchd.pid" || fail "pid1 did not start"
[ "$(cat "$T/kneebenchd.pid")" = "$DAEMON_PID" ] || fail "pidfile holds $(cat "$T/kneebenchd.pid"), pid is $DAEMON_PID"
"$B/kneebenchd" -f --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/p2.h5" \
    --run-dir "$T/run-p2" --pidfile "$T/kneebenchd.pid" >"$T/pid2.out" 2>&1
rc=$?
[ $rc -ne 0 ] && grep -q "already runs (pid $DAEMON_PID)" "$T/pid2.out" || fail "second instance: exit $rc: $(cat "$T/pid2.out")"
kill -TERM "$DAEMON_PID"
wait_daemon
[ "$DAEMON_RC" -eq 6 ] || fail "pid1: exit $DAEMON_RC after SIGTERM"
[ ! -e "$T/kneebenchd.pid" ] || fail "pidfile left behind"
ok "pidfile written, second instance refused, removed at exit"

# detached: the starter exits 0 once ready; the daemon records and removes its pidfile
stop_pid "$FRAME_PID"
start_frame frame4 --listen 127.0.0.1:0 --clock lockstep
"$B/kneebenchd" --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/bg.h5" --run-dir "$T/run-bg" \
    --runs F000E000_fast --pidfile "$T/bg.pid" --log "$T/bg.log" || fail "detached start: exit $?"
[ -s "$T/bg.pid" ] || fail "detached daemon has no pidfile after readiness"
BGPID=$(cat "$T/bg.pid")
for i in $(seq 200); do [ -e "$T/bg.pid" ] || break; sleep 0.05; done
[ ! -e "$T/bg.pid" ] || { kill "$BGPID"; fail "detached daemon did not finish"; }
grep -q "campaign complete: 1 runs" "$T/bg.log" || fail "detached daemon log: $(tail -3 "$T/bg.log")"
ok "detached daemon (pid $BGPID) recorded its run and exited"
echo PASS
