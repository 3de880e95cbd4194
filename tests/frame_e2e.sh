#!/bin/sh
# End to end: kneebench-frame as a Modbus TCP server, read by Debian's mbpoll (a
# third-party client with its own float decoding) and replayed over FC 0x17 against
# the campaign the generator wrote for the same world (must be identical), then
# stopped by SIGTERM (and SIGINT) with a clean exit. Real time clock: two reads see it advance.
set -u
B=${KB_BUILDDIR:-.}
FRAME="$B/kneebench-frame"
T=${TMPDIR:-/tmp}
fail=0
pid=
command -v mbpoll >/dev/null 2>&1 || { echo "SKIP: mbpoll not installed (Debian package mbpoll)"; exit 77; }

cleanup() { [ -n "$pid" ] && kill "$pid" 2>/dev/null; }
trap cleanup EXIT

check() { # check WHAT GOT WANT
    if [ "$2" = "$3" ]; then echo "ok   $1: $2"; else echo "FAIL $1: got '$2', want '$3'"; fail=1; fi
}

# Start the frame; readiness comes through a FIFO (never a sleep): the frame writes
# "ready PORT" to fd 3 once listening and closes it; timeout bounds the wait.
start_frame() {
    rm -f "$T/ready"
    mkfifo "$T/ready"
    "$FRAME" --listen 127.0.0.1:0 --ready-fd 3 "$@" 3>"$T/ready" >"$T/frame.out" 2>"$T/frame.err" &
    pid=$!
    line=$(timeout 20 head -n 1 "$T/ready")
    port=${line#ready }
    case "$line" in
    "ready "[0-9]*) echo "frame pid $pid ready on port $port" ;;
    *) echo "FAIL: frame not ready: '$line'"; cat "$T/frame.err"; exit 1 ;;
    esac
}

stop_frame() { # stop_frame SIGNAL
    kill -"$1" "$pid"
    wait "$pid"
    rc=$?
    pid=
    check "exit status after SIG$1" "$rc" 0
    grep -q "stopping on signal" "$T/frame.err" && echo "ok   clean stop logged" ||
        { echo "FAIL: no clean stop in the log"; cat "$T/frame.err"; fail=1; }
}

# mbpoll prints "[REF]: <tab>VALUE" lines; keep the values.
mb() { mbpoll -m tcp -0 -1 -o 5 -p "$port" "$@" 127.0.0.1 | sed -n 's/^\[[0-9]*\]:[[:space:]]*//p'; }

cat >"$T/e2e.world" <<'EOF'
seed = 4711;
servo = { stroke_max = 0.04; safe_position = 0.0005; };
noise = { position = 1.0e-6; force = 8.0; };
effects = {
  force_lag = { tau = 0.003; };
  latch_delay = { tau = 0.02; };
  mains_hum = { a = 3.0; f = 50.0; };
};
EOF

"$FRAME" --generate "$T/gen.h5" --world "$T/e2e.world" || { echo "FAIL: --generate"; exit 1; }

start_frame --clock lockstep --world "$T/e2e.world"

check "magic (reg 65, hex)" "$(mb -r 65 -t 4:hex)" "0x4B42"
check "map version (reg 64)" "$(mb -r 64 -t 4)" "1"
check "clock mode lockstep (reg 80)" "$(mb -r 80 -t 3)" "1"
# f32 ABCD = big-endian word order for mbpoll (-B); values from the world file
check "stroke_max f32 (reg 72)" "$(mb -r 72 -t 4:float -B)" "0.04"
check "safe_position f32 (reg 68)" "$(mb -r 68 -t 3:float -B)" "0.0005"
check "rate f32 (reg 78)" "$(mb -r 78 -t 4:float -B)" "361.4"
# at rest at the safe position, with 1 µm sensor noise: within 10 µm
x=$(mb -r 30 -t 3:float -B)
check "initial position f32 (reg 30) near 0.0005 m ($x)" \
    "$(awk -v x="$x" 'BEGIN { print (x > 0.00049 && x < 0.00051) ? "yes" : "no" }')" yes

