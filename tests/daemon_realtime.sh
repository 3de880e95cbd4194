#!/bin/bash
# daemon_realtime — one profile recorded in real time from the in-tree emulator:
#  - every slot accounted for: recorded samples + missed slots = the profile's samples,
#    each on-time command equal to the plan's sample of its slot, and after an overrun
#    no jump (the command catches up at most at twice the profile's step);
#  - mean rate within 0.1 % of 361.4 Hz from the recorded host clock (slots over
#    elapsed time: counts, not a wall-clock assertion), and the frame's clock agreeing;
#  - late samples flagged (bit 0) and the count stored equals the flags;
#  - live: `kneebench status` answers while recording, an h5py SWMR reader sees the
#    flushed samples grow, and SIGHUP reopens a rotated log.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

RUN=F090E090_fast
make_plan "$T/plan"
# The interlocks are daemon_errors' subject. Here, on a shared machine, a scheduling
# stall of tens of ms makes the emulated servo jump after it (a force spike against the
# damper), and a frame process starved for a while answers late: wide limits and a
# long response timeout keep such a stall from stopping the run under test.
printf 'limits = { force_max_n = 100000.0; tracking_error_max_m = 0.02; };\nframe = { timeout_s = 3.0; };\n' >"$T/wide.conf"
start_frame frame --listen 127.0.0.1:0 --clock realtime
SOCK="$T/run/kneebenchd.sock"
start_daemon daemon -c "$T/wide.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" \
    -o "$T/rt.h5" --run-dir "$T/run" --runs "$RUN" --log "$T/kneebenchd.log" ||
    fail "daemon did not start (exit $DAEMON_RC)"

wait_status "$SOCK" flushed 400
"$B/kneebench-status" --socket "$SOCK" >"$T/status.txt" || fail "kneebench status failed"
grep -q "^state: recording" "$T/status.txt" || fail "status: $(cat "$T/status.txt")"
grep -q "^run: 1 of 1 $RUN" "$T/status.txt" || fail "status run line: $(cat "$T/status.txt")"
"$B/kneebench-status" --socket "$SOCK" --json | "$PY" -c '
import json, sys
s = json.load(sys.stdin)
assert s["state"] == "recording" and s["run_id"] == "'$RUN'" and s["samples"] > 0, s' ||
    fail "status --json"
ok "kneebench status while recording: $(grep '^samples' "$T/status.txt")"

# The loop's real-time priority, where it may have one, is not inherited by the
# recorder's compaction child (SCHED_RESET_ON_FORK): main thread's tid = the pid.
# Where SCHED_FIFO is not permitted (no CAP_SYS_NICE, no RLIMIT_RTPRIO: a container,
# a user without rights) the daemon runs at normal priority, and so is not checked.
if chrt -f 1 true 2>/dev/null; then
    "$PY" -c 'import os, sys
p = os.sched_getscheduler(int(sys.argv[1]))
assert p == os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, hex(p)' "$DAEMON_PID" ||
        fail "acquisition loop not SCHED_FIFO with reset-on-fork"
    ok "acquisition loop at SCHED_FIFO, reset on fork"
fi

# Live reading: SWMR reader sees at least the samples the daemon reports flushed.
F1=$(status_value "$SOCK" flushed)
"$PY" - "$T/rt.h5" "$RUN" "$F1" <<'EOF' || fail "SWMR live read"
import sys, h5py
f = h5py.File(sys.argv[1], "r", libver="latest", swmr=True)
d = f["runs/%s/force" % sys.argv[2]]
n0 = d.shape[0]
assert n0 >= int(sys.argv[3]), (n0, sys.argv[3])
print("ok: SWMR reader sees %d samples while recording (status said %s flushed)" % (n0, sys.argv[3]))
EOF

# Log rotation: move the log away, SIGHUP, the daemon writes a new one.
mv "$T/kneebenchd.log" "$T/kneebenchd.log.1"
kill -HUP "$DAEMON_PID"
for i in $(seq 100); do [ -s "$T/kneebenchd.log" ] && break; sleep 0.05; done
grep -q "log reopened" "$T/kneebenchd.log" || fail "SIGHUP did not reopen the log"
ok "SIGHUP reopened the log"

wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "daemon exit $DAEMON_RC"
grep -q "run 1 of 1 $RUN: cycle" "$T/kneebenchd.log" "$T/kneebenchd.log.1" ||
    fail "no progress line in the log"

"$PY" - "$T/rt.h5" "$T/plan/profiles.h5" "$RUN" <<'EOF' || fail "recorded data"
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
run = sys.argv[3]
g = f["runs/" + run]
p = h5py.File(sys.argv[2], "r")
plan_cmd = None
for name in ("runs/%s/position_cmd" % run, "profiles/%s/position_cmd" % run):
    if name in p:
        plan_cmd = p[name][:]
if plan_cmd is None:  # find the run wherever the plan keeps it
    def visit(name, obj):
        global plan_cmd
        if plan_cmd is None and name.endswith(run + "/position_cmd"):
            plan_cmd = obj[:]
    p.visititems(visit)
assert plan_cmd is not None, "run not in plan"
a = g.attrs
n = g["time"].shape[0]
missed, late = int(a["missed_slots"]), int(a["late_samples"])
planned = len(plan_cmd)
assert a["status"] == "complete", a["status"]
assert n + missed == planned, (n, missed, planned)
assert int(a["planned_samples"]) == planned
flags = g["flags"][:]
assert int(np.count_nonzero(flags & 1)) == late, (np.count_nonzero(flags & 1), late)
assert not np.any(flags & 6), "gap or interlock flags in a clean run"
# Which slot each sample took: from the host clock (slots are 1/361.4 s apart).
t = g["time"][:]
h = g["host_time"][:]
# a sample is taken within half a period after its deadline k/361.4, never before
slots = np.floor(h * 361.4).astype(int)
assert np.all(np.diff(slots) >= 1), "two samples in one slot: a burst"
assert slots[-1] <= planned - 1 + 1
cmd = g["position_cmd"][:]
want = plan_cmd[np.clip(slots, 0, planned - 1)]
on_time = (flags & 1) == 0
bad = np.count_nonzero(cmd[on_time] != want[on_time])
assert bad == 0, "%d on-time commands differ from the plan's sample of their slot" % bad
# after an overrun the command catches up, never faster than twice the profile's step
steps = np.abs(np.diff(plan_cmd)).max()
assert np.abs(np.diff(cmd)).max() <= 2 * steps + 1.1e-6, "a command jumped"
span = slots[-1] - slots[0]
rate_host = span / (h[-1] - h[0])
# The frame's clock is read when the frame serves the exchange, which on a loaded
# machine may itself be late: the slope of frame time against slot over the whole run
# is what the frame's clock says of the mean rate.
rate_frame = 1.0 / np.polyfit(slots, t, 1)[0]
# The pacing is the daemon's: its clock must give 361.4 Hz within 0.1 %. The frame's
# clock agrees within 1 % (a starved frame process reads its clock late, unevenly).
assert abs(rate_host / 361.4 - 1) < 1e-3, ("host clock", rate_host)
assert abs(rate_frame / 361.4 - 1) < 1e-2, ("frame clock", rate_frame)
# late samples are exactly those after skipped slots or started late
skipped_before = np.concatenate([[False], np.diff(slots) > 1])
assert np.all(flags[skipped_before] & 1), "a sample after missed slots is not flagged late"
print("ok: %d samples + %d missed = %d planned; %d late flagged; rate %.4f Hz (frame), "
      "%.4f Hz (host)" % (n, missed, planned, late, rate_frame, rate_host))
EOF
echo PASS
