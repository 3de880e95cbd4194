"""Read `kneebench profile` outputs back with a third-party reader (Debian's python3-h5py)
and check them against the documented layout (kneebench-profile(1), FILES).

usage: read_profiles.py OUTDIR SUMMARY [--ac M --ab M --rate HZ --cycles N --hold S
                        --floor DEG --normal-table PATH]
Exits 0 when everything holds, 1 with one line per problem otherwise.
"""
import argparse
import csv
import os
import sys

import h5py
import numpy as np

ap = argparse.ArgumentParser()
ap.add_argument("out")
ap.add_argument("summary")
ap.add_argument("--ac", type=float, default=0.030)
ap.add_argument("--ab", type=float, default=0.150)
ap.add_argument("--rate", type=float, default=361.4)
ap.add_argument("--cycles", type=int, default=5)
ap.add_argument("--hold", type=float, default=0.5)
ap.add_argument("--floor", type=float, default=0.5)
ap.add_argument("--slow-table", default=None)
args = ap.parse_args()

problems = []


def check(cond, msg):
    if not cond:
        problems.append(msg)
    return cond


def sattr(obj, name):
    v = obj.attrs.get(name)
    return v.decode() if isinstance(v, bytes) else v


PERIOD = {"slow": 1.382, "normal": 1.1396, "fast": 0.975}
CADENCES = ["slow", "normal", "fast"]
DIALS = [0, 90, 180]
order = [f"F{f:03d}E{e:03d}_{c}" for f in DIALS for e in DIALS for c in CADENCES]

