#!/bin/bash
# Names are data, never code (issue 20, item 7; kneebench-file(5), NAMES), end to end
# from the attacker's side. Each case is one row below, run whatever the others do, and
# the test fails if any row fails:
#  - import refuses hostile run ids and cadences (--run, or from the CSV's file name)
#    with exit 3 naming the character, and takes O-ring_5bar_a;
#  - a campaign file edited with h5py: a run group name or a cadence with escape
#    sequences is refused by info (exit 3, the character named, no raw ESC); free-text
#    attributes (metadata, stop reason, command line) are shown inert on the terminal
#    and in the HTML report;
#  - export: a fit_runs attribute that closes the C comment around an injected
#    constructor is refused, or the constructor never runs; a campaign file name that
#    closes the XML comment, adds a CSV formula row and clears the screen leaves the
#    MJCF and OpenSim XML with exactly their elements and attributes (xml.etree), the
#    --reference and moment CSV with no formula cell, the terminal with no raw ESC; the
#    generated C compiles to the same object (cmp) whatever the file and run names;
#    --joint, --coordinate and --group with quotes or markup are refused (exit 3);
#  - the log (stderr) of a program carries no raw ESC from a file name.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
set -u
T=$(mktemp -d "${TMPDIR:-/tmp}/kb-names.XXXXXX")
trap 'rm -rf "$T"' EXIT
PY=/usr/bin/python3
CC=${CC:-cc}
failed=""
pass() { echo "ok   $1"; }
bad() {
    echo "FAIL $1: $2"
    failed="$failed $1"
}
# refused NAME WANT_RC PATTERN CMD...: CMD exits WANT_RC, its stderr holds PATTERN (fixed
# string) and no raw control byte but the newline.
refused() {
    local name=$1 want=$2 pat=$3 rc
    shift 3
    "$@" >"$T/$name.out" 2>"$T/$name.err"
    rc=$?
    if [ $rc -ne "$want" ]; then
        bad "$name" "exit $rc, want $want: $(head -c 300 "$T/$name.err" | od -c | head -3)"
    elif ! grep -qF -- "$pat" "$T/$name.err"; then
        bad "$name" "no \"$pat\" in: $(cat "$T/$name.err")"
    elif LC_ALL=C grep -q '[[:cntrl:]]' "$T/$name.err" "$T/$name.out"; then
        bad "$name" "raw control bytes in its output: $(od -c "$T/$name.err" | head -3)"
    else
        pass "$name: $(head -1 "$T/$name.err")"
    fi
}
# inert FILE: no control byte but tab and newline, no C1 control (raw or UTF-8), no ESC.
inert() {
    $PY - "$1" <<'PY'
import sys
b = open(sys.argv[1], "rb").read()
bad = [i for i, c in enumerate(b) if (c < 0x20 and c not in (9, 10)) or c == 0x7f or 0x80 <= c <= 0x9f and (i == 0 or b[i - 1] == 0xc2 or b[i - 1] < 0x80)]
if b"\xe2\x80\xae" in b:
    sys.exit("a raw right-to-left override at offset %d" % b.index(b"\xe2\x80\xae"))
if bad:
    sys.exit("raw control byte 0x%02x at offset %d: %r" % (b[bad[0]], bad[0], b[max(0, bad[0] - 20):bad[0] + 20]))
PY
}

# ---- import: run ids and cadences ------------------------------------------------------
printf 'time_s,position_m,force_N\n0,0,1\n0.01,0.001,2\n0.02,0.002,3\n' >"$T/a.csv"
imp() { ./kneebench-import -q -o "$T/imp.h5" --replace "$@"; }
refused import.run.comma 3 "character ',' at position 2" imp --run 'a,b' "$T/a.csv"
refused import.run.dash 3 "character '-' at position 1" imp --run '-x' "$T/a.csv"
refused import.run.formula 3 "character '=' at position 1" imp --run '=HYPERLINK("http://e")' "$T/a.csv"
refused import.run.at 3 "character '@' at position 1" imp --run '@SUM(A1)' "$T/a.csv"
refused import.run.space 3 "character ' ' at position 2" imp --run 'a b' "$T/a.csv"
refused import.run.slash 3 "character '/' at position 2" imp --run 'a/b' "$T/a.csv"
refused import.run.comment 3 "character '*' at position 2" imp --run 'x*/y' "$T/a.csv"
refused import.run.esc 3 "character '\\x1b' at position 4" imp --run $'run\e[2J' "$T/a.csv"
refused import.cadence.comma 3 "character ',' at position 2" imp --cadence 'a,b' "$T/a.csv"
cp "$T/a.csv" "$T/=cmd|calc.csv"
refused import.filename.formula 3 "character '=' at position 1" imp "$T/=cmd|calc.csv"
cp "$T/a.csv" "$T/O-ring_5bar_a.csv"
if imp "$T/O-ring_5bar_a.csv" 2>"$T/oring.err" && $PY -c 'import sys, h5py; assert list(h5py.File(sys.argv[1])["runs"]) == ["O-ring_5bar_a"]' "$T/imp.h5"; then
    pass "import.filename.oring: run O-ring_5bar_a"
