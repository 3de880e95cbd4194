#!/bin/bash
# live_limits — kneebenchd's live view cannot be starved, and is not served on a network
# by accident (issue 16). Against the in-tree emulator (lockstep), the daemon told the
# frame is hardware so that it holds at the operator pause while the web side is tried.
#
#  A. --http 0.0.0.0:0 without --http-remote: exit 2 before the frame is contacted,
#     naming the option; live.allow_remote = true in the configuration, or
#     --http-remote, accepts it with a warning in the log, and the Host check still
#     refuses a foreign name (403) while 127.0.0.1 is answered.
#  B. 300 connections on 127.0.0.1 (150 idle, 150 slowloris: a header one byte a
#     second): /status answers 200, ten times in a row, each within 1 s (the bound of a
#     socket timeout: functional, not a benchmark), and an event stream still starts;
#     then the operator's continue records the run, complete, with the flood still on.
# Acquisition's late and missed counts under such a flood, against a baseline run, are
# measured by `make bench` (real time), not here. KB_LIVE_PARTS="B" runs one part.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
CL="$S/tests/live/clients.py"
part() { case " ${KB_LIVE_PARTS:-A B} " in *" $1 "*) return 0 ;; esac; return 1; }
port_of() { local u=${1%/}; echo "${u##*:}"; }
# http_code PORT HOSTHEADER: the status code of GET /status with that Host header.
http_code() {
    "$PY" - "$1" "$2" <<'EOF'
import socket, sys
s = socket.create_connection(("127.0.0.1", int(sys.argv[1])), timeout=5)
s.sendall(b"GET /status HTTP/1.0\r\nHost: %s\r\n\r\n" % sys.argv[2].encode())
print(s.recv(64).split(b" ")[1].decode())
EOF
}

make_plan "$T/plan" --cycles 1 --hold 0.1
RUN=F000E090_normal

start_frame frame --listen 127.0.0.1:0 --clock lockstep
# ---- A. a non-loopback address -----------------------------------------------------
if part A; then
# Nothing listens at the frame address and give_up_s is 0: a daemon that did not refuse
# the address at once would exit 4 (frame unreachable).
printf 'reconnect = { give_up_s = 0.0; };\n' >"$T/nf.conf"
"$B/kneebenchd" -f -c "$T/nf.conf" --frame 127.0.0.1:1 --plan "$T/plan/profiles.h5" -o "$T/r0.h5" \
    --run-dir "$T/rd0" --http 0.0.0.0:0 >"$T/remote0.out" 2>&1
rc=$?
[ $rc -eq 2 ] || fail "A: --http 0.0.0.0:0 without --http-remote: exit $rc, want 2: $(cat "$T/remote0.out")"
grep -q -- "--http-remote" "$T/remote0.out" || fail "A: the refusal does not name --http-remote: $(cat "$T/remote0.out")"
grep -q "frame unreachable" "$T/remote0.out" && fail "A: the frame was contacted before the refusal"
ok "A: refused: $(head -1 "$T/remote0.out")"

printf 'frame = { kind = "hardware"; };\nlive = { allow_remote = true; };\n' >"$T/remote.conf"
start_daemon remote -c "$T/remote.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" \
    --runs "$RUN" -o "$T/r1.h5" --run-dir "$T/rd1" --http 0.0.0.0:0 ||
    fail "A: live.allow_remote = true: the daemon did not start (exit $DAEMON_RC)"
grep -q "warning: live view on 0.0.0.0 .*not a loopback address" "$T/remote.log" ||
    fail "A: no warning for the remote address: $(cat "$T/remote.log")"
