#!/bin/bash
# live_alarm — an alarm rule of durability.alarms (kneebenchd(8) ALARMS) stops an
# emulated durability run safely when the world's seeded leak arrives (issue 23, Done
# when). Lockstep, 120 cycles of F090E090 normal; the world (never shown to the daemon)
# has sensor noise and, in one recording, the wear effect: a step of -30 % in one
# phase's damping at a cycle drawn from the seed. The rule: that coefficient below 85 %
# of its table value stops the test. Wanted:
#   - with the leak: the run ends aborted, its stop_reason attribute (and so
#     `kneebench info`) names rule 1 and a
#     cycle within 2 of the leak's first cycle (never before it), the daemon exits as
#     stopped (6) after the move to the safe position, and the frame is at the safe
#     position (0 m) when it ends;
#   - without it (another noise seed): the same rule lets all 120 cycles complete.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
"$PY" -c "import h5py, numpy" 2>/dev/null || { echo "SKIP: python3-h5py missing"; exit 77; }
leak_world 50 41
make_plan "$T/plan" --durability 120 --setting F090E090 --cadence natural --hold 0.5
printf 'seed = %s;\nnoise = { position = 1e-6; force = 2.0; };\n' "$((SEED + 1))" >"$T/stat.world"
printf 'durability = { alarms = ( { coefficient = "%s.c"; min = %s; action = "stop"; } ); };\n' \
    "$PHASE" "$("$PY" -c "print(0.85 * $C)")" >"$T/alarm.conf"

# Bad rules are refused at load (exit 2) naming the problem. One row per case:
#   config text | message
crows=(
    'durability = { alarms = ( { coefficient = "stance.c"; min = 1.0; action = "stop"; } ); };|coefficient "stance.c" is not PHASE.c'
    'durability = { alarms = ( { coefficient = "extension.q"; max = 1; action = "stop"; } ); };|coefficient "extension.q" is not'
    'durability = { alarms = ( { min = 1.0; action = "stop"; } ); };|a band needs coefficient'
    'durability = { alarms = ( { change = true; rmse_max_n = 4; action = "stop"; } ); };|needs exactly one test'
    'durability = { alarms = ( { action = "stop"; } ); };|needs exactly one test'
    'durability = { alarms = ( { rmse_max_n = -4; action = "stop"; } ); };|rmse_max_n > 0'
    'durability = { alarms = ( { coefficient = "extension.c"; min = 5; max = 2; action = "stop"; } ); };|min < max'
    'durability = { alarms = ( { change = true; action = "hold"; } ); };|action must be "stop" or "pause"'
    'durability = { alarms = ( { change = true; action = "halt"; } ); };|action must be "stop"'
    'durability = { alarms = ( { change = true; colour = 1; action = "stop"; } ); };|unknown setting '"'"'colour'"'"''
    'durability = { alarms = ( { coefficient = "extension.c"; max = "big"; action = "stop"; } ); };|must be numbers'
    'durability = { alarms = ( { change = true; coefficient = "extension.c"; action = "stop"; } ); };|watches every coefficient'
    'durability = { track = false; alarms = ( { change = true; action = "stop"; } ); };|need the live fit'
    'durability = { alarms = 3; };|list ( { ... }, ... ) of alarm rules'
)
for row in "${crows[@]}"; do
    printf '%s\n' "${row%%|*}" >"$T/bad.conf"
    "$B/kneebenchd" --foreground --config "$T/bad.conf" --plan "$T/plan/profiles.h5" -o "$T/bad.h5" \
        --run-dir "$T/badrun" >"$T/bad.out" 2>&1
    rc=$?
    [ $rc -eq 2 ] && grep -qF -- "${row#*|}" "$T/bad.out" || fail "config '${row%%|*}': exit $rc: $(cat "$T/bad.out")"
done
ok "${#crows[@]} bad alarm rules refused"

record_lockstep leak "$T/leak.world" "$T/alarm.conf"
[ "$DAEMON_RC" -eq 6 ] || fail "leak: daemon exit $DAEMON_RC, want 6 (stopped): $(grep -i 'error\|alarm' "$T/daemon_leak.log" | head -3)"
grep -q "alarm: durability.alarms rule 1 ($PHASE.c = .* outside" "$T/daemon_leak.log" ||
    fail "leak: no alarm logged: $(grep -i warn "$T/daemon_leak.log" | head -3)"
grep -q "safe position" "$T/daemon_leak.log" || fail "leak: no move to the safe position logged"
"$PY" - "$T/leak.h5" "$AT" "$PHASE" "$FRAME_STATE" <<'PY' || fail "leak: the run's record"
import h5py, re, sys
f = h5py.File(sys.argv[1], "r")
at, phase = int(sys.argv[2]), sys.argv[3]
(name,) = list(f["runs"])
a = f["runs"][name].attrs
st = a["status"].decode() if isinstance(a["status"], bytes) else a["status"]
why = a["stop_reason"].decode() if isinstance(a["stop_reason"], bytes) else a["stop_reason"]
assert st == "aborted", "status %r" % st
m = re.search(r"durability\.alarms rule 1 \(%s\.c = [^)]* outside [^)]*\) at cycle (\d+)" % phase, why)
assert m, "stop_reason %r" % why
cyc = int(m.group(1))
assert at <= cyc <= at + 2, "fired at cycle %d, the leak began at cycle %d" % (cyc, at)
pos = float(sys.argv[4].split()[1])
assert abs(pos) < 1e-4, "the frame ended at %g m, not at the safe position 0" % pos
print("ok: leak at cycle %d, %s" % (at, why))
PY
"$B/kneebench-info" "$T/leak.h5" 2>/dev/null | grep -q "stopped: alarm: durability.alarms rule 1 ($PHASE.c" ||
    fail "leak: kneebench info does not say which rule fired: $("$B/kneebench-info" "$T/leak.h5" 2>&1 | grep -i stop)"
ok "leak: the run stopped safely by the alarm (frame: $FRAME_STATE)"
record_lockstep stat "$T/stat.world" "$T/alarm.conf"
[ "$DAEMON_RC" -eq 0 ] || fail "stationary: daemon exit $DAEMON_RC: $(grep -i 'alarm\|error' "$T/daemon_stat.log" | head -3)"
ok "stationary: the same rule let the 120 cycles complete"
echo PASS
