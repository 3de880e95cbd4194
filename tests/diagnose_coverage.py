#!/usr/bin/env python3
"""Inertia with a force lag (issue 12, item 5): two effects that both lead the force
trade against each other. On seeded emulator campaigns (kneebench-frame --generate,
the world written where diagnose never looks) with a hidden inertia m and a hidden
force lag tau, drawn per seed, diagnose must name both, the mean relative error of m
over the seeds must be within 3 % (no bias), and the stated 95 % interval
(m +- 1.96 se) must cover the true m in at least 80 % of the seeds (about 95 %
expected; 80 % is the lower end of what 20 seeds of a 95 % interval give, p ~ 0.02).
Seeds: KB_COVERAGE_SEEDS (default 20), master seed KB_COVERAGE_SEED; dial settings
per campaign KB_COVERAGE_DIALS (default 2); the bias tolerance KB_COVERAGE_BIAS_TOL
(default 0.03) and the least share covered KB_COVERAGE_MIN_COVER (default 0.8). Slow
(a campaign per seed): 20 seeds run by `make bench`; a short version
(tests/diagnose_coverage_quick.sh) by `make check`."""
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile

B = os.environ.get("KB_BUILDDIR", ".")
DIALS = ["F%03dE%03d" % (f, e) for f in (0, 90, 180) for e in (0, 90, 180)]


def run(cmd):
    return subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def main():
    top = tempfile.mkdtemp(prefix="kb-coverage-", dir=os.environ.get("TMPDIR"))
    prof = os.path.join(top, "prof")
    if run([os.path.join(B, "kneebench-profile"), "--out", prof]).returncode:
        print("profile failed")
        return 1
    rng = random.Random(int(os.environ.get("KB_COVERAGE_SEED", "20261216")))
    nseeds = int(os.environ.get("KB_COVERAGE_SEEDS", "20"))
    ndials = int(os.environ.get("KB_COVERAGE_DIALS", "2"))
    bias_tol = float(os.environ.get("KB_COVERAGE_BIAS_TOL", "0.03"))
    min_cover = float(os.environ.get("KB_COVERAGE_MIN_COVER", "0.8"))
    rel, cover, tau_rel, fails = [], 0, [], []
    print("| seed | m | tau [ms] | m found | se | covered | tau found [ms] | causes |")
    print("|---|---|---|---|---|---|---|---|")
    for k in range(nseeds):
        seed, m, tau = rng.randrange(1, 10**6), rng.uniform(5, 20), rng.uniform(0.002, 0.008)
        secret, work = tempfile.mkdtemp(dir=top), tempfile.mkdtemp(dir=top)
        plan, world = os.path.join(secret, "plan.h5"), os.path.join(secret, "w.world")
        with open(world, "w") as f:
            f.write("seed = %d;\nnoise = { position = 1.0e-6; force = %.2f; };\n"
                    "effects = { inertia = { m = %.6g; }; force_lag = { tau = %.6g; }; };\n"
                    % (seed, rng.uniform(2, 6), m, tau))
        camp = os.path.join(work, "c.h5")
        if (run([os.path.join(B, "tests/kb-plan-subset"), os.path.join(prof, "profiles.h5"), plan] +
                rng.sample(DIALS, ndials)).returncode or
                run([os.path.join(B, "kneebench-frame"), "--generate", camp, "--plan", plan, "--world",
                     world]).returncode):
            fails.append("seed %d: campaign not made" % seed)
            continue
        shutil.rmtree(secret)
        r = run([os.path.join(B, "kneebench-diagnose"), "--json", "-q", camp])
        shutil.rmtree(work)
        if r.returncode:
            fails.append("seed %d: diagnose exit %d" % (seed, r.returncode))
            continue
        rep = json.loads(r.stdout)
        by = {c["effect"]: c for c in rep["causes"]}
        if sorted(by) != ["force_lag", "inertia"]:
            fails.append("seed %d: causes %s" % (seed, sorted(by)))
        if "inertia" not in by:
            continue
        mf, se = by["inertia"]["parameters"]["m"], by["inertia"]["uncertainty"]["m"]
        tf = by.get("force_lag", {}).get("parameters", {}).get("tau", float("nan"))
        ok = abs(mf - m) <= 1.96 * se
        rel.append((mf - m) / m)
        tau_rel.append((tf - tau) / tau)
        cover += ok
        print("| %d | %.3f | %.2f | %.3f | %.3f | %s | %.2f | %s |" % (seed, m, 1e3 * tau, mf, se, "yes" if ok else "no",
                                                                   1e3 * tf, ",".join(by)))
    shutil.rmtree(top, ignore_errors=True)
    if rel:
        bias = sum(rel) / len(rel)
        print("m: mean relative error %+.2f %%, 95 %% interval covers the truth in %d of %d seeds; "
              "tau: mean relative error %+.2f %%" % (100 * bias, cover, len(rel), 100 * sum(tau_rel) / len(tau_rel)))
        sd = (sum((r - bias) ** 2 for r in rel) / max(1, len(rel) - 1)) ** 0.5
        print("m: spread of the relative error over the seeds (sd) %.2f %%" % (100 * sd))
        if abs(bias) > bias_tol:
            fails.append("m biased by %+.1f %%" % (100 * bias))
        if cover < min_cover * len(rel):
            fails.append("coverage %d of %d" % (cover, len(rel)))
    for f in fails:
        print("FAIL:", f)
    return 1 if fails or not rel else 0


if __name__ == "__main__":
    sys.exit(main())
