#!/bin/bash
# live_view — kneebenchd's live view (--http) end to end, against the in-tree emulator.
#
# 1. Lockstep, the same campaign twice from the same seed: once with no web client,
#    once with a client reading the stream very slowly and clients that vanish
#    mid-stream (reset, no goodbye). Acquisition must not notice: both files hold the
#    same samples, bit for bit, none late or missed; the slow client was told what it
#    lost ("dropped" events); the vanished streams were closed while acquisition ran.
# 2. Real time, two runs, the page in Debian's headless Chromium (playwright-core):
#    the plot's data grows while the run records, and the page's numbers (run id,
#    run i of N, samples, late, gaps) are the file's. Screenshot:
#    $KB_BUILDDIR/tests/artifacts/live.png.
# Needs node, npm and /usr/bin/chromium (debian-packages; ./quickstart check installs
# them): without them this test FAILS, it does not skip.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

command -v node >/dev/null || fail "node not found: the live view test needs Node.js and npm"
command -v npm >/dev/null || fail "npm not found: the live view test needs npm"
[ -x /usr/bin/chromium ] || fail "/usr/bin/chromium not found: apt-get install chromium (debian-packages)"
mkdir -p "$B/tests/artifacts"
ART=$(cd "$B/tests/artifacts" && pwd)

playwright_ready
cp "$S/tests/live/page.mjs" "$NODE_DIR/page.mjs"

# ---- 1. lockstep: no client vs. a slow client and vanishing clients ----------------
# Long runs (60 cycles) so that the clients are surely connected while it records; the
# clean world, whose force does not drift over such a long run (the default world's
# oil thinning would trip the force interlock).
make_plan "$T/plan" --cycles 60
RUNS=F000E000_normal,F090E000_fast,F090E180_slow
lockstep_campaign() { # NAME: records $T/NAME.h5
    start_frame "frame-$1" --listen 127.0.0.1:0 --clock lockstep --clean
    start_daemon "$1" --lockstep --no-pause --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" \
        --runs "$RUNS" --out "$T/$1.h5" --run-dir "$T/rd-$1" --http 127.0.0.1:0 --log-level debug ||
        fail "daemon $1 did not start (exit $DAEMON_RC)"
    live_url "$T/$1.log"
}

lockstep_campaign quiet
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "daemon without clients exited $DAEMON_RC"
stop_pid "$FRAME_PID"
ok "campaign without web clients recorded"

