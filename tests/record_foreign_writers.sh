#!/bin/bash
# record_foreign_writers — no other program writes into a campaign file that kneebenchd
# is recording (issue 20, item 6; kneebench-file(5) ONE WRITER). While a lockstep
# campaign of three runs records, held by a proxy (tests/hold_proxy.py) at three points:
#   1. during run 1 (SWMR writing),
#   2. between runs 1 and 2 (run 1 ended and compacted, run 2 not begun: the emulator's
#      dials being set),
#   3. during run 2 (after that compaction: a new file under the same name),
# each of kneebench import -o (appending), import --replace -o, identify --save,
# diagnose --save and recover is refused: exit status not 0, and its message says
# "FILE is being recorded by kneebenchd, pid N" with the daemon's pid; and kneebench
# info there says the same, exit 0, listing the runs finished by then. Then the
# campaign must end complete, and its runs be bit-identical to a baseline campaign
# recorded through the same proxy without the attempts: no run lost, none foreign.
# Before the fix: import --replace truncated the live file, the others failed with
# "truncated or damaged" (or a lock error) without naming the recording.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

RUNS=F000E000_slow,F000E000_normal,F000E000_fast
make_plan "$T/plan" --cycles 8 --hold 0.2
PLAN=$T/plan/profiles.h5
# Frequent flushes: in lockstep they leave enough old chunk copies that each run ends
# with a compaction (the file replaced by its compacted copy), which point 3 needs.
printf 'flush_interval_s = 0.01;\nframe = { timeout_s = 30.0; };\n' >"$T/d.conf"
printf 'time_s,position_m,force_N\n0,0,1\n0.01,0.001,2\n0.02,0.002,3\n0.03,0.001,2\n' >"$T/foreign.csv"

# start_proxy NAME UPSTREAM_PORT HOLD...: the proxy as a coprocess; sets PXPID,
# PROXY_PORT, and fds 5 (its output) and 6 (its input).
start_proxy() {
    local name=$1 line
    shift
    coproc PROXY { "$PY" "$S/tests/hold_proxy.py" "$@" 2>>"$T/$name.log"; }
    PXPID=$PROXY_PID # bash forgets them once the coprocess ends: copies
    exec 5<&"${PROXY[0]}" 6>&"${PROXY[1]}"
    MY_PIDS="$MY_PIDS $PXPID"
    read -r -t 20 -u 5 line || fail "proxy $name not ready"
    PROXY_PORT=${line#port }
}
end_proxy() {
    wait "$PXPID" 2>/dev/null
    forget_pid "$PXPID"
    exec 5<&- 6>&-
}

# ---- the baseline: the same campaign, nothing else touching the file ----
start_frame frameBase --listen 127.0.0.1:0 --clock lockstep
start_proxy proxyBase "$FRAME_PORT"
start_daemon base -c "$T/d.conf" --lockstep --frame "127.0.0.1:$PROXY_PORT" --plan "$PLAN" \
    -o "$T/base.h5" --runs "$RUNS" --run-dir "$T/runBase" || fail "baseline: daemon did not start ($DAEMON_RC)"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "baseline campaign: exit $DAEMON_RC"
stop_pid "$FRAME_PID"
end_proxy

# ---- the campaign the other writers try to write into ----
CAMP=$T/camp.h5
start_frame frame --listen 127.0.0.1:0 --clock lockstep
start_proxy proxy "$FRAME_PORT" x1500 w1 x5000
start_daemon camp -c "$T/d.conf" --lockstep --frame "127.0.0.1:$PROXY_PORT" --plan "$PLAN" \
    -o "$CAMP" --runs "$RUNS" --run-dir "$T/runCamp" || fail "daemon did not start ($DAEMON_RC)"
DPID=$DAEMON_PID
WANT="$CAMP is being recorded by kneebenchd, pid $DPID"

# refused WHAT COMMAND...: COMMAND must fail, naming the recording and the daemon's pid.
refused() {
    local what=$1 rc
    shift
    "$@" >"$T/attempt.out" 2>&1
    rc=$?
    [ $rc -ne 0 ] || fail "$what on the live file: exit 0: $(head -c 600 "$T/attempt.out")"
    grep -qF "$WANT" "$T/attempt.out" ||
        fail "$what on the live file: exit $rc without '$WANT': $(head -c 600 "$T/attempt.out")"
    kill -0 "$DPID" 2>/dev/null || fail "$what: the daemon is gone"
}
# attempts POINT RUN SAMPLES: at the proxy's next hold (the daemon in run RUN, SAMPLES
# "0" when the run has not begun, else any), every other writer refused.
attempts() {
    local line run samples
    read -r -t 60 -u 5 line || fail "point $1: the proxy never held the daemon"
    run=$(status_value "$T/runCamp/kneebenchd.sock" run)
    samples=$(status_value "$T/runCamp/kneebenchd.sock" samples)
    [ "$run" = "$2" ] || fail "point $1: held in run '$run', want run $2"
    if [ "$3" = 0 ]; then
        [ "$samples" = 0 ] || fail "point $1: held with $samples samples of run $2 recorded, want 0"
    else
        [ "${samples:-0}" -gt 0 ] || fail "point $1: held before run $2 began"
    fi
    INO[$1]=$(stat -c %i "$CAMP")
    refused "import -o" "$B/kneebench-import" -o "$CAMP" --run foreign "$T/foreign.csv"
    refused "import --replace -o" "$B/kneebench-import" --replace -o "$CAMP" --run foreign "$T/foreign.csv"
    refused "identify --save" "$B/kneebench-identify" --save "$CAMP"
    refused "diagnose --save" "$B/kneebench-diagnose" --save "$CAMP"
    refused "recover" "$B/kneebench-recover" "$CAMP"
    # and a reader, there, is told the truth and reads the finished runs
    "$B/kneebench-info" "$CAMP" >"$T/info.out" 2>&1 || fail "point $1: info on the live file: $(cat "$T/info.out")"
    grep -qF "$WANT" "$T/info.out" || fail "point $1: info does not say '$WANT': $(cat "$T/info.out")"
    [ "$(grep -c ' complete ' "$T/info.out")" -eq $(($2 - 1)) ] ||
        fail "point $1: info does not list the $(($2 - 1)) finished run(s): $(cat "$T/info.out")"
    echo go >&6
    ok "point $1 (request ${line#held }, run $run, $samples samples, inode ${INO[$1]}): import -o, import --replace, identify --save, diagnose --save, recover refused: $(head -c 300 "$T/attempt.out"); info: $(grep '^live' "$T/info.out")"
}
attempts 1 1 some
attempts 2 2 0
attempts 3 2 some
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "the campaign: exit $DAEMON_RC"
stop_pid "$FRAME_PID"
end_proxy
[ "${INO[2]}" != "${INO[3]}" ] || [ "${INO[1]}" != "${INO[2]}" ] ||
    fail "no compaction replaced the file during the campaign (inode ${INO[1]} throughout)"
"$PY" "$S/tests/same_campaign.py" "$T/base.h5" "$CAMP" 3 || fail "the campaign differs from the baseline"
[ -e "$CAMP.lock" ] && fail "the lock file outlived the daemon"
echo PASS
