#!/bin/sh
# Build the native controller core with AddressSanitizer and UBSan and run it on a measured
# trajectory (default: the paper's run, recorded by the Python engine), failing on any report.
#
#   fmus/native/sanitize_core.sh [trajectory.txt [reference [cycles]]]
#   fmus/native/sanitize_core.sh --references strings.txt   (each line a reference string: all
#                                                          read and built, none may crash)
#
# trajectory.txt: lines "t x y phi v omega"; without it, it is recorded first with
# /work/venv/bin/python (or $PYTHON) from scenarios/paper_fig4.toml. reference: the String
# parameter "reference" (default: the eight). cycles: create/evaluate/free that many controllers
# first (default 1000), so that a leak shows.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
out=${TMPDIR:-/tmp}/mhhinf_sanitize.$$
mkdir -p "$out"
trap 'rm -rf "$out"' EXIT
cc=${CC:-cc}
"$cc" -std=c99 -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all \
    -Wall -Wextra -pedantic -Werror -I "$repo/fmu_controller" -I "$here/controller" \
    "$here/controller/mhhinf.c" "$here/controller/drive_core.c" -o "$out/drive_core" -lm
if [ "${1:-}" = "--references" ]; then
    ASAN_OPTIONS=detect_leaks=1:abort_on_error=0:exitcode=99 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
        "$out/drive_core" --references < "$2" > "$out/out.txt"
    echo "sanitised reference reader: $(wc -l < "$out/out.txt") strings, $(grep -c '^ok' "$out/out.txt") built, no report"
    exit 0
fi
traj=${1:-}
if [ -z "$traj" ]; then
    traj="$out/paper_fig4.txt"
    (cd "$repo" && "${PYTHON:-/work/venv/bin/python}" -c \
        "import sys; sys.path.insert(0, 'tests'); from test_native_core import write_trajectory; write_trajectory(*sys.argv[1:])" \
        scenarios/paper_fig4.toml "$traj")
fi
ASAN_OPTIONS=detect_leaks=1:abort_on_error=0:exitcode=99 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    "$out/drive_core" "${2:-}" "${3:-1000}" < "$traj" > "$out/out.txt"
echo "sanitised run: $(wc -l < "$out/out.txt") points, no report"
