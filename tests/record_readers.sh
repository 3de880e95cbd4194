#!/bin/bash
# record_readers — readers never stop or damage a recording, and tell the truth about a
# live file (issue 20, item 6; kneebench-file(5) READING A FILE BEING RECORDED). A
# lockstep campaign of nine short runs, flushed often enough that run ends compact the
# file (a new inode under the same name), with readers started during run 1 (a proxy,
# tests/hold_proxy.py, holds the daemon until they run) and kept running to the end:
#   - an h5py SWMR reader that opened the live file and keeps it open, refreshing, across
#     every run boundary and compaction (HDF5's file lock held the whole time: before
#     the fix, the daemon's reopen at the end of run 1 failed on it, deterministically);
#   - an h5py reader opening and closing the file in a tight loop (default HDF5 file
#     locking, as a user's script has it);
#   - `kneebench info` in a tight loop, as a user checking progress would.
# The campaign must end complete (exit 0), every run with exactly its profile's samples;
# info must exit 0 every time, never call the live file "truncated or damaged", say it
# is "being recorded by kneebenchd, pid N" (the daemon's) and list finished runs while
# the campaign records; the loop readers must have run across at least one compaction.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

make_plan "$T/prof" --cycles 2 --hold 0.2
"$B/tests/kb-plan-subset" "$T/prof/profiles.h5" "$T/plan.h5" F000E000 F090E090 F180E180 >/dev/null ||
    fail "plan subset"
PLAN=$T/plan.h5
printf 'flush_interval_s = 0.01;\nframe = { timeout_s = 30.0; };\n' >"$T/d.conf"
CAMP=$T/camp.h5
STOP=$T/stop-readers

start_frame frame --listen 127.0.0.1:0 --clock lockstep
coproc PROXY { "$PY" "$S/tests/hold_proxy.py" "$FRAME_PORT" x300 2>>"$T/proxy.log"; }
PXPID=$PROXY_PID
exec 5<&"${PROXY[0]}" 6>&"${PROXY[1]}"
MY_PIDS="$MY_PIDS $PXPID"
read -r -t 20 -u 5 line || fail "proxy not ready"
start_daemon camp -c "$T/d.conf" --lockstep --frame "127.0.0.1:${line#port }" --plan "$PLAN" -o "$CAMP" \
    --run-dir "$T/run" || fail "daemon did not start ($DAEMON_RC)"
DPID=$DAEMON_PID
read -r -t 60 -u 5 line || fail "the proxy never held the daemon"
[ "$(status_value "$T/run/kneebenchd.sock" run)" = 1 ] || fail "held outside run 1"

# The holder: open during run 1, kept open to the end, every dataset refreshed in turn.
"$PY" - "$CAMP" "$STOP" >"$T/holder.log" 2>&1 <<'PYEOF' &
import os, sys, h5py
path, stop = sys.argv[1:3]
f = h5py.File(path, "r", libver="latest", swmr=True)
print("open inode %d" % os.stat(path).st_ino, flush=True)
n = 0
while not os.path.exists(stop):
    try:
        for run in list(f["runs"]):
            f["runs"][run]["time"].refresh()
            n += 1
    except Exception as e:  # the writer may change what this old view points at
        print("refresh: %s" % e, flush=True)
print("refreshes %d" % n, flush=True)
PYEOF
HOLDER=$!
MY_PIDS="$MY_PIDS $HOLDER"
# The loop of opens and closes, noting the inode it opened (a compaction changes it).
"$PY" - "$CAMP" "$STOP" >"$T/loop.log" 2>&1 <<'PYEOF' &
import os, sys, h5py
path, stop = sys.argv[1:3]
opened, refused, inodes = 0, 0, set()
while not os.path.exists(stop):
    try:
        ino = os.stat(path).st_ino
        with h5py.File(path, "r", libver="latest", swmr=True) as f:
            len(f["runs"])
        opened += 1
        inodes.add(ino)
        if opened == 1:
            print("first open", flush=True)
    except Exception:
        refused += 1  # a reader's own failure (the writer between states) is allowed