lockstep_campaign busy
HP=${URL#http://}
HP=${HP%/}
HOST=${HP%:*}
PORT=${HP##*:}
mkfifo "$T/resume"
"$PY" "$S/tests/live/clients.py" slow "$HOST" "$PORT" "$T/slow.json" "$T/resume" >"$T/slow.log" 2>&1 &
SLOW_PID=$!
MY_PIDS="$MY_PIDS $SLOW_PID"
"$PY" "$S/tests/live/clients.py" vanish "$HOST" "$PORT" 3 3 >"$T/vanish.log" 2>&1 ||
    fail "vanishing clients: $(cat "$T/vanish.log")"
grep -q "^vanishing clients: 9 of 9 got samples" "$T/vanish.log" ||
    fail "the vanishing clients did not all get samples while it recorded: $(cat "$T/vanish.log")"
# The slow client has stalled on its first samples; once two runs (46 577 samples, the
# ring holds 16 384) are recorded it must have lost some: let it read again.
wait_output "$T/busy.log" "F090E000_fast complete" "$DAEMON_PID" 2400 \
    "daemon ended before its second run completed" "second run not complete within 120 s"
kill -0 "$SLOW_PID" 2>/dev/null || fail "slow client ended early: $(cat "$T/slow.log")"
timeout 30 sh -c 'echo resume >"$1"' _ "$T/resume" || fail "slow client did not take the resume line"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "daemon with clients exited $DAEMON_RC"
stop_pid "$FRAME_PID"
wait "$SLOW_PID" || fail "slow client failed: $(cat "$T/slow.log")"
forget_pid "$SLOW_PID"
cat "$T/vanish.log" "$T/slow.log"

# The 9 vanished streams were closed while the campaign still ran (the daemon logs each
# stream it closes, and "campaign complete" at the end).
closed_before=$(sed -n '/campaign complete/q;/event stream closed/p' "$T/busy.log" | wc -l)
[ "$closed_before" -ge 9 ] || fail "only $closed_before streams closed before the campaign ended (want the 9 vanished ones)"
ok "$closed_before vanished streams cleaned up while acquisition ran"

"$PY" - "$T/quiet.h5" "$T/busy.h5" "$T/slow.json" <<'EOF' || fail "acquisition affected by the web clients"
import json, sys, h5py, numpy as np
a, b = h5py.File(sys.argv[1], "r"), h5py.File(sys.argv[2], "r")
slow = json.load(open(sys.argv[3]))
ra, rb = list(a["runs"]), list(b["runs"])
assert ra == rb and len(ra) == 3, (ra, rb)
total = 0
for r in ra:
    ga, gb = a["runs/" + r], b["runs/" + r]
    for k in ("samples", "late_samples", "missed_slots", "gaps"):
        assert int(ga.attrs[k]) == int(gb.attrs[k]), (r, k, ga.attrs[k], gb.attrs[k])
    assert int(gb.attrs["late_samples"]) == 0 and int(gb.attrs["missed_slots"]) == 0, r
    for d in ("time", "position_cmd", "position", "force", "cycle", "flags"):
        assert np.array_equal(ga[d][:], gb[d][:]), (r, d)
    total += ga["time"].shape[0]
# The slow client was behind, lost samples, and was told so.
assert slow["dropped"] > 0 and slow["dropped_events"] > 0, slow
assert slow["samples"] > 0 and slow["status_events"] > 0, slow
assert slow["ended"], slow  # it caught up, and got the last status and "end"
print("ok: %d samples bit-identical with and without web clients, none late or missed; "
      "the slow client got %d and was told it lost %d" % (total, slow["samples"], slow["dropped"]))
EOF

# ---- 2. real time: the page in headless Chromium ------------------------------------
make_plan "$T/plan-rt"
RT_RUNS=F000E000_fast,F090E000_normal
# The browser first: its start-up is the heaviest load here. And at low priority: on two
# shared cores a busy browser delays the emulator (which stands for the frame's own
# hardware), making samples late and, beyond the tracking limit, tripping the interlock.
rm -f "$T/url"
(cd "$NODE_DIR" && exec nice -n 15 node page.mjs "$T/url" "$ART/live.png" "$T/page.json") \
    >"$T/page.log" 2>&1 &
PAGE_PID=$!
MY_PIDS="$MY_PIDS $PAGE_PID"
i=0
until grep -q '^ready$' "$T/page.log"; do
    kill -0 "$PAGE_PID" 2>/dev/null || fail "the browser did not start: $(cat "$T/page.log")"
    i=$((i + 1))
    [ $i -lt 1200 ] || fail "the browser did not start within 60 s"
    sleep 0.05 # bounded polling for the driver's "ready"
done
start_frame frame-rt --listen 127.0.0.1:0 --clock realtime --seed 5
# This part is about the page, not the interlocks: on two cores shared with other work
# the loop misses slots, the command jumps ahead (kneebenchd(8), pacing) and the 5 mm
# tracking limit could trip; the whole stroke is allowed here. The frame's own force
# interlock can still trip on such a jump: then the page must show that, as the file.
printf 'limits = { tracking_error_max_m = 0.03; };\n' >"$T/rt.conf"
start_daemon rt -c "$T/rt.conf" --no-pause --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan-rt/profiles.h5" \
    --runs "$RT_RUNS" --out "$T/rt.h5" --run-dir "$T/rd-rt" --http 127.0.0.1:0 ||
    fail "real-time daemon did not start (exit $DAEMON_RC)"
live_url "$T/rt.log"
echo "live view at $URL"
echo "$URL" >"$T/url.tmp" && mv "$T/url.tmp" "$T/url"
# The page finishes on the stream's "end"; if the daemon has gone and the page has not
# finished 60 s later (it missed "end" on a starved machine), stop it and fail here,
# rather than let it wait out its own long timeouts.
i=0
while kill -0 "$PAGE_PID" 2>/dev/null; do
    # A daemon that exited stays a zombie (our child, not yet waited for): look at its state.
    if [ "$(awk '{print $3}' "/proc/$DAEMON_PID/stat" 2>/dev/null || echo X)" = Z ] ||
        [ ! -e "/proc/$DAEMON_PID" ]; then
        i=$((i + 1))
        if [ $i -ge 1200 ]; then
            kill "$PAGE_PID" 2>/dev/null
            wait "$PAGE_PID"
            forget_pid "$PAGE_PID"
            cat "$T/page.log"
            fail "the page did not finish within 60 s of the daemon's exit"
        fi
    fi
    sleep 0.05 # bounded polling: the daemon's and the page's lives
done
wait "$PAGE_PID"
page_rc=$?
forget_pid "$PAGE_PID"
cat "$T/page.log"
[ $page_rc -eq 0 ] || fail "browser check failed"
wait_daemon
case $DAEMON_RC in
0) ;;
5) echo "note: an interlock stopped the real-time campaign (a starved machine); the page must show it" ;;
*) fail "real-time daemon exited $DAEMON_RC" ;;
esac
[ -s "$ART/live.png" ] || fail "no screenshot"
ok "screenshot $ART/live.png"

"$PY" - "$T/rt.h5" "$T/page.json" <<'EOF' || fail "the page does not show what the file holds"
import json, sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
page = json.load(open(sys.argv[2]))
runs = list(f["runs"])
assert runs in (["F000E000_fast"], ["F000E000_fast", "F090E000_normal"]), runs
last = runs[-1]
g = f["runs/" + last]
n = g["time"].shape[0]
flags = g["flags"][:]
late = int(np.count_nonzero(flags & 1))
tripped = bool(np.any(flags & 4))
assert page["run_id"] == last, (page, last)
assert page["run_index"] == len(runs) and page["run_count"] == 2, page
assert page["samples"] == n == int(g.attrs["samples"]), (page["samples"], n)
assert page["late"] == late == int(g.attrs["late_samples"]), (page["late"], late)
assert page["gaps"] == int(g.attrs["gaps"]), (page["gaps"], int(g.attrs["gaps"]))
assert page["run_status"] == g.attrs["status"], (page["run_status"], g.attrs["status"])
assert (page["interlock"] != "clear") == tripped, (page["interlock"], tripped)
# Everything the page plotted is a sample of the file, nothing invented.
assert 0 < page["points"] <= n, page
if page["dropped"] == 0:
    assert page["points"] == n, page  # the plot holds the whole run
print("ok: page shows run %s (%d of %d), %d samples, %d late, %d gaps, %s, interlock %s, "
      "as the file" % (page["run_id"], page["run_index"], page["run_count"], n, late,
                       page["gaps"], page["run_status"], page["interlock"]))
EOF
echo PASS
