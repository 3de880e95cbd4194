#!/bin/bash
# live_pause — an alarm rule with action "pause" (kneebenchd(8) ALARMS) against the
# in-tree emulator, lockstep: 100 cycles of F090E090 natural, the world (never shown to
# the daemon) with sensor noise and a step of -30 % in one phase's damping at a cycle
# drawn from the seed; the rule: that coefficient below 85 % of its table value pauses.
# Wanted:
#   - the daemon pauses within 2 cycles of the leak (never before), the frame at the safe
#     position (0 m, read by an independent Modbus client) while it waits;
#   - `kneebench status` (text and --json) and the live view's /status name the rule: its
#     number, its text as configured, its action, why it fired;
#   - /trend of the paused run equals `kneebench trend --every 1` afterwards on the same
#     cycles (1e-9 relative), its cycle cut short left out of both;
#   - `kneebench status --continue` resumes: the file holds the paused run (aborted, its
#     stop_reason naming rule 1 and "paused") and the resumed run F090E090_normal_d0001_r1
#     (complete, durability_kind durability, first_cycle = the cycles recorded whole
#     before the pause), the rule (acknowledged, its cause still there) does not pause
#     again, the daemon exits 0;
#   - `kneebench trend --every 1` over the file reads one durability: every cycle 0..99
#     exactly once, in order, the leaking coefficient at 70 % after the pause and
#     within 3 % of its table value before;
#   - a --continue when nothing waits is refused (exit 6); a stop request while paused
#     ends the campaign as stopped (exit 6) with the frame at the safe position;
#   - hostile: the actuator moved while paused: the resume refuses to drive it (below).
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
"$PY" -c "import h5py, numpy" 2>/dev/null || { echo "SKIP: python3-h5py missing"; exit 77; }
leak_world 30 41
make_plan "$T/plan" --durability 100 --setting F090E090 --cadence natural --hold 0.5
MIN=$("$PY" -c "print(0.85 * $C)")
printf 'durability = { alarms = ( { rmse_max_n = 1000; action = "stop"; }, { coefficient = "%s.c"; min = %s; action = "pause"; } ); };\n' \
    "$PHASE" "$MIN" >"$T/pause.conf"
get() { "$PY" -c "import sys, urllib.request; sys.stdout.write(urllib.request.urlopen(sys.argv[1], timeout=5).read().decode())" "$1"; }

start_frame frame --listen 127.0.0.1:0 --clock lockstep --world "$T/leak.world"
start_daemon daemon --lockstep --no-pause -c "$T/pause.conf" --frame "127.0.0.1:$FRAME_PORT" \
    --plan "$T/plan/profiles.h5" -o "$T/p.h5" --run-dir "$T/rd" --http 127.0.0.1:0 ||
    fail "daemon did not start (exit $DAEMON_RC)"
SOCK=$T/rd/kneebenchd.sock
live_url "$T/daemon.log"
wait_operator "$SOCK"
FRAME_STATE=$(read_frame "$FRAME_PORT")
"$B/kneebench-status" --socket "$SOCK" >"$T/st.txt" || fail "status while paused"
"$B/kneebench-status" --socket "$SOCK" --json >"$T/st.json" || fail "status --json while paused"
get "${URL}status" >"$T/live_status.json" || fail "GET /status while paused"
get "${URL}trend" >"$T/live_trend.json" || fail "GET /trend while paused"
RULE_TEXT="{ coefficient = \"$PHASE.c\"; min = $("$PY" -c "print('%.9g' % (0.85 * $C))"); action = \"pause\"; }"
grep -qxF "alarm: rule 2 (pause) $RULE_TEXT" "$T/st.txt" || fail "status: no alarm line '$RULE_TEXT': $(cat "$T/st.txt")"
grep -q "^alarm_why: alarm: durability.alarms rule 2 ($PHASE.c = .* outside .*) at cycle [0-9]*, run F090E090_normal_d0001: paused$" \
    "$T/st.txt" || fail "status: no alarm_why: $(cat "$T/st.txt")"
