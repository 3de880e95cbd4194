#!/bin/bash
# live_alarm_rearm — a band rule re-arms only once a cycle clears it (kneebenchd(8)
# ALARMS: "a block after the resume still outside the band does not pause again, one
# that returned and leaves again does"). Actions are "stop" and "pause" only, and a stop
# ends the campaign, so the rule pauses and the operator confirms every pause. In-tree
# emulator, lockstep, one durability of F090E090 natural; the worlds (never shown to the
# daemon) draw everything from the seed: a phase, the damping's fall per cycle s (2 % to
# 3 % of its Table 2 value C, a viscosity drift) and the cycle of a seal's recovery.
# The rule: that coefficient below 0.85 C pauses.
#   - back: the drift takes the coefficient out of its band at cycle 0.15/s, a step of
#     +0.45 C some cycles later brings it back inside (by 15 % and more), the drift takes
#     it out again near cycle 0.6/s: exactly two pauses, the first at the first crossing
#     (3 cycles before to 1 after cycle 0.15/s), the second after blocks back inside;
#   - stays: the same drift, no step: it leaves once and never comes back: exactly one
#     pause, and every block after the resume (at least 10, all outside) is quiet.
# In both the pauses are those the documented rule gives on the cycles recorded (kneebench
# trend --every 1 afterwards, which equals the live fit: tests/live_pause.sh): armed, a
# block outside pauses, the blocks until the resume are not tested, the confirmed rule is
# quiet until a block inside clears it. Each pause: the frame at the safe position; the
# daemon exits 0; the emulator counted no command outside the envelope or the stroke.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
"$PY" -c "import h5py, numpy" 2>/dev/null || { echo "SKIP: python3-h5py missing"; exit 77; }
SEED=${KB_SEED:-$(od -An -N2 -tu2 /dev/urandom | tr -d ' ')}
echo "seed $SEED"
PHASE=$(echo stance_flexion swing_flexion extension | cut -d' ' -f$((SEED % 3 + 1)))
C=$(awk -F, -v ph="$PHASE" '$1 == 90 && $2 == 90 && $3 == ph { print $6 }' \
    "$S/src/data/thesis-table2-4phase.csv")
