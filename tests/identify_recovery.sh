#!/bin/sh
# kneebench-identify end to end on a campaign with a known truth (tests/kb-gen-identify:
# thesis Table 2 coefficients as a 4-phase truth, servo-shaped motion, low noise: 1 N on
# the force, 0.2 um on the position), checked by an independent NumPy implementation of
# SPEC §4:
#  - the JSON metrics equal ME, RMSE, R² computed directly (own Savitzky-Golay, latch,
#    phase weights, model force) on the same samples (gait cycle 2), 1e-9 relative;
#  - the text and CSV tables print the same numbers as the JSON;
#  - every coefficient of the dominant phases (stance flexion, swing flexion, extension)
#    is recovered, judged in newtons (relative tolerances would be unfair to small
#    coefficients such as the extension damping of ~110 N·s/m, which the data pin down
#    in newtons, not %): (a) each coefficient's error times the RMS of its regressor in
#    that phase is below 5 N, and (b) jointly, the phase's force with the estimated
#    coefficients differs from the truth's by less than 3 N RMS over the phase's
#    samples. Why these and not a few standard errors: in stance flexion x varies
#    little, so k and f trade off (correlation near -1), and the velocity estimate's
#    noise (c ~ 2e4 N·s/m times 3e-5 m/s) is correlated over the 15-sample filter
#    window, so the least-squares standard errors, which assume independent residuals,
#    understate the scatter several-fold. Over seeds 1-8 of this generator the worst
#    cases were 3.3 N (a) and 1.95 N (b), typically 1 N and 0.6 N; a broken pipeline
#    (wrong latch, swapped phases, a 30 N noise floor) misses by tens to hundreds of N;
#  - the 2-phase model on 4-phase truth is less accurate on every run (Table 3 vs 4).
set -eu
T=${TMPDIR:-/tmp}
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
tests/kb-gen-identify --out "$T/c.h5" --seed 7 --force-noise 1 --position-noise 0.2e-6 >/dev/null
./kneebench-identify --format json "$T/c.h5" >"$T/id.json"
./kneebench-identify --compare-thesis "$T/c.h5" >"$T/id.txt"
./kneebench-identify --format csv "$T/c.h5" >"$T/id.csv"
KB_THESIS=${KB_SRCDIR:-..}/src/data/thesis-table2-4phase.csv
$PY - "$T/c.h5" "$T/id.json" "$T/id.txt" "$T/id.csv" "$KB_THESIS" <<'PY'
import sys, json, csv, h5py, numpy as np
h5, js, txt, csvp, table2 = sys.argv[1:]
J = json.load(open(js))
fails = []
def check(cond, msg):
    if not cond:
        fails.append(msg)

opt = J["options"]; sw = opt["switch"]
v0, x0, xhy, kset, kres = sw["v0_m_per_s"], sw["x0_m"], sw["x_hy_m"], sw["k_set_per_s"], sw["k_reset_per_s"]
order, hw = opt["velocity"]["order"], opt["velocity"]["half_window"]

def sg(t, x):
    """Savitzky-Golay value and slope, window sliding inwards at the ends (own code)."""
    n = len(x); nw = 2 * hw + 1; dt = np.median(np.diff(t)); h = hw * dt
    xs = np.empty(n); v = np.empty(n)
    for i in range(n):
        lo = min(max(i - hw, 0), n - nw)
        u = (t[lo:lo + nw] - t[i]) / h
        P = np.linalg.pinv(np.vander(u, order + 1, increasing=True))
        xs[i] = P[0] @ x[lo:lo + nw]; v[i] = P[1] @ x[lo:lo + nw] / h
    return xs, v

def weights(kind, t, x, v):
    s1 = 0.5 * (1 + np.tanh(v / v0)); H = 0.5 * (1 - np.tanh((x - xhy) / x0))
    R = 0.5 * (1 + np.tanh((x - (xhy + 4 * x0)) / x0))
    L = np.zeros(len(x)); l = 0.0
    for i in range(1, len(x)):
        a = kset * H[i]; b = kres * R[i] * (1 - s1[i]); s = a + b
        if s > 0:
            linf = a / s; l = linf + (l - linf) * np.exp(-s * (t[i] - t[i - 1]))
        L[i] = l
    s8 = 1 - H
    if kind == "2phase":
        hi = s1 * (1 - L); return np.stack([1 - hi, hi], 1)
    return np.stack([s1 * (1 - L) * s8, s1 * L * s8, (1 - s1) * s8, 1 - s8], 1)

runs = {}
with h5py.File(h5, "r") as f:
    for name, g in f["runs"].items():
        t = g["time"][:]; x = g["position"][:]; F = g["force"][:]; cyc = g["cycle"][:]
        xs, v = sg(t, x)
        runs[name] = dict(t=t, x=xs, v=v, F=F, sel=cyc == 2)