"$PY" - "$T/st.json" "$T/live_status.json" "$RULE_TEXT" "$FRAME_STATE" <<'PY' || fail "status JSON while paused"
import json, sys
st, live = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
for name, a in (("kneebench status --json", st["alarm"]), ("/status", live["alarm"])):
    assert a and a["rule"] == 2 and a["action"] == "pause" and a["text"] == sys.argv[3], "%s: %r" % (name, a)
    assert "rule 2" in a["why"] and a["why"].endswith(": paused"), "%s: %r" % (name, a)
assert st["state"] == "waiting-for-operator", st["state"]
pos = float(sys.argv[4].split()[1])
assert abs(pos) < 1e-4, "paused with the frame at %g m, not at the safe position 0" % pos
print("ok: paused: %s" % st["alarm"]["why"])
PY
ok "paused, the frame at the safe position ($FRAME_STATE); status and /status name rule 2"
"$B/kneebench-status" --socket "$SOCK" --continue >/dev/null || fail "continue refused"
wait_daemon
stop_pid "$FRAME_PID"
[ "$DAEMON_RC" -eq 0 ] || fail "resumed durability: daemon exit $DAEMON_RC: $(grep -i 'error\|alarm' "$T/daemon.log" | head -3)"
[ "$(grep -c 'pausing safely\|stopping safely' "$T/daemon.log")" -eq 1 ] ||
    fail "the rule fired more than once: $(grep 'alarm:' "$T/daemon.log")"
"$B/kneebench-trend" --json --every 1 "$T/p.h5" >"$T/after.json" || fail "kneebench trend over the durability"
"$PY" - "$T/p.h5" "$T/after.json" "$T/live_trend.json" "$AT" "$PHASE" "$C" <<'PY' || fail "the recorded durability"
import h5py, json, re, sys
f = h5py.File(sys.argv[1], "r")
after, live = json.load(open(sys.argv[2])), json.load(open(sys.argv[3]))
at, phase, c0 = int(sys.argv[4]), sys.argv[5], float(sys.argv[6])
s = lambda v: v.decode() if isinstance(v, bytes) else v
names = list(f["runs"])
assert names == ["F090E090_normal_d0001", "F090E090_normal_d0001_r1"], names
p, q = f["runs/" + names[0]].attrs, f["runs/" + names[1]].attrs
assert s(p["status"]) == "aborted" and s(q["status"]) == "complete", (s(p["status"]), s(q["status"]))
m = re.search(r"durability\.alarms rule 2 \(%s\.c = [^)]* outside [^)]*\) at cycle (\d+), run [^ ]*: paused$" % phase,
              s(p["stop_reason"]))
assert m, "stop_reason %r" % s(p["stop_reason"])
fired = int(m.group(1))
assert at <= fired <= at + 2, "paused at cycle %d, the leak began at cycle %d" % (fired, at)
cyc = f["runs/" + names[0] + "/cycle"][:]
done = int(cyc[-1])  # the cycle cut short: the cycles before it are whole
assert done > fired, "the paused run ended in cycle %d, before the cycle %d that fired" % (done, fired)
assert int(q["first_cycle"]) == done and int(q["cycles"]) == 100 - done, (int(q["first_cycle"]), int(q["cycles"]), done)
assert s(q["durability_kind"]) == "durability" and s(p["durability_kind"]) == "durability"
blocks = after["blocks"]
cycles = [b["first_cycle"] for b in blocks]
assert cycles == list(range(100)), "trend over the durability: cycles %s" % cycles[:5]
assert all(b["last_cycle"] == b["first_cycle"] for b in blocks)
t0 = [b["t0_s"] for b in blocks]
assert all(b > a for a, b in zip(t0, t0[1:])), "t0_s does not increase"
v = [b["coefficients"][phase]["c"] for b in blocks]
pre, post = v[5:at - 1], v[done:]
mean = lambda x: sum(x) / len(x)
assert abs(mean(pre) / c0 - 1) < 0.03, "before the leak %s.c = %g, table %g" % (phase, mean(pre), c0)
assert abs(mean(post) / c0 - 0.7) < 0.03, "after the pause %s.c = %g, want 70 %% of %g" % (phase, mean(post), c0)
# /trend of the paused run (its cycle cut short left out) = trend afterwards on those cycles
lb = live["blocks"]
assert live["ended"] and live["run"] == names[0] and [b["first_cycle"] for b in lb] == list(range(done)), \
    "/trend of the paused run: %d blocks, ended %r" % (len(lb), live["ended"])
