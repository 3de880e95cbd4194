#!/bin/bash
# code_shape — programs as outlines (issue 22, item 5): every program's main at most
# 60 lines, every other function at most 100, in the tree outside tests/. A function
# runs from the first line of its signature (at column 0) to its closing brace at
# column 0: .clang-format puts a function's braces there and every other brace inside.
# A function over its limit fails the test, named with its file and line: split it into
# named steps (as identify/diagnose.c and profiles/profile.c are) rather than list it.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
set -u
cd "${KB_SRCDIR:-.}" || exit 1
MAIN_MAX=60 FUNC_MAX=100

# LINES FILE:LINE NAME for each function definition of the files given.
measure() {
    awk 'FNR == 1 { sig = 0; infn = 0 }
         /^[A-Za-z_]/ && !/;[ \t]*$/ && !infn { sig = FNR; line = $0 }
         /^\{/ && sig && !infn { start = sig; name = line; sub(/\(.*/, "", name)
                                 n = split(name, w, /[ *]+/); name = w[n]; infn = 1; next }
         /^\}/ && infn { print FNR - start + 1, FILENAME ":" start, name; infn = 0; sig = 0 }' "$@"
}

files=$(find src common profiles acquisition identify fuzz bench -name '*.c' | sort)
[ -n "$files" ] || { echo "code_shape: no sources under ${KB_SRCDIR:-.}"; exit 1; }
bad=0 over=0
while read -r n at name; do
    max=$FUNC_MAX
    [ "$name" = main ] && max=$MAIN_MAX
    [ "$n" -gt "$max" ] || continue
    over=$((over + 1))
    echo "FAIL $at: $name is $n lines, over $max: split it into named steps"
    bad=1
done < <(measure $files)
echo "code_shape: $over function(s) over their limit"
exit $bad
