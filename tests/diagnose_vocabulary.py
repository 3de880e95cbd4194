#!/usr/bin/env python3
"""Decisions that do not depend on the size of the vocabulary (issue 21, item 5;
kneebench-diagnose(1), ANSWERS): an effect the data do not contain must not change
what is named or left undecided. Each real record is diagnosed with the default
vocabulary and with it less one effect; the named and the undecided sets must be the
same, the removed effect aside (a candidate the data leave undecided may be the one
removed: what else is undecided must not change). Legend of a row: data set, the split, the effect removed. stribeck_friction is
removed where the build has it (the effect most like the friction these records do
have); mains_hum (none of these records has mains pickup) always. Data outside the
tree ($KB_MR_DIR, $KB_EMPS_DIR, $KB_PN_DIR or ../shared/datasets/ next to the source
tree); a data set that is absent is skipped, all absent: 77."""
import glob
import json
import os
import subprocess
import sys
import tempfile

B = os.environ.get("KB_BUILDDIR", ".")
S = os.environ.get("KB_SRCDIR", ".")
sys.path.insert(0, os.path.join(S, "tests"))
import kb_vocab  # noqa: E402

DS = os.path.join(S, "..", "shared", "datasets")
SETS = {
    "mr": (os.environ.get("KB_MR_DIR") or os.path.join(DS, "mr-damper"), "v0_e*_1.csv", [], ["--folds", "4"]),
    "emps": (os.environ.get("KB_EMPS_DIR") or os.path.join(DS, "emps"), "emps_*.csv", [],
             ["--validate", "emps_pulses"]),
    "pneumatic": (os.environ.get("KB_PN_DIR") or os.path.join(DS, "pneumatic"), "O-ring_5bar_?.csv",
                  ["--meta", "moving_mass_kg=0.3", "--meta", "stroke_m=0.04"], ["--validate", "O-ring_5bar_b"]),
}


def diagnose(h5, split, effects=None):
    args = [os.path.join(B, "kneebench-diagnose"), "--json", "-q", "--model", "linear"] + split
    if effects is not None:
        args += ["--effects", ",".join(effects)]
    r = subprocess.run(args + [h5], capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError("diagnose %s failed (%d): %s" % (" ".join(args[4:]), r.returncode, r.stderr.strip()))
    rep = json.loads(r.stdout)
    return sorted(c["effect"] for c in rep["causes"]), sorted(u["effect"] for u in rep.get("undecided", []))


tmp = tempfile.mkdtemp(dir=os.environ.get("TMPDIR"))
vocab = kb_vocab.vocabulary(B)
remove = [e for e in ("stribeck_friction", "mains_hum") if e in vocab]
fails, ran = [], 0
print("| data | split | removed | named, undecided (default) | without it |")
print("|---|---|---|---|---|")
for name, (d, pat, meta, split) in SETS.items():
    files = sorted(glob.glob(os.path.join(d, pat)))
    if len(files) < 2:
        print("%s: data not found in %s: skipped" % (name, d))
        continue
    h5 = os.path.join(tmp, name + ".h5")
    r = subprocess.run([os.path.join(B, "kneebench-import"), "-q", "-o", h5] + meta + files, capture_output=True,
                       text=True)
    if r.returncode:
        fails.append("%s: import failed: %s" % (name, r.stderr.strip()))
        continue
    ran += 1
    try:
        full = diagnose(h5, split)
        if diagnose(h5, split, vocab) != full:  # the list is the default: else the rows say nothing
            fails.append("%s: --effects %s is not the default vocabulary" % (name, ",".join(vocab)))
        for e in remove:
            named, und = diagnose(h5, split, [t for t in vocab if t != e])
            print("| %s | %s | %s | %s | %s |" % (name, " ".join(split), e, full, (named, und)))
            if named != full[0] or und != [u for u in full[1] if u != e]:
                fails.append("%s: without %s named %s, undecided %s; with it %s, %s" % (name, e, named, und,
                                                                                     full[0], full[1]))
    except RuntimeError as err:
        fails.append("%s: %s" % (name, err))
for f in fails:
    print("FAIL:", f)
sys.exit(1 if fails else 0 if ran else 77)
