#!/bin/bash
# daemon_lockstep — the whole campaign through the real daemon and the in-tree emulator
# in lockstep, as `kneebench demo` runs it: all 27 runs complete, each with exactly its
# profile's sample count, commands equal to the plan, the frame clock advancing one
# period per sample, nothing late, missed or gapped; the summary agrees; h5py reads it.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

"$B/kneebench" demo --out "$T/demo" --steps profile,frame,acquire,summary >"$T/demo.log" 2>&1 ||
    fail "kneebench demo failed: $(tail -5 "$T/demo.log")"
grep -q "^runs 27 of 27, samples [0-9]*, late 0, missed 0, gaps 0" "$T/demo/summary.txt" ||
    fail "summary: $(tail -1 "$T/demo/summary.txt")"
[ "$(grep -c ' complete ' "$T/demo/summary.txt")" -eq 27 ] || fail "not 27 complete runs in the summary"

"$PY" - "$T/demo/campaign.h5" "$T/demo/profiles.h5" <<'EOF' || fail "campaign check"
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
p = h5py.File(sys.argv[2], "r")
assert f.attrs["format"] == "kneebench" and int(f.attrs["format_version"]) == 2
runs = list(f["runs"])
plan = list(p["runs"])
assert len(runs) == 27 and sorted(runs) == sorted(plan), (len(runs), len(plan))
total = 0
for r in runs:
    g, q = f["runs/" + r], p["runs/" + r]
    n = g["time"].shape[0]
    want = q["position_cmd"].shape[0]
    assert n == want, (r, n, want)
    for d in ("position_cmd", "position", "force", "cycle", "phase", "flags", "host_time"):
        assert g[d].shape == (n,), (r, d, g[d].shape)
        assert "units" in g[d].attrs, (r, d)
    assert g.attrs["status"] == "complete", (r, g.attrs["status"])
    assert np.array_equal(g["position_cmd"][:], q["position_cmd"][:]), r
    assert np.array_equal(g["cycle"][:], q["cycle"][:]), r
    assert not np.any(g["flags"][:]), r
    dt = np.diff(g["time"][:])
    assert np.allclose(dt, 1 / 361.4, rtol=1e-9, atol=1e-12), (r, dt.min(), dt.max())
    assert int(g.attrs["samples"]) == n and int(g.attrs["late_samples"]) == 0
    for a in ("dial_flexion", "dial_extension", "cadence", "cycle_period_s", "rate_hz", "cycles", "started"):
        assert a in g.attrs, (r, a)
    assert int(g.attrs["dial_flexion"]) == int(r[1:4]) and int(g.attrs["dial_extension"]) == int(r[5:8])
    # the emulator answered with a moving actuator and a force
    assert np.ptp(g["position"][:]) > 0.015 and np.ptp(g["force"][:]) > 10, r
    total += n
print("ok: 27 runs, %d samples, every run its profile's length" % total)
EOF
echo PASS
