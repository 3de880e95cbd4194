#!/usr/bin/env python3
"""Real data (SPEC §8): an MR damper on a shaking table (shared/datasets/mr-damper,
Vargas et al., Labcontrol UTFPR; its README has the published Dahl model), the ten
0 V tests imported raw (each starts at rest for 1-3 s; nothing trimmed) and diagnosed
with --model linear, one test held out, for three different held-out tests. For each:
  - no inertia above 5 kg named (the moving parts weigh far less than a kilogram);
  - no damping c <= 0 in the extended model;
  - a friction or hysteresis cause whose yield level is within 30 % of the published
    Kw = 50.24 N (the yield level: the sum of the saturation forces of the friction-like
    causes named: hysteresis Fh, coulomb Fc, asymmetric (Fc+ + Fc-)/2);
  - held-out RMSE no worse than the published Dahl model refitted on the same split
    (rho = 42 745 /m as published; Kx, Kw, an offset and a stiffness free: the authors
    centred their records), on the same samples (diagnose's in-motion selection, the
    same count checked) and the same velocity estimate (Savitzky-Golay degree 6 over 9
    samples, as diagnose says it uses at 100 Hz).
And the honest answers (SPEC §8; kneebench-diagnose(1), ANSWERS): leave-one-run-out over
K = 3, 4 and 10 folds names the same set (hysteresis: the Dahl model the authors
published), whichever tests the folds hold out; everything else a fold selected is
undecided, with its rivals and a why; and every test held out in turn (a single split)
names exactly that set, what more it selected undecided with a why and rivals (its
gain does not show on every test left out, the model fixed; or another effect in its
place predicts the held-out test as well). v0_e9_1 is the split that named a Coulomb
level beside the hysteresis until a Stribeck peak in the level's place was seen to
predict it as well: its coulomb_friction must be undecided with stribeck_friction among
its rivals (kneebench-diagnose(1), ANSWERS). And the answers of every single split must
not depend on the vocabulary: diagnosed again without stribeck_friction, the same set is
named and the same left undecided, stribeck_friction aside (issue 21, item 5). On
v0_e9_1 and v0_e10_1 the Coulomb level was named without it (its only rival gone) until
the check of a single split's causes on every test left out applied the stability
test's gain rule there too (loro.c: on v0_e1_1 the level's gain is the first velocity
estimate's). The data live outside the tree:
$KB_MR_DIR, or ../shared/datasets/mr-damper next to the source tree; skipped (77)
when absent."""
import csv
import glob
import json
import math
import os
import subprocess
import sys
import tempfile

B = os.environ.get("KB_BUILDDIR", ".")
S = os.environ.get("KB_SRCDIR", ".")
sys.path.insert(0, os.path.join(S, "tests"))
import kb_vocab  # noqa: E402
d = os.environ.get("KB_MR_DIR") or os.path.join(S, "..", "shared", "datasets", "mr-damper")
files = sorted(glob.glob(os.path.join(d, "v0_e*_1.csv")))
if len(files) < 4:
    print("MR damper data not found in %s: skipped" % d)
    sys.exit(77)
HELDOUT = ["v0_e2_1", "v0_e5_1", "v0_e8_1"]
KW, RHO = 50.24, 42745.0
HALF, ORDER = 4, 6


def solve(A, b):
    """Gaussian elimination with partial pivoting (small dense systems)."""
    n = len(b)
    M = [row[:] + [b[i]] for i, row in enumerate(A)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(M[r][c]))
        M[c], M[p] = M[p], M[c]
        for r in range(n):
            if r != c and M[c][c] != 0:
                f = M[r][c] / M[c][c]
                M[r] = [a - f * q for a, q in zip(M[r], M[c])]
    return [M[i][n] / M[i][i] for i in range(n)]


def sg_weights(deriv):
    """Savitzky-Golay weights at the window centre (value or first derivative per sample)."""
    ks = range(-HALF, HALF + 1)
    G = [[sum(k ** (i + j) for k in ks) for j in range(ORDER + 1)] for i in range(ORDER + 1)]
    e = [1.0 if i == deriv else 0.0 for i in range(ORDER + 1)]
    a = solve(G, e)
    return [sum(a[i] * k ** i for i in range(ORDER + 1)) for k in ks]


W0, W1 = sg_weights(0), sg_weights(1)