worst = 0.0
for x, y in zip(lb, blocks):
    for ph in x["coefficients"]:
        for k in "ckf":
            a, b = x["coefficients"][ph][k], y["coefficients"][ph][k]
            worst = max(worst, abs(a - b) / max(abs(a), abs(b), 1e-300))
    worst = max(worst, abs(x["t0_s"] - y["t0_s"]) / max(abs(y["t0_s"]), 1e-300))
assert worst <= 1e-9, "/trend of the paused run differs from trend afterwards by %.2e" % worst
print("ok: leak at %d, paused at cycle %d, resumed at cycle %d; %s.c %.1f -> %.1f (table %.1f); live = after to %.1e"
      % (at, fired, done, phase, mean(pre), mean(post), c0, worst))
PY
ok "resumed: one durability of 100 cycles in two runs, trend continuous"

# A --continue when the daemon does not wait is refused; a stop request while paused ends
# the campaign as stopped, the frame at the safe position.
start_frame frame2 --listen 127.0.0.1:0 --clock lockstep --world "$T/leak.world"
start_daemon daemon2 --lockstep --no-pause -c "$T/pause.conf" --frame "127.0.0.1:$FRAME_PORT" \
    --plan "$T/plan/profiles.h5" -o "$T/s.h5" --run-dir "$T/rd2" || fail "daemon2 did not start (exit $DAEMON_RC)"
SOCK=$T/rd2/kneebenchd.sock
"$B/kneebench-status" --socket "$SOCK" --continue >"$T/early.out" 2>&1
rc=$?
[ $rc -eq 6 ] && grep -q "not waiting" "$T/early.out" || fail "continue while recording: exit $rc: $(cat "$T/early.out")"
wait_operator "$SOCK"
kill -TERM "$DAEMON_PID"
wait_daemon
FRAME_STATE=$(read_frame "$FRAME_PORT")
stop_pid "$FRAME_PID"
[ "$DAEMON_RC" -eq 6 ] || fail "stopped while paused: exit $DAEMON_RC, want 6"
pos=$(echo "$FRAME_STATE" | awk '{print $2}')
"$PY" -c "import sys; sys.exit(abs($pos) > 1e-4)" || fail "stopped while paused: the frame at $pos m"
ok "stopped while paused: exit 6, the frame at the safe position; --continue while recording refused"

# Hostile: the actuator moved while paused (an operator jogging the frame by hand: here a
# second Modbus client ramping it to 20 mm within the envelope and holding it there). On
# --continue the daemon must not drive it back to where it left it nor start a ramp from
# where it is: the resume's resync refuses ("not where the last command put it"), no run
# is opened, and the daemon ends with an interlock, never having sent a command outside
# the envelope: the emulator charges each command to the connection that sent it
# (kneebench-frame(1) --counts, client.N.*), the hand's connection is declared the test's
# own (hand_client: it may step as it likes), and the daemon's are held to 0 below and by
# daemon_lib's exit check.
start_frame frame3 --listen 127.0.0.1:0 --clock lockstep --world "$T/leak.world"
start_daemon daemon3 --lockstep --no-pause -c "$T/pause.conf" --frame "127.0.0.1:$FRAME_PORT" \
    --plan "$T/plan/profiles.h5" -o "$T/m.h5" --run-dir "$T/rd3" || fail "daemon3 did not start (exit $DAEMON_RC)"
SOCK=$T/rd3/kneebenchd.sock
wait_operator "$SOCK"
mkfifo "$T/hand.fifo"
exec 9<>"$T/hand.fifo"
"$PY" - "$FRAME_PORT" >"$T/hand.log" 2>&1 9<&- 3<"$T/hand.fifo" <<'PY' &
import os, select, struct, sys
from pymodbus.client import ModbusTcpClient
c = ModbusTcpClient("127.0.0.1", port=int(sys.argv[1]))
c.connect()
print("hand at %s:%d" % c.socket.getsockname()[:2], flush=True)  # the frame's name for it
def f32(regs):
    return struct.unpack(">f", struct.pack(">HH", regs[0], regs[1]))[0]
