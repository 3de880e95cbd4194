#!/bin/bash
# live_flood — does a flood of the live view cost acquisition anything? (issue 16)
# The same real-time run recorded twice against the emulator, both with --http on
# 127.0.0.1: once with no web client (baseline), once with 300 connections open on it
# (150 idle, 150 slowloris: tests/live/clients.py flood) and /status asked 20 times
# meanwhile. Prints, per case, the run's samples, late samples and missed slots (from
# the file) and the slowest /status; figures only, no verdict. Compare late and missed
# between the two lines: on a shared machine they vary from run to run by themselves,
# so run it more than once (KB_BENCH_FLOOD_CYCLES gait cycles per run, default 20).
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
TMPDIR=$(mktemp -d)
export TMPDIR
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
trap 'cleanup; rm -rf "$TMPDIR"' EXIT
CL="$S/tests/live/clients.py"
RUN=F090E090_fast
make_plan "$T/plan" --cycles "${KB_BENCH_FLOOD_CYCLES:-20}" --hold 0.2
printf 'limits = { tracking_error_max_m = 0.03; };\n' >"$T/wide.conf"

one() { # NAME FLOOD(0|1)
    start_frame "frame-$1" --listen 127.0.0.1:0 --clock realtime
    start_daemon "$1" -c "$T/wide.conf" --no-pause --frame "127.0.0.1:$FRAME_PORT" \
        --plan "$T/plan/profiles.h5" --runs "$RUN" -o "$T/$1.h5" --run-dir "$T/rd-$1" \
        --http 127.0.0.1:0 || fail "$1: daemon did not start ($DAEMON_RC)"
    local url port worst="-"
    url=$(sed -n 's/.*live view at \(http:[^ ]*\).*/\1/p' "$T/$1.log" | tail -1)
    port=${url%/}
    port=${port##*:}
    if [ "$2" = 1 ]; then
        "$PY" "$CL" flood 127.0.0.1 "$port" 300 600 >"$T/flood.out" 2>&1 &
        FLOOD_PID=$!
        MY_PIDS="$MY_PIDS $FLOOD_PID"
        local i=0
        until grep -q '^ready' "$T/flood.out"; do
            kill -0 "$FLOOD_PID" 2>/dev/null || fail "flood: $(cat "$T/flood.out")"
            i=$((i + 1)); [ $i -lt 400 ] || fail "flood never ready"
            sleep 0.05 # bounded wait for the flood's "ready"
        done
        "$PY" "$CL" timed 127.0.0.1 "$port" 20 5.0 >"$T/timed.out" 2>&1
        worst=$(sed -n 's/.*slowest \([0-9.]*\) s.*/\1 s/p' "$T/timed.out")
    fi
    wait_daemon
    [ "$2" = 1 ] && stop_pid "$FLOOD_PID"
    stop_pid "$FRAME_PID"
    "$PY" - "$T/$1.h5" "$RUN" "$1" "$DAEMON_RC" "$worst" <<'EOF'
import sys, h5py
g = h5py.File(sys.argv[1], "r")["runs/" + sys.argv[2]]
a = g.attrs
print("%-9s exit %s  %-8s samples %6d of %6d  late %5d  missed %5d  slowest /status %s" %
      (sys.argv[3], sys.argv[4], a["status"], int(a["samples"]), int(a["planned_samples"]),
       int(a["late_samples"]), int(a["missed_slots"]), sys.argv[5]))
EOF
}
one baseline 0
one flooded 1