def load(path):
    t, x, f = [], [], []
    with open(path) as fh:
        for row in csv.DictReader(line for line in fh if not line.startswith("#")):
            t.append(float(row["time_s"]))
            x.append(float(row["position_m"]))
            f.append(float(row["force_N"]))
    dt = (t[-1] - t[0]) / (len(t) - 1)
    n = len(x)
    xs, v = x[:], [0.0] * n
    for i in range(HALF, n - HALF):
        win = x[i - HALF:i + HALF + 1]
        xs[i] = sum(w * q for w, q in zip(W0, win))
        v[i] = sum(w * q for w, q in zip(W1, win)) / dt
    # Dahl state from the start (w = 0), exact for a position linear between samples
    w, s = [0.0] * n, 0.0
    for i in range(1, n):
        dx = xs[i] - xs[i - 1]
        if dx != 0:
            sg = 1.0 if dx > 0 else -1.0
            s = sg + (s - sg) * math.exp(-RHO * abs(dx))
        w[i] = s
    # diagnose's selection: the in-motion span (2 % of the range), widened by the
    # velocity window, and the filter's edges
    lo, hi = min(xs), max(xs)
    thr, edge = 0.02 * (hi - lo), 2 * HALF + 1
    a = next(i for i in range(n) if abs(xs[i] - xs[0]) > thr)
    b = next(i for i in range(n - 1, -1, -1) if abs(xs[i] - xs[-1]) > thr)
    sel = [i for i in range(max(a - edge, edge), min(b + edge, n - 1) + 1) if i + edge < n]
    return {"x": xs, "v": v, "w": w, "f": f, "sel": sel}


def published_refit(runs, held):
    """F = Kx v + Kw w + k x + f0 fitted on the other runs; RMSE on the held-out one."""
    A = [[0.0] * 4 for _ in range(4)]
    b = [0.0] * 4
    for name, r in runs.items():
        if name == held:
            continue
        for i in r["sel"]:
            phi = (r["v"][i], r["w"][i], r["x"][i], 1.0)
            for j in range(4):
                b[j] += phi[j] * r["f"][i]
                for k in range(4):
                    A[j][k] += phi[j] * phi[k]
    th = solve(A, b)
    r = runs[held]
    ss = sum((r["f"][i] - (th[0] * r["v"][i] + th[1] * r["w"][i] + th[2] * r["x"][i] + th[3])) ** 2
             for i in r["sel"])
    return math.sqrt(ss / len(r["sel"])), th, len(r["sel"])


def yield_level(causes):
    y = 0.0
    for c in causes:
        p = c["parameters"]
        if c["effect"] == "hysteresis":
            y += p["Fh"]
        elif c["effect"] == "coulomb_friction":
            y += p["Fc"]
        elif c["effect"] == "asymmetric_friction":
            y += 0.5 * (p["Fc_plus"] + p["Fc_minus"])
    return y


tmp = tempfile.mkdtemp(dir=os.environ.get("TMPDIR"))
h5 = os.path.join(tmp, "mr0.h5")
r = subprocess.run([os.path.join(B, "kneebench-import"), "-q", "-o", h5] + files, capture_output=True, text=True)
if r.returncode:
    print("import failed:", r.stderr)
    sys.exit(1)
runs = {os.path.basename(p)[:-4]: load(p) for p in files}
fails, seen, first_json = [], [], {}
print("| held out | causes | parameters | yield [N] | c [N s/m] | RMSE base -> extended | published Dahl refit |")
print("|---|---|---|---|---|---|---|")
for held in HELDOUT:
    r = subprocess.run([os.path.join(B, "kneebench-diagnose"), "--json", "-q", "--model", "linear", "--validate",
                        held, h5], capture_output=True, text=True)
    if r.returncode:
        fails.append("%s: diagnose failed (%d): %s" % (held, r.returncode, r.stderr.strip()))
        continue
    rep = json.loads(r.stdout)
    first_json[held] = rep
    causes = rep["causes"]
    names = sorted(c["effect"] for c in causes)
    seen.append(names)
    for c in causes:
        if c["effect"] == "inertia" and c["parameters"]["m"] > 5:
            fails.append("%s: inertia %.3g kg named" % (held, c["parameters"]["m"]))
    cs = [ph["c"] for g in rep["extended_model"]["groups"] for ph in g["after"].values()]
    if not all(cv > 0 for cv in cs):
        fails.append("%s: damping c <= 0 after the extension (%s)" % (held, cs))
    y = yield_level(causes)
    if not abs(y - KW) <= 0.3 * KW:
        fails.append("%s: yield level %.1f N, want %.1f +- 30 %%" % (held, y, KW))
    ho = next(x for x in rep["runs"] if x["id"] == held)
    pub, th, npub = published_refit(runs, held)
    if ho["after"]["n"] != npub:
        fails.append("%s: %d held-out samples in diagnose, %d here: not the same selection" %
                     (held, ho["after"]["n"], npub))
    if not ho["after"]["RMSE"] <= pub:
        fails.append("%s: held-out RMSE %.2f N worse than the published model's %.2f N" %
                     (held, ho["after"]["RMSE"], pub))
    par = "; ".join("%s %s" % (c["effect"], ", ".join("%s=%.4g" % kv for kv in c["parameters"].items()))
                    for c in causes)
    print("| %s | %s | %s | %.1f | %s | %.2f -> %.2f N | %.2f N (Kx %.0f, Kw %.1f) |" %
          (held, ",".join(c["effect"] for c in causes), par, y, ",".join("%.0f" % cv for cv in cs),
           ho["before"]["RMSE"], ho["after"]["RMSE"], pub, th[0], th[1]))
