#!/usr/bin/env bash
# The long fuzzing run of the compiled interior-point method (fmu_controller/sdp_ipm.c) under
# AddressSanitizer and UBSan, on demand (tests/test_ipm_fuzz.py runs 2000 seeds in the suite):
#
#   benchmarks/ipm_fuzz.sh [COUNT] [FIRST_SEED]      (defaults 1000000 and 0)
#
# tests/fuzz/ipm_fuzz.c says what the seeds draw and what is checked; the run stops at the
# first failed check or sanitiser report and names the seed. About 1 ms a seed on one core.
set -euo pipefail
ROOT=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
COUNT=${1:-1000000}
FIRST=${2:-0}
DIR=$(mktemp -d /tmp/ipm_fuzz.XXXXXX)
trap 'rm -rf "$DIR"' EXIT
gcc -std=c99 -Wall -Wextra -pedantic -Werror -g -O1 -fno-omit-frame-pointer \
    -fsanitize=address,undefined -fno-sanitize-recover=all \
    "$ROOT/tests/fuzz/ipm_fuzz.c" "$ROOT/fmu_controller/sdp_ipm.c" -lm -o "$DIR/ipm_fuzz"
CHUNK=100000
seed=$FIRST
end=$((FIRST + COUNT))
while [ "$seed" -lt "$end" ]; do
  n=$(( end - seed < CHUNK ? end - seed : CHUNK ))
  ASAN_OPTIONS=detect_leaks=1 "$DIR/ipm_fuzz" "$seed" "$n"
  seed=$((seed + n))
done
