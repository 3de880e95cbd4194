#!/bin/bash
# frame_bench_drift — a real-time emulated campaign drifts on the clock diagnose reads
# (issue 21, item 4; kneebench-frame(1), the drift clock).
#
# kneebench diagnose measures the drifts (offset_drift, viscosity_drift) on the bench's
# clock: each run's `started` plus time within the run (kneebench-diagnose(1), DRIFT).
# A real-time frame keeps that clock too: its oil keeps warming between runs. So a
# campaign recorded by the real daemon from `kneebench frame --clock realtime`, with a
# world whose viscosity_drift beta is drawn from the seed (only the world file reaches
# the emulator; the daemon and diagnose read none of it), must be diagnosed with
# time_base "absolute" and viscosity_drift named at the hidden beta.
#
# The plan: RUNS runs of CYCLES gait cycles of F090E090 at normal cadence (a durability
# plan, so every run has the same dial setting and cadence and diagnose pools one base
# model over them, leave-one-run-out). A frame whose drift restarts at each run (the old
# emulator) makes a saw-tooth that the absolute clock reads as a much weaker drift (roughly: a
# least-squares slope over n teeth is about 1/n^2 of the teeth's: 1/16 with 4 runs) or
# as none: beta off by far more than the tolerance, and the test fails.
#
# Tolerance on beta: 10 %. What limits it: the daemon writes `started` in whole seconds
# (kneebench-file(5)), so each run's start on diagnose's clock is off from the frame's by
# less than 1 s (a standard deviation of about 0.3 s), against a campaign span of about
# 30 s (RUNS=4) — about 1 % on the slope; the force noise (2 N against damping forces
# of hundreds of N) much less; the run starts are taken a few exchanges before the
# frame starts the run (milliseconds). Measured: within 1.4 % over five seeds. 10 %
# leaves room for a loaded machine and is still far inside what a per-run restart gives
# (at seed 12345: beta -0.00046 /s for a hidden -0.00567, not named).
#
# Usage: frame_bench_drift.sh [RUNS [CYCLES]] (default 4 runs of 5 cycles: about 30 s of
# wall time for the campaign, a few for diagnose). With more runs (e.g. 12 5, 90 s) the
# same check over a longer campaign.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
"$PY" -c "import h5py, numpy" 2>/dev/null || { echo "SKIP: python3-h5py missing"; exit 77; }

RUNS=${1:-4}
CYCLES=${2:-5}
SEED=${KB_SEED:-$(od -An -N2 -tu2 /dev/urandom | tr -d ' ')}
echo "seed $SEED"
# |beta| in [0.008, 0.012] /s, either sign: over the campaign the damping changes by
# 25-40 % and within a run of 6 s by 5-7 % (a thinning one stays far above the floor,
# 79 s away at the most). Within a run matters: the folds hold out each run in turn,
# and a run in the middle of the campaign shows a drift only through its own slope (the
# base fitted on the others has its mean damping); at 0.0048 /s, on a loaded machine, a
# middle run's gain with the second velocity estimate was 0.74 %, and the drift was
# left undecided (seed 2743, 10 % of the slots missed).
BETA=$("$PY" -c "import random; r = random.Random($SEED); print('%.6f' % (r.uniform(0.008, 0.012) * r.choice((-1, 1))))")
printf 'seed = %s;\nnoise = { position = 1e-6; force = 2.0; };\neffects = { viscosity_drift = { beta = %s; }; };\n' \
    "$SEED" "$BETA" >"$T/drift.world"

make_plan "$T/plan" --durability $((RUNS * CYCLES)) --setting F090E090 --cadence normal --segment "$CYCLES" --hold 0.2
# As in daemon_realtime.sh: on a shared machine a scheduling stall makes the emulated
# servo jump after it, and a starved frame answers late; wide limits and a long response
# timeout keep such a stall from stopping the campaign under test.
printf 'limits = { force_max_n = 100000.0; tracking_error_max_m = 0.02; };\nframe = { timeout_s = 3.0; };\n' >"$T/wide.conf"

start_frame frame --listen 127.0.0.1:0 --clock realtime --world "$T/drift.world"
start_daemon daemon -c "$T/wide.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" \
    -o "$T/rt.h5" --run-dir "$T/run" --log "$T/kneebenchd.log" || fail "daemon did not start (exit $DAEMON_RC)"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "daemon exit $DAEMON_RC"
stop_pid "$FRAME_PID"
grep -q "drift clock: bench" "$T/frame.log" || fail "the frame did not say its drift clock is the bench's"
# A real-time recording on a loaded machine misses slots and its emulated servo jumps
# after the stalls (daemon_realtime.sh): then what diagnose sees is the machine, not the
# drift (seen: 10 % of the slots missed, the drift's gain 7.7 % where it is 89 %). Such a
# record says nothing either way: skipped, with the figures, not failed.
read -r NS NMISS <<<"$(sed -n 's/.*campaign complete: [0-9]* runs, \([0-9]*\) samples, [0-9]* late, \([0-9]*\) missed.*/\1 \2/p' "$T/kneebenchd.log")"
[ -n "${NS:-}" ] || fail "no campaign summary in the daemon's log"
if [ $((100 * NMISS)) -gt $((2 * (NS + NMISS))) ]; then
    echo "SKIP: the machine was too loaded for a real-time test: $NMISS of $((NS + NMISS)) slots missed (more than 2 %)"
    exit 77
fi
ok "campaign of $RUNS runs recorded in real time"

"$B/kneebench-diagnose" --json -q "$T/rt.h5" >"$T/diag.json" || fail "diagnose failed: $(head -c 400 "$T/diag.json")"
"$PY" - "$T/diag.json" "$T/rt.h5" "$BETA" "$RUNS" <<'EOF' || fail "diagnose's drift"
import json, sys, h5py
rep = json.load(open(sys.argv[1]))
beta, runs = float(sys.argv[3]), int(sys.argv[4])
f = h5py.File(sys.argv[2], "r")
st = {k: f["runs/" + k].attrs["status"] for k in f["runs"]}
st = {k: v.decode() if isinstance(v, bytes) else v for k, v in st.items()}
assert len(st) == runs and set(st.values()) == {"complete"}, st
tb = rep.get("time_base", {})
assert tb.get("clock") == "absolute", ("time base", tb)
named = {c["effect"]: c for c in rep["causes"]}
und = [u["effect"] for u in rep.get("undecided", [])]
assert "viscosity_drift" in named, ("viscosity_drift not named", sorted(named), und)
got = named["viscosity_drift"]["parameters"]["beta"]
print("ok: time base %s (%s); viscosity_drift beta %.5f /s, hidden %.5f /s (%+.1f %%); named %s" %
      (tb["clock"], tb["why"], got, beta, 100 * (got / beta - 1), sorted(named)))
assert abs(got - beta) <= 0.10 * abs(beta), ("beta", got, beta)
EOF
echo PASS