print("opened %d refused %d inodes %d" % (opened, refused, len(inodes)), flush=True)
PYEOF
LOOP=$!
MY_PIDS="$MY_PIDS $LOOP"
(
    i=0
    while [ ! -e "$STOP" ]; do
        i=$((i + 1))
        "$B/kneebench-info" "$CAMP" >"$T/info.$i.out" 2>&1
        echo "$i $?" >>"$T/info.rc"
    done
) &
INFO=$!
MY_PIDS="$MY_PIDS $INFO"
wait_output "$T/holder.log" "^open" "$HOLDER" 400 "the SWMR holder did not open the live file" "holder: no open"
wait_output "$T/loop.log" "^first open" "$LOOP" 400 "the reader loop never opened the live file" "loop: no open"
wait_output "$T/info.rc" "^1 " "$INFO" 400 "info loop" "info loop: no first run"
echo go >&6
wait_daemon
touch "$STOP"
# A bounded wait for the open/close loop, not a wait for readiness: an h5py reader that
# opened the old file just as a compaction replaced it can sit in HDF5 1.10's metadata
# retry, whose sleep doubles each time (seen in CI: 9 min in H5C_protect/H5_nanosleep).
# That is the library's reader, not the daemon; it is reported and stopped, and the
# campaign is judged below as for any reader (docs/RELIABILITY.md, "SWMR readers").
for i in $(seq 120); do
    kill -0 "$LOOP" 2>/dev/null || break
    sleep 0.5
done
LOOP_STUCK=0
if kill -0 "$LOOP" 2>/dev/null; then
    echo "known: the h5py open/close loop is still inside HDF5 60 s after the end; stopped"
    kill "$LOOP" 2>/dev/null
    LOOP_STUCK=1
fi
for p in $HOLDER $LOOP $INFO; do
    wait "$p"
    forget_pid "$p"
done
stop_pid "$FRAME_PID"
wait "$PXPID" 2>/dev/null
forget_pid "$PXPID"
exec 5<&- 6>&-

[ "$DAEMON_RC" -eq 0 ] || fail "the campaign with readers: exit $DAEMON_RC: $(grep -i error "$T/camp.log" | head -3)"
ok "campaign exit 0 with readers; holder: $(tail -1 "$T/holder.log"); loop: $(tail -1 "$T/loop.log")"
"$PY" - "$CAMP" "$PLAN" <<'PYEOF' || fail "campaign check"
import sys, h5py, numpy as np
f, p = h5py.File(sys.argv[1], "r"), h5py.File(sys.argv[2], "r")
runs, plan = list(f["runs"]), list(p["runs"])
assert sorted(runs) == sorted(plan), (runs, plan)
total = 0
for r in runs:
    g = f["runs/" + r]
    n = g["time"].shape[0]
    want = p["runs/" + r]["position_cmd"].shape[0]
    assert g.attrs["status"] == "complete", (r, g.attrs["status"])
    assert n == want and int(g.attrs["samples"]) == n, (r, n, want)
    for d in ("position_cmd", "position", "force", "cycle", "phase", "flags", "host_time"):
        assert g[d].shape == (n,), (r, d)
    assert np.array_equal(g["position_cmd"][:], p["runs/" + r]["position_cmd"][:]), r
    total += n
assert len(runs) == 9, runs
print("ok: 9 runs complete, %d samples, every run its profile's length" % total)
PYEOF

ninfo=$(wc -l <"$T/info.rc")
bad=$(grep -l "truncated or damaged" "$T"/info.*.out | head -1)
[ -z "$bad" ] || fail "info called the live file truncated or damaged: $(cat "$bad")"
# Every info exit 0: the recorder keeps the file SWMR-readable between runs, and waits
# for kneebench readers before it changes the file in place (kb_claim.h), so none reads
# a half-changed file. While the daemon lived, each says who records it.
live=0 listed=0
while read -r i rc; do
    out=$T/info.$i.out
    [ "$rc" -eq 0 ] || fail "info $i on the live file: exit $rc: $(head -c 800 "$out")"
    if grep -qF "being recorded by kneebenchd, pid $DPID" "$out"; then
        live=$((live + 1))
        grep -q " complete " "$out" && listed=$((listed + 1))
    fi
done <"$T/info.rc"
[ "$live" -gt 0 ] || fail "no info of the $ninfo said the file is being recorded by kneebenchd, pid $DPID: $(head -c 600 "$T/info.1.out")"
[ "$listed" -gt 0 ] || fail "no info listed a finished run while the campaign recorded ($live said live): $(head -c 800 "$T/info.$ninfo.out")"
inodes=$(sed -n 's/.* inodes \([0-9]*\)$/\1/p' "$T/loop.log")
# (a loop stopped inside HDF5 above printed no count: it was killed there, the known
# case, and what it saw is not known; the campaign was judged above all the same)
if [ "$LOOP_STUCK" = 1 ]; then
    echo "known: the loop reader was stopped inside HDF5, its inodes not counted ($(tail -1 "$T/loop.log"))"
else
    [ "${inodes:-0}" -ge 2 ] || fail "the loop reader saw ${inodes:-no} inode(s): no compaction while it read ($(tail -1 "$T/loop.log"))"
fi
ok "info ran $ninfo times ($live said 'being recorded by kneebenchd, pid $DPID', $listed listed finished runs), never 'truncated or damaged'"
echo PASS