PORT=$(port_of "$(url_of "$T/remote.log")")
[ -n "$PORT" ] || fail "A: no live view address logged"
c1=$(http_code "$PORT" "127.0.0.1:$PORT")
c2=$(http_code "$PORT" "attacker.example:$PORT")
[ "$c1" = 200 ] && [ "$c2" = 403 ] || fail "A: on 0.0.0.0, Host 127.0.0.1 -> $c1 (want 200), attacker.example -> $c2 (want 403)"
stop_pid "$DAEMON_PID"
ok "A: live.allow_remote accepted with a warning; Host check on (127.0.0.1 $c1, attacker.example $c2)"
start_daemon remote2 --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" -c "$T/nf.conf" \
    --runs "$RUN" -o "$T/r2.h5" --run-dir "$T/rd2" --no-pause --http 0.0.0.0:0 --http-remote ||
    fail "A: --http-remote: the daemon did not start (exit $DAEMON_RC)"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] && grep -q "not a loopback address" "$T/remote2.log" ||
    fail "A: --http-remote: exit $DAEMON_RC, warning $(grep -c 'not a loopback' "$T/remote2.log")"
ok "A: --http-remote accepted with a warning, campaign complete"
fi
part B || { echo PASS; exit 0; }

# ---- B. 300 idle and slowloris connections -----------------------------------------------
# A long response timeout: on a loaded shared machine (a sanitizer build) the emulator
# can be starved for more than the default 0.5 s, a dropped link that is not this
# test's subject.
printf 'frame = { kind = "hardware"; timeout_s = 3.0; };\n' >"$T/hw.conf"
start_daemon flood -c "$T/hw.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" \
    --runs "$RUN" -o "$T/f.h5" --run-dir "$T/rdf" --http 127.0.0.1:0 ||
    fail "B: daemon did not start (exit $DAEMON_RC)"
SOCK=$T/rdf/kneebenchd.sock
PORT=$(port_of "$(url_of "$T/flood.log")")
wait_operator "$SOCK"
"$PY" "$CL" flood 127.0.0.1 "$PORT" 300 120 >"$T/flood.out" 2>&1 &
FLOOD_PID=$!
MY_PIDS="$MY_PIDS $FLOOD_PID"
wait_output "$T/flood.out" '^ready 300$' "$FLOOD_PID" 400 "B: flood client" \
    "B: the 300 connections never opened"
"$PY" "$CL" timed 127.0.0.1 "$PORT" 10 1.0 >"$T/timed.out" 2>&1 || fail "B: $(cat "$T/timed.out")"
ok "B: beside 300 idle/slowloris connections: $(tail -1 "$T/timed.out")"
"$PY" - "$PORT" <<'EOF' || fail "B: no event stream beside the flood"
import socket, sys
port = int(sys.argv[1])
s = socket.create_connection(("127.0.0.1", port), timeout=1.0)
s.sendall(b"GET /events HTTP/1.0\r\nHost: 127.0.0.1:%d\r\n\r\n" % port)
buf = b""
while b"event: hello" not in buf:
    c = s.recv(4096)
    if not c:
        break
    buf += c
assert b"event: hello" in buf, buf[:200]
print("event stream started")
EOF
"$B/kneebench-status" --socket "$SOCK" --continue >/dev/null || fail "B: --continue"
wait_daemon
kill -0 "$FLOOD_PID" 2>/dev/null || fail "B: the flood ended before the campaign did: $(cat "$T/flood.out")"
stop_pid "$FLOOD_PID"
[ "$DAEMON_RC" -eq 0 ] || fail "B: daemon exit $DAEMON_RC under the flood"
"$PY" - "$T/f.h5" "$RUN" <<'EOF' || fail "B: the run recorded under the flood"
import sys, h5py
g = h5py.File(sys.argv[1], "r")["runs/" + sys.argv[2]]
assert g.attrs["status"] == "complete", g.attrs["status"]
assert int(g.attrs["samples"]) == int(g.attrs["planned_samples"]) > 0
print("run complete under the flood: %d samples" % int(g.attrs["samples"]))
EOF
ok "B: the run recorded complete with 300 connections open"
echo PASS
