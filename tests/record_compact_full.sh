#!/bin/bash
# record_compact_full — the compaction at run end (kb_record.h) when the disk is full
# for its copy: the LD_PRELOAD shim (tests/libenospc.so) fails every write to
# FILE.compact~ with ENOSPC. The run must still end cleanly, the campaign file be kept
# as it was (uncompacted: the run's chunks as recorded, without filters) and readable,
# with every sample, and no copy left. Then the same recording without the shim
# compacts (deflated chunks, a smaller file): the case above really reached the
# compaction.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
. "${KB_SRCDIR:-.}/tests/daemon_lib.sh" || exit 1
SHIM="$B/tests/libenospc.so"
[ -f "$SHIM" ] || fail "no $SHIM"
export ASAN_OPTIONS="${ASAN_OPTIONS:+$ASAN_OPTIONS:}verify_asan_link_order=0"
N=20000
touch "$T/disk-is-full"
KB_ENOSPC_MATCH=".compact~" KB_ENOSPC_TRIGGER="$T/disk-is-full" LD_PRELOAD="$SHIM" \
    "$B/bench/bench_record" "$T/full.h5" $N 90 >"$T/full.log" 2>&1 || fail "recording with the copy's disk full: $(cat "$T/full.log")"
[ ! -e "$T/full.h5.compact~" ] || fail "the failed copy was left behind"
"$B/bench/bench_record" "$T/ok.h5" $N 90 >"$T/ok.log" 2>&1 || fail "recording: $(cat "$T/ok.log")"
full=$(stat -c %s "$T/full.h5")
ok=$(stat -c %s "$T/ok.h5")
[ "$full" -gt "$ok" ] || fail "no compaction was attempted: $full bytes (copy failed) against $ok (compacted)"
"$PY" - "$T/full.h5" "$T/ok.h5" $N <<'PYEOF' || fail "files"
import sys, h5py, numpy as np
a, b = (h5py.File(p, "r") for p in sys.argv[1:3])
n = int(sys.argv[3])
(ra,), (rb,) = list(a["runs"]), list(b["runs"])
for d in ("time", "position_cmd", "position", "force", "cycle", "phase", "flags", "host_time"):
    assert a["runs"][ra][d].shape == (n,), (d, a["runs"][ra][d].shape)
    assert np.array_equal(a["runs"][ra][d][:], b["runs"][rb][d][:]), d
    assert a["runs"][ra][d].compression is None, ("copy failed, yet compressed", d)
    assert b["runs"][rb][d].compression == "gzip", ("compacted, yet not compressed", d)
assert a["runs"][ra].attrs["status"] == "complete"
print("ok: uncompacted file intact (%d samples, every dataset equal to the compacted one's)" % n)
PYEOF
ok "copy failed: $full bytes kept as they were; with space: $ok bytes"
