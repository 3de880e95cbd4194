#!/bin/sh
# `identify --save` writes /models readable from h5py without kneebench (layout of
# kneebench-identify(1)), with the same numbers as the JSON output; `kneebench moment`
# reads them back and its force and moment equal a direct computation from the saved
# coefficients (SPEC §4 model, thesis Eq. 5.6); the 2-phase/4-phase difference is
# small on a gait that never enters the hyperextension zone and large on one that does
# (thesis figure 14 and §5 discussion); --plot writes a PNG.
set -eu
T=${TMPDIR:-/tmp}
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
S=${KB_SRCDIR:-..}
tests/kb-gen-identify --out "$T/c.h5" --settings F000E000,F180E090 >/dev/null
./kneebench-identify -q --save --format json "$T/c.h5" >"$T/id.json"
./kneebench-identify -q --model 4phase --save-prefix alt_ "$T/c.h5" >/dev/null
./kneebench-moment -q --setting F000E000 --csv "$T/m.csv" --plot "$T/m.png" "$T/c.h5" >"$T/m.txt"
./kneebench-moment -q --setting F000E000 --modified --csv "$T/mm.csv" "$T/c.h5" >"$T/mm.txt"
[ -s "$T/m.png" ] && head -c 8 "$T/m.png" | grep -q PNG
$PY - "$T" <<'PY'
import sys, json, h5py, numpy as np
T = sys.argv[1]
J = json.load(open(f"{T}/id.json"))
with h5py.File(f"{T}/c.h5", "r") as f:
    assert sorted(f["models"]) == ["2phase", "4phase", "alt_4phase"], list(f["models"])
    for M in J["models"]:
        g = f["models"][M["model"]]
        assert g.attrs["model"] == M["model"] and g.attrs["phases"] == ",".join(M["phases"])
        assert g.attrs["coefficient_columns"] == "c_Ns_per_m,k_N_per_m,f_N"
        assert g.attrs["velocity_method"] == "savitzky-golay" and g.attrs["fit_cadence"] == "normal"
        assert abs(g.attrs["v0_m_per_s"] - 2e-3) < 1e-15 and g.attrs["fit_cycles"] == "one"
        for S in M["settings"]:
            s = g[S["setting"]]
            c = s["coefficients"][:]; se = s["standard_errors"][:]
            assert c.shape == (len(M["phases"]), 3) and c.dtype == np.float64
            for p, ph in enumerate(M["phases"]):
                for j, k in enumerate(("c_Ns_per_m", "k_N_per_m", "f_N")):
                    assert c[p, j] == S["coefficients"][ph][k], (S["setting"], ph, k)
                    assert se[p, j] == S["coefficients"][ph]["se_" + k]
            assert int(s.attrs["rank"]) == S["rank"] and int(s.attrs["dial_flexion"]) == S["dial_flexion"]
            acc = s["accuracy"][:]
            assert sorted(a.decode() if isinstance(a, bytes) else a for a in acc["run"]) == sorted(a["run"] for a in S["accuracy"])
            for a in S["accuracy"]:
                row = acc[[ (r.decode() if isinstance(r, bytes) else r) == a["run"] for r in acc["run"]]][0]
                assert row["RMSE_N"] == a["RMSE_N"] and row["R2_pct"] == a["R2_pct"] and bool(row["fitted_on"]) == a["fitted_on"]
    geo = f["geometry"].attrs; ac, ab = geo["ac_m"], geo["ab_m"]
    models = {m: (f["models"][m]["F000E000"]["coefficients"][:], dict(f["models"][m].attrs)) for m in ("2phase", "4phase")}

def weights(kind, a, t, x, v):
    v0, x0, xhy, kset, kres = a["v0_m_per_s"], a["x0_m"], a["x_hy_m"], a["k_set_per_s"], a["k_reset_per_s"]
    s1 = 0.5 * (1 + np.tanh(v / v0)); H = 0.5 * (1 - np.tanh((x - xhy) / x0))
    R = 0.5 * (1 + np.tanh((x - (xhy + 4 * x0)) / x0)); L = np.zeros(len(x)); l = 0.0
    for i in range(1, len(x)):
        aa = kset * H[i]; b = kres * R[i] * (1 - s1[i]); s = aa + b
        if s > 0:
            li = aa / s; l = li + (l - li) * np.exp(-s * (t[i] - t[i - 1]))
        L[i] = l
    if kind == "2phase":
        hi = s1 * (1 - L); return np.stack([1 - hi, hi], 1)
    s8 = 1 - H
    return np.stack([s1 * (1 - L) * s8, s1 * L * s8, (1 - s1) * s8, 1 - s8], 1)

diff = {}
for name in ("m", "mm"):
    d = np.genfromtxt(f"{T}/{name}.csv", delimiter=",", names=True, skip_header=1)
    t, x, v, th = d["time_s"], d["position_m"], d["velocity_m_per_s"], np.radians(d["knee_deg"])
    alpha = th + np.pi / 2
    bc = np.sqrt(ac * ac + ab * ab - 2 * ac * ab * np.cos(alpha))
    for m, (c, a) in models.items():
        W = weights(m, a, t, x, v)
        F = (W * (np.outer(v, c[:, 0]) + np.outer(x, c[:, 1]) + c[:, 2])).sum(1)
        assert np.max(np.abs(F - d[f"force_{m}_N"])) < 1e-6 * max(1, np.max(np.abs(F))), (name, m, np.max(np.abs(F - d[f"force_{m}_N"])))
        Mom = -F * ac * ab * np.sin(alpha) / bc
        assert np.max(np.abs(Mom - d[f"moment_{m}_Nm"])) < 1e-6, (name, m, np.max(np.abs(Mom - d[f"moment_{m}_Nm"])))
    last = d["time_s"] >= d["time_s"][-1] - 1.1396 + 1e-6
    rms = lambda y: np.sqrt(np.mean(y[last] ** 2))
    diff[name] = rms(d["moment_4phase_Nm"] - d["moment_2phase_Nm"]) / rms(d["moment_4phase_Nm"])
    print(name, "min x", x.min(), "relative RMS 2- vs 4-phase moment difference", diff[name])
# Natural gait: no hyperextension, slight differences; modified gait: the 4-phase model's
# hyperextension phase makes them differ far more.
assert np.genfromtxt(f"{T}/m.csv", delimiter=",", names=True, skip_header=1)["position_m"].min() > 1.3e-4
assert diff["m"] < 0.15 and diff["mm"] > 2 * diff["m"], diff
print("models and moment ok")
PY
grep -q "RMS difference" "$T/m.txt"
# A missing model is named.
set +e
./kneebench-moment --model 9phase "$T/c.h5" 2>"$T/e.err"; rc=$?
set -e
[ $rc -eq 3 ] && grep -q "9phase" "$T/e.err" && grep -q "alt_4phase" "$T/e.err" || { echo "FAIL missing model: $rc"; cat "$T/e.err"; exit 1; }
