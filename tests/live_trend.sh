#!/bin/bash
# live_trend — kneebenchd's live tracking (kneebenchd(8), LIVE TRACKING) against the
# in-tree emulator, lockstep: what /trend shows at the end of a run equals what
# `kneebench trend --json --every 1` computes afterwards on the recorded file, block
# for block and coefficient for coefficient, to 1e-9 relative (and the same changes).
# The daemon is held at the operator pause after the run (frame kind hardware), so the
# document is fetched while the daemon still serves it.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

make_plan "$T/plan" --cycles 40
RUN1=F000E000_normal
RUN2=F090E090_normal
printf 'frame = { kind = "hardware"; };\n' >"$T/hw.conf"
start_frame frame --listen 127.0.0.1:0 --clock lockstep --clean
start_daemon daemon -c "$T/hw.conf" --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" \
    --runs "$RUN1,$RUN2" -o "$T/c.h5" --run-dir "$T/rd" --http 127.0.0.1:0 ||
    fail "daemon did not start (exit $DAEMON_RC)"
SOCK=$T/rd/kneebenchd.sock
live_url "$T/daemon.log"
wait_operator "$SOCK"
# before any run is tracked there is nothing to show, which is no error: 204 No Content
# (a 404 there was logged by the browser as a failed resource on every page opened
# before the first cycle: live_view.sh's page check failed so on a loaded machine)
"$PY" - "$URL" <<'PY' || fail "GET /trend before any run"
import sys, urllib.request
with urllib.request.urlopen(sys.argv[1] + "trend", timeout=5) as r:
    body = r.read()
    assert r.status == 204 and body == b"", (r.status, body[:80])
print("ok: /trend before any run tracked: 204, no body")
PY
"$B/kneebench-status" --socket "$SOCK" --continue >/dev/null || fail "continue refused"
# the pause before the second run: the first has ended and its document is final
wait_output "$T/daemon.log" "for run 2 of 2" "$DAEMON_PID" 1200 "the daemon ended" "run 1 never ended"
wait_operator "$SOCK"
"$PY" - "$URL" "$T/live.json" <<'PY' || fail "GET /trend failed"
import sys, urllib.request
with urllib.request.urlopen(sys.argv[1] + "trend", timeout=5) as r:
    open(sys.argv[2], "wb").write(r.read())
PY
"$B/kneebench-status" --socket "$SOCK" --continue >/dev/null || fail "second continue refused"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "daemon exited $DAEMON_RC"
"$B/kneebench-trend" --json --every 1 --run "$RUN1" "$T/c.h5" >"$T/after.json" || fail "kneebench trend failed"
"$PY" - "$T/live.json" "$T/after.json" "$RUN1" <<'PY' || fail "/trend differs from kneebench trend"
import json, math, sys
live, after = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
def close(a, b, what):
    if a is None or b is None:
        assert a is None and b is None, what
        return 0.0
    if isinstance(a, (bool, str)) or isinstance(b, (bool, str)):
        assert a == b, what
        return 0.0
    d = abs(a - b) / max(abs(a), abs(b), 1e-300)
    assert d <= 1e-9 or a == b, "%s: live %r, after %r" % (what, a, b)
    return d
assert live["run"] == sys.argv[3] and live["ended"], "live document: run %r ended %r" % (live["run"], live["ended"])
assert live["model"] == after["model"], (live["model"], after["model"])
lb, ab = live["blocks"], after["blocks"]
assert len(lb) == len(ab) and len(lb) >= 35, "blocks: live %d, after %d" % (len(lb), len(ab))
worst = 0.0
for i, (x, y) in enumerate(zip(lb, ab)):
    for k in ("first_cycle", "last_cycle", "n_samples", "rank_deficient"):
        assert x[k] == y[k], "block %d %s: live %r, after %r" % (i, k, x[k], y[k])
    for k in ("t0_s", "rmse_N"):
        worst = max(worst, close(x[k], y[k], "block %d %s" % (i, k)))
    for ph, cs in y["coefficients"].items():
        for c, v in cs.items():
            worst = max(worst, close(x["coefficients"][ph][c], v, "block %d %s.%s" % (i, ph, c)))
assert len(live["changes"]) == len(after["changes"]), "changes: live %d, after %d" % (len(live["changes"]), len(after["changes"]))
for x, y in zip(live["changes"], after["changes"]):
    for k, v in y.items():
        close(x[k], v, "change %s" % k)
print("ok: /trend at the run's end equals kneebench trend --every 1: %d blocks, %d changes, "
      "largest relative difference %.3g" % (len(lb), len(live["changes"]), worst))
PY
echo PASS
