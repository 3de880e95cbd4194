#!/bin/bash
# status_socket — kneebenchd's status socket and run directory against other users and
# misbehaving clients (issue 16), through the real daemon and the in-tree emulator. The
# daemon is told the frame is hardware (frame.kind), so it holds at the operator pause
# before run 1 until someone sends "continue": a continue that should be refused and
# was not shows as the run starting.
#
#  A. started under umask 000: the socket is 0600, the run directory 0700.
#  B. "continue\0junk", "continue\njunk": refused, the daemon still waits.
#  C. eight slow clients (a request's first bytes, never its end): the operator's
#     `kneebench status` answers eight times out of eight meanwhile.
#  D. uid nobody (setpriv; the test runs as root in CI): cannot connect at all, and with
#     the socket and directory opened up by hand (mode 0666 / 0711) is refused by its
#     credentials: "permission denied", no run started. With status.group naming its
#     group it may (and its --continue starts the run).
#  E. run directory a symlink, another uid's, or world-writable: exit 2 before the frame
#     is contacted; kneebench status refuses such a directory too (exit 2).
#  F. log file or pidfile a symlink: exit 2, the file it points to untouched.
#  G. a second kneebenchd on the first one's run directory (another campaign file):
#     refused with exit 2 naming the first one's pid, before the frame is contacted;
#     the first one's socket still answers and is still there.
# Parts D and the other-owner row of E need root (or setpriv to nobody): without it they
# are skipped with a note, the rest still runs. KB_STATUS_PARTS="B D" runs only those
# checks (the daemon is started under umask 000 in any case).
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
CL="$S/tests/status_clients.py"
part() { case " ${KB_STATUS_PARTS:-A B C D E F G} " in *" $1 "*) return 0 ;; esac; return 1; }
hex() { printf '%s' "$1" | od -An -tx1 | tr -d ' \n'; }
# ask SOCK TEXT(printf format): the raw answer of the daemon to those bytes.
ask() { "$PY" "$CL" ask "$1" "$(printf "$2" | od -An -tx1 | tr -d ' \n')"; }
state_of() { status_value "$1" state; }
# confirmations LOG: how many times the daemon took a continue.
confirmations() { grep -c "operator confirmed the dials F" "$1"; }

make_plan "$T/plan" --cycles 1 --hold 0.1
RUN=F000E090_normal
printf 'frame = { kind = "hardware"; };\n' >"$T/hw.conf"
start_frame frame --listen 127.0.0.1:0 --clock lockstep

# ---- A. umask 000 ----------------------------------------------------------------
RD=$T/rd
OLD_UMASK=$(umask)
umask 000
start_daemon daemon -c "$T/hw.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" \
    --runs "$RUN" -o "$T/c.h5" --run-dir "$RD" || fail "daemon did not start ($DAEMON_RC)"
umask "$OLD_UMASK"
SOCK=$RD/kneebenchd.sock
wait_operator "$SOCK"
mode=$(stat -c %a "$SOCK")
dmode=$(stat -c %a "$RD")
if part A; then
    [ "$mode" = 600 ] || fail "A: socket mode $mode under umask 000, want 600"
    [ "$dmode" = 700 ] || fail "A: run directory mode $dmode under umask 000, want 700"
    ok "A: under umask 000 the socket is $mode, the run directory $dmode"
fi

# ---- B. exact messages --------------------------------------------------------------
part B && for req in 'continue\0junk\n' 'continue\njunk' 'continue\0' 'continue \n'; do
    a=$(ask "$SOCK" "$req")
    case $a in error:*) ;; *) fail "B: '$req' answered '$a', want an error" ;; esac
    [ "$(state_of "$SOCK")" = waiting-for-operator ] || fail "B: '$req' made the daemon go on"
done
[ "$(confirmations "$T/daemon.log")" -eq 0 ] || fail "B: a malformed continue was taken"
part B && ok "B: malformed continues refused ('$(ask "$SOCK" 'continue\0junk\n')'), still waiting"

# ---- C. eight slow clients -------------------------------------------------------------
if part C; then
"$PY" "$CL" slow "$SOCK" 8 30 >"$T/slow.out" 2>&1 &
SLOW_PID=$!
MY_PIDS="$MY_PIDS $SLOW_PID"
wait_output "$T/slow.out" '^ready$' "$SLOW_PID" 200 "C: slow clients" "C: slow clients never connected"
answered=0
for n in 1 2 3 4 5 6 7 8; do
    "$B/kneebench-status" --socket "$SOCK" >"$T/op$n.txt" 2>&1 && grep -q '^state: ' "$T/op$n.txt" &&
        answered=$((answered + 1))
