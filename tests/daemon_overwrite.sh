#!/bin/bash
# daemon_overwrite — kneebenchd never replaces an existing campaign file unasked
# (kneebenchd(8), -o and --overwrite):
#  A. an existing non-empty output file (named by -o, or by `output` in the config) is
#     refused with exit 2 and a message naming the file and --overwrite, before any
#     exchange with the frame (the emulator counts 0 exchanges), the file unchanged;
#  B. an empty output file (mktemp) holds nothing and is recorded into;
#  C. with --overwrite the existing file is replaced by the new campaign;
# and one writer per campaign file (kb_record_claim, kneebenchd(8) FILES):
#  D. a second kneebenchd on a file being recorded, with and without --overwrite, is
#     refused (exit 2, "being recorded"), as is kneebench recover, twice: during run 1
#     and during run 2 (after run 1 was completed and compacted); the refused daemons
#     exchange nothing with their frame, and the first campaign's runs are
#     bit-identical to a baseline campaign recorded without the attempts (lockstep; a
#     proxy holds one request of the first daemon while the attempts are made);
#  E. output-path problems are refused before the frame sees any exchange, exit 2,
#     with the system's reason: --overwrite on a symbolic link (the target untouched),
#     a dangling symbolic link, a missing directory, an unwritable directory, a
#     directory as the file; and --runs with more ids than a campaign holds.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

RUN=F000E000_fast
make_plan "$T/plan" --cycles 1 --hold 0.2
PLAN=$T/plan/profiles.h5
# Something worth keeping: a campaign-like HDF5 file (the plan) and its pristine copy.
cp "$PLAN" "$T/keep.h5"
cp "$PLAN" "$T/keep.orig"

# ---- A: refused, before the frame is touched ----
start_frame frameA --listen 127.0.0.1:0 --clock lockstep
"$B/kneebenchd" -f --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/keep.h5" \
    --runs "$RUN" --run-dir "$T/runA" >"$T/refuse.out" 2>&1
rc=$?
[ $rc -eq 2 ] || fail "existing file: exit $rc, want 2 ($(cat "$T/refuse.out"))"
grep -q "$T/keep.h5" "$T/refuse.out" || fail "the message does not name the file: $(cat "$T/refuse.out")"
grep -q -- "--overwrite" "$T/refuse.out" || fail "the message does not say --overwrite: $(cat "$T/refuse.out")"
cmp -s "$T/keep.h5" "$T/keep.orig" || fail "the existing file was changed"
ok "A: -o existing file refused: $(head -1 "$T/refuse.out")"

printf 'output = "%s";\nplan = "%s";\n' "$T/keep.h5" "$PLAN" >"$T/out.conf"
"$B/kneebenchd" -f --lockstep -c "$T/out.conf" --frame "127.0.0.1:$FRAME_PORT" --runs "$RUN" \
    --run-dir "$T/runA" >"$T/refuse2.out" 2>&1
rc=$?
[ $rc -eq 2 ] || fail "existing file from the config: exit $rc, want 2 ($(cat "$T/refuse2.out"))"
grep -q "$T/keep.h5" "$T/refuse2.out" || fail "config case: the message does not name the file"
cmp -s "$T/keep.h5" "$T/keep.orig" || fail "the existing file was changed (config case)"
stop_pid "$FRAME_PID"
grep -q "after 0 exchanges" "$T/frameA.log" ||
    fail "the refused daemons exchanged with the frame: $(grep exchanges "$T/frameA.log")"
ok "A: output from the config refused too; the frame saw 0 exchanges"

# ---- B and C: an empty file, and --overwrite ----
start_frame frameB --listen 127.0.0.1:0 --clock lockstep
EMPTY=$(mktemp "$T/empty.XXXXXX")
start_daemon empty --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$EMPTY" \
    --runs "$RUN" --run-dir "$T/runB" || fail "empty output file: daemon did not start ($DAEMON_RC)"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "empty output file: exit $DAEMON_RC"
start_daemon over --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/keep.h5" \
    --overwrite --runs "$RUN" --run-dir "$T/runB" || fail "--overwrite: daemon did not start ($DAEMON_RC)"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "--overwrite: exit $DAEMON_RC"
