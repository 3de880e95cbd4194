#!/bin/bash
# daemon_plan_changed — kneebenchd reads a run's samples from the plan file when the run
# comes up (its memory does not grow with the plan), so it must notice a plan file
# replaced during the campaign. Against the pymodbus frame (hardware to the daemon: it
# waits for the operator before run 1), the plan is replaced by one with more gait
# cycles while the daemon waits, then the operator confirms. Run 1 was read before the
# pause and records whole; run 2 is refused before it moves ("changed since"), the
# daemon exits 3 (bad input data) and the file holds run 1, complete.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
"$PY" -c "import pymodbus, h5py" 2>/dev/null || { echo "SKIP: python3-pymodbus or python3-h5py missing"; exit 77; }

make_plan "$T/plan" --cycles 1 --hold 0.1
make_plan "$T/plan3" --cycles 3 --hold 0.1
start_pyframe pyframe
SOCK=$T/run/kneebenchd.sock
start_daemon daemon --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" -o "$T/c.h5" \
    --run-dir "$T/run" --runs F000E090_normal,F090E000_fast || fail "daemon did not start ($DAEMON_RC)"
i=0
until "$B/kneebench-status" --socket "$SOCK" 2>/dev/null | tr '\n' ' ' |
    grep -q "state: waiting-for-operator run: 1 of 2"; do
    kill -0 "$DAEMON_PID" 2>/dev/null || fail "daemon exited before the first pause"
    i=$((i + 1)); [ $i -lt 400 ] || fail "no operator pause"; sleep 0.05 # bounded polling of the status socket
done
cp "$T/plan3/profiles.h5" "$T/plan/profiles.h5.new" && mv "$T/plan/profiles.h5.new" "$T/plan/profiles.h5" ||
    fail "replace the plan"
"$B/kneebench" status --socket "$SOCK" --continue >/dev/null || fail "--continue"
wait_daemon
[ "$DAEMON_RC" -eq 3 ] || fail "daemon exit $DAEMON_RC, want 3 (bad input data)"
grep -q "before run F090E000_fast: .*run F090E000_fast changed since" "$T/daemon.log" ||
    fail "no 'changed since' for run 2: $(grep -i error "$T/daemon.log")"
ok "plan replaced mid-campaign: $(grep -o 'before run F090E000_fast: .*' "$T/daemon.log" | head -1)"
stop_pid "$FRAME_PID"
"$PY" - "$T/c.h5" <<'PYEOF' || fail "campaign file"
import sys, h5py
f = h5py.File(sys.argv[1], "r")
assert list(f["runs"]) == ["F000E090_normal"], list(f["runs"])
g = f["runs/F000E090_normal"]
assert g.attrs["status"] == "complete", g.attrs["status"]
assert g["time"].shape[0] == g.attrs["planned_samples"] - g.attrs["missed_slots"]
print("ok: run 1 complete (%d samples), run 2 never started" % g["time"].shape[0])
PYEOF
echo "PASS"
