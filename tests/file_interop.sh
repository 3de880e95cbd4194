#!/bin/sh
# The campaign format against a third-party reader and writer (Debian's python3-h5py):
# h5py reads what we write (datasets, attributes, units), and we read what h5py writes
# (variable-length strings, no creation order, optional datasets absent).
set -eu
T=${TMPDIR:-/tmp}
tests/test_file --write "$T/ours.h5"
python3 - "$T/ours.h5" "$T/theirs.h5" <<'PY'
import sys, h5py, numpy as np
ours, theirs = sys.argv[1], sys.argv[2]
with h5py.File(ours, "r") as f:
    assert f.attrs["format"] == "kneebench", f.attrs["format"]
    assert int(f.attrs["format_version"]) == 2  # version 2: + /metadata, provenance
    assert "T" in f.attrs["created"] and f.attrs["software"].startswith("kneebench")
    assert abs(f["geometry"].attrs["ac_m"] - 0.031) < 1e-15
    runs = list(f["runs"])
    assert sorted(runs) == ["F090E180_fast", "F090E180_normal", "F090E180_slow"], runs
    units = {"time": "s", "position_cmd": "m", "position": "m", "force": "N", "cycle": "1", "phase": "1", "flags": "1", "host_time": "s"}
    for r in runs:
        g = f["runs"][r]
        for name, u in units.items():
            assert g[name].attrs["units"] == u, (r, name)
            assert g[name].shape == g["time"].shape
        assert g["cycle"].dtype == np.int32 and g["flags"].dtype == np.uint16 and g["force"].dtype == np.float64
        for a in ("dial_flexion", "dial_extension", "cadence", "cycle_period_s", "rate_hz", "cycles", "status", "started"):
            assert a in g.attrs, (r, a)
        assert g.attrs["status"] == "complete" and int(g.attrs["cycles"]) == 5
# A file written by h5py the way a user's script would.
with h5py.File(theirs, "w") as f:
    f.attrs["format"] = "kneebench"
    f.attrs["format_version"] = 1
    f.create_group("geometry").attrs.update({"ac_m": 0.03, "ab_m": 0.15})
    for cad, n in (("normal", 120), ("fast", 80)):
        g = f.create_group(f"runs/F000E090_{cad}")
        g.attrs.update(dial_flexion=0, dial_extension=90, cadence=cad, cycle_period_s=1.0,
                       rate_hz=361.4, cycles=1, status="complete", started="2026-01-01T00:00:00Z")
        t = np.arange(n) / 361.4
        g["time"] = t; g["position_cmd"] = t * 0; g["position"] = t * 0
        g["force"] = np.arange(n, dtype=float); g["phase"] = t * 0
        g["cycle"] = np.zeros(n, np.int32); g["flags"] = np.zeros(n, np.uint16)
        g["extra_unknown"] = np.ones(3)  # readers ignore what they do not know
PY
out=$(tests/test_file --read "$T/theirs.h5")
echo "$out"
echo "$out" | grep -q '^run F000E090_fast n=80 F=0 E=90 cadence=fast status=complete cycles=1 rate=361.4 sumF=3160$'
echo "$out" | grep -q '^run F000E090_normal n=120 .* sumF=7140$'
echo "interop ok"