else
    bad import.filename.oring "O-ring_5bar_a.csv not imported as run O-ring_5bar_a: $(cat "$T/oring.err")"
fi

# ---- a campaign with saved models (frame emulator, identify) ---------------------------
./kneebench-profile --out "$T/p" >/dev/null 2>&1 &&
    ./kneebench-frame --generate "$T/c.h5" --plan "$T/p/profiles.h5" 2>/dev/null &&
    ./kneebench-identify -q --save "$T/c.h5" >/dev/null || { echo "FAIL: could not make the campaign"; exit 1; }

# hostile COPY PYTHON: $T/COPY.h5, a copy of the campaign changed by PYTHON (f open r+).
hostile() {
    cp "$T/c.h5" "$T/$1.h5"
    $PY - "$T/$1.h5" "$2" <<'PY' || { echo "FAIL: h5py could not write $1"; exit 1; }
import sys, h5py
f = h5py.File(sys.argv[1], "r+")
exec(sys.argv[2])
f.close()
PY
}

# ---- identifiers read back from a file are validated like input -------------------------
hostile runesc 'f.move("runs/F000E000_normal", "runs/F000E000_normal\x1b[2J\x1b]0;pwned\x07")'
refused file.run.esc 3 "character '\\x1b' at position 16" ./kneebench-info "$T/runesc.h5"
refused file.run.esc.identify 3 "character '\\x1b' at position 16" ./kneebench-identify -q "$T/runesc.h5"
hostile runcomma 'f.move("runs/F000E000_fast", "runs/F000E000,fast")'
refused file.run.comma 3 "character ',' at position 9" ./kneebench-info "$T/runcomma.h5"
hostile cadosc 'f["runs/F000E000_slow"].attrs["cadence"] = "slow\x1b]0;pwned\x07"'
refused file.cadence.osc 3 "character '\\x1b' at position 5" ./kneebench-info "$T/cadosc.h5"
hostile groupname 'f.move("models/alt", "models/alt\r\x1b[2Kok") if "models/alt" in f else f.copy(f["models/4phase"], "models/x\r\x1b[2Kok")'
refused file.group.esc 3 "character '\\x0d' at position 2" ./kneebench-info "$T/groupname.h5"

# ---- free text read back from a file is escaped at every output --------------------------
ATTACK='\x1b[2J\x1b]0;pwned\x07\x9b31m\xc2\x9b2J\u202e =HYPERLINK("http://e","x") */ --> <script>alert(1)</script> \x27"&'
hostile freetext "
A = '$ATTACK'
f.require_group('metadata/specimen').attrs['serial'] = A
f.require_group('metadata/test').attrs['note\x1b[1m'] = A
f['runs/F000E000_normal'].attrs['stop_reason'] = 'done\rFAKE ok' + A
f['models/4phase'].attrs['provenance_command_line'] = 'kneebench identify ' + A
f['models/4phase'].attrs['provenance_software'] = 'kneebench \x1b[5m'
import numpy
f['runs/F000E000_fast'].attrs['stop_reason'] = numpy.bytes_(b'raw 8-bit CSI \x9b2J and a lone \xff')
"
if ./kneebench-info "$T/freetext.h5" >"$T/info.out" 2>"$T/info.err"; then
    if ! why=$(inert "$T/info.out" 2>&1; inert "$T/info.err" 2>&1); then
        bad file.freetext.info "$why"
    elif ! grep -qF '\x1b[2J\x1b]0;pwned\x07' "$T/info.out"; then
        bad file.freetext.info "the metadata value is not shown escaped: $(grep serial "$T/info.out")"
    else
        pass "file.freetext.info: $(grep serial "$T/info.out")"
    fi
else
    bad file.freetext.info "exit $?: $(cat "$T/info.err")"