[ -n "$C" ] || fail "no table value for $PHASE"
# The world's time of cycle n's start: the 0.5 s hold (181 samples), then 1.1396 s
# cycles; the drift and the step run on the run's time (kneebench-frame(1)), which a
# resumed run carries on (its run number is the paused run's).
read -r SLOPE N1 N0 N2 NC BETA T0 <<<"$("$PY" -c "
import math
s = 0.02 + 0.001 * ($SEED // 3 % 11)
n1 = 0.15 / s
n0 = math.ceil(n1) + 5 + $SEED // 33 % 4
n2 = 0.6 / s
print(s, '%.2f' % n1, n0, '%.2f' % n2, math.ceil(n2) + 15, -s / 1.1396, 181 / 361.4 + n0 * 1.1396 - 1e-6)")"
echo "phase $PHASE: C $C, falling $SLOPE C per cycle: out at cycle $N1, back at $N0, out again at $N2 (less the pauses' time), $NC cycles"
printf 'seed = %s;\ndrift_clock = "run";\nnoise = { position = 1e-6; force = 2.0; };\neffects = { viscosity_drift = { beta = %s; }; wear = { dc = %s; phases = ["%s"]; t0 = %s; }; };\n' \
    "$SEED" "$BETA" "$("$PY" -c "print(0.45 * $C)")" "$PHASE" "$T0" >"$T/back.world"
printf 'seed = %s;\ndrift_clock = "run";\nnoise = { position = 1e-6; force = 2.0; };\neffects = { viscosity_drift = { beta = %s; }; };\n' \
    "$((SEED + 1))" "$BETA" >"$T/stays.world"
make_plan "$T/plan" --durability "$NC" --setting F090E090 --cadence natural --hold 0.5
MIN=$("$PY" -c "print(0.85 * $C)")
# flush_interval_s: the writer fits the cycles at its wake-ups, so at 10 ms a lockstep
# daemon stops within a cycle or so of the rule firing.
printf 'flush_interval_s = 0.01;\ndurability = { alarms = ( { coefficient = "%s.c"; min = %s; action = "pause"; } ); };\n' \
    "$PHASE" "$MIN" >"$T/rule.conf"

# record NAME: the durability against $T/NAME.world into $T/NAME.h5, every pause
# confirmed once the frame is seen at the safe position; PAUSES: how many (a new
# alarm_why each: one rule, another cycle or run).
record() {
    local name=$1 i=0 st state why seen="" pos
    PAUSES=0
    start_frame "frame_$name" --listen 127.0.0.1:0 --clock lockstep --world "$T/$name.world"
    start_daemon "daemon_$name" --lockstep --no-pause -c "$T/rule.conf" --frame "127.0.0.1:$FRAME_PORT" \
        --plan "$T/plan/profiles.h5" -o "$T/$name.h5" --run-dir "$T/rd_$name" ||
        fail "$name: daemon did not start (exit $DAEMON_RC)"
    local sock=$T/rd_$name/kneebenchd.sock
    while kill -0 "$DAEMON_PID" 2>/dev/null; do
        st=$("$B/kneebench-status" --socket "$sock" 2>/dev/null)
        state=$(echo "$st" | sed -n 's/^state: //p')
        why=$(echo "$st" | sed -n 's/^alarm_why: //p')
        if [ "$state" = waiting-for-operator ] && [ "$why" != "$seen" ]; then
            PAUSES=$((PAUSES + 1))
            [ $PAUSES -le 5 ] || fail "$name: more than 5 pauses: $(grep 'alarm:' "$T/daemon_$name.log")"
            pos=$(read_frame "$FRAME_PORT" | awk '{print $2}')
            "$PY" -c "import sys; sys.exit(abs($pos) > 1e-4)" ||
                fail "$name: pause $PAUSES with the frame at $pos m, not at the safe position 0"
            "$B/kneebench-status" --socket "$sock" --continue >"$T/cont.out" 2>&1 && grep -qx ok "$T/cont.out" ||
                fail "$name: continue refused at pause $PAUSES: $(cat "$T/cont.out")"
            seen=$why
        fi
        i=$((i + 1))
        [ $i -lt 1200 ] || fail "$name: the campaign did not end within 60 s"
        sleep 0.05 # bounded polling of the status socket
    done
    wait_daemon
    stop_pid "$FRAME_PID"
    [ "$DAEMON_RC" -eq 0 ] || fail "$name: daemon exit $DAEMON_RC: $(grep -i 'error\|alarm' "$T/daemon_$name.log" | head -3)"
    [ "$(grep -c 'pausing safely' "$T/daemon_$name.log")" -eq "$PAUSES" ] ||
        fail "$name: $PAUSES pauses seen, the log says: $(grep 'alarm:' "$T/daemon_$name.log")"
    [ -f "$FRAME_COUNTS" ] && grep -qx "envelope_violations 0" "$FRAME_COUNTS" && grep -qx "bad_commands 0" "$FRAME_COUNTS" ||
        fail "$name: the frame's counts: $(tr '\n' ' ' <"$FRAME_COUNTS" 2>/dev/null)"
    "$B/kneebench-trend" --json --every 1 "$T/$name.h5" >"$T/$name.trend.json" || fail "$name: kneebench trend"
}

# check NAME WANT: the file's runs and pauses against the documented rule on the cycles
# recorded, and WANT pauses.
check() {
    "$PY" - "$T/$1.h5" "$T/$1.trend.json" "$PHASE" "$MIN" "$C" "$NC" "$N1" "$2" "$PAUSES" "$1" <<'PY'
import h5py, json, re, sys
f = h5py.File(sys.argv[1], "r")
blocks = json.load(open(sys.argv[2]))["blocks"]
phase, lo, c0, nc, n1, want, seen, name = sys.argv[3], float(sys.argv[4]), float(sys.argv[5]), int(sys.argv[6]), \
    float(sys.argv[7]), int(sys.argv[8]), int(sys.argv[9]), sys.argv[10]
s = lambda v: v.decode() if isinstance(v, bytes) else v
base = "F090E090_normal_d0001"
names = sorted(f["runs"], key=lambda r: int(r.rpartition("_r")[2]) if "_r" in r else 0)
assert names == [base] + ["%s_r%d" % (base, i) for i in range(1, len(names))], "runs: %s" % names
fired, starts = [], []
for i, r in enumerate(names):
    a = f["runs/" + r].attrs
    starts.append(int(a["first_cycle"]))
    if i == len(names) - 1:
        assert s(a["status"]) == "complete", "%s: the last run is %s" % (r, s(a["status"]))
        continue
    assert s(a["status"]) == "aborted", "%s: %s" % (r, s(a["status"]))
    m = re.fullmatch(r"alarm: durability\.alarms rule 1 \(%s\.c = [^)]* outside [^)]*\) at cycle (\d+), run %s: paused"
                     % (phase, r), s(a["stop_reason"]))
    assert m, "%s: stop_reason %r" % (r, s(a["stop_reason"]))
    fired.append(int(m.group(1)))
assert len(fired) == seen, "%d pauses seen by the status, %d paused runs in the file" % (seen, len(fired))
cyc = [b["first_cycle"] for b in blocks]
assert cyc == list(range(nc)), "trend over the durability: cycles %s" % cyc
# The documented rule on these blocks: armed, the first block outside pauses; the blocks
# after it until the resumed run's first cycle are not tested; confirmed, the rule is
# quiet until a block inside clears it.
rule, acked, skip_to, quiet_out, cleared = [], False, -1, [], []
for b in blocks:
    n, v = b["first_cycle"], b["coefficients"][phase]["c"]
    if n < skip_to or b["rank_deficient"] or v is None:
        continue
    out = v < lo
    if acked and not out:
        acked = False
        cleared.append(n)
    if out and acked:
        quiet_out.append(n)
    if out and not acked:
        rule.append(n)
        acked = True
        later = [x for x in starts if x > n]
        skip_to = later[0] if later else nc
assert fired == rule, "%s: paused at cycles %s, the documented rule on the cycles recorded gives %s" % (name, fired, rule)
assert len(fired) == want, "%s: %d pauses (cycles %s), want %d" % (name, len(fired), fired, want)
# The drift runs from the run's start, the hold included, and a phase late in the cycle
# is fitted later still: the crossing at 0.15/s cycles of drift shows a cycle or two
# earlier on the cycle count; the fit's scatter (extension.c: 1.7 % a cycle) adds one.
assert n1 - 3 <= fired[0] <= n1 + 1, "%s: first pause at cycle %d, the drift crosses the band at %.1f" % (name, fired[0], n1)
if want == 2:
    between = [n for n in cleared if fired[0] < n < fired[1]]
    assert between, "%s: no block inside between the pauses at %s" % (name, fired)
else:
    after = [b for b in blocks if b["first_cycle"] >= starts[1]]
    assert len(after) >= 10 and all(b["coefficients"][phase]["c"] < lo for b in after), \
        "%s: after the resume: %s" % (name, [round(b["coefficients"][phase]["c"] / c0, 3) for b in after])
print("%s: paused at cycles %s, runs resumed at %s, cleared at cycles %s; blocks outside after a pause, quiet: %d"
      " (%d of them before the first clear)" % (name, fired, starts[1:], cleared, len(quiet_out),
                                             len([n for n in quiet_out if not cleared or n < cleared[0]])))
PY
}

record back
check back 2 >"$T/back.out" 2>&1 || fail "back: $(cat "$T/back.out")"
ok "$(cat "$T/back.out")"
record stays
check stays 1 >"$T/stays.out" 2>&1 || fail "stays: $(cat "$T/stays.out")"
ok "$(cat "$T/stays.out")"
echo PASS
