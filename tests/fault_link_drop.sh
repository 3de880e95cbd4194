#!/bin/bash
# fault_link_drop — the Modbus TCP link drops (connection reset) while kneebenchd
# records, the frame itself stays up (docs/RELIABILITY.md). A proxy between daemon and
# emulator (tests/tcp_drop_proxy.py) resets the connection once on demand.
# Expected: the daemon reconnects, flags the gap (bit 1) on the first sample after it,
# resumes at the next gait-cycle start (the slots in between counted as missed), every
# run completes with recorded + missed = planned, and no sample before the drop is lost.
# Lockstep clock: the test is about the link, not about timing on a loaded machine.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

RUNS=F000E000_slow,F000E000_normal,F000E000_fast
make_plan "$T/plan" --cycles 30 # long runs: time to drop the link well inside one
PLAN="$T/plan/profiles.h5"
start_frame frame --listen 127.0.0.1:0 --clock lockstep
mkfifo "$T/proxy.out" "$T/proxy.in"
exec 5<>"$T/proxy.in"
"$PY" "$S/tests/tcp_drop_proxy.py" "$FRAME_PORT" "$T/drop-now" <"$T/proxy.in" >"$T/proxy.out" 2>"$T/proxy.log" &
PROXY_PID=$!
MY_PIDS="$MY_PIDS $PROXY_PID"
exec 6<"$T/proxy.out"
read -r -t 20 -u 6 line || fail "proxy not ready"
PPORT=${line#port }
start_daemon daemon --lockstep --frame "127.0.0.1:$PPORT" --plan "$PLAN" -o "$T/drop.h5" \
    --run-dir "$T/run" --runs "$RUNS" --log "$T/kneebenchd.log" || fail "daemon did not start ($DAEMON_RC)"
# Drop while a run is being recorded, well inside it (lockstep runs take ~0.2 s; the
# proxy acts within 10 ms): poll the status until such a moment, bounded.
SOCK="$T/run/kneebenchd.sock"
dropped_in=""
for i in $(seq 2000); do
    "$B/kneebench-status" --socket "$SOCK" >"$T/status.txt" 2>/dev/null || { kill -0 "$DAEMON_PID" 2>/dev/null || break; continue; }
    read -r n of planned <<<"$(sed -n 's/^samples: //p' "$T/status.txt")"
    if grep -q '^state: recording' "$T/status.txt" && [ "${n:-0}" -ge 300 ] && [ "${n:-0}" -le $(( ${planned:-0} - 1200 )) ]; then
        dropped_in=$(sed -n 's/^run: [0-9]* of [0-9]* //p' "$T/status.txt")
        break
    fi
done
[ -n "$dropped_in" ] || fail "never saw a run in progress to drop the link in"
: >"$T/drop-now"
ok "link dropped during run $dropped_in at sample $n of $planned"
read -r -t 20 -u 6 line || fail "proxy did not drop the link"
[ "$line" = dropped ] || fail "proxy said '$line'"
wait_daemon
exec 5>&- 6<&-
[ "$DAEMON_RC" -eq 0 ] || fail "daemon exit $DAEMON_RC after the link drop"
grep -q "link back after" "$T/kneebenchd.log" || fail "no reconnect in the log"
grep -i "link" "$T/kneebenchd.log" | head -n 3 | sed 's/^/  log: /'
"$PY" - "$T/drop.h5" "$PLAN" "$RUNS" <<'PYEOF' || fail "recorded runs"
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
p = h5py.File(sys.argv[2], "r")
total_gaps = 0
for run in sys.argv[3].split(","):
    g = f["runs/" + run]
    a = g.attrs
    n = g["time"].shape[0]
    planned = p["runs/%s/position_cmd" % run].shape[0]
    assert a["status"] == "complete", (run, a["status"])
    assert n + int(a["missed_slots"]) == planned, (run, n, a["missed_slots"], planned)
    flags = g["flags"][:]
    gaps = np.flatnonzero(flags & 2)
    assert len(gaps) == int(a["gaps"]), (run, gaps, a["gaps"])
    total_gaps += len(gaps)
    # the commands are the plan's, in order, only the missed slots left out
    plan = p["runs/%s/position_cmd" % run][:]
    cmd = g["position_cmd"][:]
    j = 0
    for x in cmd:
        while j < planned and plan[j] != x:
            j += 1
        assert j < planned, (run, "a recorded command is not the next plan sample")
        j += 1
    if len(gaps):
        # before the gap: every slot recorded (lockstep: nothing missed before it)
        assert np.array_equal(cmd[:gaps[0]], plan[:gaps[0]]), (run, "samples before the drop lost")
        print("ok: run %s: gap flagged at sample %d, %d samples + %d missed = %d planned"
              % (run, gaps[0], n, int(a["missed_slots"]), planned))
assert total_gaps == 1, ("one drop, one gap", total_gaps)
PYEOF
echo PASS
