# daemon_lib.sh — shared by the daemon's end-to-end tests (bash; sourced).
# Starts the in-tree emulator, the pymodbus frame and kneebenchd with readiness read
# from a pipe (never a sleep), and stops only the pids it started.
set -u
B=${KB_BUILDDIR:-.}
S=${KB_SRCDIR:-.}
T=${TMPDIR:-/tmp}
# Debian's python (python3-h5py, python3-pymodbus), whatever python3 comes first in PATH.
PY=${KB_PYTHON:-/usr/bin/python3}
MY_PIDS=""
FRAME_COUNTS_FILES="" # every emulator started writes its counts there at exit
HAND_CLIENTS=""       # COUNTS=ADDR:PORT of a test's own commanding clients (hand_client)
# hand_client COUNTS PEER: the client at PEER (its ADDR:PORT) of the frame writing COUNTS
# is the test's own, which may command anything: the exit check below leaves out what
# kneebench-frame charged to it (its client.N lines) and holds every other client to 0.
hand_client() { HAND_CLIENTS="$HAND_CLIENTS $1=$2"; }
# frame_count FILE KEY: the total KEY of a counts file less what it charged to hand clients.
frame_count() {
    local h hands=""
    for h in $HAND_CLIENTS; do [ "${h%%=*}" = "$1" ] && hands="$hands ${h#*=}"; done
    awk -v key="$2" -v hands="$hands" '
        BEGIN { n = split(hands, h, " "); for (i = 1; i <= n; i++) hand[h[i]] = 1 }
        $1 == key { total = $2 }
        { split($1, p, ".") }
        p[1] == "client" && p[3] == "peer" && ($2 in hand) { mine[p[2]] = 1 }
        p[1] == "client" && p[3] == key { per[p[2]] = $2 }
        END { for (c in mine) total -= per[c]; print total + 0 }' "$1"
}
cleanup() {
    local rc=$? f bad
    for p in $MY_PIDS; do
        kill "$p" 2>/dev/null
        wait "$p" 2>/dev/null
    done
    # No test may make the daemon send a command that is not finite or is outside the
    # stroke (issue 16), or outside the command envelope (issue 20): the frames count
    # them from their side (kneebench-frame and hostile_frame.py --counts), kneebench-frame
    # per client, so that a test's own client (hand_client) is not the daemon.
    for f in $FRAME_COUNTS_FILES; do
        [ -f "$f" ] || continue # killed by SIGKILL, or never started: no counts
        bad=$(frame_count "$f" bad_commands)
        if [ "${bad:-0}" != 0 ]; then
            echo "FAIL: the frame received $bad commands non-finite or outside its stroke ($f)"
            rc=1
        fi
        bad=$(frame_count "$f" envelope_violations)
        if [ "${bad:-0}" != 0 ]; then
            echo "FAIL: the frame received $bad commands outside the command envelope ($f: $(tr '\n' ' ' <"$f"))"
            rc=1
        fi
    done
    exit $rc
}
trap cleanup EXIT
fail() {
    echo "FAIL: $*"
    for f in "$T"/*.log; do [ -f "$f" ] && { echo "--- $f"; tail -n 20 "$f"; }; done
    exit 1
}

# playwright_ready: playwright-core, pinned by tests/live/package-lock.json, installed in
# NODE_DIR=$B/tests/live-node (never in git), reinstalled only when the lock file
# changes. Under a lock: run-tests runs two tests at a time, and the live view's and
# the report's tests installing into one folder at once would collide.
playwright_ready() {
    NODE_DIR="$B/tests/live-node"
    mkdir -p "$NODE_DIR"
    (
        flock 9
        if ! cmp -s "$S/tests/live/package-lock.json" "$NODE_DIR/package-lock.json" ||
            [ ! -f "$NODE_DIR/node_modules/playwright-core/package.json" ]; then
            cp "$S/tests/live/package.json" "$S/tests/live/package-lock.json" "$NODE_DIR/" &&
                cd "$NODE_DIR" && { npm ci --offline --no-audit --no-fund >"$T/npm.log" 2>&1 ||
                npm ci --no-audit --no-fund >>"$T/npm.log" 2>&1; }
        fi
    ) 9>"$NODE_DIR.lock" || fail "npm ci failed: $(tail -5 "$T/npm.log" 2>/dev/null)"
}
ok() { echo "ok: $*"; }
forget_pid() { MY_PIDS=$(echo " $MY_PIDS " | sed "s/ $1 / /"); }

# make_plan DIR [profile options]: the 27-run plan from kneebench profile.
make_plan() {
    local d=$1
    shift
    "$B/kneebench-profile" --out "$d" "$@" >"$T/profile.log" 2>&1 || fail "kneebench profile failed"
    [ -f "$d/profiles.h5" ] || fail "no $d/profiles.h5"
}

# ready_pipe NAME: a new FIFO $T/NAME.ready for a frame's ready line, held open
# read-write on fd 7 so that neither end's open blocks; sets READY_FIFO.
ready_pipe() {
    READY_FIFO="$T/$1.ready"
    rm -f "$READY_FIFO"
    mkfifo "$READY_FIFO"
    exec 7<>"$READY_FIFO"
}

# ready_line SECONDS WHAT: the ready line from fd 7 (closed after) into READY_LINE; fails
# with "WHAT not ready" when none comes within SECONDS.
ready_line() {
    read -r -t "$1" -u 7 READY_LINE || fail "$2 not ready"
    exec 7<&-
}

# start_frame NAME [frame options]: sets FRAME_PID, FRAME_PORT and FRAME_COUNTS (the
# file the emulator writes its counts to when it stops; checked at exit); with --rtu
# also FRAME_TTY, the pty's path (the ready line's "ready /dev/pts/N").
FRAME_STARTS=0
start_frame() {
    local name=$1
    shift
    ready_pipe "$name"
    FRAME_STARTS=$((FRAME_STARTS + 1))
    FRAME_COUNTS="$T/$name.$FRAME_STARTS.counts"
    FRAME_COUNTS_FILES="$FRAME_COUNTS_FILES $FRAME_COUNTS"
    "$B/kneebench-frame" --ready-fd 3 --counts "$FRAME_COUNTS" "$@" 3>"$READY_FIFO" >>"$T/$name.log" 2>&1 &
    FRAME_PID=$!
    MY_PIDS="$MY_PIDS $FRAME_PID"
    ready_line 20 "frame $name"
    FRAME_PORT=${READY_LINE#ready }
    [ -n "$FRAME_PORT" ] || fail "frame $name: bad ready line '$READY_LINE'"
    FRAME_TTY=""
    case $FRAME_PORT in /*) FRAME_TTY=$FRAME_PORT ;; esac
}

# start_pyframe NAME [options]: the pymodbus frame; sets FRAME_PID and FRAME_PORT.
start_pyframe() {
    local name=$1
    shift
    ready_pipe "$name"
    "$PY" "$S/tests/pymodbus_frame.py" "$@" >"$READY_FIFO" 2>>"$T/$name.log" &
    FRAME_PID=$!
    MY_PIDS="$MY_PIDS $FRAME_PID"
    ready_line 30 "pymodbus frame"
    FRAME_PORT=${READY_LINE#port }
}

# start_hostile_frame NAME [hostile_frame.py options]: the frame that misbehaves on cue
# (tests/hostile_frame.py; pass --counts FILE to learn what it was sent); sets FRAME_PID
# and FRAME_PORT.
start_hostile_frame() {
    local name=$1
    shift
    ready_pipe "$name"
    "$PY" "$S/tests/hostile_frame.py" "$@" </dev/null >"$READY_FIFO" 2>>"$T/$name.log" &
    FRAME_PID=$!
    local prev=""
    for a in "$@"; do [ "$prev" = --counts ] && FRAME_COUNTS_FILES="$FRAME_COUNTS_FILES $a"; prev=$a; done
    MY_PIDS="$MY_PIDS $FRAME_PID"
    ready_line 20 "hostile frame $name"
    FRAME_PORT=${READY_LINE#ready }
    [ -n "$FRAME_PORT" ] || fail "hostile frame $name: bad ready line '$READY_LINE'"
}

stop_pid() {
    kill "$1" 2>/dev/null
    wait "$1" 2>/dev/null
    forget_pid "$1"
}

# start_daemon NAME [kneebenchd options]: runs kneebenchd --foreground, waits for
# "ready" on its --ready-fd; sets DAEMON_PID. Returns 1 (daemon exited) when it never
# became ready; DAEMON_RC then holds its exit code.
start_daemon() {
    local name=$1 fifo="$T/$1.dready" line
    shift
    rm -f "$fifo"
    mkfifo "$fifo"
    exec 8<>"$fifo"
    "$B/kneebenchd" --foreground --ready-fd 4 "$@" 4>"$fifo" >>"$T/$name.log" 2>&1 &
    DAEMON_PID=$!
    MY_PIDS="$MY_PIDS $DAEMON_PID"
    # The daemon closes its end when it is ready or exits; our own write end keeps the
    # fifo open, so poll for either: a line, or the process gone.
    # bash reads a pipe byte by byte, and a read that times out keeps what it got so
    # far in the variable (those bytes are gone from the pipe): accumulate across reads.
    local i=0 acc=""
    while :; do
        if read -r -t 0.2 -u 8 line; then
            acc=$acc$line
            [ "$acc" = ready ] && { exec 8<&-; return 0; }
            acc=""
        else
            acc=$acc$line
        fi
        if ! kill -0 "$DAEMON_PID" 2>/dev/null; then
            # A fast (lockstep) daemon may have said ready and finished since the read.
            if read -r -t 0.5 -u 8 line; then acc=$acc$line; fi
            if [ "$acc" = ready ]; then
                exec 8<&-
                return 0
            fi
            wait "$DAEMON_PID"
            DAEMON_RC=$?
            forget_pid "$DAEMON_PID"
            exec 8<&-
            return 1
        fi
        i=$((i + 1))
        [ $i -lt 150 ] || fail "daemon $name not ready within 30 s"
    done
}

wait_daemon() {
    wait "$DAEMON_PID"
    DAEMON_RC=$?
    forget_pid "$DAEMON_PID"
}

# status_value SOCKET KEY: one value from `kneebench status`.
status_value() {
    "$B/kneebench-status" --socket "$1" 2>/dev/null | sed -n "s/^$2: //p" | awk '{print $1}'
}

# wait_status SOCKET KEY MIN: until KEY >= MIN (bounded: 30 s).
wait_status() {
    local i=0 v
    while :; do
        v=$(status_value "$1" "$2")
        [ -n "$v" ] && [ "$v" -ge "$3" ] 2>/dev/null && return 0
        kill -0 "$DAEMON_PID" 2>/dev/null || fail "daemon exited while waiting for $2 >= $3"
        i=$((i + 1))
        [ $i -lt 600 ] || fail "status $2 never reached $3 (last: $v)"
        sleep 0.05 # bounded polling of the status socket
    done
}

# wait_operator SOCKET: until the daemon waits for the operator (bounded: 20 s).
wait_operator() {
    local i=0
    until [ "$(status_value "$1" state)" = waiting-for-operator ]; do
        kill -0 "$DAEMON_PID" 2>/dev/null || fail "daemon exited before the operator pause"
        i=$((i + 1)); [ $i -lt 400 ] || fail "no operator pause"
        sleep 0.05 # bounded polling of the status socket
    done
}

# wait_output FILE RE PID TRIES GONE LATE: until FILE, the output of the background
# process PID, has a line matching RE (polled every 0.05 s, at most TRIES times). Fails
# with "GONE: <what FILE holds>" when PID ends first, with LATE when the bound runs out.
wait_output() {
    local i=0
    until grep -q "$2" "$1"; do
        kill -0 "$3" 2>/dev/null || fail "$5: $(cat "$1")"
        i=$((i + 1)); [ $i -lt "$4" ] || fail "$6"
        sleep 0.05 # bounded polling of the process's output
    done
}

# url_of LOG: the live view's address the daemon logged ("live view at http://HOST:PORT/").
url_of() { sed -n 's/.*live view at \(http:[^ ]*\).*/\1/p' "$1" | tail -1; }
# live_url LOG: URL set to that address, or the test fails naming LOG
live_url() {
    URL=$(url_of "$1")
    [ -n "$URL" ] || fail "the daemon logged no live view address ($1)"
}

# record_lockstep NAME WORLD CONFIG: one lockstep recording of $T/plan into $T/NAME.h5
# through the emulator with WORLD; DAEMON_RC its exit (a refusal at start too),
# FRAME_STATE the frame's "status position run" when it ended (read_frame).
record_lockstep() {
    start_frame "frame_$1" --listen 127.0.0.1:0 --clock lockstep --world "$2"
    start_daemon "daemon_$1" --lockstep --no-pause -c "$3" --frame "127.0.0.1:$FRAME_PORT" \
        --plan "$T/plan/profiles.h5" -o "$T/$1.h5" --run-dir "$T/rd_$1" || true
    [ -z "${DAEMON_PID:-}" ] || ! kill -0 "$DAEMON_PID" 2>/dev/null || wait_daemon
    FRAME_STATE=$(read_frame "$FRAME_PORT")
    stop_pid "$FRAME_PID"
}

# read_frame PORT: the emulator's measurement block via an independent Modbus client
# (pymodbus): prints "status position run".
read_frame() {
    "$PY" - "$1" <<'EOF'
import struct, sys
from pymodbus.client import ModbusTcpClient
c = ModbusTcpClient("127.0.0.1", port=int(sys.argv[1]))
c.connect()
r = c.read_holding_registers(16, 22, slave=1)
regs = r.registers
pos = struct.unpack(">f", struct.pack(">HH", regs[14], regs[15]))[0]
print(regs[0], "%.6f" % pos, regs[3])
c.close()
EOF
}

# start_coupler NAME [pymodbus_coupler.py options]: the pymodbus I/O coupler (issue 24);
# sets FRAME_PID and FRAME_PORT.
start_coupler() {
    local name=$1
    shift
    ready_pipe "$name"
    "$PY" "$S/tests/pymodbus_coupler.py" "$@" >"$READY_FIFO" 2>>"$T/$name.log" &
    FRAME_PID=$!
    local prev=""
    for a in "$@"; do [ "$prev" = --counts ] && FRAME_COUNTS_FILES="$FRAME_COUNTS_FILES $a"; prev=$a; done
    MY_PIDS="$MY_PIDS $FRAME_PID"
    ready_line 30 "pymodbus coupler"
    FRAME_PORT=${READY_LINE#port }
}

# leak_world BASE SPAN — the seeded leak of the alarm tests (live_alarm.sh,
# live_alarm_rules.sh, live_pause.sh): SEED (KB_SEED, or drawn and printed), PHASE (one
# of the three phases with a damping, from the seed), AT (the leak's cycle, BASE + SEED %
# SPAN), C (that phase's damping in thesis Table 2 at F090E090), T0 (the leak's time,
# just before cycle AT begins) and $T/leak.world: sensor noise and a wear step of -30 %
# of C at T0. Only the world file reaches the emulator; the daemon reads none of it.
leak_world() {
    SEED=${KB_SEED:-$(od -An -N2 -tu2 /dev/urandom | tr -d ' ')}
    echo "seed $SEED"
    PHASE=$(echo stance_flexion swing_flexion extension | cut -d' ' -f$((SEED % 3 + 1)))
    AT=$(($1 + SEED % $2))
    C=$(awk -F, -v ph="$PHASE" '$1 == 90 && $2 == 90 && $3 == ph { print $6 }' \
        "$S/src/data/thesis-table2-4phase.csv")
    [ -n "$C" ] || fail "no table value for $PHASE"
    T0=$("$PY" -c "print((181 + $AT * 412) / 361.4 - 1e-6)")
    printf 'seed = %s;\nnoise = { position = 1e-6; force = 2.0; };\neffects = { wear = { dc = %s; phases = ["%s"]; t0 = %s; }; };\n' \
        "$SEED" "$("$PY" -c "print(-0.3 * $C)")" "$PHASE" "$T0" >"$T/leak.world"
}
