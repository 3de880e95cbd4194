#!/bin/bash
# kneebench demo — the whole campaign on the in-tree emulator (kneebench-demo(1)):
#   profile -> emulator -> kneebenchd records all 27 runs into one campaign file -> summary
# and whatever later steps are listed in STEPS.
#
# Adding a step: write a function step_NAME (it may use $OUT, $CAMPAIGN, $PLAN, $KB and
# the helpers below; return non-zero to fail the demo) and append NAME to STEPS.
set -euo pipefail

STEPS="profile frame acquire summary identify diagnose report"

usage() {
    cat <<EOF
usage: kneebench demo [--out DIR] [--realtime] [--runs ID,ID...] [--seed N] [--http ADDR]
Run the whole campaign on the frame emulator: $STEPS.

  --out DIR       where everything goes (default: ./out)
  --realtime      emulator on a real-time clock, paced at the frame rate (about 3 minutes);
                  default: lockstep, as fast as the exchanges go (a few seconds)
  --runs LIST     record only these runs (comma-separated run ids)
  --seed N        emulator noise seed
  --steps LIST    run only these steps, in their order (comma-separated names)
  --http ADDR     watch it in a browser: the daemon's live view on ADDR
                  (e.g. 127.0.0.1:8080; best with --realtime)
  -h, --help, --version

Outputs: DIR/profiles.h5 (plan), DIR/campaign.h5, DIR/summary.txt, DIR/kneebenchd.log,
DIR/frame.log, plus whatever later steps write.
Exit: 0 ok; otherwise the exit code of the step that failed (see kneebenchd(8)).
EOF
}

OUT=out
CLOCK=lockstep
RUNS=""
SEED=""
HTTP=""
while [ $# -gt 0 ]; do
    case "$1" in
    --out) OUT=${2:?--out needs a directory}; shift 2 ;;
    --out=*) OUT=${1#--out=}; shift ;;
    --realtime) CLOCK=realtime; shift ;;
    --runs) RUNS=${2:?--runs needs a list}; shift 2 ;;
    --seed) SEED=${2:?--seed needs a number}; shift 2 ;;
    --http) HTTP=${2:?--http needs HOST:PORT}; shift 2 ;;
    --steps)
        want=" $(echo "${2:?--steps needs a list}" | tr ',' ' ') "
        for w in $want; do
            case " $STEPS " in *" $w "*) ;; *) echo "kneebench-demo: no step '$w' (steps: $STEPS)" >&2; exit 2 ;; esac
        done
        sel=""
        for st in $STEPS; do case "$want" in *" $st "*) sel="$sel $st" ;; esac; done
        STEPS=${sel# }
        shift 2 ;;
    -h|--help) usage; exit 0 ;;
    --version) echo "kneebench-demo (kneebench) @VERSION@"; exit 0 ;;
    *) echo "kneebench-demo: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
    esac
done

# The programs next to this one (build tree or install directory).
KB=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
PLAN=$OUT/profiles.h5
CAMPAIGN=$OUT/campaign.h5
FRAME_PID=""

say() { printf '\n== %s\n' "$*"; }
cleanup() {
    if [ -n "$FRAME_PID" ]; then
        kill "$FRAME_PID" 2>/dev/null || true
        wait "$FRAME_PID" 2>/dev/null || true
    fi
    rm -f "$OUT/.frame.ready"
}
trap cleanup EXIT

step_profile() {
    say "profile: 27 cylinder displacement profiles -> $PLAN"
    "$KB/kneebench-profile" --out "$OUT"
}