stop_pid "$FRAME_PID"
"$PY" - "$EMPTY" "$T/keep.h5" "$RUN" <<'EOF' || fail "recorded files"
import sys, h5py
for path in sys.argv[1:3]:
    f = h5py.File(path, "r")
    assert f.attrs["format"] == "kneebench", (path, dict(f.attrs))
    runs = list(f["runs"])
    assert runs == [sys.argv[3]], (path, runs)
    g = f["runs/" + sys.argv[3]]
    assert g.attrs["status"] == "complete" and g["time"].shape[0] > 0, (path, g.attrs["status"])
print("ok: B, C: the empty file and the --overwrite file each hold the new run, complete")
EOF
cmp -s "$T/keep.h5" "$T/keep.orig" && fail "--overwrite left the old file"
ok "C: --overwrite replaced the file"

# ---- D: one writer per campaign file ----
RUNS2=F000E000_fast,F090E000_fast,F180E000_fast
# Runs of 20 cycles (about 7400 exchanges each with the approach).
make_plan "$T/plan20" --cycles 20 --hold 0.2
PLAN20=$T/plan20/profiles.h5
printf 'frame = { timeout_s = 30.0; };\n' >"$T/hold.conf"
# A transparent proxy between the first daemon and its frame (tests/hold_proxy.py) that
# holds the daemon's Nth Modbus request (rN) until told "go" on stdin, printing "held N":
# the daemon then waits for its answer (frame.timeout_s = 30) at a known point of the
# campaign, whatever the machine's load. Nothing else changes: the lockstep frame sees
# the same requests in the same order, so the campaign is the baseline's.
# start_proxy UPSTREAM_PORT HOLD...: the proxy as a coprocess; sets PROXY_PORT.
start_proxy() {
    coproc PROXY { "$PY" "$S/tests/hold_proxy.py" "$@" 2>>"$T/proxy.log"; }
    # bash forgets PROXY_PID and the PROXY descriptors once the coprocess ends: copies
    PXPID=$PROXY_PID
    exec 5<&"${PROXY[0]}" 6>&"${PROXY[1]}"
    MY_PIDS="$MY_PIDS $PXPID"
    read -r -t 20 -u 5 line || fail "proxy not ready"
    PROXY_PORT=${line#port }
}
start_frame frameBase --listen 127.0.0.1:0 --clock lockstep
start_proxy "$FRAME_PORT"
start_daemon base -c "$T/hold.conf" --lockstep --frame "127.0.0.1:$PROXY_PORT" --plan "$PLAN20" \
    -o "$T/base.h5" --runs "$RUNS2" --run-dir "$T/runBase" || fail "baseline: daemon did not start ($DAEMON_RC)"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "baseline campaign: exit $DAEMON_RC"
stop_pid "$FRAME_PID"
wait "$PXPID" 2>/dev/null
forget_pid "$PXPID"
exec 5<&- 6>&-

# The refused daemons get a frame of their own, to count their exchanges.
start_frame frameOther --listen 127.0.0.1:0 --clock lockstep
OTHER_PID=$FRAME_PID OTHER_PORT=$FRAME_PORT
start_frame frameD --listen 127.0.0.1:0 --clock lockstep
# Held at request 3000 (run 1) and 12000 (run 2: run 1 complete and compacted).
start_proxy "$FRAME_PORT" r3000 r12000
start_daemon first -c "$T/hold.conf" --lockstep --frame "127.0.0.1:$PROXY_PORT" --plan "$PLAN20" \
    -o "$T/camp.h5" --runs "$RUNS2" --run-dir "$T/runD" || fail "first daemon did not start ($DAEMON_RC)"
FIRST_PID=$DAEMON_PID
# attempts WANT_RUN: while the first daemon waits in run WANT_RUN for its held request,
# a second daemon with and without --overwrite, and kneebench recover.
attempts() {
    local line run
    read -r -t 60 -u 5 line || fail "the proxy never held the first daemon"
    run=$(status_value "$T/runD/kneebenchd.sock" run)
    [ "$run" = "$1" ] || fail "held at ${line#held } requests in run '$run', want run $1"
    for ow in "" --overwrite; do
        "$B/kneebenchd" -f --lockstep $ow --frame "127.0.0.1:$OTHER_PORT" --plan "$PLAN" -o "$T/camp.h5" \
            --runs F000E000_fast --run-dir "$T/runSecond" >"$T/second.out" 2>&1
        rc=$?
        [ $rc -eq 2 ] && grep -q "being recorded" "$T/second.out" ||
            fail "run $1: second daemon ${ow:-without --overwrite}: exit $rc, want 2 and 'being recorded': $(cat "$T/second.out")"
    done
    "$B/kneebench-recover" "$T/camp.h5" >"$T/recover.out" 2>&1
    rc=$?
    [ $rc -ne 0 ] && grep -q "being recorded" "$T/recover.out" ||
        fail "run $1: kneebench recover on the live file: exit $rc: $(cat "$T/recover.out")"
    kill -0 "$FIRST_PID" 2>/dev/null || fail "run $1: the first daemon is gone"
    echo go >&6
    ok "D run $1 (request ${line#held }): second daemon refused with and without --overwrite, recover refused: $(head -c 240 "$T/second.out")"
}
attempts 1
attempts 2
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "the first campaign: exit $DAEMON_RC"
stop_pid "$FRAME_PID"
stop_pid "$OTHER_PID"
wait "$PXPID" 2>/dev/null
forget_pid "$PXPID"
exec 5<&- 6>&-
grep -q "after 0 exchanges" "$T/frameOther.log" ||
    fail "the refused daemons exchanged with their frame: $(grep exchanges "$T/frameOther.log")"
[ -e "$T/camp.h5.lock" ] && fail "the lock file outlived the daemon"
"$PY" "$S/tests/same_campaign.py" "$T/base.h5" "$T/camp.h5" 3 || fail "D: the first campaign differs from the baseline"

# ---- E: output-path problems, before the frame sees any exchange ----
start_frame frameE --listen 127.0.0.1:0 --clock lockstep
# refuse CASE OUT PATTERN [options]: exit 2, PATTERN in the message.
refuse() {
    local case=$1 out=$2 pat=$3
    shift 3
    "$B/kneebenchd" -f --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$out" \
        --runs "$RUN" --run-dir "$T/runE" "$@" >"$T/$case.out" 2>&1
    rc=$?
    [ $rc -eq 2 ] || fail "$case: exit $rc, want 2 ($(cat "$T/$case.out"))"
    grep -q -- "$pat" "$T/$case.out" || fail "$case: no '$pat' in: $(cat "$T/$case.out")"
    ok "E $case: $(head -c 240 "$T/$case.out")"
}
cp "$T/keep.orig" "$T/target.h5"
ln -s "$T/target.h5" "$T/link.h5"
refuse symlink "$T/link.h5" "symbolic link" --overwrite
cmp -s "$T/target.h5" "$T/keep.orig" || fail "symlink: the target was changed"
ln -s "$T/nowhere.h5" "$T/dangling.h5"
refuse dangling "$T/dangling.h5" "symbolic link"
[ -e "$T/nowhere.h5" ] && fail "dangling: a file was created through the link"
refuse nodir "$T/nosuch/c.h5" "No such file or directory"
mkdir "$T/adir"
refuse isdir "$T/adir" "is a directory" --overwrite
if [ "$(id -u)" != 0 ]; then
    mkdir "$T/ro" && chmod 0555 "$T/ro"
    refuse rodir "$T/ro/c.h5" "Permission denied"
else
    # permissions do not stop root: a place no one can create files in instead
    refuse rodir "/proc/kneebench-test-c.h5" "/proc"
fi
# 64 ids and a 65th that is another run: before, the 65th was dropped without a word.
ids=$(for i in $(seq 64); do printf 'F000E000_fast,'; done)F090E000_fast
refuse runs65 "$T/new65.h5" "more than 64 run ids" --runs "$ids"
[ -e "$T/new65.h5" ] && fail "runs65: the refused daemon left its empty output file behind"
stop_pid "$FRAME_PID"
grep -q "after 0 exchanges" "$T/frameE.log" ||
    fail "E: the refused daemons exchanged with the frame: $(grep exchanges "$T/frameE.log")"
ok "E: the frame saw 0 exchanges"
