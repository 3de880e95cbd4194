#!/bin/bash
# frame_client_envelope — kneebench-frame counts envelope violations per client
# connection (--counts: client.N.* lines, N the order of connection, client.N.peer the
# client's ADDR:PORT), so a test whose own client also commands the frame (live_pause's
# "hand") can still hold the daemon's connection to zero. Each row: a fresh lockstep
# emulator (the clean world, no noise), two raw Modbus TCP clients A and B connected in
# that order, a script of FC 0x17 exchanges, and the violations each must be charged.
# Every command is measured on the frame's one commanded stream, the one the servo
# follows, and charged to the client that wrote it: a hand-over is measured from the
# frame's commanded position (and its history), not from the new writer's own last.
# The envelope: 0.5 m/s (1.383 mm a sample at 361.4 Hz), 25 m/s^2 (0.191 mm second
# difference); the first ENABLE after SAFE is measured from the actuator, two steps.
# Then the RTU link, one client.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1

# Legend of a script: steps separated by spaces, each CLIENT:WHAT with WHAT one of
#   (positions X in mm from where the actuator starts)
#   rX0,X1,N  N ENABLE commands from X0 to X1 mm, evenly spaced (X0 itself excluded)
#   eX        one ENABLE command at X mm
#   s         one SAFE command (position 0): the servo leaves position_cmd, not counted
#   ab        alternate: A at 0 mm, B at 10 mm, ENABLE, 4 times each (A first)
# WANT: the violations charged to A and to B.
#   name         | script                                   | want | why
read -r -d '' ROWS <<'TABLE'
alone_smooth   | A:r0,2,200 B:s                             | 0,0  | a ramp at 3.6 mm/s: inside
alone_step     | A:r0,2,200 A:e7 B:s                        | 1,0  | A steps 5 mm: A charged
hand_steps     | A:r0,2,200 A:s B:e0 B:r0,2,200 B:e7 A:s    | 0,1  | live_pause: B jogs after A's SAFE, then steps 5 mm
handover_jump  | A:r0,10,1000 B:e12.5                       | 0,1  | B takes over 2.5 mm from A's last command: B charged
handover_cont  | A:r0,10,1000 B:r10,12,200                  | 0,0  | B continues A's ramp: nothing
interleaved    | ab                                         | 3,4  | each own stream still, the servo stepped 10 mm every exchange
TABLE

# run_row SCRIPT PORT: the exchanges; prints "A_PEER B_PEER" (each client's ADDR:PORT).
run_row() {
    "$PY" - "$1" "$2" <<'EOF'
import socket, struct, sys
script, port = sys.argv[1].split(), int(sys.argv[2])
cl = {k: socket.create_connection(("127.0.0.1", port)) for k in "AB"}
tid = [0]
def request(k, pdu):
    tid[0] += 1
    cl[k].sendall(struct.pack(">HHHB", tid[0] & 0xFFFF, 0, len(pdu) + 1, 1) + pdu)
    ans = cl[k].recv(300)
    assert len(ans) > 8 and ans[7] == pdu[0], "client %s: answer %r" % (k, ans[:9])
    return ans[9:]
# the scripts' positions are from where the actuator starts (position, register 30)
home = struct.unpack(">f", request("A", struct.pack(">BHH", 3, 30, 2))[:4])[0]
def exchange(k, control, x_mm):
    regs = (control, 1, (tid[0] + 1) & 0xFFFF, 0) + struct.unpack(">HH", struct.pack(">f", home + x_mm / 1000.0))
    request(k, struct.pack(">BHHHHB6H", 0x17, 16, 22, 0, 6, 12, *regs))
for step in script:
    if step == "ab":
        for _ in range(4):
            exchange("A", 1, 0.0)
            exchange("B", 1, 10.0)
        continue
    k, what = step.split(":")
    if what == "s":
        exchange(k, 2, 0.0)
    elif what[0] == "e":
        exchange(k, 1, float(what[1:]))
    else:
        x0, x1, n = what[1:].split(",")
        x0, x1, n = float(x0), float(x1), int(n)
        for i in range(1, n + 1):
            exchange(k, 1, x0 + (x1 - x0) * i / n)
print(" ".join("%s:%d" % cl[k].getsockname() for k in "AB"))
EOF
}