h5 = os.path.join(args.out, "profiles.h5")
with h5py.File(h5, "r") as f:
    check(sattr(f, "format") == "kneebench", "root format")
    fv = f.attrs.get("format_version")
    check(fv == 1 and np.issubdtype(np.asarray(fv).dtype, np.integer), f"format_version {fv!r} is integer 1")
    check(str(sattr(f, "created")).endswith("Z"), "created is ISO 8601 UTC")
    check(str(sattr(f, "software")).startswith("kneebench "), "software")
    check(sattr(f, "content") == "profiles", "content = profiles")

    g = f["geometry"]
    check(abs(g.attrs["ac_m"] - args.ac) < 1e-15, f"ac_m {g.attrs['ac_m']}")
    check(abs(g.attrs["ab_m"] - args.ab) < 1e-15, f"ab_m {g.attrs['ab_m']}")

    p = f["plan"]
    for name, want in [("rate_hz", args.rate), ("hold_s", args.hold), ("floor_deg", args.floor),
                       ("cycles", args.cycles), ("hold_points", 2), ("stance_from_pct", 20),
                       ("stance_to_pct", 60), ("nruns", 27)]:
        check(name in p.attrs and abs(p.attrs[name] - want) < 1e-12, f"/plan {name} = {p.attrs.get(name)}, want {want}")
    ro = [s.decode() if isinstance(s, bytes) else s for s in p["run_order"][()]]
    check(ro == order, f"run order {ro[:4]}...")
    check(list(f["runs"]) == order, "/runs in creation order = run order")

    ref = {}
    for i, rid in enumerate(order):
        r = f["runs"][rid]
        cad = rid.split("_")[1]
        check(r.attrs["dial_flexion"] == int(rid[1:4]) and r.attrs["dial_extension"] == int(rid[5:8]),
              f"{rid}: dial attributes")
        check(sattr(r, "cadence") == cad, f"{rid}: cadence")
        check(abs(r.attrs["cycle_period_s"] - PERIOD[cad]) < 1e-12, f"{rid}: cycle_period_s")
        check(abs(r.attrs["rate_hz"] - args.rate) < 1e-12, f"{rid}: rate_hz")
        check(r.attrs["cycles"] == args.cycles, f"{rid}: cycles")
        check(r.attrs["run_index"] == i, f"{rid}: run_index")
        src = sattr(r, "angles_source")
        if cad == "slow" and args.slow_table:
            check(src == args.slow_table, f"{rid}: angles_source {src}")
        else:
            check(src.endswith("winter-natural-knee.csv"), f"{rid}: angles_source {src}")
        want = {"time": ("float64", "s"), "position_cmd": ("float64", "m"), "cycle": ("int32", "1"),
                "phase": ("float64", "1")}
        n = None
        for name, (dt, units) in want.items():
            if not check(name in r, f"{rid}: dataset {name} missing"):
                continue
            d = r[name]
            check(d.dtype == np.dtype(dt) and d.ndim == 1, f"{rid}/{name}: {d.dtype} {d.shape}")
            check(sattr(d, "units") == units, f"{rid}/{name}: units {sattr(d, 'units')!r}, want {units!r}")
            n = d.shape[0] if n is None else n
            check(d.shape[0] == n, f"{rid}/{name}: length {d.shape[0]} != {n}")
        t, x, cyc, ph = (r[k][()] for k in ("time", "position_cmd", "cycle", "phase"))
        T = PERIOD[cad]
        check(np.allclose(t, np.arange(n) / args.rate, rtol=0, atol=1e-12), f"{rid}: time = i / rate")
        check(abs(t[-1] - (2 * args.hold + args.cycles * T)) <= 1 / args.rate, f"{rid}: run length {t[-1]}")
        check(set(np.unique(cyc)) == set(range(-1, args.cycles)), f"{rid}: cycle values {np.unique(cyc)}")
        for k in range(args.cycles):
            cnt = int(np.sum(cyc == k))
            check(abs(cnt - T * args.rate) < 1, f"{rid}: cycle {k} has {cnt} samples, T*rate = {T * args.rate}")
        check(np.all((ph >= 0) & (ph < 1)), f"{rid}: phase in [0, 1)")
        check(np.all(ph[cyc == -1] == 0), f"{rid}: phase 0 in holds")
        check(x.min() == 0.0, f"{rid}: stance hold reaches x = 0 (min {x.min()})")
        check(0.015 < x.max() < 0.035, f"{rid}: stroke {x.max()} m plausible for the knee")
        if cad in ref:
            check(np.array_equal(ref[cad], x), f"{rid}: same profile as the other dial settings")
        ref[cad] = x

        # The frame controller's CSV: same samples.
        path = os.path.join(args.out, "csv", rid + ".csv")
        if check(os.path.exists(path), f"{path} missing"):
            with open(path) as fp:
                rows = list(csv.reader(fp))
            check(rows[0] == ["time_s", "position_cmd_m"], f"{path}: header {rows[0]}")
            a = np.array(rows[1:], dtype=float)
            check(a.shape == (n, 2), f"{path}: {a.shape} rows, want {n}")
            if a.shape == (n, 2):
                check(np.allclose(a[:, 0], t, atol=1e-6) and np.allclose(a[:, 1], x, rtol=1e-8, atol=1e-15),
                      f"{path}: values match profiles.h5")

csvs = [n for n in os.listdir(os.path.join(args.out, "csv")) if n.endswith(".csv")]
check(len(csvs) == 27, f"{len(csvs)} CSV files, want 27")
png = os.path.join(args.out, "profiles.png")
if check(os.path.exists(png), "profiles.png missing"):
    with open(png, "rb") as fp:
        check(fp.read(8) == b"\x89PNG\r\n\x1a\n", "profiles.png is a PNG")
    check(os.path.getsize(png) > 20000, f"profiles.png has {os.path.getsize(png)} bytes: nothing drawn?")

# Summary: one line per cadence; the dwell warning at fast, not at slow (SPEC §3).
with open(args.summary) as fp:
    lines = {l.split()[0]: l for l in fp if l.split() and l.split()[0] in CADENCES}
check(sorted(lines) == sorted(CADENCES), f"summary has cadences {sorted(lines)}")
if "fast" in lines and "slow" in lines:
    check("dwell" in lines["fast"].split("  ")[-1], "fast line warns about the dwell")
    check("dwell" not in lines["slow"].split("  ")[-1], "slow line has no dwell warning")
    if args.rate == 361.4:
        for cad, spc in [("slow", "499.5"), ("normal", "411.9"), ("fast", "352.4")]:
            check(spc in lines[cad], f"{cad}: samples per cycle {spc} in summary")

for p in problems:
    print("FAIL", p)
print(f"read_profiles: {len(problems)} problems")
sys.exit(1 if problems else 0)
