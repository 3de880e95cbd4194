#!/bin/bash
# soak_durability — `make soak-durability` (part of `make soak`, never of `make check`):
# a durability run of KB_SOAK_DURABILITY_HOURS (default 24) hours of emulated time,
# recorded by kneebenchd in lockstep against the in-tree emulator, rotated every
# KB_SOAK_ROTATE_HOURS (default 6) hours. Checked: every run complete with no gap, late
# or missed sample; the set rotated as configured (one file per started rotation
# period); `kneebench info` over the set lists every planned sample; the daemon's
# resident set flat (its largest value over the last quarter of the campaign within
# 1.5 MB of the largest over the first quarter), read from /proc as each run (segment)
# of the durability ends, so that the quarters are of the campaign's progress. Beside
# it, the same plan against a second emulator of the same world and seed recorded
# without rotation (lockstep: the same samples bit for bit); `kneebench trend --json`
# over the rotated set must equal `kneebench trend --json` over that one file byte for
# byte, every block of the durability there once (issue 23, Done when). The two
# recordings run at once (two daemons, two emulators): the soak takes about as long as
# one recording on a machine with two free cores.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
H=${KB_SOAK_DURABILITY_HOURS:-24}
R=${KB_SOAK_ROTATE_HOURS:-6}
SEG=${KB_SOAK_SEGMENT:-1000}
mkdir -p "$T/out"
cycles=$(echo "scale=6; x = $H * 3600 / 1.14; scale=0; x / 1" | bc)
make_plan "$T/plan" --durability "$cycles" --setting F090E090 --segment "$SEG"
printf 'durability = { rotation = { every_hours = %s; }; };\n' "$R" >"$T/rot.conf"
t_start=$(date +%s)
mkdir -p "$T/one"
start_frame frame_one --listen 127.0.0.1:0 --clock lockstep --log-level warn
ONE_FRAME=$FRAME_PID
start_daemon daemon_one --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" \
    -o "$T/one/c.h5" --run-dir "$T/run_one" || fail "unrotated daemon did not start ($DAEMON_RC)"
ONE_DAEMON=$DAEMON_PID
start_frame frame --listen 127.0.0.1:0 --clock lockstep --log-level warn
start_daemon daemon --lockstep --config "$T/rot.conf" --frame "127.0.0.1:$FRAME_PORT" \
    --plan "$T/plan/profiles.h5" -o "$T/out/c.h5" --run-dir "$T/run" --summary "$T/summary.txt" ||
    fail "daemon did not start ($DAEMON_RC)"
: >"$T/rss"
# the daemon's resident set at each run's end line in its log (tail --pid ends with it)
tail --pid="$DAEMON_PID" -n +1 -F "$T/daemon.log" 2>/dev/null | while read -r line; do
    case $line in
    *"run "*" of "*" samples of "*" planned"*)
        awk '/^VmRSS/ {print $2}' "/proc/$DAEMON_PID/status" >>"$T/rss" 2>/dev/null ;;
    esac
done
wait_daemon
stop_pid "$FRAME_PID"
[ "$DAEMON_RC" -eq 0 ] || fail "daemon exit $DAEMON_RC: $(grep -i error "$T/daemon.log" | head -3)"
DAEMON_PID=$ONE_DAEMON
wait_daemon
stop_pid "$ONE_FRAME"
[ "$DAEMON_RC" -eq 0 ] || fail "unrotated daemon exit $DAEMON_RC: $(grep -i error "$T/daemon_one.log" | head -3)"
t_rec=$(($(date +%s) - t_start))
grep -q "late 0, missed 0, gaps 0" "$T/summary.txt" || fail "summary: $(tail -1 "$T/summary.txt")"
files=("$T/out/c.h5")
k=2
while [ -f "$(printf '%s/out/c-%04d.h5' "$T" $k)" ]; do files+=("$(printf '%s/out/c-%04d.h5' "$T" $k)"); k=$((k + 1)); done
# A file changes only between runs: each file holds R hours and at most one segment more.
lo=$(echo "scale=6; x = $H / ($R + $SEG * 1.14 / 3600); scale=0; x / 1" | bc)
hi=$(echo "scale=6; x = ($H + $R - 0.000001) / $R; scale=0; x / 1" | bc)
[ "${#files[@]}" -ge "$lo" ] && [ "${#files[@]}" -le "$hi" ] && [ "${#files[@]}" -ge 2 ] ||
    fail "${#files[@]} files for $H h rotated every $R h (want $lo to $hi)"
"$B/kneebench-info" "${files[@]}" >"$T/info.txt" || fail "info over the set: $(tail -3 "$T/info.txt")"
planned=$(awk '/^runs / {print $6}' "$T/summary.txt" | tr -d ,)
grep -q "set of ${#files[@]} files: $planned samples in all" "$T/info.txt" ||
    fail "info: $(grep 'set of' "$T/info.txt"), summary $planned samples"
n=$(wc -l <"$T/rss")
q=$((n / 4))
[ "$q" -ge 2 ] || fail "too few RSS samples ($n)"
first=$(head -n "$q" "$T/rss" | sort -n | tail -1)
last=$(tail -n "$q" "$T/rss" | sort -n | tail -1)
echo "$H h ($cycles cycles, $planned samples) in ${#files[@]} files; RSS first quarter max $first kB, last quarter max $last kB"
# trend over the rotated set = trend over the one unrotated file, byte for byte
t0=$(date +%s)
"$B/kneebench-trend" --json "${files[@]}" >"$T/trend_set.json" || fail "trend over the rotated set"
t1=$(date +%s)
"$B/kneebench-trend" --json "$T/one/c.h5" >"$T/trend_one.json" || fail "trend over the unrotated file"
t2=$(date +%s)
cmp -s "$T/trend_set.json" "$T/trend_one.json" ||
    fail "trend over the rotated set differs from trend over the one file: $(cmp "$T/trend_set.json" "$T/trend_one.json")"
"$PY" - "$T/trend_set.json" "$cycles" <<'PY' || fail "trend over the set: not one durability"
import json, sys
d, n = json.load(open(sys.argv[1])), int(sys.argv[2])
first = [b["first_cycle"] for b in d["blocks"]]
assert first == list(range(0, n, 10)), "blocks %d, first cycles %s ..." % (len(first), first[:4])
print("ok: %d blocks of 10 cycles over cycles 0..%d, %d changes" % (len(first), n - 1, len(d["changes"])))
PY
ok "trend over the ${#files[@]} rotated files = trend over one unrotated file ($(wc -c <"$T/trend_one.json") bytes of JSON); recording ${t_rec} s, trend $((t1 - t0)) s and $((t2 - t1)) s"
# memory judged last, so that a failure here still leaves the comparison above said
[ $((last - first)) -le 1536 ] || fail "memory grew: $first kB -> $last kB"
ok "memory flat: RSS first quarter max $first kB, last quarter max $last kB"
echo PASS
