#!/bin/sh
# kneebench info and provenance (kneebench-info(1), kneebench-file(5)):
#  - identify --save and diagnose --save record provenance on /models/* and
#    /diagnoses/*: the SHA-256 of the run data used (recomputed here in numpy from the
#    documented byte layout), the runs, software, commit, command line, time, switch
#    constants and velocity method; h5py reads it;
#  - kneebench info prints the metadata, the runs and that provenance, the data matching;
#  - after one sample of one run is changed with h5py (a sample drawn from a seed),
#    info flags both saved results DATA CHANGED and --check exits 1.
set -eu
. "${KB_SRCDIR:-..}/tests/seed_lib.sh"
./kneebench-profile --out "$T/plan" --cycles 1 --hold 0.2 >/dev/null 2>&1
./kneebench-frame --generate "$T/c.h5" --plan "$T/plan/profiles.h5" --seed 3 >/dev/null 2>&1
./kneebench-identify -q --save --format json "$T/c.h5" >/dev/null
./kneebench-diagnose -q --save "$T/c.h5" >/dev/null
./kneebench-info --check "$T/c.h5" >"$T/info1.txt" || { echo "FAIL: info --check on fresh results"; cat "$T/info1.txt"; exit 1; }
cat "$T/info1.txt" | sed -n '/^Models/,$p'
for want in "/models/4phase" "/models/2phase" "/diagnoses/4phase" "matches the data in the file" "command     " \
    "switches    v0" "velocity    " "software    kneebench"; do
    grep -qF -- "$want" "$T/info1.txt" || { echo "FAIL: info lacks '$want'"; exit 1; }
done
if grep -q "DATA CHANGED" "$T/info1.txt"; then echo "FAIL: fresh results flagged"; exit 1; fi

$PY - "$T/c.h5" "$SEED" <<'PY'
import sys, h5py, hashlib, numpy as np, random
path, seed = sys.argv[1], int(sys.argv[2])
with h5py.File(path, "r") as f:
    for g in ("models/4phase", "models/2phase", "diagnoses/4phase"):
        a = f[g].attrs
        for k in ("data_sha256", "data_runs", "software", "git_commit", "command_line", "created",
                  "velocity_method", "v0_m_per_s", "x_hy_m"):
            assert "provenance_" + k in a, (g, k)
        # the hash, recomputed from the documented layout
        h = hashlib.sha256()
        for run in a["provenance_data_runs"].split(","):
            r = f["runs"][run]
            h.update(run.encode() + b"\0")
            h.update(np.uint64(r["time"].shape[0]).tobytes())
            for d, t in (("time", "<f8"), ("position_cmd", "<f8"), ("position", "<f8"), ("force", "<f8"),
                         ("cycle", "<i4"), ("flags", "<u2")):
                h.update(r[d][:].astype(t).tobytes())
        assert h.hexdigest() == a["provenance_data_sha256"], g
    assert "--save" in f["models/4phase"].attrs["provenance_command_line"]
    runs = sorted(f["runs"])
rnd = random.Random(seed)
run = rnd.choice(runs)
with h5py.File(path, "r+") as f:
    d = f["runs"][run]["force"]
    i = rnd.randrange(d.shape[0])
    d[i] = d[i] + 1.0
print(f"changed force[{i}] of {run}")
PY
set +e
./kneebench-info --check "$T/c.h5" >"$T/info2.txt"
rc=$?
set -e
[ $rc -eq 1 ] || { echo "FAIL: --check after a change: exit $rc, want 1"; exit 1; }
n=$(grep -c "DATA CHANGED" "$T/info2.txt")
[ "$n" -eq 3 ] || { echo "FAIL: $n results flagged, want 3"; cat "$T/info2.txt"; exit 1; }
grep "DATA CHANGED" "$T/info2.txt" | head -1
./kneebench-info "$T/c.h5" >/dev/null || { echo "FAIL: info without --check exits non-zero"; exit 1; }
echo "ok: provenance recorded, checked and the changed sample flagged"