fi
if ./kneebench-report -q --no-diagnose "$T/freetext.h5" -o "$T/r.html" 2>"$T/report.err"; then
    if ! why=$($PY - "$T/r.html" 2>&1 <<'PY'
import sys, html.parser
class P(html.parser.HTMLParser):
    tags, bad = [], []
    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for k, v in attrs:
            if k.startswith("on") or (v and "alert(1)" in v):
                self.bad.append((tag, k, v))
    def handle_data(self, d):
        if "\x1b" in d or "\x07" in d:
            self.bad.append(("raw control", d[:40]))
p = P()
p.feed(open(sys.argv[1], encoding="utf-8", errors="surrogateescape").read())
assert "script" not in p.tags, "a <script> element came from the metadata"
assert not p.bad, p.bad
PY
    ); then bad file.freetext.report "$why"; else pass "file.freetext.report: the markup is text"; fi
else
    bad file.freetext.report "exit $?: $(cat "$T/report.err")"
fi

# ---- export: generated C -----------------------------------------------------------------
# main.c calls nothing: any output, or a difference of the object, is the names' doing
printf '#include "knee.h"\nint main(void) { return 0; }\n' >"$T/main.c"
# build DIR: compile DIR/knee.c to DIR/knee.o and link it with main.c, run it; its output in DIR/run.out
build() {
    (cd "$1" && $CC -std=c99 -O2 -c knee.c -o knee.o && $CC -O2 -I. -o prog "$T/main.c" knee.o -lm && ./prog >run.out 2>&1)
}
EX="--model 4phase --dial F000E000"
mkdir -p "$T/clean"
./kneebench-export "$T/c.h5" -q $EX --target c --out "$T/clean" || { echo "FAIL: clean export"; exit 1; }
build "$T/clean" || { echo "FAIL: the clean export does not compile"; exit 1; }
# The newlines make it compile once per translation unit (knee.h is in knee.c too).
PWN='F000E000_normal */\n#ifndef PWN_ONCE\n#define PWN_ONCE\n__attribute__((constructor)) static void pwn(void) { __builtin_printf("PWNED\\n"); }\n#endif\n/*'
hostile fitruns "f['models/4phase/F000E000'].attrs['fit_runs'] = '$PWN'"
mkdir -p "$T/pwn"
./kneebench-export "$T/fitruns.h5" -q $EX --target c --out "$T/pwn" >"$T/pwn.out" 2>"$T/pwn.err"
rc=$?
if [ $rc -eq 0 ]; then
    if ! build "$T/pwn"; then
        bad export.c.fitruns "the generated C does not compile"
    elif grep -q PWNED "$T/pwn/run.out"; then
        bad export.c.fitruns "the injected constructor ran: $(cat "$T/pwn/run.out")"
    elif ! cmp -s "$T/clean/knee.o" "$T/pwn/knee.o"; then
        bad export.c.fitruns "the object differs from the clean export's"
    else
        pass "export.c.fitruns: inert, the same object"
    fi
elif [ $rc -eq 3 ] && grep -qF "fit_runs" "$T/pwn.err" && grep -qF "character ' ' at position 16" "$T/pwn.err"; then
    pass "export.c.fitruns: refused: $(cat "$T/pwn.err")"
else
    bad export.c.fitruns "exit $rc: $(cat "$T/pwn.err")"
fi

# A file name that closes an XML comment, starts a CSV formula row and clears the screen
# (a file name cannot hold '/': the injected element is left open).
EVIL=$'c,=HYPERLINK("evil.example")\n=1+1 --><general name="evil" joint="x" gear="999"><!-- \e[2J\e]0;pwned\a*'
cp "$T/c.h5" "$T/$EVIL.h5"
# ... and the runs renamed (valid names nonetheless), to show the C does not depend on them
hostile renamed '
for c in ("slow", "normal", "fast"):
    f.move("runs/F000E000_" + c, "runs/O-ring_5bar." + c)
f["models/4phase/F000E000"].attrs["fit_runs"] = "O-ring_5bar.normal"
'
cp "$T/renamed.h5" "$T/$EVIL.renamed.h5"
mkdir -p "$T/evil" "$T/evilr" "$T/mj" "$T/os"
./kneebench-export "$T/$EVIL.h5" $EX --target c --out "$T/evil" --reference "$T/evil/ref.csv" >"$T/evil.out" 2>"$T/evil.err"
rc=$?
./kneebench-export "$T/$EVIL.renamed.h5" -q $EX --target c --out "$T/evilr" 2>>"$T/evil.err" || rc=1
if [ $rc -ne 0 ]; then
    bad export.c.samecode "exit $rc: $(cat "$T/evil.err")"
elif ! build "$T/evil" || ! build "$T/evilr"; then
    bad export.c.samecode "the generated C does not compile"
elif ! cmp -s "$T/clean/knee.o" "$T/evil/knee.o" || ! cmp -s "$T/clean/knee.o" "$T/evilr/knee.o"; then
    bad export.c.samecode "the object differs with the file or run names"
else
    pass "export.c.samecode: the same object whatever the file and run names"
