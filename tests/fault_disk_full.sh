#!/bin/bash
# fault_disk_full — the disk fills up while kneebenchd records (docs/RELIABILITY.md).
# The disk is made full by an LD_PRELOAD shim (tests/libenospc.so: every write to the
# campaign file fails with ENOSPC once a trigger file exists), so the test runs the same
# unprivileged and as root, without a tmpfs or loop mount, and fills the disk exactly
# when wanted: after the daemon has reported samples flushed.
# Lockstep clock (a real-time run on a loaded machine may trip the tracking interlock
# first, which is not what this test is about) and runs of 60 gait cycles, so a run
# lasts long enough, even in lockstep, for several flushes and a status snapshot.
# Expected: the daemon stops with exit 1 and a message saying the disk is full and how
# many samples are kept; the frame is sent to its safe position; once there is space
# again `kneebench recover` makes the file readable and every sample reported flushed
# before the disk filled is in it (at most one flush interval, 0.25 s, is lost).
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
SHIM="$B/tests/libenospc.so"
[ -f "$SHIM" ] || fail "no $SHIM"

make_plan "$T/plan" --cycles 60
PLAN="$T/plan/profiles.h5"
RUNS=F000E000_slow,F000E000_normal,F000E000_fast
start_frame frame --listen 127.0.0.1:0 --clock lockstep
# The shim and an ASan runtime cannot both come first in the link order; the check
# only matters for interposing allocators, which the shim does not.
export ASAN_OPTIONS="${ASAN_OPTIONS:+$ASAN_OPTIONS:}verify_asan_link_order=0"
KB_ENOSPC_MATCH="$T/full.h5" KB_ENOSPC_TRIGGER="$T/disk-is-full" LD_PRELOAD="$SHIM" \
    start_daemon daemon --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/full.h5" \
    --run-dir "$T/run" --runs "$RUNS" --log "$T/kneebenchd.log" ||
    fail "daemon did not start ($DAEMON_RC)"
SOCK="$T/run/kneebenchd.sock"
wait_status "$SOCK" flushed 300
# One snapshot while a run is being recorded with samples of it on disk (between runs
# the counters of the last run and the id of the next may be mixed): retried, bounded.
for i in $(seq 400); do
    "$B/kneebench-status" --socket "$SOCK" >"$T/status.txt" 2>/dev/null ||
        { kill -0 "$DAEMON_PID" 2>/dev/null || fail "daemon gone before the disk filled"; continue; }
    RUN=$(sed -n 's/^run: [0-9]* of [0-9]* //p' "$T/status.txt")
    FLUSHED=$(sed -n 's/^flushed: //p' "$T/status.txt" | awk '{print $1}')
    grep -q '^state: recording' "$T/status.txt" && [ -n "$RUN" ] && [ "${FLUSHED:-0}" -gt 0 ] && break
    RUN=""
done
[ -n "$RUN" ] || fail "no recording snapshot: $(cat "$T/status.txt")"
: >"$T/disk-is-full"
ok "disk full during run $RUN with $FLUSHED samples of it flushed"
wait_daemon
[ "$DAEMON_RC" -eq 1 ] || fail "disk full: exit $DAEMON_RC, want 1"
grep -qi "disk full" "$T/kneebenchd.log" || fail "no 'disk full' message in the log"
grep -i "disk full" "$T/kneebenchd.log" | head -n 2 | sed 's/^/  log: /'
read -r ST POS RUNNO <<<"$(read_frame "$FRAME_PORT")"
[ $((ST & 4)) -ne 0 ] || fail "frame not at the safe position after the failure (status $ST, position $POS)"
ok "daemon stopped with exit 1, frame at the safe position (status $ST)"
stop_pid "$FRAME_PID"

# Space again: recover keeps every flushed sample.
rm -f "$T/disk-is-full"
"$B/kneebench" recover "$T/full.h5" >"$T/recover.out" 2>&1 || fail "recover: $(cat "$T/recover.out")"
sed 's/^/  recover: /' "$T/recover.out"
"$PY" - "$T/full.h5" "$PLAN" "$RUN" "$FLUSHED" "$RUNS" <<'PYEOF' || fail "recovered run"
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
p = h5py.File(sys.argv[2], "r")
run, flushed = sys.argv[3], int(sys.argv[4])
order = sys.argv[5].split(",")
done = [r for r in order if r in f["runs"]]
assert run in done, (run, done)
# the runs before the fault are whole and complete; the last one recorded is not
for r in done[:-1]:
    g = f["runs/" + r]
    assert g.attrs["status"] == "complete", (r, g.attrs["status"])
    assert g["time"].shape[0] == p["runs/%s/time" % r].shape[0], r
last = f["runs/" + done[-1]]
assert last.attrs["status"] in ("incomplete", "aborted"), last.attrs["status"]
g = f["runs/" + run]
n = g["time"].shape[0]
assert n >= flushed, ("flushed samples lost", n, flushed)
for d in ("position_cmd", "position", "force", "cycle", "phase", "flags"):
    assert g[d].shape == (n,), d
plan = p["runs/%s/position_cmd" % run][:]
assert np.array_equal(g["position_cmd"][:], plan[:n]), "kept commands differ from the plan"
print("ok: %d runs complete before the fault; run %s: %d samples kept (status %s), %d were "
      "reported flushed before the disk filled; %d of %d runs recorded"
      % (len(done) - 1, run, n, g.attrs["status"], flushed, len(done), len(order)))
PYEOF
echo PASS