# Dials are writable, the measurement block is not.
mbpoll -m tcp -0 -1 -p "$port" -r 66 -t 4 127.0.0.1 -- 90 180 >/dev/null
check "dials written and read back" "$(mb -r 66 -c 2 -t 4 | tr '\n' ' ')" "90 180 "
if mbpoll -m tcp -0 -1 -p "$port" -r 30 -t 4 127.0.0.1 -- 1 >"$T/ro.out" 2>&1; then
    echo "FAIL: writing the measurement block was accepted"; fail=1
else
    echo "ok   write to read-only register refused: $(grep -i -m1 'illegal\|error' "$T/ro.out")"
fi
# A command write by FC 0x10 is echoed (run, seq) but does not advance the lockstep clock.
mbpoll -m tcp -0 -1 -p "$port" -r 0 -t 4 127.0.0.1 -- 0 9 1234 >/dev/null
check "run and seq echoed (regs 18-19)" "$(mb -r 18 -c 2 -t 4 | tr '\n' ' ')" "1234 9 "
check "sample counter still 0 (u32 reg 20)" "$(mb -r 20 -t 4:int -B)" "0"
mbpoll -m tcp -0 -1 -p "$port" -r 0 -t 4 127.0.0.1 -- 0 0 0 >/dev/null  # back to run 0

# Two runs through FC 0x17 must equal the generator's recording bit for bit, while a
# second client (mbpoll, a monitor) reads the frame at the same time: several clients
# are served at once and a monitor's reads never disturb a lockstep frame.
"$B/tests/frame_replay" "$port" "$T/gen.h5" 2 >"$T/replay.out" 2>&1 &
rpid=$!
reads=0
for i in 1 2 3 4 5 6 7 8; do
    v=$(mb -r 30 -c 2 -t 4:float -B | wc -l)
    [ "$v" = 2 ] && reads=$((reads + 1))
done
wait $rpid
rrc=$?
cat "$T/replay.out"
[ $rrc = 0 ] || { echo "FAIL: replay differs"; fail=1; }
check "monitor reads served during the replay" "$reads" 8
samples=$(mb -r 20 -t 4:int -B)
[ "$samples" -gt 4000 ] && echo "ok   lockstep sample counter after replay: $samples" ||
    { echo "FAIL: sample counter $samples after two runs"; fail=1; }
stop_frame TERM

# Real time: the frame clock (f64 at 22-25, read as 4 words) advances between reads.
start_frame --clock realtime --clean
check "clock mode realtime (reg 80)" "$(mb -r 80 -t 4)" "0"
c1=$(mb -r 22 -c 4 -t 4:hex | tr -d '\n')
c2=$(mb -r 22 -c 4 -t 4:hex | tr -d '\n')
[ "$c1" != "$c2" ] && echo "ok   real-time clock advances ($c1 -> $c2)" || { echo "FAIL: clock frozen at $c1"; fail=1; }
# A monitor's malformed request (FC 0x03 for 0 registers) is answered with an exception
# at once: libmodbus would sleep its response timeout (0.5 s) first, and the emulator,
# which serves every client from one loop, would leave the daemon unanswered that long.
/usr/bin/python3 - "$port" <<'PYEOF' || fail=1
import socket, sys, time
s = socket.create_connection(("127.0.0.1", int(sys.argv[1])))
worst = 0.0
for i in range(3):
    t = time.monotonic()
    s.sendall(bytes([0, i, 0, 0, 0, 6, 1, 3, 0, 0, 0, 0]))
    r = s.recv(64)
    worst = max(worst, time.monotonic() - t)
    if r[7:9] != bytes([0x83, 3]):
        print("FAIL: malformed read answered %s, want exception 0x83 code 3" % r.hex())
        sys.exit(1)
if worst >= 0.4:
    print("FAIL: exception for a malformed request took %.3f s (libmodbus's 0.5 s sleep)" % worst)
    sys.exit(1)
print("ok   malformed requests answered with exception 3 at once (worst %.1f ms)" % (1e3 * worst))
PYEOF
stop_frame INT

exit $fail
