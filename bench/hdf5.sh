#!/bin/sh
# HDF5 writing through the daemon's recorder (production chunking, shuffle+deflate,
# SWMR): samples per second at the default flush interval (every 90 samples = 0.25 s
# at 361.4 Hz) and with rare flushes. Target context: real time needs 361.4 samples/s.
set -u
B=${KB_BUILDDIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
for every in 90 4096; do
    best=""
    for rep in 1 2 3; do
        out=$("$B/bench/bench_record" "$T/r.h5" $((every == 90 ? 100000 : 400000)) $every) || { echo "bench_record failed"; exit 1; }
        rate=$(echo "$out" | sed -n 's/.*s, \([0-9]*\) samples\/s.*/\1/p')
        if [ -z "$best" ] || [ "$rate" -gt "$best" ]; then best=$rate; line=$out; fi
        rm -f "$T/r.h5"
    done
    echo "hdf5 write (best of 3): $line"
done
