#!/bin/bash
# kneebench report (kneebench-report(1)) on an emulated campaign with metadata and a
# saved model:
#  - the HTML opens in Debian's headless Chromium (playwright-core, as the live-view
#    test drives it: tests/live/report.mjs) with no console error and no network
#    request, and every figure decodes;
#  - every number in its tables (data-v of each data-key cell) equals the value of
#    `identify --format json` and `diagnose --json` on the same file, and no value of
#    those is missing from the tables;
#  - the PDF (--pdf, Chromium) holds the same sections (pdftotext);
#  - the campaign file is not modified.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
command -v node >/dev/null || fail "node not found: the report test needs Node.js and npm"
[ -x /usr/bin/chromium ] || fail "/usr/bin/chromium not found: apt-get install chromium (debian-packages)"
command -v pdftotext >/dev/null || fail "pdftotext not found: apt-get install poppler-utils (debian-packages)"
SEED=${KB_SEED:-$(od -An -N2 -tu2 /dev/urandom | tr -d ' ')}
echo "seed $SEED"

make_plan "$T/plan" --cycles 3 --hold 0.2   # cycle 2 exists (the thesis fit set), the rest kept short
# three dial settings of the nine keep the diagnosis (run twice here) short
"$B/tests/kb-plan-subset" "$T/plan/profiles.h5" "$T/plan3.h5" F000E000 F090E090 F180E180 || fail "plan subset"
"$B/kneebench-frame" --generate "$T/c.h5" --plan "$T/plan3.h5" --seed "$SEED" >"$T/gen.log" 2>&1 ||
    fail "frame --generate"
"$PY" - "$T/c.h5" <<'PY' || fail "adding metadata"
import sys, h5py
with h5py.File(sys.argv[1], "r+") as f:
    f.create_group("metadata/specimen").attrs.update(model="Mauch S-N-S", serial="<SNS & 42>", moving_mass_kg=0.35)
    f.create_group("metadata/test").attrs.update(operator="J. Doe", lab="Gait lab 2")
    # one run as a recording that went wrong: aborted, with the recorder's counters
    f["runs/F090E090_fast"].attrs.update(status="aborted", late_samples=3, missed_slots=5, gaps=1)
    fl = f["runs/F090E090_fast/flags"]
    v = fl[:]; v[100:104] |= 4; fl[:] = v          # four samples flagged by an interlock
PY
"$B/kneebench-identify" -q --save "$T/c.h5" >/dev/null || fail "identify --save"
sha_before=$(sha256sum "$T/c.h5" | cut -d' ' -f1)
"$B/kneebench-report" -q "$T/c.h5" -o "$T/r.html" --pdf >"$T/report.log" 2>&1 || fail "report: $(cat "$T/report.log")"
[ "$(sha256sum "$T/c.h5" | cut -d' ' -f1)" = "$sha_before" ] || fail "the report modified the campaign file"
[ -s "$T/r.pdf" ] || fail "no PDF"
"$B/kneebench-identify" --format json "$T/c.h5" >"$T/id.json" || fail "identify --format json"
"$B/kneebench-diagnose" -q --json "$T/c.h5" >"$T/dg.json" || fail "diagnose --json"

playwright_ready
cp "$S/tests/live/report.mjs" "$NODE_DIR/report.mjs"
(cd "$NODE_DIR" && node report.mjs "$T/r.html" "$T/seen.json" "$T/shot.png") || fail "the report in Chromium"
pdftotext "$T/r.pdf" "$T/r.txt" || fail "pdftotext"

"$PY" - "$T" <<'PY' || fail "report numbers or sections"
import sys, json, math
d = sys.argv[1]
seen = json.load(open(f"{d}/seen.json"))
ident, diag = json.load(open(f"{d}/id.json")), json.load(open(f"{d}/dg.json"))
vals = {k: v["v"] for k, v in seen["values"].items()}
want = {}
for m in ident["models"]:
    for s in m["settings"]:
        for ph, c in s["coefficients"].items():
            for k, v in c.items():
                want[f"id:{m['model']}:{s['setting']}:{ph}:{k}"] = v
        for a in s["accuracy"]:
            for k in ("ME_N", "RMSE_N", "R2_pct"):
                want[f"acc:{m['model']}:{a['run']}:{k}"] = a[k]
for c in diag["causes"]:
    for p, v in c["parameters"].items():
        want[f"dg:cause:{c['effect']}:{p}"] = v
        want[f"dg:cause:{c['effect']}:se_{p}"] = c["uncertainty"][p]
    want[f"dg:cause:{c['effect']}:gain_pct"] = 100 * c["gain"]
    for k in ("p_value", "rmse_before", "rmse_after"):
        want[f"dg:cause:{c['effect']}:{k}"] = c[k]
for w in ("before", "after"):
    for k in ("ME", "RMSE", "R2"):
        want[f"dg:heldout:{w}:{k}"] = diag["heldout_metrics"][w][k]
    for r in diag["runs"]:
        for k in ("ME", "RMSE", "R2"):
            want[f"dg:run:{r['id']}:{w}:{k}"] = r[w][k]
missing = [k for k in want if k not in vals and want[k] is not None and math.isfinite(want[k])]
assert not missing, f"{len(missing)} values of the JSON not in the report, e.g. {missing[:5]}"
bad = [(k, vals[k], want[k]) for k in want if k in vals and vals[k] != want[k]]
assert not bad, f"{len(bad)} report numbers differ from the JSON, e.g. {bad[:5]}"
checked = sum(1 for k in want if k in vals)
assert checked > 200, checked
assert len(diag["causes"]) >= 1, "the default world hides effects: the diagnosis should name some"
ids = [s["id"] for s in seen["sections"]]
assert ids == ["specimen", "plan", "quality", "tables", "fits", "diagnosis", "moment"], ids
assert len(seen["images"]) == 1 + 3 + 1, len(seen["images"])   # plan, 3 settings, figure 14
assert not seen["requests"] and not seen["errors"] and seen["scripts"] == 0
text = " ".join(open(f"{d}/r.txt").read().split())  # table cells wrap: compare words
for s in seen["sections"]:
    assert " ".join(s["title"].split()) in text, f"section '{s['title']}' not in the PDF"
for t in ("Table 1", "Table 2", "Table 3", "Table 4", "<SNS & 42>", "J. Doe", "Provenance of this report",
          "Saved in the file", "/models/4phase", "matches the data in the file"):
    assert t in text, f"'{t}' not in the PDF"
q = {k: vals[f"q:F090E090_fast:{k}"] for k in ("late", "missed", "gaps", "interlock")}
assert q == {"late": 3, "missed": 5, "gaps": 1, "interlock": 4}, q
html = open(f"{d}/r.html").read()
assert '<td class="bad">aborted</td>' in html, "the aborted run is not marked"
print(f"report: {checked} numbers equal to identify/diagnose JSON; {len(ids)} sections in HTML and PDF; "
      f"{len(seen['images'])} figures")
PY
ok "report checked in Chromium and in its PDF"