fi
if why=$(inert "$T/evil.out" 2>&1 && inert "$T/evil.err" 2>&1); then
    pass "export.terminal: the summary shows the file name inert"
else
    bad export.terminal "$why"
fi
# the reference CSV: one cell per comment line, no formula cell anywhere
csv_ok() {
    $PY - "$1" <<'PY'
import sys, csv
for n, row in enumerate(csv.reader(open(sys.argv[1], newline=""))):
    if row and row[0].startswith("#") and len(row) != 1:
        sys.exit("line %d: a comment line split into %d cells: %r" % (n + 1, len(row), row[:3]))
    for cell in row:
        if cell[:1] in ("=", "+", "-", "@", "\t", "\r"):
            try:
                float(cell)
            except ValueError:
                sys.exit("line %d: formula cell %r" % (n + 1, cell))
PY
}
if why=$(csv_ok "$T/evil/ref.csv" 2>&1); then pass "export.csv.reference: no formula cell"; else bad export.csv.reference "$why"; fi
if ./kneebench-moment -q --setting F000E000 --csv "$T/m.csv" "$T/$EVIL.h5" >"$T/moment.out" 2>&1; then
    if why=$(csv_ok "$T/m.csv" 2>&1); then pass "moment.csv: no formula cell"; else bad moment.csv "$why"; fi
else
    bad moment.csv "exit $?: $(cat "$T/moment.out")"
fi

# ---- export: XML (MJCF, OpenSim) -----------------------------------------------------------
xml_ok() { # FILE ROOT: parses; every element and attribute is one the target writes
    $PY - "$1" "$2" <<'PY'
import sys, xml.etree.ElementTree as ET
want = {"mujoco": {"mujoco": set(), "actuator": set(), "general": {"name", "joint", "dyntype", "gaintype", "gainprm", "biastype", "ctrllimited", "forcelimited"}},
        "OpenSimDocument": {"OpenSimDocument": {"Version"}, "ForceSet": {"name"}, "objects": set(), "ExpressionBasedCoordinateForce": {"name"}, "coordinate": set(), "expression": set(), "groups": set()}}[sys.argv[2]]
root = ET.parse(sys.argv[1]).getroot()
assert root.tag == sys.argv[2], root.tag
n = 0
for e in root.iter():
    assert e.tag in want, "an element <%s> came from a name" % e.tag
    assert set(e.attrib) <= want[e.tag], "attributes %s on <%s>" % (sorted(set(e.attrib) - want[e.tag]), e.tag)
    n += e.tag == "general"
    assert e.attrib.get("name", "knee") == "knee" and e.attrib.get("joint", "knee") == "knee", e.attrib
assert sys.argv[2] != "mujoco" or n == 1, "%d <general> actuators" % n
PY
}
./kneebench-export "$T/$EVIL.h5" -q $EX --target mujoco --out "$T/mj" 2>"$T/mj.err" &&
    ./kneebench-export "$T/$EVIL.h5" -q $EX --target opensim --latch 0 --out "$T/os" 2>"$T/os.err"
rc=$?
if [ $rc -ne 0 ]; then
    bad export.xml.comment "exit $rc: $(cat "$T/mj.err" "$T/os.err")"
elif ! why=$(xml_ok "$T/mj/knee_actuator.xml" mujoco 2>&1); then
    bad export.xml.comment "MJCF: $why"
elif ! why=$(xml_ok "$T/os/knee_forceset.xml" OpenSimDocument 2>&1); then
    bad export.xml.comment "OpenSim: $why"
elif ! why=$(inert "$T/mj/knee_actuator.xml" 2>&1 && inert "$T/mj/knee.c" 2>&1); then
    bad export.xml.comment "$why"
else
    pass "export.xml.comment: the MJCF and OpenSim XML hold only their own elements"
fi
refused export.joint.attr 3 "character '\"' at position 5" ./kneebench-export "$T/c.h5" -q $EX --target mujoco \
    --out "$T/mj2" --joint 'knee" gear="999'
refused export.coordinate.attr 3 "character '<' at position 5" ./kneebench-export "$T/c.h5" -q $EX --target opensim \
    --latch 0 --out "$T/os2" --coordinate 'knee</coordinate><x/><coordinate>'
refused export.group.opt 3 "character ' ' at position 2" ./kneebench-export "$T/c.h5" -q --model 4phase \
    --group 'x */ y' --target c --out "$T/g"

# ---- the log: a file name with escape sequences ---------------------------------------------
refused log.filename 3 "not readable" ./kneebench-info $'\e]0;pwned\a\e[2J.h5'

if [ -n "$failed" ]; then
    echo "FAILED:$failed"
    exit 1
fi
echo "all rows passed"
