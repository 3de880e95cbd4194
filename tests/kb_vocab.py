"""The default vocabulary of kneebench-diagnose (SPEC §7; kneebench-diagnose(1) EFFECTS),
as far as this build has it, for the tests that diagnose with an effect removed
(diagnose_vocabulary.py, diagnose_mr.py)."""
import os
import subprocess

SPEC7 = ["coulomb_friction", "asymmetric_friction", "quadratic_damping", "latch_delay", "force_lag", "inertia",
         "viscosity_drift", "offset_drift", "mains_hum", "stiffness_nonlinear", "hysteresis", "stribeck_friction"]


def known(builddir, effect):
    """The build knows the effect: --effects takes it (exit 3, no such file) or not (2)."""
    r = subprocess.run([os.path.join(builddir, "kneebench-diagnose"), "-q", "--effects", effect, "/nonexistent.h5"],
                       capture_output=True, text=True)
    return r.returncode != 2


def vocabulary(builddir):
    return [e for e in SPEC7 if known(builddir, e)]