direct = {}
scale = {}
fitrun = {}
for M in J["models"]:
    kind = M["model"]; phases = M["phases"]
    for S in M["settings"]:
        coef = np.array([[S["coefficients"][p][k] for k in ("c_Ns_per_m", "k_N_per_m", "f_N")] for p in phases])
        for A in S["accuracy"]:
            r = runs[A["run"]]
            W = weights(kind, r["t"], r["x"], r["v"])
            pred = (W * (np.outer(r["v"], coef[:, 0]) + np.outer(r["x"], coef[:, 1]) + coef[:, 2])).sum(1)
            e = (r["F"] - pred)[r["sel"]]; y = r["F"][r["sel"]]
            me = np.max(np.abs(e)); rmse = np.sqrt(np.sum(e * e) / len(e))
            r2 = 100 * (1 - np.sum(e * e) / np.sum((y - y.mean()) ** 2))
            direct[(kind, A["run"])] = (me, rmse, r2)
            check(A["n"] == len(e), f"{kind} {A['run']}: n {A['n']} != {len(e)}")
            for got, want, what in ((A["ME_N"], me, "ME"), (A["RMSE_N"], rmse, "RMSE"), (A["R2_pct"], r2, "R2")):
                check(abs(got - want) <= 1e-9 * max(1, abs(want)), f"{kind} {A['run']} {what}: json {got} direct {want}")
            if kind == "4phase" and A["fitted_on"]:
                sel = r["sel"]
                fitrun[S["setting"]] = (r, W, sel)
                scale[S["setting"]] = [(np.sqrt(np.sum(W[sel, p] * r["v"][sel] ** 2) / np.sum(W[sel, p])),
                                        np.sqrt(np.sum(W[sel, p] * r["x"][sel] ** 2) / np.sum(W[sel, p])), 1.0)
                                       for p in range(4)]

# Recovery of the dominant phases against thesis Table 2 (the truth).
truth = {}
for row in csv.DictReader(l for l in open(table2) if not l.startswith("#")):
    truth[(f"F{int(row['dial_flexion']):03d}E{int(row['dial_extension']):03d}", row["phase"])] = \
        (float(row["c_Ns_per_m"]), float(row["k_N_per_m"]), float(row["f_N"]))
M4 = next(M for M in J["models"] if M["model"] == "4phase")
worst = worst_joint = 0
for S in M4["settings"]:
    check(S["rank"] == 12 and not S["rank_deficient"], f"{S['setting']}: rank {S['rank']}")
    for p, ph in enumerate(M4["phases"][:3]):
        est = S["coefficients"][ph]
        for j, k in enumerate(("c_Ns_per_m", "k_N_per_m", "f_N")):
            want = truth[(S["setting"], ph)][j]
            dF = abs(est[k] - want) * scale[S["setting"]][p][j]
            worst = max(worst, dF)
            check(dF < 5.0, f"{S['setting']} {ph} {k}: {est[k]:.2f} vs truth {want:.2f} moves force by {dF:.2f} N")
        d = np.array([S["coefficients"][ph][k] for k in ("c_Ns_per_m", "k_N_per_m", "f_N")]) - np.array(truth[(S["setting"], ph)])
        r, W, sel = fitrun[S["setting"]]
        dFp = d[0] * r["v"][sel] + d[1] * r["x"][sel] + d[2]
        joint = np.sqrt(np.sum(W[sel, p] * dFp ** 2) / np.sum(W[sel, p]))
        worst_joint = max(worst_joint, joint)
        check(joint < 3.0, f"{S['setting']} {ph}: estimated phase force off the truth by {joint:.2f} N RMS")
print(f"recovery: worst single-coefficient force effect {worst:.3f} N (tolerance 5 N), "
      f"worst joint phase-force error {worst_joint:.3f} N RMS (tolerance 3 N)")

# 2-phase less accurate than 4-phase on every run.
for (kind, run), (me, rmse, r2) in direct.items():
    if kind == "2phase":
        m4 = direct[("4phase", run)]
        check(rmse > 5 * m4[1] and r2 < m4[2], f"{run}: 2phase RMSE {rmse:.1f} R2 {r2:.1f} vs 4phase {m4[1]:.1f} {m4[2]:.1f}")

# Text Tables 3-4: the numbers printed are the JSON ones rounded to 0.1.
lines = open(txt).read().split("\n")
for kind, title in (("2phase", "Table 3"), ("4phase", "Table 4")):
    i = next(k for k, l in enumerate(lines) if l.startswith(title))
    cads = [c.strip().split()[0].lower() for c in lines[i + 2].split("|")[1:]]
    seen = 0
    for l in lines[i + 4:]:
        if not l.strip():
            break
        if not l.startswith("F"):
            continue
        cells = [c.split() for c in l.split("|")]
        lab = cells[0][0]
        fdeg, edeg = lab[1:].split("E")
        run_base = f"F{int(fdeg):03d}E{int(edeg):03d}"
        for c, vals in zip(cads, cells[1:]):
            me, rmse, r2 = direct[(kind, f"{run_base}_{c}")]
            check([float(v) for v in vals] == [round(me, 1), round(rmse, 1), round(r2, 1)] or
                  all(abs(float(a) - b) <= 0.05 + 1e-9 for a, b in zip(vals, (me, rmse, r2))),
                  f"text {title} {lab} {c}: {vals} vs {(me, rmse, r2)}")
            seen += 1
    check(seen == 27, f"text {title}: {seen} cells")
check("thesis" in open(txt).read(), "--compare-thesis prints the thesis rows")

# CSV accuracy block.
block = open(csvp).read().split("# accuracy")[1].split("\n", 1)[1]
n = 0
for row in csv.DictReader(block.splitlines()):
    me, rmse, r2 = direct[(row["model"], row["run"])]
    check(abs(float(row["RMSE_N"]) - rmse) <= 1e-9 * rmse and abs(float(row["R2_pct"]) - r2) < 1e-9 * 100, f"csv {row['run']}")
    n += 1
check(n == 54, f"csv rows {n}")

for m in fails[:20]:
    print("FAIL", m)
print(f"{len(fails)} failures")
sys.exit(1 if fails else 0)
PY
