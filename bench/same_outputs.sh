#!/bin/bash
# same_outputs.sh OLD_BUILD NEW_BUILD — a refactor changes no output (issue 22, item 6).
# Runs the same commands with the programs of two build trees (the refactor's parent and
# its result) on the same inputs, and compares every standard output, standard error,
# exit status and file written, once the provenance fields (commit, time, command line,
# the build tree's path) are masked. Inputs: the demo campaign (profile, frame and
# daemon in lockstep; then one campaign file, the parent's, analysed by both), the EMPS
# benchmark and the MR damper ($KB_DATASETS, default ../shared/datasets beside the
# source tree; each skipped with a note when absent). Prints one line per command and
# file that differs, and exits 1 if any did, 0 when all are identical.
# Not in make check: it takes a few minutes. Example:
#   git worktree add /tmp/parent 9a98998 && (cd /tmp/parent && ./quickstart check)
#   bench/same_outputs.sh /tmp/parent/build build
set -u
[ $# -eq 2 ] || { echo "usage: $0 OLD_BUILD NEW_BUILD" >&2; exit 2; }
OLD=$(cd "$1" && pwd) NEW=$(cd "$2" && pwd)
# each build's source tree (data files are found there, and named in outputs)
srcdir() { (cd "$(sed -n 's/^abs_top_srcdir = //p' "$1/Makefile")" && pwd); }
OLD_SRC=$(srcdir "$OLD") NEW_SRC=$(srcdir "$NEW")
SRC=$(cd "$(dirname "$0")/.." && pwd)
DATA=${KB_DATASETS:-$SRC/../shared/datasets}
T=$(mktemp -d "${TMPDIR:-/tmp}/kb-same.XXXXXX")
trap 'rm -rf "$T"' EXIT
PY=/usr/bin/python3

# run SIDE NAME PROGRAM ARGS...: in $T/SIDE, with that side's programs; keeps stdout,
# stderr and the exit status under out/NAME.*
run() {
    local side=$1 name=$2 prog=$3 b
    shift 3
    [ "$side" = old ] && b=$OLD || b=$NEW
    (cd "$T/$side" && "$b/$prog" "$@" >"out/$name.stdout" 2>"out/$name.stderr"; echo $? >"out/$name.rc")
}

# The same command lines for both sides: all paths relative to the side's directory.
commands() {
    local s=$1
    mkdir -p "$T/$s/out"
    cp "$T/in/campaign.h5" "$T/$s/c.h5"
    # demo campaign: the steps that make it, each build on its own
    run "$s" demo kneebench demo --out demo --steps profile,frame,acquire,summary
    run "$s" profile kneebench-profile --out prof
    run "$s" profile_q kneebench-profile -q --out prof2 --cycles 2
    # the analyses of one campaign file
    run "$s" identify kneebench-identify -q --compare-thesis --save --plot idplots c.h5
    run "$s" identify_json kneebench-identify -q --format json c.h5
    run "$s" identify_2phase kneebench-identify --model 2phase c.h5
    run "$s" moment kneebench-moment -q --plot moment.png --csv moment.csv c.h5
    run "$s" moment_modified kneebench-moment --modified --model 4phase --step 10 c.h5
    run "$s" diagnose kneebench-diagnose -q --save --plot dplots c.h5
    run "$s" diagnose_json kneebench-diagnose -q --json c.h5
    run "$s" info kneebench-info c.h5
    run "$s" report kneebench-report -q c.h5 -o report.html
    run "$s" compare kneebench-compare c.h5 c.h5
    # options, help, exit codes and messages
    for p in profile frame identify moment diagnose import info report compare status recover; do
        run "$s" "help_$p" "kneebench-$p" --help
        [ "$p" = frame ] || run "$s" "noargs_$p" "kneebench-$p" # the frame would serve
        run "$s" "badopt_$p" "kneebench-$p" --no-such-option
    done
    run "$s" moment_badperiod kneebench-moment --period -1 c.h5
    run "$s" moment_nomodel kneebench-moment --model none c.h5
    run "$s" identify_nofile kneebench-identify no-such.h5
    run "$s" diagnose_nofile kneebench-diagnose no-such.h5
    run "$s" frame_badport kneebench-frame --listen 127.0.0.1:99999
    # EMPS and the MR damper, imported from CSV
    if [ -f "$DATA/emps/emps_train.csv" ]; then
        cp "$DATA/emps/emps_train.csv" "$DATA/emps/emps_pulses.csv" "$T/$s/"
        run "$s" emps_import kneebench-import -q -o emps.h5 emps_train.csv emps_pulses.csv
        run "$s" emps_diagnose kneebench-diagnose --json -q --model linear --validate emps_pulses emps.h5
        run "$s" emps_diagnose_text kneebench-diagnose -q --model linear --validate emps_pulses emps.h5
        run "$s" emps_info kneebench-info emps.h5
        run "$s" emps_report kneebench-report -q emps.h5 -o emps.html
    fi
    if ls "$DATA"/mr-damper/v0_e*_1.csv >/dev/null 2>&1; then
        mkdir -p "$T/$s/mr" && cp "$DATA"/mr-damper/v0_e*_1.csv "$T/$s/mr/"
        run "$s" mr_import kneebench-import -q -o mr.h5 $(cd "$T/$s" && ls mr/v0_e*_1.csv)
        run "$s" mr_diagnose kneebench-diagnose --json -q --model linear --folds 4 mr.h5
        run "$s" mr_identify kneebench-identify --model linear mr.h5
        run "$s" mr_info kneebench-info mr.h5
    fi
}

# The input campaign: the parent's demo, so both sides analyse the same bytes.
mkdir -p "$T/in"
(cd "$T/in" && "$OLD/kneebench" demo --out demo --steps profile,frame,acquire >/dev/null 2>&1) ||
    { echo "cannot make the demo campaign with $OLD" >&2; exit 1; }
cp "$T/in/demo/campaign.h5" "$T/in/campaign.h5"
[ -d "$DATA/emps" ] || echo "note: no EMPS data in $DATA/emps: skipped"
[ -d "$DATA/mr-damper" ] || echo "note: no MR damper data in $DATA/mr-damper: skipped"
commands old
commands new

# canon FILE: the file as compared, provenance masked. HDF5 through h5py (attributes and
# dataset contents; provenance attributes and the host clock left out), text with the
# build path, timestamps and commits masked; anything else byte for byte.
canon() {
    "$PY" - "$1" "$OLD" "$NEW" "$OLD_SRC" "$NEW_SRC" "$T" <<'PY'
import hashlib, re, sys
path, old, new, old_src, new_src, tmp = sys.argv[1:7]
PROV = {"created", "started", "ended", "software", "host", "hostname", "pid"}
def mask(s):
    s = s.replace(old, "BUILD").replace(new, "BUILD").replace(old_src, "SRC").replace(new_src, "SRC")
    s = s.replace(tmp + "/old", "SIDE").replace(tmp + "/new", "SIDE")
    s = re.sub(r"127\.0\.0\.1:\d+", "127.0.0.1:PORT", s)
    s = re.sub(r"/kneebench-report\.\w+/", "/kneebench-report.TMP/", s)
    s = re.sub(r"\bpid \d+", "pid PID", s)
    # the daemon's periodic progress lines fall where the scheduler puts them
    s = re.sub(r"(?m)^.*: cycle -?\d+, samples \d+ of \d+, late .*\n", "", s)
    s = re.sub(r"\d{4}-\d\d-\d\d[T ]\d\d:\d\d:\d\d(\.\d+)?(Z|[+-]\d\d:?\d\d)?", "TIME", s)
    s = re.sub(r"\b[0-9a-f]{7,40}(-dirty)?\b", "COMMIT", s)
    s = re.sub(r"kneebench \d[\w.~+-]*", "kneebench VERSION", s)
    s = re.sub(r"\b\d+(\.\d+)? s\b(?= \(|$)", "T s", s) if "elapsed" in s else s
    return s
if path.endswith(".h5"):
    import h5py, numpy
    out = []
    def attrs(name, obj):
        for k in sorted(obj.attrs):
            if k in PROV or k.startswith("provenance_command_line") or k.startswith("provenance_created") \
               or k.startswith("provenance_git_commit") or k.startswith("provenance_software") or k.endswith("_time") \
               or k in ("command_line", "git_commit"):
                continue
            v = obj.attrs[k]
            out.append("%s@%s=%s" % (name, k, mask(repr(v.tolist() if hasattr(v, "tolist") else v))))
        if isinstance(obj, h5py.Dataset) and not name.endswith("host_time"):
            v = obj[()]
            # strings and compounds by value: the bytes of an object array are pointers
            if v.dtype.hasobject or v.dtype.names:
                b = mask(repr(v.tolist())).encode()
            else:
                b = numpy.ascontiguousarray(v).tobytes()
            out.append("%s: %s" % (name, hashlib.sha256(b).hexdigest()))
    with h5py.File(path, "r") as f:
        attrs("/", f)
        f.visititems(attrs)
    print("\n".join(out))
elif re.search(r"\.(png|pdf)$", path):
    print(hashlib.sha256(open(path, "rb").read()).hexdigest())
else:
    print(mask(open(path, "rb").read().decode("utf-8", "replace")))
PY
}

bad=0 n=0
while IFS= read -r f; do
    n=$((n + 1))
    if [ ! -e "$T/new/$f" ]; then
        echo "DIFF $f: only in the old build's outputs"
        bad=1
        continue
    fi
    if ! diff <(canon "$T/old/$f") <(canon "$T/new/$f") >"$T/d" 2>&1; then
        echo "DIFF $f:"
        head -20 "$T/d" | sed 's/^/    /'
        bad=1
    fi
done < <(cd "$T/old" && find . -type f ! -name '*.lock' | sed 's|^\./||' | sort)
for f in $(cd "$T/new" && find . -type f ! -name '*.lock' | sed 's|^\./||' | sort); do
    [ -e "$T/old/$f" ] || { echo "DIFF $f: only in the new build's outputs"; bad=1; }
done
echo "same_outputs: $n files compared (stdout, stderr and exit status of each command, every file written): $([ $bad = 0 ] && echo identical || echo DIFFERENT)"
exit $bad
