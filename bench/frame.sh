#!/bin/sh
# Frame emulator figures: --generate time for the 27-run campaign, and the FC 0x17
# write-and-read round trip against a lockstep kneebench-frame on loopback (all 27
# runs replayed as the daemon would). Prints figures, never judges them.
set -u
B=${KB_BUILDDIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
"$B/kneebench-profile" --out "$T/p" >/dev/null 2>&1 || { echo "kneebench profile failed"; exit 1; }
s=$(date +%s.%N)
"$B/kneebench-frame" --generate "$T/c.h5" --plan "$T/p/profiles.h5" 2>/dev/null || exit 1
e=$(date +%s.%N)
echo "generate 27 runs: $(echo "$e - $s" | bc) s"
mkfifo "$T/ready"
"$B/kneebench-frame" --listen 127.0.0.1:0 --clock lockstep --ready-fd 3 --log-level warn 3>"$T/ready" &
pid=$!
line=$(timeout 20 head -n 1 "$T/ready")
# (the replay also compares samples; the first ones differ here because this frame
# starts at its safe position, the generator at the first command)
"$B/tests/frame_replay" "${line#ready }" "$T/c.h5" 27 2>/dev/null | grep "round trip"
kill -TERM $pid
wait $pid
