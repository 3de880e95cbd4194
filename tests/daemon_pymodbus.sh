#!/bin/bash
# daemon_pymodbus — third-party peers: the daemon records from a load frame written with
# Debian's python3-pymodbus (tests/pymodbus_frame.py, no kneebench code), and the output
# is read with h5py. That frame does not say it is the emulator, so the daemon treats it
# as hardware: it waits for the operator at each new dial setting; the test confirms with
# `kneebench status --continue`. What was recorded must be what that frame served: its
# force law F = 3000 v + 20000 x with v from its own position steps, its lockstep clock.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
"$PY" -c "import pymodbus, h5py" 2>/dev/null || { echo "SKIP: python3-pymodbus or python3-h5py missing"; exit 77; }

make_plan "$T/plan" --cycles 1 --hold 0.1
start_pyframe pyframe
SOCK=$T/run/kneebenchd.sock
RUNS=F000E090_normal,F090E000_fast
start_daemon daemon --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" -o "$T/py.h5" \
    --run-dir "$T/run" --runs "$RUNS" || fail "daemon did not start ($DAEMON_RC)"
for n in 1 2; do
    i=0
    # the pause of run n (right after a --continue the daemon may still show the last one)
    until "$B/kneebench-status" --socket "$SOCK" 2>/dev/null |
        tr '\n' ' ' | grep -q "state: waiting-for-operator run: $n of 2"; do
        kill -0 "$DAEMON_PID" 2>/dev/null || fail "daemon exited before pause $n"
        i=$((i + 1)); [ $i -lt 400 ] || fail "no operator pause $n"; sleep 0.05
    done
    # paused before run n: its counters, not the previous run's
    "$B/kneebench-status" --socket "$SOCK" >"$T/pause$n.txt"
    grep -q '^samples: 0 of [1-9]' "$T/pause$n.txt" && grep -q '^flushed: 0$' "$T/pause$n.txt" ||
        fail "pause $n: the status shows another run's counters: $(tr '\n' ' ' <"$T/pause$n.txt")"
    "$B/kneebench" status --socket "$SOCK" --continue >"$T/cont.out" || fail "--continue: $(cat "$T/cont.out")"
    ok "operator pause $n confirmed: $(grep '^dials' <("$B/kneebench-status" --socket "$SOCK"))"
done
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "daemon exit $DAEMON_RC"
grep -q "operator confirmed the dials F090 E000" "$T/daemon.log" || fail "second pause not logged"
stop_pid "$FRAME_PID"

"$PY" - "$T/py.h5" "$T/plan/profiles.h5" <<'EOF' || fail "recorded data"
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
p = h5py.File(sys.argv[2], "r")
assert sorted(f["runs"]) == ["F000E090_normal", "F090E000_fast"], list(f["runs"])
for r in f["runs"]:
    g = f["runs/" + r]
    n = g["time"].shape[0]
    assert n == p["runs/%s/position_cmd" % r].shape[0], r
    assert g.attrs["status"] == "complete"
    x = g["position"][:].astype(np.float64)
    F = g["force"][:]
    v = np.diff(x) * 361.4            # the frame's own velocity: its last position step
    want = 3000.0 * v + 20000.0 * x[1:]
    err = np.abs(F[1:] - want)
    # float32 registers: x to ~1e-9 m relative, so v to ~4e-4 m/s * 3000 N s/m
    assert err.max() < 2.0, (r, err.max())
    t = g["time"][:]
    assert abs(t[0]) < 1e-12 and np.allclose(np.diff(t), 1 / 361.4, atol=1e-9), r
    assert np.array_equal(g["position_cmd"][:], p["runs/%s/position_cmd" % r][:]), r
print("ok: 2 runs recorded from the pymodbus frame, force law reproduced within %.3f N" % err.max())
EOF
echo PASS
