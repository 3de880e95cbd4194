#!/bin/bash
# frame_counts — the count that every daemon test asserts to be zero can be non-zero:
# both test frames (kneebench-frame --counts, tests/hostile_frame.py --counts) count the
# commands they receive that are not finite or lie outside the stroke they advertise,
# refused or not, and daemon_lib.sh's exit trap fails a test whose emulator counted one.
# A raw-socket client sends, to each frame: position_cmd NaN (refused), 0.5 m (outside
# the stroke [-0.005, 0.045] m: clamped), safe_position 0.5 m (refused), 0.01 m and one
# FC 0x17 exchange with 0.02 m (both inside the stroke): 3 bad commands, 1 exchange. The
# three finite ENABLE commands also step 0.5, 0.49 and 0.01 m at once, far beyond the
# command envelope (issue 20: 0.5 m/s at 361.4 Hz is 1.4 mm a sample): 3 envelope
# violations, which the same exit trap fails a test on.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

send_commands() {
    "$PY" - "$1" <<'EOF'
import socket, struct, sys
s = socket.create_connection(("127.0.0.1", int(sys.argv[1])))
def req(tid, pdu):
    s.sendall(struct.pack(">HHHB", tid, 0, len(pdu) + 1, 1) + pdu)
    return s.recv(300)
f = lambda x: struct.unpack(">HH", struct.pack(">f", x))
cmd = lambda seq, x: (1, 1, seq, 0) + f(x)
answers = [req(1, struct.pack(">BHHB6H", 0x10, 0, 6, 12, *cmd(1, float("nan")))),
           req(2, struct.pack(">BHHB6H", 0x10, 0, 6, 12, *cmd(2, 0.5))),
           req(3, struct.pack(">BHHB2H", 0x10, 68, 2, 4, *f(0.5))),
           req(4, struct.pack(">BHHB6H", 0x10, 0, 6, 12, *cmd(4, 0.01))),
           req(5, struct.pack(">BHHHHB6H", 0x17, 16, 22, 0, 6, 12, *cmd(5, 0.02)))]
# function code or exception (fc | 0x80) of each answer: NaN and safe_position refused
print(" ".join("%02x" % a[7] for a in answers))
EOF
}

# check_counts FILE WANT_EXCHANGES WANT_BAD WANT_ENVELOPE
check_counts() {
    local ex bad env
    ex=$(sed -n 's/^exchanges //p' "$1")
    bad=$(sed -n 's/^bad_commands //p' "$1")
    env=$(sed -n 's/^envelope_violations //p' "$1")
    [ "$ex" = "$2" ] && [ "$bad" = "$3" ] && [ "$env" = "$4" ] ||
        fail "$1: exchanges $ex, bad_commands $bad, envelope_violations $env; want $2, $3 and $4"
}

start_frame emu --listen 127.0.0.1:0 --clock lockstep
fc=$(send_commands "$FRAME_PORT") || fail "client"
[ "$fc" = "90 10 90 10 17" ] || fail "emulator answered '$fc', want '90 10 90 10 17'"
stop_pid "$FRAME_PID"
check_counts "$FRAME_COUNTS" 1 3 3
grep -q "position_cmd = nan m: not finite or outside the stroke" "$T/emu.log" || fail "no warning in $T/emu.log"
ok "kneebench-frame counted 3 bad commands and 3 envelope violations of 5 requests, 1 exchange"
FRAME_COUNTS_FILES="" # sent on purpose: not this test's failure

start_hostile_frame hostile --counts "$T/hostile.counts"
fc=$(send_commands "$FRAME_PORT") || fail "client"
[ "$fc" = "90 10 90 10 17" ] || fail "hostile frame answered '$fc', want '90 10 90 10 17'"
stop_pid "$FRAME_PID"
FRAME_COUNTS_FILES=""
check_counts "$T/hostile.counts" 1 3 3
ok "hostile_frame.py counted the same"

# The exit trap of a test that let a bad command through fails it.
cat >"$T/child.sh" <<'EOF'
. "$KB_SRCDIR/tests/daemon_lib.sh"
start_frame child --listen 127.0.0.1:0 --clock lockstep
echo "$FRAME_PORT" >"$T/child.port"
read -r _ <"$T/child.go"
echo PASS
EOF
mkfifo "$T/child.go" "$T/child.port"
exec 6<>"$T/child.port"
TMPDIR="$T" bash "$T/child.sh" >"$T/child.out" 2>&1 &
CHILD=$!
MY_PIDS="$MY_PIDS $CHILD"
read -r -t 20 -u 6 cport || fail "child test never started its frame: $(cat "$T/child.out")"
exec 6<&-
send_commands "$cport" >/dev/null || fail "client"
echo go >"$T/child.go" # the child ends its test once the commands are in
wait $CHILD
rc=$?
forget_pid $CHILD
[ $rc -ne 0 ] && grep -q "FAIL: the frame received 3 commands non-finite" "$T/child.out" &&
    grep -q "FAIL: the frame received 3 commands outside the command envelope" "$T/child.out" ||
    fail "a test whose frame got 3 bad commands exited $rc: $(cat "$T/child.out")"
ok "daemon_lib.sh failed the test whose frame got them (exit $rc)"
echo PASS
