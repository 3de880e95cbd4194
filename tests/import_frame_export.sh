#!/bin/sh
# kneebench-import reads what frame software writes, in three layouts taken from public
# code that parses such exports:
#  - MTS TestSuite CSV (a Python parse_mts_csv for TestSuite exports documents it):
#    four quoted metadata lines (File Path, Test, Test Run, Date), two blank lines,
#    quoted header cells with a trailing blank ("Running Time ","Axial Displacement ",
#    "Axial Force "), a units row ("sec","mm","kN"), quoted numbers;
#  - MTS 793 / Station Manager MPT specimen.dat (parser tests of MPT exports show it):
#    "MTS793|MPT|ENU|1|2|.|/|:|1|0|0|A", a blank line, a tab-separated
#    "Data Acquisition ... Time: 10.0 Sec <date>" line, names row, units row, data, and
#    the same title + header again above every further block of data;
#  - one header row with the units in the names: "Time (s)", "Axial Displacement (mm)",
#    "Axial Force (kN)".
# Values must be stored in SI equal to a direct conversion of the text (bit for bit:
# one multiplication by the same factor), the export's lines before the header kept as
# the run's test metadata, --meta kept as the file's metadata; an unknown unit, a unit
# of the wrong kind, and a channel without unit are refused (exit 3) naming the column.
set -eu
. "${KB_SRCDIR:-..}/tests/seed_lib.sh"
. "${KB_SRCDIR:-..}/tests/import_lib.sh"
fail=0

$PY - "$T" "$SEED" <<'PY'
import sys, random, math
d, seed = sys.argv[1], int(sys.argv[2])
rnd = random.Random(seed)
n = 400
amp, famp, w = rnd.uniform(3, 8), rnd.uniform(0.2, 1.5), rnd.uniform(3, 9)
rows = [(i * 0.0025, amp * math.sin(w * i * 0.0025) + rnd.gauss(0, 0.01),
         famp * math.cos(w * i * 0.0025) + rnd.gauss(0, 0.005)) for i in range(n)]
with open(f"{d}/testsuite.csv", "w", newline="") as f:
    f.write('"File Path: C:\\MTS TestSuite\\Exports\\sns_F090E000.csv"\r\n"Test: SNS cylinder"\r\n'
            '"Test Run: F090E000 normal"\r\n"Date: 12/16/2026 9:14:02 AM"\r\n\r\n\r\n')
    f.write('"Running Time ","Axial Displacement ","Axial Force "\r\n"sec","mm","kN"\r\n')
    for r in rows:
        f.write('"%.4f","%.6f","%.6f"\r\n' % r)
with open(f"{d}/mpt.dat", "w") as f:
    f.write("MTS793|MPT|ENU|1|2|.|/|:|1|0|0|A\n\nData Acquisition\t\t\t\t\t\tTime:\t1.0\tSec\t3/29/2016 1:54:32 PM\n")
    f.write("Running Time\tAxial Displacement\tAxial Force\nSec\tin\tlbf\n")
    for i, r in enumerate(rows):
        if i == n // 2:
            f.write("\nData Acquisition\t\t\t\t\t\tTime:\t2.0\tSec\t3/29/2016 1:54:33 PM\n"
                    "Running Time\tAxial Displacement\tAxial Force\nSec\tin\tlbf\n")
        f.write("%.4f\t%.6f\t%.6f\n" % (r[0], r[1] / 25.4, r[2] * 224.8))
with open(f"{d}/parens.txt", "w") as f:
    f.write("Specimen: SNS-0042\nOperator\tJ. Doe\n")
    f.write("Time (s)\tAxial Command (mm)\tAxial Displacement (mm)\tAxial Force (kN)\n")
    for r in rows:
        f.write("%.4f\t%.6f\t%.6f\t%.6f\n" % (r[0], r[1] * 1.01, r[1], r[2]))
PY

B=.
$B/kneebench-import -q -o "$T/x.h5" --meta serial=SNS-0042 --meta specimen.model="Mauch S-N-S" \
    --meta moving_mass_kg=0.35 --meta operator="J. Doe" --meta rig_note=free \
    "$T/testsuite.csv" --cadence fast "$T/mpt.dat" --cadence slow "$T/parens.txt"
$PY - "$T" <<'PY'
import sys, h5py, numpy as np
d = sys.argv[1]
def text(path, skip_until, sep, cols, blocks=False):
    out = []
    for line in open(path):
        c = [x.strip().strip('"').strip() for x in line.rstrip("\r\n").split(sep)]
        try:
            out.append([float(c[i]) for i in cols])
        except (ValueError, IndexError):
            pass
    return np.array(out)
