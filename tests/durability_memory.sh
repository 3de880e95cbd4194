#!/bin/bash
# durability_memory — kneebenchd's memory does not grow with a durability plan's cycle
# count (issue 23): the cycle is replayed by index, nothing is kept per cycle or per
# sample, and a run's arrays are never loaded. The same rule (segments of 50 cycles) is
# recorded in lockstep at 100 and at 400 cycles (41 k against 165 k samples, 2 against
# 8 min of recording), and the peak resident set of the two daemons (the kernel's
# maxrss of the child, read by maxrss below) must agree within 1.5 MB, where holding the samples would take 30
# bytes each (3.7 MB more) and holding a plan's arrays 28 (3.5 MB). (The writer's ring,
# 7 MiB, is touched whole at start, so it does not show as growth either.)
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
# maxrss OUT COMMAND...: runs COMMAND, writes its peak resident set [kB] (wait4's
# ru_maxrss, what GNU time's %M prints) to OUT, exits with its status. Python's, not
# /usr/bin/time: the time package is not in a minimal Debian, and the test was skipped
# there (tests/fresh-machine.sh).
maxrss() {
    "$PY" -c 'import resource, subprocess, sys
rc = subprocess.call(sys.argv[2:])
open(sys.argv[1], "w").write("%d\n" % resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
sys.exit(rc)' "$@"
}

peak() { # peak NAME CYCLES: the daemon's peak RSS [kB] recording CYCLES cycles
    make_plan "$T/plan$2" --durability "$2" --setting F090E090 --segment 50 --hold 0.1
    start_frame "frame$1" --listen 127.0.0.1:0 --clock lockstep
    # Under AddressSanitizer freed blocks wait in a quarantine of up to 256 MB before
    # reuse, and every new allocation stack is kept in its stack depot, so the resident
    # set grows with the number of frees, not with what is held (141 -> 280 MB seen in
    # CI); without both the sanitized daemon is measured like the plain one.
    ASAN_OPTIONS="${ASAN_OPTIONS:+$ASAN_OPTIONS:}quarantine_size_mb=0:malloc_context_size=0" \
        maxrss "$T/$1.rss" "$B/kneebenchd" --foreground --lockstep \
        --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan$2/profiles.h5" -o "$T/$1.h5" \
        --run-dir "$T/run$1" >"$T/$1.log" 2>&1 || fail "daemon $1: $(grep -i error "$T/$1.log" | head -3)"
    stop_pid "$FRAME_PID"
    grep -q "campaign complete: $(($2 / 50)) runs" "$T/$1.log" || fail "daemon $1 not complete: $(tail -3 "$T/$1.log")"
    tail -1 "$T/$1.rss"
}
short=$(peak short 100)
long=$(peak long 400)
ok "peak RSS: $short kB at 100 cycles, $long kB at 400 cycles"
[ $((long - short)) -le 1536 ] || fail "memory grows with the cycle count: $short kB -> $long kB"
echo PASS