done
kill -0 "$SLOW_PID" 2>/dev/null || fail "C: the slow clients ended before the operator was done"
stop_pid "$SLOW_PID"
[ $answered -eq 8 ] || fail "C: $answered of 8 operator status requests answered beside 8 slow clients: $(cat "$T/op1.txt")"
ok "C: 8 of 8 operator requests answered beside 8 slow clients"
fi

# ---- D. another uid ----------------------------------------------------------------
AS_NOBODY=""
if part D && [ "$(id -u)" -eq 0 ] && setpriv --reuid=65534 --regid=65534 --clear-groups true 2>/dev/null; then
    AS_NOBODY="setpriv --reuid=65534 --regid=65534 --clear-groups"
fi
if [ -n "$AS_NOBODY" ]; then
    chmod 0711 "$T" # our own temporary directory: let nobody reach the run directory's door
    # nobody's client: the real program when nobody may run it, else the raw request.
    nobody_continue() {
        if $AS_NOBODY test -x "$B/kneebench-status"; then
            $AS_NOBODY "$B/kneebench-status" --socket "$SOCK" --continue 2>&1
        else
            $AS_NOBODY "$PY" - ask "$SOCK" "$(hex 'continue
')" <"$CL" 2>&1
        fi
    }
    out=$(nobody_continue)
    [ "$(state_of "$SOCK")" = waiting-for-operator ] || fail "D: nobody's continue was taken: $out"
    ok "D: nobody cannot reach the socket: $out"
    # Defence in depth: with the modes opened up by hand, the credentials still say no.
    chmod 0711 "$RD"
    chmod 0666 "$SOCK"
    out=$(nobody_continue)
    echo "$out" | grep -q "permission denied" || fail "D: nobody with the socket 0666 got: $out"
    a=$($AS_NOBODY "$PY" - ask "$SOCK" "$(hex 'status
')" <"$CL" 2>&1)
    case $a in "error: permission denied"*) ;; *) fail "D: nobody's status request answered: $a" ;; esac
    [ "$(state_of "$SOCK")" = waiting-for-operator ] || fail "D: nobody's continue started the run"
    grep -q "status socket: refused continue from a client: uid 65534" "$T/daemon.log" || fail "D: the refusal was not logged"
    chmod 0600 "$SOCK"
    chmod 0700 "$RD"
    ok "D: socket opened to all, nobody still refused: $out"
elif part D; then
    echo "note: D skipped: not root or no setpriv, so no other uid to try (needs root in CI)"
fi
# ---- G. a second daemon on the same run directory -------------------------------------
if part G; then
    printf 'reconnect = { give_up_s = 0.0; };\n' >"$T/g2.conf"
    "$B/kneebenchd" -f -c "$T/g2.conf" --frame 127.0.0.1:1 --plan "$T/plan/profiles.h5" \
        -o "$T/second.h5" --run-dir "$RD" >"$T/second.out" 2>&1
    rc=$?
    [ $rc -eq 2 ] || fail "G: second daemon on the run directory: exit $rc, want 2: $(cat "$T/second.out")"
    grep -q "in use by another kneebenchd (pid $DAEMON_PID)" "$T/second.out" ||
        fail "G: the refusal does not name the first daemon (pid $DAEMON_PID): $(cat "$T/second.out")"
    grep -q "frame unreachable" "$T/second.out" && fail "G: the second daemon contacted the frame"
    [ -S "$SOCK" ] && "$B/kneebench-status" --socket "$SOCK" >/dev/null 2>&1 ||
        fail "G: the first daemon's socket no longer answers after the attempt"
    ok "G: a second daemon on the run directory refused: $(head -1 "$T/second.out")"
fi
[ "$(confirmations "$T/daemon.log")" -eq 0 ] || fail "a refused continue was taken"

# The owner's continue is taken; the run records; exit 0.
"$B/kneebench-status" --socket "$SOCK" --continue >"$T/cont.out" 2>&1 || fail "owner's --continue: $(cat "$T/cont.out")"
wait_daemon
[ "$DAEMON_RC" -eq 0 ] || fail "daemon exit $DAEMON_RC after the owner's continue"
[ "$(confirmations "$T/daemon.log")" -eq 1 ] || fail "want exactly one continue taken (the owner's)"
[ ! -e "$SOCK" ] || fail "socket left behind at exit"
ok "the owner's continue, and only it, started the run; exit 0"

