#!/bin/sh
# The default world does what kneebench-frame(1) promises: a campaign generated on it
# (the real 27-run plan from kneebench profile) fitted by kneebench identify gives a
# thesis-like 4-phase accuracy: mean R² on normal within 90-95.5 %, slow worse than
# normal, and the clean world (--clean) fits essentially perfectly (R² > 99.9 %), so
# the loss comes from the world's effects, not from the tools.
set -u
B=${KB_BUILDDIR:-.}
T=${TMPDIR:-/tmp}
"$B/kneebench-profile" --out "$T/p" >/dev/null 2>&1 || { echo "FAIL: kneebench profile"; exit 1; }
for w in default clean; do
    opt=; [ $w = clean ] && opt=--clean
    "$B/kneebench-frame" --generate "$T/$w.h5" --plan "$T/p/profiles.h5" $opt || { echo "FAIL: generate $w"; exit 1; }
    "$B/kneebench-identify" --model 4phase --format json -q "$T/$w.h5" >"$T/$w.json" ||
        { echo "FAIL: identify $w"; exit 1; }
done
python3 - "$T/default.json" "$T/clean.json" <<'PY'
import json, sys
def means(path):
    acc = {}
    for s in json.load(open(path))['models'][0]['settings']:
        for a in s['accuracy']:
            acc.setdefault(a['cadence'], []).append(a['R2_pct'])
    return {c: sum(v) / len(v) for c, v in acc.items()}
d, c = means(sys.argv[1]), means(sys.argv[2])
print('default world mean R2 %%: %s' % ', '.join('%s %.1f' % (k, d[k]) for k in ('slow', 'normal', 'fast')))
print('clean world mean R2 %%:   %s' % ', '.join('%s %.2f' % (k, c[k]) for k in ('slow', 'normal', 'fast')))
ok = True
def check(cond, what):
    global ok
    print(('ok   ' if cond else 'FAIL ') + what)
    ok = ok and cond
check(90.0 <= d['normal'] <= 95.5, 'normal within 90-95.5 %')
check(d['slow'] < d['normal'] - 1.0, 'slow worse than normal by more than 1 point')
check(d['fast'] < d['normal'], 'fast below normal (validation)')
check(min(c.values()) > 99.9, 'clean world fits (> 99.9 %)')
sys.exit(0 if ok else 1)
PY