step_frame() {
    say "frame: the emulated load frame ($CLOCK clock)"
    local fifo=$OUT/.frame.ready line
    rm -f "$fifo"
    mkfifo "$fifo"
    exec 7<>"$fifo"
    "$KB/kneebench-frame" --listen 127.0.0.1:0 --clock "$CLOCK" ${SEED:+--seed "$SEED"} \
        --ready-fd 3 3>"$fifo" >>"$OUT/frame.log" 2>&1 &
    FRAME_PID=$!
    if ! read -r -t 30 -u 7 line; then
        echo "kneebench-demo: the emulator did not start (see $OUT/frame.log)" >&2
        return 1
    fi
    exec 7<&-
    FRAME_PORT=${line#ready }
    echo "emulator pid $FRAME_PID listening on 127.0.0.1:$FRAME_PORT"
}

# The demo owns DIR (it rewrites the plan too): a campaign.h5 from an earlier demo is
# replaced (--overwrite), where kneebenchd alone refuses an existing file.
step_acquire() {
    say "acquire: kneebenchd drives the frame through the plan -> $CAMPAIGN"
    local rc=0
    case "$HTTP" in
    "") ;;
    *:0) echo "live view: kneebenchd picks a free port and logs it in $OUT/kneebenchd.log" ;;
    *) echo "live view: open http://$HTTP/ in a browser" ;;
    esac
    "$KB/kneebenchd" --foreground --no-pause --frame "127.0.0.1:$FRAME_PORT" --plan "$PLAN" \
        --out "$CAMPAIGN" --overwrite --run-dir "$OUT/run" --log "$OUT/kneebenchd.log" \
        --summary "$OUT/summary.txt" ${RUNS:+--runs "$RUNS"} ${HTTP:+--http "$HTTP"} \
        --meta specimen.model="emulated S-N-S (kneebench frame)" --meta test.frame="kneebench frame, $CLOCK clock" \
        --meta test.operator="kneebench demo" || rc=$?
    if [ $rc -ne 0 ]; then
        echo "kneebench-demo: kneebenchd failed (exit $rc); last lines of $OUT/kneebenchd.log:" >&2
        tail -n 5 "$OUT/kneebenchd.log" >&2
        return $rc
    fi
    kill "$FRAME_PID" 2>/dev/null || true
    wait "$FRAME_PID" 2>/dev/null || true
    FRAME_PID=""
}

step_summary() {
    say "summary"
    cat "$OUT/summary.txt"
}

# identify (issue 4): thesis Tables 1-4 for the emulated campaign, with the thesis's own
# numbers under ours; models saved into the campaign; figure-11 and figure-14 plots.
step_identify() {
    say "identify: the 2-phase and 4-phase models, thesis Tables 1-4 -> $OUT/identify.txt"
    "$KB/kneebench-identify" -q --compare-thesis --save --plot "$OUT/identify" "$CAMPAIGN" | tee "$OUT/identify.txt"
    "$KB/kneebench-identify" -q --format json "$CAMPAIGN" >"$OUT/identify.json"
    "$KB/kneebench-moment" -q --plot "$OUT/identify/moment-fig14.png" --csv "$OUT/identify/moment.csv" \
        "$CAMPAIGN" >"$OUT/identify/moment.txt"
    echo "plots: $OUT/identify/F*.png (measured against predicted force, thesis figure 11),"
    echo "       $OUT/identify/moment-fig14.png (knee moment, 2-phase against 4-phase, thesis figure 14)"
}

# diagnose (issue 5): what the 4-phase model gets wrong on the emulated campaign, the
# physical causes (SPEC §7) with parameters and held-out gain, the extended model;
# saved into the campaign under /diagnoses/4phase, figures per run.
step_diagnose() {
    say "diagnose: what the 4-phase model gets wrong, the causes, the gain -> $OUT/diagnose.txt"
    "$KB/kneebench-diagnose" -q --save --plot "$OUT/diagnose" "$CAMPAIGN" | tee "$OUT/diagnose.txt"
    "$KB/kneebench-diagnose" -q --json "$CAMPAIGN" >"$OUT/diagnose.json"
    echo "plots: $OUT/diagnose/*.png (measured, base and extended force; residual against gait phase)"
}

# report (issue 15): everything above in one self-contained HTML file (and a PDF when
# Chromium is installed).
step_report() {
    say "report: one self-contained HTML report -> $OUT/report.html"
    local pdf=""
    [ -x /usr/bin/chromium ] || [ -n "${KB_CHROMIUM:-}" ] && pdf=--pdf
    "$KB/kneebench-report" -q "$CAMPAIGN" -o "$OUT/report.html" $pdf
    echo "open $OUT/report.html in a browser${pdf:+ (and $OUT/report.pdf)}"
}

for step in $STEPS; do
    "step_$step" || exit $?
done
say "done: $CAMPAIGN"
