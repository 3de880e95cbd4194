#!/bin/bash
# live_alarm_rules — the change and rmse rules of durability.alarms (kneebenchd(8) ALARMS)
# end to end against the in-tree emulator, lockstep, 120 cycles of F090E090 natural; the
# world (never shown to the daemon) draws everything from the seed. Wanted:
#   - change: a step of -30 % in one phase's damping at a drawn cycle; the rule
#     { change = true; action = "stop"; } stops the run at the CUSUM's first alarm, within
#     3 cycles of the step (never before it): exit 6, the run aborted, its stop_reason
#     naming rule 1 and "a change detected (CUSUM alarm 1)", the frame at the safe
#     position;
#   - rmse: force noise of 6 N where the rule's limit is 4 N, quiet before a drawn
#     after_cycle: the run stops at that very cycle, its stop_reason giving the cycle's
#     residual RMS (5.4 N to 6.6 N and the model's own misfit);
#   - stationary: force noise of 2 N, no effect, all three rules (change, rmse 5 N, a
#     band at 85 % of a phase's damping) on: all 120 cycles complete, exit 0, no rule
#     fires. Why 5 N and not the rmse case's 4: a cycle's residual RMS on 2 N of noise
#     is 2.6 N on average (the base model's misfit where noise moves the phase
#     switches), but its largest of 120 cycles reached 3.5 N at the median and 4.18 N
#     at worst over 200 world seeds (4 of them above 4 N; seed 2024 of this test fired at
#     4.04 N), so a 4 N rule there would fail one seed in 50.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
"$PY" -c "import h5py, numpy" 2>/dev/null || { echo "SKIP: python3-h5py missing"; exit 77; }
leak_world 30 51
AFTER=$((15 + SEED % 31))
make_plan "$T/plan" --durability 120 --setting F090E090 --cadence natural --hold 0.5
printf 'seed = %s;\nnoise = { position = 1e-6; force = 6.0; };\n' "$((SEED + 1))" >"$T/noisy.world"
printf 'seed = %s;\nnoise = { position = 1e-6; force = 2.0; };\n' "$((SEED + 2))" >"$T/stat.world"
printf 'durability = { alarms = ( { change = true; action = "stop"; } ); };\n' >"$T/change.conf"
printf 'durability = { alarms = ( { rmse_max_n = 4; after_cycle = %s; action = "stop"; } ); };\n' "$AFTER" >"$T/rmse.conf"
printf 'durability = { alarms = ( { change = true; action = "stop"; }, { rmse_max_n = 5; action = "stop"; }, { coefficient = "%s.c"; min = %s; action = "stop"; } ); };\n' \
    "$PHASE" "$("$PY" -c "print(0.85 * $C)")" >"$T/all.conf"

# check NAME RE LO HI: the run aborted, its stop_reason matching RE (group 1: the cycle,
# in [LO, HI]), the frame at the safe position.
check() {
    "$PY" - "$T/$1.h5" "$2" "$3" "$4" "$FRAME_STATE" <<'PY'
import h5py, re, sys
f = h5py.File(sys.argv[1], "r")
(name,) = list(f["runs"])
a = f["runs"][name].attrs
s = lambda v: v.decode() if isinstance(v, bytes) else v
assert s(a["status"]) == "aborted", "status %r" % s(a["status"])
m = re.search(sys.argv[2], s(a["stop_reason"]))
assert m, "stop_reason %r" % s(a["stop_reason"])
cyc = int(m.group(1))
assert int(sys.argv[3]) <= cyc <= int(sys.argv[4]), "fired at cycle %d, want %s to %s" % (cyc, sys.argv[3], sys.argv[4])
pos = float(sys.argv[5].split()[1])
assert abs(pos) < 1e-4, "the frame ended at %g m, not at the safe position 0" % pos
print("ok: %s" % s(a["stop_reason"]))
PY
}

record_lockstep change "$T/leak.world" "$T/change.conf"
[ "$DAEMON_RC" -eq 6 ] || fail "change: daemon exit $DAEMON_RC, want 6: $(grep -i 'alarm\|error' "$T/daemon_change.log" | head -3)"
check change 'durability\.alarms rule 1 \(a change detected \(CUSUM alarm 1\)\) at cycle (\d+), run F090E090_normal_d0001$' \
    "$AT" $((AT + 3)) >"$T/change.out" || fail "change: $(cat "$T/change.out")"
ok "change: the step of $PHASE.c at cycle $AT stopped the run: $(head -1 "$T/change.out")"

record_lockstep rmse "$T/noisy.world" "$T/rmse.conf"
[ "$DAEMON_RC" -eq 6 ] || fail "rmse: daemon exit $DAEMON_RC, want 6: $(grep -i 'alarm\|error' "$T/daemon_rmse.log" | head -3)"
"$PY" - "$T/rmse.h5" "$AFTER" "$FRAME_STATE" <<'PY' || fail "rmse: the run's record"
import h5py, re, sys
f = h5py.File(sys.argv[1], "r")
(name,) = list(f["runs"])
a = f["runs"][name].attrs
s = lambda v: v.decode() if isinstance(v, bytes) else v
assert s(a["status"]) == "aborted", "status %r" % s(a["status"])
m = re.search(r"durability\.alarms rule 1 \(rmse_N = ([0-9.]+) above 4\) at cycle (\d+)", s(a["stop_reason"]))
assert m, "stop_reason %r" % s(a["stop_reason"])
rmse, cyc = float(m.group(1)), int(m.group(2))
assert cyc == int(sys.argv[2]), "fired at cycle %d, after_cycle %s" % (cyc, sys.argv[2])
# One cycle's RMS of 6 N noise is within 10 % of 6 N (412 samples: 3.5 % sd), plus the
# base model's own misfit in quadrature, which the stationary case bounds: its 5 N rule
# does not fire on 2 N of noise, so misfit^2 < 25 - 4 N^2 (CI saw 6.72 N at seed 48351).
assert 5.4 <= rmse <= (6.6 ** 2 + 25 - 4) ** 0.5, "rmse %g N for force noise of 6 N" % rmse
assert abs(float(sys.argv[3].split()[1])) < 1e-4, "the frame is not at the safe position: %s" % sys.argv[3]
print("ok: %s" % s(a["stop_reason"]))
PY
ok "rmse: stopped at after_cycle $AFTER"

record_lockstep stat "$T/stat.world" "$T/all.conf"
[ "$DAEMON_RC" -eq 0 ] || fail "stationary: daemon exit $DAEMON_RC: $(grep -i 'alarm\|error' "$T/daemon_stat.log" | head -3)"
! grep -q "alarm:" "$T/daemon_stat.log" || fail "stationary: a rule fired: $(grep 'alarm:' "$T/daemon_stat.log")"
"$B/kneebench-info" "$T/stat.h5" | grep -q "complete" || fail "stationary: the run is not complete"
ok "stationary: change, rmse and band rules on, the 120 cycles complete, no rule fired"
echo PASS
