#!/bin/bash
# code_shape — programs as outlines (issue 22, item 5): every program's main at most
# 60 lines, every other function at most 100, in the tree outside tests/. A function
# runs from the first line of its signature (at column 0) to its closing brace at
# column 0: .clang-format puts a function's braces there and every other brace inside.
# A function over its limit fails the test, named with its file and line, unless it is
# listed below; a listed one that has come within its limit fails too, so that the list
# only shrinks.
[ -n "${BASH_VERSION:-}" ] || exec bash "$0" "$@"
set -u
cd "${KB_SRCDIR:-.}" || exit 1
MAIN_MAX=60 FUNC_MAX=100

# Still too long (issue 22, item 5, not yet done): FILE:FUNCTION. Remove a line with
# the function's split; never add one.
KNOWN=""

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
    f=${at%%:*}
    max=$FUNC_MAX
    [ "$name" = main ] && max=$MAIN_MAX
    [ "$n" -gt "$max" ] || continue
    over=$((over + 1))
    case " $(echo $KNOWN) " in *" $f:$name "*)
        echo "known:    $at $name $n lines (limit $max)"
        continue ;;
    esac
    echo "FAIL $at: $name is $n lines, over $max: split it into named steps"
    bad=1
done < <(measure $files)
for k in $KNOWN; do
    f=${k%%:*} name=${k#*:}
    n=$(measure "$f" | awk -v f="$name" '$3 == f { print $1 }' | sort -rn | head -1)
    max=$FUNC_MAX
    [ "$name" = main ] && max=$MAIN_MAX
    if [ -z "$n" ] || [ "$n" -le "$max" ]; then
        echo "FAIL $k is listed as too long but is ${n:-gone}: take it off the KNOWN list"
        bad=1
    fi
done
echo "code_shape: $over function(s) over their limit (all listed: $([ $bad = 0 ] && echo yes || echo NO))"
exit $bad