with h5py.File(f"{d}/x.h5", "r") as f:
    assert int(f.attrs["format_version"]) == 2
    sp, te = f["metadata/specimen"].attrs, f["metadata/test"].attrs
    assert sp["serial"] == "SNS-0042" and sp["model"] == "Mauch S-N-S", dict(sp)
    assert isinstance(sp["moving_mass_kg"], (float, np.floating)) and sp["moving_mass_kg"] == 0.35
    assert te["operator"] == "J. Doe" and te["rig_note"] == "free", dict(te)
    for run, path, sep, fac in (("testsuite", "testsuite.csv", ",", (1.0, 1e-3, 1e3)),
                                ("mpt", "mpt.dat", "\t", (1.0, 0.0254, 4.4482216152605)),
                                ("parens", "parens.txt", "\t", (1.0, 1e-3, 1e3))):
        cols = (0, 2, 3) if run == "parens" else (0, 1, 2)
        raw = text(f"{d}/{path}", 0, sep, cols)
        g = f["runs"][run]
        assert g["time"].shape == (raw.shape[0],), (run, g["time"].shape, raw.shape)
        t = raw[:, 0] * fac[0]
        assert np.array_equal(g["time"][:], t - t[0]), run
        assert np.array_equal(g["position"][:], raw[:, 1] * fac[1]), run
        assert np.array_equal(g["force"][:], raw[:, 2] * fac[2]), run
        assert abs(g.attrs["rate_hz"] - 400) < 1e-6, g.attrs["rate_hz"]
        assert "[" in g.attrs["imported_columns"], g.attrs["imported_columns"]
    tm = f["runs/testsuite/metadata/test"].attrs
    assert tm["export_test_run"] == "F090E000 normal" and tm["export_date"] == "12/16/2026 9:14:02 AM", dict(tm)
    assert tm["export_file_path"].endswith("sns_F090E000.csv"), dict(tm)
    mm = f["runs/mpt/metadata/test"].attrs
    assert mm["export_line_1"].startswith("MTS793|MPT"), dict(mm)
    assert mm["export_data_acquisition"].startswith("Time: 1.0 Sec"), dict(mm)
    pm = f["runs/parens/metadata/test"].attrs
    assert pm["export_specimen"] == "SNS-0042" and pm["export_operator"] == "J. Doe", dict(pm)
    raw = text(f"{d}/parens.txt", 0, "\t", (1,))
    assert np.array_equal(f["runs/parens/position_cmd"][:], raw[:, 0] * 1e-3)
print("frame exports stored in SI, metadata kept")
PY
# The imported run is used by identify like any other.
$B/kneebench-identify --model linear --format json "$T/x.h5" >"$T/x.json"

# An uncalibrated channel in volts: unknown as a force unit.
bad volts 'Test: x\nTime (s),Axial Displacement (mm),Axial Force (V)\n0,1,2\n0.01,1,2\n' \
    "volts.csv:2:" "column 3 (Axial Force (V))" "unit 'V'" "force"
bad unitrow '"Running Time ","Axial Displacement ","Axial Force "\n"sec","furlong","kN"\n0,1,2\n0.1,1,2\n' \
    "unitrow.csv:1:" "column 2 (Axial Displacement)" "unit 'furlong'"
bad wrongdim 'Time (s)\tAxial Displacement (kN)\tAxial Force (kN)\n0\t1\t2\n0.1\t1\t2\n' \
    "column 2 (Axial Displacement (kN))" "is a force, not a length"
bad nounit 'Time\tDisplacement\tForce\n0\t1\t2\n0.1\t1\t2\n' "column 1 (Time) has no unit"
bad ambiguous 'Time (s),Load (kN),Axial Force (kN),Position (mm)\n0,1,2,3\n0.1,1,2,3\n' \
    "could both be force_N" "--column force_N=NAME"
# A text line inside the data that is not a repeated header stays an error.
bad textinside 'Time (s),Position (mm),Force (N)\n0,1,2\nsensor fault\n0.2,1,2\n' "textinside.csv:3:"
set +e
$B/kneebench-import -q -o "$T/bad.h5" --meta moving_mass_kg=heavy "$T/volts.csv" 2>"$T/meta.err"; rc=$?
set -e
[ $rc -eq 2 ] && grep -qF "moving_mass_kg" "$T/meta.err" || { echo "FAIL --meta bad number: exit $rc"; cat "$T/meta.err"; fail=1; }
exit $fail