# client_of FILE PEER KEY: the value of client.N.KEY for the client whose peer is PEER.
client_of() {
    awk -v peer="$2" -v key="$3" '
        { split($1, f, ".") }
        f[1] == "client" && f[3] == "peer" && $2 == peer { n = f[2] }
        f[1] == "client" && f[3] == key { v[f[2]] = $2 }
        END { if (n != "" && (n in v)) print v[n]; else exit 1 }' "$1"
}

rows=0
while IFS="|" read -r name script want why; do
    name=$(echo $name) script=$(echo $script) want=$(echo $want) why=$(echo $why)
    [ -n "$name" ] || continue
    start_frame "$name" --listen 127.0.0.1:0 --clock lockstep --clean
    peers=$(run_row "$script" "$FRAME_PORT") || fail "$name: the clients failed"
    stop_pid "$FRAME_PID"
    FRAME_COUNTS_FILES=${FRAME_COUNTS_FILES% "$FRAME_COUNTS"} # sent on purpose: checked here
    set -- $peers
    ga=$(client_of "$FRAME_COUNTS" "$1" envelope_violations) || fail "$name: no client.N lines for A ($1): $(tr '\n' ' ' <"$FRAME_COUNTS")"
    gb=$(client_of "$FRAME_COUNTS" "$2" envelope_violations) || fail "$name: no client.N lines for B ($2): $(tr '\n' ' ' <"$FRAME_COUNTS")"
    na=$(client_of "$FRAME_COUNTS" "$1" id) nb=$(client_of "$FRAME_COUNTS" "$2" id)
    [ "$na,$nb" = "1,2" ] || fail "$name: A, B are clients $na, $nb: want 1, 2 (the order of connection)"
    total=$(sed -n 's/^envelope_violations //p' "$FRAME_COUNTS")
    [ "$ga,$gb" = "$want" ] || fail "$name ($why): violations A,B = $ga,$gb; want $want: $(tr '\n' ' ' <"$FRAME_COUNTS")"
    [ "$total" = $((ga + gb)) ] || fail "$name: envelope_violations $total is not A's $ga + B's $gb"
    grep -q "client $([ "$ga" = 0 ] && echo 2 || echo 1) ([^)]*) commanded a step" "$T/$name.log" ||
        [ "$ga$gb" = 00 ] || fail "$name: the first violation is not logged naming its client: $(grep -i step "$T/$name.log")"
    ok "$name: A $ga, B $gb envelope violations (total $total): $why"
    rows=$((rows + 1))
done <<<"$ROWS"
[ "$rows" = 6 ] || fail "ran $rows rows of 6"

# The RTU link (--rtu, a pty) is one client, peer "rtu": two commands at the start, then a
# 10 mm step, charged to it.
start_frame rtu --rtu --clock lockstep --clean
"$PY" - "$FRAME_TTY" <<'EOF' || fail "rtu: the client failed"
import os, struct, sys, tty
fd = os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY)
tty.setraw(fd)
def crc(b):
    c = 0xFFFF
    for x in b:
        c ^= x
        for _ in range(8):
            c = (c >> 1) ^ 0xA001 if c & 1 else c >> 1
    return struct.pack("<H", c)
def reply():
    got = b""
    while len(got) < 49:  # unit, fc, count, 22 registers, CRC
        got += os.read(fd, 300)
    assert got[1] == 0x17, got[:3]
for seq, x in enumerate((0.005, 0.005, 0.015)):
    w = struct.unpack(">HH", struct.pack(">f", x))
    f = struct.pack(">BBHHHHB6H", 1, 0x17, 16, 22, 0, 6, 12, 1, 1, seq + 1, 0, *w)
    os.write(fd, f + crc(f))
    reply()
EOF
stop_pid "$FRAME_PID"
FRAME_COUNTS_FILES=${FRAME_COUNTS_FILES% "$FRAME_COUNTS"}
[ "$(client_of "$FRAME_COUNTS" rtu envelope_violations),$(client_of "$FRAME_COUNTS" rtu commands)" = 1,3 ] ||
    fail "rtu: want client.1.peer rtu with 3 commands, 1 violation: $(tr '\n' ' ' <"$FRAME_COUNTS")"
ok "rtu: the link is client 1 (rtu), charged 1 violation of 3 commands"
echo PASS
