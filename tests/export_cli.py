#!/usr/bin/env python3
"""kneebench export from the command line (kneebench-export(1)).

Bad input gets a clear message and the kneebench(1) exit code: no /models (3), a dial
setting not saved (3), a malformed dial (2), the extended model of a file without /diagnoses (3), a stateful model
to opensim (2), an unknown target (2), a missing file (3), --refit without --smooth (2).

The sidecar: valid JSON with the model's coefficients as saved in /models (read here
with h5py), the geometry of the file, the angle map given, and a run-data sha256 that
this test recomputes from the file by the recipe the sidecar states. --smooth is
recorded in the sidecar and the header, with a report row per run.
"""
import hashlib, json, os, subprocess, sys, tempfile

import h5py
import numpy as np


def run(*cmd):
    return subprocess.run(cmd, capture_output=True, text=True)


def main():
    t = tempfile.mkdtemp(prefix="kb-export-cli.")
    raw, h5 = os.path.join(t, "raw.h5"), os.path.join(t, "c.h5")
    assert run("./kneebench-profile", "--out", os.path.join(t, "p")).returncode == 0
    assert run("./kneebench-frame", "--generate", raw, "--plan", os.path.join(t, "p", "profiles.h5")).returncode == 0
    assert run("cp", raw, h5).returncode == 0
    assert run("./kneebench-identify", "-q", "--save", h5).returncode == 0
    out = os.path.join(t, "o")
    ex = ["./kneebench-export"]
    # legend: what is wrong, arguments, exit code, words the message must hold
    cases = [
        ("no /models", [raw, "--model", "4phase", "--target", "c", "--out", out], 3, ["/models", "identify --save"]),
        ("no such saved model", [h5, "--model", "4phase", "--dial", "F090E090", "--group", "none", "--target", "c", "--out", out], 3,
         ["/models/none", "not in the file"]),
        ("malformed dial", [h5, "--model", "4phase", "--dial", "F045E090", "--target", "c", "--out", out], 2, ["F045E090", "000, 090 or 180"]),
        ("several dials, none named", [h5, "--model", "4phase", "--target", "c", "--out", out], 2, ["several dial settings"]),
        ("extended without a diagnosis", [h5, "--model", "extended", "--target", "c", "--out", out], 3,
         ["no /diagnoses", "diagnose --save"]),
        ("stateful to opensim", [h5, "--model", "2phase", "--dial", "F000E000", "--target", "opensim", "--out", out], 2,
         ["stateful", "latch", "--latch"]),
        ("unknown target", [h5, "--model", "4phase", "--dial", "F000E000", "--target", "simulink", "--out", out], 2, ["simulink"]),
        ("missing file", [os.path.join(t, "nope.h5"), "--model", "4phase", "--target", "c", "--out", out], 3, ["nope.h5"]),
        ("refit without smooth", [h5, "--model", "4phase", "--dial", "F000E000", "--refit", "--target", "c", "--out", out], 2,
         ["--smooth"]),
        ("bad angle sign", [h5, "--model", "4phase", "--dial", "F000E000", "--angle-sign", "2", "--target", "c", "--out", out], 2,
         ["sign"]),
    ]
    fails = 0
    for what, args, code, words in cases:
        r = run(*ex, *args)
        msg = r.stderr.strip().splitlines()[0] if r.stderr.strip() else ""
        ok = r.returncode == code and all(w in r.stderr for w in words) and not os.path.exists(os.path.join(out, "knee.c"))
        fails += not ok
        print(f"{'ok  ' if ok else 'FAIL'} {what}: exit {r.returncode} (want {code}): {msg[:150]}")

    d = os.path.join(t, "side")
    r = run(*ex, h5, "--model", "4phase", "--dial", "F090E090", "--angle-sign", "-1", "--angle-offset", "4",
            "--smooth", "2", "--target", "c", "--out", d)
    if r.returncode:
        print("FAIL export:", r.stderr)
        return 1
    J = json.load(open(os.path.join(d, "knee.json")))
    with h5py.File(h5, "r") as f:
        coef = f["/models/4phase/F090E090/coefficients"][()]
        ac, ab = f["/geometry"].attrs["ac_m"], f["/geometry"].attrs["ab_m"]
        h = hashlib.sha256()
        runs = [n for n in f["/runs"] if f["/runs"][n].attrs["dial_flexion"] == 90 and f["/runs"][n].attrs["dial_extension"] == 90]
        # the file's order (kneebench lists runs in creation order when the file tracks it)
        order = J["source"]["runs"].split(",")
        for n in order:
            g = f["/runs"][n]
            h.update(n.encode() + b"\0")
            h.update(np.uint64(g["time"].shape[0]).tobytes())
            for ds, t in (("time", "<f8"), ("position_cmd", "<f8"), ("position", "<f8"), ("force", "<f8"),
                          ("cycle", "<i4"), ("flags", "<u2")):
                h.update(np.asarray(g[ds][()]).astype(t).tobytes())
    checks = [
        ("sha256 of the run data", J["source"]["run_data_sha256"] == h.hexdigest()),
        ("the runs of the setting", sorted(order) == sorted(runs) and len(runs) == 3),
        ("the saved model's provenance, its data unchanged",
         J.get("model_provenance", {}).get("data_still_matches") is True
         and "--save" in J["model_provenance"]["command_line"] and J["model_provenance"]["created"]),
        ("coefficients as saved", all(J["coefficients"][ph][k] == coef[p][j] for p, ph in enumerate(J["phases"])
                                      for j, k in enumerate(("c_Ns_per_m", "k_N_per_m", "f_N")))),
        ("geometry", J["geometry"]["ac_m"] == ac and J["geometry"]["ab_m"] == ab),
        ("angle map", J["angle_map"]["sign"] == -1 and abs(J["angle_map"]["offset_deg"] - 4) < 1e-12),
        ("smoothing recorded", J["smoothing"]["factor"] == 2 and J["switch"]["v0_m_per_s"] == 2 * J["switch_as_fitted"]["v0_m_per_s"]
         and len(J["smoothing"]["moment_change_on_campaign_data"]) == 3
         and all(r["rms_dM_Nm"] > 0 for r in J["smoothing"]["moment_change_on_campaign_data"])),
        ("smoothing in the header", "widened 2 x" in open(os.path.join(d, "knee.h")).read()),
        ("valid range", J["valid_range"]["knee_flexion_deg"][1] > 50 and J["valid_range"]["knee_flexion_deg"][0] < 1),
        ("toolkit version", J["toolkit"].startswith("kneebench ")),
        ("stdout reports the change", "RMS dM" in r.stdout and "F090E090_slow" in r.stdout),
    ]
    for what, ok in checks:
        fails += not ok
        print(f"{'ok  ' if ok else 'FAIL'} sidecar: {what}")
    print("smoothing x2 on the campaign's data:", ", ".join(
        f"{w['run']} RMS dM {w['rms_dM_Nm']:.3f} N*m of RMS M {w['rms_M_Nm']:.3f}" for w in J["smoothing"]["moment_change_on_campaign_data"]))
    subprocess.run(["rm", "-rf", t])
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