if [ -n "$AS_NOBODY" ]; then
    # status.group: the members of nobody's group (nogroup, gid 65534) may command.
    NOGROUP=$(getent group 65534 | cut -d: -f1)
    printf 'frame = { kind = "hardware"; };\nstatus = { group = "%s"; };\n' "$NOGROUP" >"$T/grp.conf"
    start_daemon grp -c "$T/grp.conf" --frame "127.0.0.1:$FRAME_PORT" --plan "$T/plan/profiles.h5" \
        --runs "$RUN" -o "$T/g.h5" --run-dir "$T/rdg" || fail "group daemon did not start ($DAEMON_RC)"
    SOCK=$T/rdg/kneebenchd.sock
    wait_operator "$SOCK"
    [ "$(stat -c '%a %g' "$SOCK")" = "660 65534" ] || fail "D: group socket is $(stat -c '%a %g' "$SOCK")"
    [ "$(stat -c '%a %g' "$T/rdg")" = "750 65534" ] || fail "D: group run dir is $(stat -c '%a %g' "$T/rdg")"
    out=$(nobody_continue)
    wait_daemon
    [ "$DAEMON_RC" -eq 0 ] && [ "$(confirmations "$T/grp.log")" -eq 1 ] ||
        fail "D: a member of status.group could not continue (exit $DAEMON_RC): $out"
    ok "D: with status.group = \"$NOGROUP\" (socket 660, run dir 750) nobody's continue is taken"
fi

part E || part F || { echo PASS; exit 0; }
# ---- E. run directories not ours -------------------------------------------------------
# The frame address has nothing behind it and give_up_s is 0: a daemon that got past
# the run directory would exit 4 (frame unreachable), not 2.
printf 'reconnect = { give_up_s = 0.0; };\n' >"$T/nf.conf"
refused() { # NAME WHAT [daemon options]: exit 2 and a message containing WHAT
    local name=$1 what=$2
    shift 2
    "$B/kneebenchd" -f -c "$T/nf.conf" --frame 127.0.0.1:1 --plan "$T/plan/profiles.h5" \
        -o "$T/$name.h5" "$@" >"$T/$name.out" 2>&1
    local rc=$?
    [ $rc -eq 2 ] || fail "E/F $name: exit $rc, want 2: $(cat "$T/$name.out")"
    grep -q -- "$what" "$T/$name.out" || fail "E/F $name: no '$what' in: $(cat "$T/$name.out")"
    grep -q "frame unreachable" "$T/$name.out" && fail "E/F $name: the frame was contacted"
    ok "E/F $name refused: $(head -1 "$T/$name.out")"
}
if part E; then
mkdir -p "$T/real-rd"
ln -s "$T/real-rd" "$T/link-rd"
refused rd-link "symbolic link" --run-dir "$T/link-rd"
mkdir -m 0777 "$T/open-rd"
chmod 0777 "$T/open-rd"
refused rd-open "writable by group or others" --run-dir "$T/open-rd"
"$B/kneebench-status" --run-dir "$T/open-rd" >"$T/st-open.out" 2>&1
[ $? -eq 2 ] && grep -q "not ours" "$T/st-open.out" || fail "E: kneebench status used a world-writable run dir: $(cat "$T/st-open.out")"
if [ "$(id -u)" -eq 0 ]; then
    mkdir -m 0700 "$T/nobody-rd"
    chown 65534:65534 "$T/nobody-rd"
    refused rd-nobody "owned by uid 65534" --run-dir "$T/nobody-rd"
    "$B/kneebench-status" --run-dir "$T/nobody-rd" >"$T/st-nobody.out" 2>&1
    [ $? -eq 2 ] && grep -q "owned by uid 65534" "$T/st-nobody.out" ||
        fail "E: kneebench status used another user's run dir: $(cat "$T/st-nobody.out")"
    ok "E: kneebench status refuses another user's run dir"
else
    echo "note: E's other-owner row skipped: only root can make a directory of another uid"
fi
fi
part F || { echo PASS; exit 0; }

# ---- F. symlinked log and pidfile -----------------------------------------------------
mkdir -m 0700 "$T/own-rd"
: >"$T/victim"
ln -s "$T/victim" "$T/own-rd/kneebenchd.log"
refused log-link "log file .*symbolic link" --run-dir "$T/own-rd" --log "$T/own-rd/kneebenchd.log"
ln -s "$T/victim" "$T/own-rd/kneebenchd.pid"
"$B/kneebenchd" -f -c "$T/nf.conf" --frame 127.0.0.1:1 --plan "$T/plan/profiles.h5" -o "$T/pid.h5" \
    --run-dir "$T/own-rd" --pidfile "$T/own-rd/kneebenchd.pid" >"$T/pid.out" 2>&1
rc=$?
[ $rc -ne 0 ] && grep -q "pidfile .*symbolic link" "$T/pid.out" || fail "F: symlinked pidfile: exit $rc: $(cat "$T/pid.out")"
[ ! -s "$T/victim" ] || fail "F: the daemon wrote through a symlink: $(cat "$T/victim")"
ok "F: symlinked pidfile refused (exit $rc); the file they point to is untouched"
echo PASS
