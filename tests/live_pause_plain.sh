#!/bin/bash
# live_pause_plain — a pause (kneebenchd(8) ALARMS, action "pause") in a plain campaign,
# not a durability: "A paused plain run ... is not resumed: the campaign goes on with the
# next run". In-tree emulator, lockstep, three runs of 16 cycles (F090E090_normal, then
# F180E180_normal and F180E180_fast); the world (never shown to the daemon) has sensor
# noise and a step of -30 % of one phase's damping at F090E090 (thesis Table 2, the
# phase and the cycle drawn from the seed) that every run meets at the same time into
# it; the rule: that coefficient below 85 % of its F090E090 value pauses. At F180E180 the
# same step leaves it above the bound (Table 2's damping is larger there), so only the
# first run pauses. Wanted:
#   - the first run pauses within 2 cycles of the step (never before); while the daemon
#     waits the frame is at the safe position (0 m, an independent Modbus client), and
#     `kneebench status` says waiting-for-operator, run 1 of 3, its samples (all flushed,
#     the campaign's so far) and the rule that fired;
#   - on `kneebench status --continue` the campaign goes on with F180E180_normal: no
#     run is resumed (no _r1, no "resuming the durability"; the log says the paused run
#     stays aborted), the rule does not fire again, the daemon exits 0 (EXIT STATUS);
#   - the file holds the three runs: the paused one aborted, its stop_reason naming the
#     rule and ending ": paused", its samples those the status gave while paused, fewer
#     than planned, its cycles before the cut one whole; the other two complete with all
#     their planned samples; no durability attributes; the --summary table and the log's
#     "campaign complete" line give the same runs and samples, the line saying that a
#     pause left one run aborted;
#   - the emulator counted no command outside the envelope or the stroke.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
"$PY" -c "import h5py, numpy" 2>/dev/null || { echo "SKIP: python3-h5py missing"; exit 77; }
leak_world 3 5
RUNS=F090E090_normal,F180E180_normal,F180E180_fast
make_plan "$T/plan" --cycles 16 --hold 0.5
MIN=$("$PY" -c "print(0.85 * $C)")
# The writer fits each cycle at its wake-ups (flush_interval_s): at 10 ms a lockstep
# daemon, thousands of samples a second, is stopped by the rule within a cycle or so,
# well before the run's end.
printf 'flush_interval_s = 0.01;\ndurability = { alarms = ( { coefficient = "%s.c"; min = %s; action = "pause"; } ); };\n' \
    "$PHASE" "$MIN" >"$T/pause.conf"
RULE_TEXT="{ coefficient = \"$PHASE.c\"; min = $("$PY" -c "print('%.9g' % (0.85 * $C))"); action = \"pause\"; }"
# At F180E180 the step leaves the coefficient above the bound: the test's premise.
"$PY" - "$S/src/data/thesis-table2-4phase.csv" "$PHASE" "$C" <<'PY' || fail "the world's premise"
import csv, sys
rows = [r for r in csv.reader(l for l in open(sys.argv[1]) if not l.startswith("#"))][1:]
c180 = [float(r[5]) for r in rows if r[0] == "180" and r[1] == "180" and r[2] == sys.argv[2]][0]
c = float(sys.argv[3])
assert c180 - 0.3 * c > 1.1 * 0.85 * c, "F180E180 %s.c %g: the step would take it below the bound" % (sys.argv[2], c180)
PY

start_frame frame --listen 127.0.0.1:0 --clock lockstep --world "$T/leak.world"
start_daemon daemon --lockstep --no-pause -c "$T/pause.conf" --frame "127.0.0.1:$FRAME_PORT" \
    --plan "$T/plan/profiles.h5" -o "$T/p.h5" --run-dir "$T/rd" --runs "$RUNS" \
    --summary "$T/summary.txt" || fail "daemon did not start (exit $DAEMON_RC)"
SOCK=$T/rd/kneebenchd.sock
wait_operator "$SOCK"
FRAME_STATE=$(read_frame "$FRAME_PORT")
"$B/kneebench-status" --socket "$SOCK" >"$T/st.txt" || fail "status while paused"
pos=$(echo "$FRAME_STATE" | awk '{print $2}')
"$PY" -c "import sys; sys.exit(abs($pos) > 1e-4)" || fail "paused with the frame at $pos m, not at the safe position 0"
grep -qx "run: 1 of 3 F090E090_normal" "$T/st.txt" || fail "status while paused: $(cat "$T/st.txt")"
grep -qxF "alarm: rule 1 (pause) $RULE_TEXT" "$T/st.txt" || fail "status: no alarm line '$RULE_TEXT': $(cat "$T/st.txt")"
grep -q "^alarm_why: alarm: durability.alarms rule 1 ($PHASE.c = .* outside .*) at cycle [0-9]*, run F090E090_normal: paused$" \
    "$T/st.txt" || fail "status: no alarm_why: $(cat "$T/st.txt")"
PAUSED_SAMPLES=$(sed -n 's/^samples: \([0-9]*\) of .*/\1/p' "$T/st.txt")
[ -n "$PAUSED_SAMPLES" ] && [ "$(sed -n 's/^flushed: //p' "$T/st.txt")" = "$PAUSED_SAMPLES" ] &&
    [ "$(sed -n 's/^campaign_samples: //p' "$T/st.txt")" = "$PAUSED_SAMPLES" ] ||
    fail "status while paused: samples, flushed and campaign_samples differ: $(cat "$T/st.txt")"
