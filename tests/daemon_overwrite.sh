#!/bin/bash
# daemon_overwrite — kneebenchd never replaces an existing campaign file unasked
# (kneebenchd(8), -o and --overwrite):
#  A. an existing non-empty output file (named by -o, or by `output` in the config) is
#     refused with exit 2 and a message naming the file and --overwrite, before any
#     exchange with the frame (the emulator counts 0 exchanges), the file unchanged;
#  B. an empty output file (mktemp) holds nothing and is recorded into;
#  C. with --overwrite the existing file is replaced by the new campaign.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

RUN=F000E000_fast
make_plan "$T/plan" --cycles 1 --hold 0.2
PLAN=$T/plan/profiles.h5
# Something worth keeping: a campaign-like HDF5 file (the plan) and its pristine copy.
cp "$PLAN" "$T/keep.h5"
cp "$PLAN" "$T/keep.orig"

# ---- A: refused, before the frame is touched ----
start_frame frameA --listen 127.0.0.1:0 --clock lockstep
"$B/kneebenchd" -f --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/keep.h5" \
    --runs "$RUN" --run-dir "$T/runA" >"$T/refuse.out" 2>&1
rc=$?
[ $rc -eq 2 ] || fail "existing file: exit $rc, want 2 ($(cat "$T/refuse.out"))"
grep -q "$T/keep.h5" "$T/refuse.out" || fail "the message does not name the file: $(cat "$T/refuse.out")"
grep -q -- "--overwrite" "$T/refuse.out" || fail "the message does not say --overwrite: $(cat "$T/refuse.out")"
cmp -s "$T/keep.h5" "$T/keep.orig" || fail "the existing file was changed"
ok "A: -o existing file refused: $(head -1 "$T/refuse.out")"

printf 'output = "%s";\nplan = "%s";\n' "$T/keep.h5" "$PLAN" >"$T/out.conf"
"$B/kneebenchd" -f --lockstep -c "$T/out.conf" --frame "127.0.0.1:$FRAME_PORT" --runs "$RUN" \
    --run-dir "$T/runA" >"$T/refuse2.out" 2>&1
rc=$?
[ $rc -eq 2 ] || fail "existing file from the config: exit $rc, want 2 ($(cat "$T/refuse2.out"))"
grep -q "$T/keep.h5" "$T/refuse2.out" || fail "config case: the message does not name the file"
cmp -s "$T/keep.h5" "$T/keep.orig" || fail "the existing file was changed (config case)"
stop_pid "$FRAME_PID"
grep -q "after 0 exchanges" "$T/frameA.log" ||
    fail "the refused daemons exchanged with the frame: $(grep exchanges "$T/frameA.log")"
ok "A: output from the config refused too; the frame saw 0 exchanges"

# ---- B and C: an empty file, and --overwrite ----
start_frame frameB --listen 127.0.0.1:0 --clock lockstep
EMPTY=$(mktemp "$T/empty.XXXXXX")
start_daemon empty --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$EMPTY" \
    --runs "$RUN" --run-dir "$T/runB" || fail "empty output file: daemon did not start ($DAEMON_RC)"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "empty output file: exit $DAEMON_RC"
start_daemon over --lockstep --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" -o "$T/keep.h5" \
    --overwrite --runs "$RUN" --run-dir "$T/runB" || fail "--overwrite: daemon did not start ($DAEMON_RC)"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "--overwrite: exit $DAEMON_RC"
stop_pid "$FRAME_PID"
"$PY" - "$EMPTY" "$T/keep.h5" "$RUN" <<'EOF' || fail "recorded files"
import sys, h5py
for path in sys.argv[1:3]:
    f = h5py.File(path, "r")
    assert f.attrs["format"] == "kneebench", (path, dict(f.attrs))
    runs = list(f["runs"])
    assert runs == [sys.argv[3]], (path, runs)
    g = f["runs/" + sys.argv[3]]
    assert g.attrs["status"] == "complete" and g["time"].shape[0] > 0, (path, g.attrs["status"])
print("ok: B, C: the empty file and the --overwrite file each hold the new run, complete")
EOF
cmp -s "$T/keep.h5" "$T/keep.orig" && fail "--overwrite left the old file"
ok "C: --overwrite replaced the file"
