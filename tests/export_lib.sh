# Shared by the export tests (sourced): a campaign with saved models, made quickly
# with the frame emulator (27 runs, the default world) and kneebench identify.
# Sets T (a private temporary directory, removed on exit), SRC, CC, STRICT.
T=$(mktemp -d "${TMPDIR:-/tmp}/kb-export.XXXXXX")
trap 'rm -rf "$T"' EXIT
SRC=${KB_SRCDIR:-..}
CC=${CC:-cc}
STRICT="-std=c99 -Wall -Wextra -pedantic -Werror -O2"
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
campaign() {
    ./kneebench-profile --out "$T/p" >/dev/null 2>&1
    ./kneebench-frame --generate "$T/c.h5" --plan "$T/p/profiles.h5" 2>/dev/null
    ./kneebench-identify -q --save "$T/c.h5" >/dev/null
}
# export_to DIR MODEL DIAL [OPTIONS...]: the C target, its complex twin and the reference
export_to() {
    d=$1 m=$2 s=$3
    shift 3
    ./kneebench-export "$T/c.h5" -q --model "$m" --dial "$s" --target c --out "$d" --reference "$d/ref.csv" "$@" >/dev/null
    ./kneebench-export "$T/c.h5" -q --model "$m" --dial "$s" --target c-complex --out "$d" "$@" >/dev/null
}
