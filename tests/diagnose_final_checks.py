#!/usr/bin/env python3
"""The final model's checks and the paired rival test, from the data's side (issue 21,
item 2; kneebench-diagnose(1), ANSWERS and CHECKS; src/diagnose/select.c, checks.c).

Seeded synthetic stroke records: a piston pushed and pulled over a 30 mm stroke at the
speeds of the row (cycled, raised-cosine ramps, a dwell at each end unless the row says
none), ten strokes each way per run, two runs (a: fit, b: held out), imported from CSV
with their starts and diagnosed with the linear model (--json, --validate b). The force
is the row's law,
    F = c v + k x + f + Fc(dir) tanh(v / vc) + m a + Fh w + noise,
    dw/dt = rho (v - |v| w)  (SPEC 7, Dahl), Fc(dir) = Fcp pushing, Fcn pulling,
with lag_share of the pre-sliding Fh w read instead as a first-order lag in time of the
whole force (see write_run). What the law holds reaches diagnose only through the force.
Legend of a row: name, speeds [mm/s] each direction, the law, the vocabulary (--effects),
what the answer must be:
  physical C  a cause named (the final model is an extension) and base coefficient C
              (c or k) breaking its sign rule in the final model: its JSON checks say
              physical false with a why, in every phase where it breaks it;
  physical E.P  cause E named first with parameter P within its sign rule, and a cause
              named after it that takes part of its force (a Dahl level beside an
              asymmetric friction whose pull level is below zero in the world), so that P
              breaks the rule in the final model: causes[E].checks.P physical false, why;
  rival       two explanations the record cannot tell apart (a seal's pre-sliding at one
              speed: rising in travel, hysteresis, or in time, force_lag, are the same
              law there): the cause undecided, its rivals naming the other, its why
              saying the record does not tell them apart, neither named;
  named E     the same seal at four speeds, where the lag is clearly worse: E named,
              nothing undecided.
And in every row whose law has no spring (k = 0), no phase's k is called a negative
spring (significantly below zero): the record holds none (see write_run).
"""
import json
import math
import os
import random
import subprocess
import sys
import tempfile

B = os.environ.get("KB_BUILDDIR", ".")
SEED = 20261223
RATE, STROKE, DWELL, RAMP = 100.0, 0.03, 0.3, 0.1
ROWS = [
    # name, speeds [mm/s], law, --effects, expect
    ("a force falling with speed, an inertia named", (5, 10, 20, 40),
     dict(c=-30, m=8.0), "inertia", "physical c"),
    ("a negative spring, an inertia named", (5, 10, 20, 40),
     dict(c=300, k=-800, m=8.0), "inertia", "physical k"),
    ("asymmetric friction, a Dahl level named after it", (10, 20),
     dict(c=300, Fcp=6, Fcn=-0.6, Fh=2, rho=300, noise=0.5), "coulomb_friction,asymmetric_friction,hysteresis",
     "physical asymmetric_friction.Fc_minus"),
    ("one speed: pre-sliding in travel or in time", (10,),
     dict(c=100, Fh=5, rho=2500, lag_share=0.5, noise=1.0, dwell=0, ramp=0.01), "hysteresis,force_lag", "rival"),
    ("four speeds: the pre-sliding told apart", (5, 10, 20, 40),
     dict(c=100, Fh=5, rho=2500, noise=1.0, dwell=0, ramp=0.01), "hysteresis,force_lag", "named hysteresis"),
]