ok "paused in run 1 of 3 after $PAUSED_SAMPLES samples, the frame at the safe position ($FRAME_STATE)"

"$B/kneebench-status" --socket "$SOCK" --continue >"$T/cont.out" 2>&1 && grep -qx ok "$T/cont.out" ||
    fail "continue refused: $(cat "$T/cont.out")"
wait_daemon
stop_pid "$FRAME_PID"
[ "$DAEMON_RC" -eq 0 ] || fail "plain campaign after the pause: daemon exit $DAEMON_RC: $(grep -i 'error\|alarm' "$T/daemon.log" | head -3)"
[ "$(grep -c 'pausing safely\|stopping safely' "$T/daemon.log")" -eq 1 ] ||
    fail "the rule fired more than once: $(grep 'alarm:' "$T/daemon.log")"
! grep -q "resuming the durability" "$T/daemon.log" || fail "a plain run was resumed: $(grep resuming "$T/daemon.log")"
grep -q "run F090E090_normal stays aborted: a paused plain run is not resumed; the campaign goes on with the next run" \
    "$T/daemon.log" || fail "the log does not say the paused run stays aborted"
[ -f "$FRAME_COUNTS" ] && grep -qx "envelope_violations 0" "$FRAME_COUNTS" && grep -qx "bad_commands 0" "$FRAME_COUNTS" ||
    fail "the frame's counts: $(tr '\n' ' ' <"$FRAME_COUNTS" 2>/dev/null)"
DONE_LINE=$(grep -o "campaign complete: .*" "$T/daemon.log")
"$PY" - "$T/p.h5" "$AT" "$PHASE" "$PAUSED_SAMPLES" "$T/summary.txt" "$DONE_LINE" "$T/plan/profiles.h5" <<'PY' || fail "the recorded campaign"
import h5py, re, sys
import numpy as np
f = h5py.File(sys.argv[1], "r")
at, phase, paused = int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
s = lambda v: v.decode() if isinstance(v, bytes) else v
order = ["F090E090_normal", "F180E180_normal", "F180E180_fast"]
assert sorted(f["runs"]) == sorted(order), "runs in the file: %s" % list(f["runs"])
rec = {}
for name in order:
    g = f["runs/" + name]
    a = g.attrs
    n = g["time"].shape[0]
    assert all(g[d].shape[0] == n for d in g), "%s: datasets of different lengths" % name
    assert int(a["samples"]) == n, "%s: samples attribute %d, %d samples stored" % (name, int(a["samples"]), n)
    assert "first_cycle" not in a and "durability_kind" not in a, "%s: a plain run with durability attributes" % name
    rec[name] = (s(a["status"]), n, int(a["planned_samples"]))
p = f["runs/F090E090_normal"].attrs
assert rec["F090E090_normal"][0] == "aborted", rec
m = re.fullmatch(r"alarm: durability\.alarms rule 1 \(%s\.c = [^)]* outside [^)]*\) at cycle (\d+), run F090E090_normal: paused"
                 % phase, s(p["stop_reason"]))
assert m, "stop_reason %r" % s(p["stop_reason"])
fired = int(m.group(1))
assert at <= fired <= at + 2, "paused at cycle %d, the step began at cycle %d" % (fired, at)
n1, plan1 = rec["F090E090_normal"][1:]
assert n1 == paused, "the paused run holds %d samples, the status said %d while paused" % (n1, paused)
assert n1 < plan1, "the paused run holds all its %d planned samples" % plan1
cyc = f["runs/F090E090_normal/cycle"][:]
last = int(cyc[-1])
assert fired < last < 16, "the paused run's last sample is in cycle %d (fired at %d)" % (last, fired)
planned = h5py.File(sys.argv[7], "r")["runs/F090E090_normal/cycle"][:]
want = np.bincount(planned[planned >= 0])
got = np.bincount(cyc[cyc >= 0], minlength=last + 1)
assert (got[:last] == want[:last]).all() and got[last] < want[last], \
    "cycles not whole before the cut: %s, planned %s" % (got, want[:last + 1])
for name in order[1:]:
    st, n, plan = rec[name]
    assert st == "complete" and n == plan, "%s: %s with %d of %d samples" % (name, st, n, plan)
total = sum(r[1] for r in rec.values())
rows = [l.split() for l in open(sys.argv[5]) if re.match(r"\d+ ", l)]
want = [[str(i + 1), name, rec[name][0], str(rec[name][1]), str(rec[name][2])] for i, name in enumerate(order)]
assert [r[:5] for r in rows] == want, "summary %s, want %s" % (rows, want)
tail = open(sys.argv[5]).read().splitlines()[-1]
assert tail.startswith("runs 3 of 3, samples %d," % total), "summary: %r (%d samples in the file)" % (tail, total)
assert sys.argv[6].startswith("campaign complete: 3 runs, %d samples," % total) and \
    sys.argv[6].endswith(" (a pause by an alarm rule left 1 run aborted: a plain run is not resumed)"), \
    "log: %r, %d samples in the file" % (sys.argv[6], total)
print("ok: paused at cycle %d (step at %d) after %d of %d samples, cut in cycle %d; runs 2 and 3 complete; %d samples"
      % (fired, at, n1, plan1, last, total))
PY
ok "the campaign went on with the next run: three runs, the paused one aborted and kept"
echo PASS
