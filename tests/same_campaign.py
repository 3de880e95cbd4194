#!/usr/bin/python3
"""same_campaign.py BASE FILE NRUNS — FILE holds the campaign BASE holds, bit for bit:
the same groups, the same NRUNS runs, each complete, with the same datasets (host_time
aside: the host's clock, the one dataset two recordings never share) of identical type,
shape and bytes, and every run attribute but the times (started, ended) equal. For the
tests that record a campaign twice, once with something trying to interfere, and must
find no trace of it. Exit 0 and one line per run, or an assertion naming what differs."""
import sys

import h5py

a, b = h5py.File(sys.argv[1], "r"), h5py.File(sys.argv[2], "r")
nruns = int(sys.argv[3])
assert list(a["runs"]) == list(b["runs"]) and len(a["runs"]) == nruns, (list(a["runs"]), list(b["runs"]))
assert sorted(b) == sorted(a), ("groups", sorted(a), sorted(b))
n = 0
for run in a["runs"]:
    ga, gb = a["runs"][run], b["runs"][run]
    assert ga.attrs["status"] == gb.attrs["status"] == "complete", run
    assert sorted(ga) == sorted(gb), (run, sorted(ga), sorted(gb))
    for d in ga:
        if d == "host_time":
            continue
        x, y = ga[d][:], gb[d][:]
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), (run, d, x.shape, y.shape)
        n += 1
    for k in set(ga.attrs) | set(gb.attrs):
        if k not in ("started", "ended"):
            assert str(ga.attrs.get(k)) == str(gb.attrs.get(k)), (run, k, ga.attrs.get(k), gb.attrs.get(k))
    print(f"   {run}: {ga['time'].shape[0]} samples, bit-identical to the baseline")
print(f"ok: {n} datasets and every attribute but the times identical to the baseline; no foreign run")