def profile(speeds, ramp, dwell, strokes):
    """(v, a) of one run: push and pull strokes, the speed cycled over the list."""
    v, a = [], []
    for s in range(strokes):
        sp = speeds[(s // 2) % len(speeds)] * 1e-3 * (1 if s % 2 == 0 else -1)
        nr = max(1, int(ramp * RATE))
        nf = int(round((STROKE / abs(sp) - nr / RATE) * RATE))  # ramps at half speed: same stroke
        for i in range(2 * nr + nf):
            if i < nr:
                u = 0.5 - 0.5 * math.cos(math.pi * i / nr)
                du = 0.5 * math.pi / (nr / RATE) * math.sin(math.pi * i / nr)
            elif i >= nr + nf:
                j = 2 * nr + nf - 1 - i
                u = 0.5 - 0.5 * math.cos(math.pi * j / nr)
                du = -0.5 * math.pi / (nr / RATE) * math.sin(math.pi * j / nr)
            else:
                u, du = 1.0, 0.0
            v.append(sp * u)
            a.append(sp * du)
        for _ in range(int(dwell * RATE)):
            v.append(0.0)
            a.append(0.0)
    return v, a


def force(law, v, x, a, w, rng):
    """The law's force at (v, x, a), the pre-sliding state w."""
    vc = 5e-4
    th = math.tanh(v / vc)
    fc = law.get("Fc", 0.0) if v >= 0 else law.get("Fcn", law.get("Fc", 0.0))
    if v > 0 and "Fcp" in law:
        fc = law["Fcp"]
    F = law.get("c", 0) * v + law.get("k", 0) * x + law.get("f", 1.0) + fc * th + law.get("m", 0) * a
    F += law.get("Fh", 0) * w
    if law.get("Fs"):
        F += law["Fs"] * math.exp(-((v / law["vs"]) ** 2)) * th
    return F + rng.gauss(0, law.get("noise", 0.3))


def write_run(path, law, speeds, rng, strokes=20):
    """One run of the row into a CSV; its length [s]. The pre-sliding of a seal rises
    after each reversal; law["lag_share"] of it is read as the force's lag in time
    (tau = 1 / (rho V) at the one speed V: the force_lag form, the whole damper force
    c V + Fh lagged), the rest as Dahl's w in travel (the hysteresis form): at one
    speed the two are the same but for the reversals' ramps.
    The velocity is constant over each sample period; the position written, and the one
    in the law, is the period's midpoint, where that velocity is the position's
    derivative (a centred estimate of it, as diagnose makes, is then the force's own).
    Written at the period's start instead, the force led the position by half a sample:
    an apparent inertia c dt / 2 (1.5 kg at c = 300, 100 Hz) and friction and Dahl
    levels switching half a sample early, which the base absorbed as k = -5.4 +- 0.8
    N/m ('a negative spring') in the asymmetric friction row (acceleration falls with
    position over a ramped stroke: -1.7 N/m per kg of it here); at the midpoint -1.1 +-
    0.7, and k of every other row within its uncertainty of the law's."""
    v, a = profile(speeds, law.get("ramp", RAMP), law.get("dwell", DWELL), strokes)
    x, w, y, rho, share = 0.0, 0.0, 0.0, law.get("rho", 0.0), law.get("lag_share", 0.0)
    V = speeds[0] * 1e-3
    tau = 1 / (rho * V) if rho else 1.0
    cl = law.get("c", 0) + law.get("Fh", 0) / V
    with open(path, "w") as fh:
        fh.write("time_s,position_m,force_N\n")
        for i in range(len(v) + int(RATE)):
            vi, ai = (v[i], a[i]) if i < len(v) else (0.0, 0.0)
            xm = x + 0.5 * vi / RATE  # the period's midpoint
            F = (1 - share) * force(law, vi, xm, ai, w, rng) + share * y
            xr = xm + law.get("x_off", 0.0)  # the stroke's start (x_off: outside the hyperextension zone)
            fh.write("%.3f,%.7f,%.4f\n" % (i / RATE, round(xr / 1e-6) * 1e-6, F))
            for _ in range(10):  # dw/dt = rho (v - |v| w), SPEC 7, and the lag, at 1 kHz
                w += rho * (vi - abs(vi) * w) / (10 * RATE)
                y += (cl * vi + law.get("f", 1.0) - y) / tau / (10 * RATE)
            x += vi / RATE
    return (len(v) + RATE) / RATE


def diagnose(tmp, name, speeds, law, effects, extra=()):
    rng = random.Random(SEED)
    args, t = [], 0.0
    for run in ("a", "b"):
        p = os.path.join(tmp, "%s_%s.csv" % (name, run))
        dur = write_run(p, law, speeds, rng, law.get("held_strokes", 20) if run == "b" else 20)
        args += ["--started", "2026-12-22T08:%02d:%02dZ" % (int(t) // 60, int(t) % 60), "--run", run, p]
        t += dur + 10
    h5 = os.path.join(tmp, name + ".h5")
    r = subprocess.run([os.path.join(B, "kneebench-import"), "-q", "-o", h5] + args, capture_output=True, text=True)
    if r.returncode:
        raise SystemExit("import failed: " + r.stderr)
    r = subprocess.run([os.path.join(B, "kneebench-diagnose"), "--json", "-q", "--model", "linear", "--validate", "b",
                        "--effects", effects] + list(extra) + [h5], capture_output=True, text=True)
    return h5, r


def check_row(name, expect, rep, fails):
    named = [c["effect"] for c in rep["causes"]]
    und = rep.get("undecided", [])
    after = rep["extended_model"]["groups"][0]["after"]
    kind, _, what = expect.partition(" ")
    if kind == "physical" and "." in what:  # a cause's parameter
        eff, par = what.split(".")
        cause = [c for c in rep["causes"] + rep.get("model_causes", []) if c["effect"] == eff]
        ck = cause[0].get("checks", {}).get(par, {}) if cause else {}
        val = cause[0]["parameters"].get(par) if cause else None
        if not (val is not None and val < 0):
            fails.append("%s: the case did not arise (%s = %s)" % (name, what, val))
        if ck.get("physical") is not False or not ck.get("why"):
            fails.append("%s: %s = %s without physical false and a why: %s" % (name, what, val, ck))
        if len(named) < 2 or named[0] != eff:
            fails.append("%s: want %s named first and a cause after it, got %s" % (name, eff, named))
    elif kind == "physical":
        bad = [(ph, ck) for ph, o in after.items() if isinstance(o, dict) and "checks" in o
               for coef, ck in o["checks"].items() if coef == what and ck.get("physical") is False]
        if not bad or not all(ck.get("why") for _, ck in bad):
            fails.append("%s: no %s with physical false and a why: %s" % (name, what, after))
        vals = [o.get(what) for o in after.values() if isinstance(o, dict)]
        if not any(v is not None and v <= 0 for v in vals):
            fails.append("%s: the case did not arise (%s = %s)" % (name, what, vals))
        if not named:
            fails.append("%s: no cause named: not a final model after an extension" % name)
    elif kind == "rival":
        pair = {"hysteresis", "force_lag"}
        hit = [u for u in und if {u["effect"]} | set(u.get("rivals", [])) >= pair]
        if not hit or "does not tell them apart" not in hit[0]["why"]:
            fails.append("%s: no undecided pair %s (undecided %s)" % (name, sorted(pair), und))
        if pair & set(named):
            fails.append("%s: %s named" % (name, sorted(pair & set(named))))
    elif kind == "named":
        if what not in named or und:
            fails.append("%s: want %s named and nothing undecided, got %s, undecided %s" % (name, what, named, und))


def main():
    tmp = tempfile.mkdtemp(dir=os.environ.get("TMPDIR"))
    fails = []
    print("| row | named | undecided | c after | why of c |")
    print("|---|---|---|---|---|")
    for i, (name, speeds, law, effects, expect) in enumerate(ROWS):
        tag = "row%d" % i
        h5, r = diagnose(tmp, tag, speeds, law, effects)
        if r.returncode:
            fails.append("%s: diagnose failed (%d): %s" % (name, r.returncode, r.stderr.strip()))
            continue
        rep = json.loads(r.stdout)
        after = rep["extended_model"]["groups"][0]["after"]
        ph = [p for p in after if isinstance(after[p], dict) and "c" in after[p]]
        c = after[ph[0]]["c"] if ph else None
        why = after[ph[0]].get("checks", {}).get("c", {}).get("why") if ph else None
        print("| %s | %s | %s | %s | %s |" % (name, [x["effect"] for x in rep["causes"]],
                                              [(u["effect"], u.get("rivals")) for u in rep.get("undecided", [])], c, why))
        check_row(name, expect, rep, fails)
        spring = [o["checks"]["k"].get("why", "") for o in after.values()
                  if isinstance(o, dict) and "k" in o.get("checks", {})]
        if not law.get("k") and any("negative spring" in w for w in spring):
            fails.append("%s: no spring in the law, yet %s" % (name, [w for w in spring if "negative spring" in w]))
    for f in fails:
        print("FAIL:", f)
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