def move(x, seq):
    w = struct.unpack(">HH", struct.pack(">f", x))
    r = c.readwrite_registers(read_address=16, read_count=22, write_address=0,
                              write_registers=[1, 1, seq & 0xFFFF, 0, w[0], w[1]], slave=1)
    return f32(r.registers[14:16])
# A jog within the envelope as the emulator judges it (kneebench-frame --counts): steps
# of 20 um, and after the daemon's SAFE commands have pulled the actuator back (this
# client stalled), on again from where the actuator is, never a jump to the target.
x, seq, pos, held = 0.0, 1, 0.0, False
while not (held and select.select([3], [], [], 0)[0]):  # then held there until told
    now = f32(c.read_holding_registers(16, 22, slave=1).registers[14:16])
    x = now + 2e-5 if now < x - 1e-3 else min(0.02, x + 2e-5)
    pos = move(x, seq); seq += 1
    if not held and x >= 0.02:
        held = True
        print("moved to %.6f m" % pos, flush=True)
print("let go at %.6f m" % pos, flush=True)
PY
HAND_PID=$!
MY_PIDS="$MY_PIDS $HAND_PID"
wait_output "$T/hand.log" "moved to" "$HAND_PID" 400 "the hand client failed" "the frame was not moved"
HAND=$(sed -n 's/^hand at //p' "$T/hand.log")
[ -n "$HAND" ] || fail "the hand client did not say its address: $(cat "$T/hand.log")"
hand_client "$FRAME_COUNTS" "$HAND"
"$B/kneebench-status" --socket "$SOCK" --continue >/dev/null || fail "continue refused (moved frame)"
wait_output "$T/daemon3.log" "not driving it back" "$DAEMON_PID" 600 "daemon3 ended without refusing" \
    "daemon3 did not refuse the moved frame"
echo go >&9
exec 9>&-
wait "$HAND_PID"
forget_pid "$HAND_PID"
wait_daemon
stop_pid "$FRAME_PID"
[ "$DAEMON_RC" -eq 5 ] || fail "moved while paused: daemon exit $DAEMON_RC, want 5 (interlock)"
grep -q "is not where the last command 0.000000 m put it: measured 0.0" "$T/daemon3.log" ||
    fail "moved while paused: no refusal naming the position: $(grep -i interlock "$T/daemon3.log" | head -3)"
"$PY" - "$T/m.h5" <<'PY' || fail "moved while paused: the file"
import h5py, sys
names = list(h5py.File(sys.argv[1], "r")["runs"])
assert names == ["F090E090_normal_d0001"], "runs after the refused resume: %s" % names
PY
# The daemon's connection(s): every commanding client but the hand, each held to 0 (the
# exit check holds their sum to 0 too); there must be one, or nothing was checked.
DAEMON_COUNTS=$(awk -v hand="$HAND" '
    { split($1, p, ".") }
    p[1] == "client" && p[3] == "peer" { peer[p[2]] = $2 }
    p[1] == "client" && p[3] != "peer" && p[3] != "id" { v[p[2], p[3]] = $2 }
    END {
        for (c in peer) {
            if (peer[c] == hand) { printf "hand client %s %s: %d outside the envelope; ", c, peer[c], v[c, "envelope_violations"]; continue }
            n++; bad += v[c, "envelope_violations"] + v[c, "bad_commands"]
            printf "daemon client %s %s: %d commands, %d outside the envelope, %d outside the stroke; ", c, peer[c], v[c, "commands"], v[c, "envelope_violations"], v[c, "bad_commands"]
        }
        exit !(n >= 1 && bad == 0)
    }' "$FRAME_COUNTS") || fail "moved while paused: the daemon's commands on the frame: $DAEMON_COUNTS($(tr '\n' ' ' <"$FRAME_COUNTS"))"
grep -q "^client\.[0-9]*\.peer $HAND$" "$FRAME_COUNTS" || fail "moved while paused: the frame counted no commands of the hand ($HAND)"
ok "moved while paused: the resume refused ($(grep -o 'put it: measured [^,]*' "$T/daemon3.log" | head -1)), no run opened, exit 5; $DAEMON_COUNTS"
echo PASS