# leave-one-run-out over K folds: the named set must not depend on K (nor so on which
# tests the folds hold out); what is not named is undecided with a why
WANT = ["hysteresis"]
undecided = set()
for K in (3, 4, 10):
    r = subprocess.run([os.path.join(B, "kneebench-diagnose"), "--json", "-q", "--model", "linear", "--folds",
                        str(K), h5], capture_output=True, text=True)
    if r.returncode:
        fails.append("--folds %d: diagnose failed (%d): %s" % (K, r.returncode, r.stderr.strip()))
        continue
    rep = json.loads(r.stdout)
    names = sorted(c["effect"] for c in rep["causes"])
    und = {u["effect"]: u for u in rep.get("undecided", [])}
    undecided |= set(und)
    print("--folds %d: named %s, undecided %s, votes %s" % (K, names, sorted(und), rep.get("fold_votes")))
    if len(rep.get("folds", [])) != K or len(set(f["heldout"] for f in rep["folds"])) != K:
        fails.append("--folds %d: want %d folds with %d different held-out runs: %s" % (K, K, K, rep.get("folds")))
    if names != WANT:
        fails.append("--folds %d: named %s, want %s" % (K, names, WANT))
    for e, votes in rep.get("fold_votes", {}).items():
        if e not in names and not (e in und and und[e]["why"] and "rivals" in und[e]):
            fails.append("--folds %d: %s selected in %d folds, neither named nor undecided with a why" % (K, e, votes))
# every test held out in turn (a single split each): exactly the folds' set named, what
# else the split selected undecided with a why and rivals (its gain does not show on
# every test left out in turn, the model fixed; or a rival in its place predicts as
# well); a row per split whose undecided cause must have a given rival
RIVAL = {"v0_e9_1": ("coulomb_friction", "stribeck_friction")}
singles = {}
VOCAB = kb_vocab.vocabulary(B)
LESS = [e for e in VOCAB if e != "stribeck_friction"]
for held in sorted(runs, key=lambda n: int(n.split("_")[1][1:])):
    if held not in first_json:  # (those of the table above: diagnosed once)
        r = subprocess.run([os.path.join(B, "kneebench-diagnose"), "--json", "-q", "--model", "linear",
                            "--validate", held, h5], capture_output=True, text=True)
        if r.returncode:
            fails.append("%s: diagnose failed (%d): %s" % (held, r.returncode, r.stderr.strip()))
            continue
        first_json[held] = json.loads(r.stdout)
    rp = first_json[held]
    names = sorted(c["effect"] for c in rp["causes"])
    und = rp.get("undecided", [])
    singles[held] = names
    print("--validate %s: named %s, undecided %s" % (held, names, sorted(u["effect"] for u in und)))
    if not set(WANT) <= set(names):
        fails.append("%s held out: named %s, want %s among them" % (held, names, WANT))
    for e in set(names) - set(WANT):
        if e not in undecided:
            fails.append("%s held out: %s named, but the folds do not call it undecided" % (held, e))
    if any(not u["why"] or "rivals" not in u for u in und):
        fails.append("%s held out: an undecided cause without a why or rivals: %s" % (held, und))
    if "stribeck_friction" in VOCAB:  # (the build has it: the split again without it)
        r = subprocess.run([os.path.join(B, "kneebench-diagnose"), "--json", "-q", "--model", "linear",
                            "--validate", held, "--effects", ",".join(LESS), h5], capture_output=True, text=True)
        rl = json.loads(r.stdout) if not r.returncode else {"causes": [], "undecided": []}
        n2 = sorted(c["effect"] for c in rl["causes"])
        u1 = sorted(u["effect"] for u in und if u["effect"] != "stribeck_friction")
        u2 = sorted(u["effect"] for u in rl.get("undecided", []))
        if r.returncode or n2 != names or u2 != u1:
            fails.append("%s held out, without stribeck_friction: named %s, undecided %s; with it %s, %s (exit %d)" %
                         (held, n2, u2, names, u1, r.returncode))
    if held in RIVAL:
        e, riv = RIVAL[held]
        u = next((x for x in und if x["effect"] == e), None)
        if u is None or riv not in u.get("rivals", []):
            fails.append("%s held out: %s not undecided with %s among its rivals (%s)" % (held, e, riv, u))
        # the experiment it names reads this record's speeds: sine tests at many speeds,
        # so more of them would not do; speeds beyond them would
        elif "beyond this record's speeds" not in u["why"]:
            fails.append("%s held out: the experiment named ignores the record's speeds: %s" % (held, u["why"]))
same = sum(n == WANT for n in singles.values())
print("single splits naming exactly %s: %d of %d" % (WANT, same, len(singles)))
if same < len(singles):
    fails.append("single splits: %d of %d name exactly %s" % (same, len(singles), WANT))
for f in fails:
    print("FAIL:", f)
sys.exit(1 if fails else 0)
