#!/usr/bin/env bash
# Mutation testing of fmu_controller/ with mutmut (on demand; too slow for every CI run).
#
#   benchmarks/mutation.sh [REV] [OUT_DIR]
#
# REV (default HEAD) is exported with `git archive` into OUT_DIR (default a new /tmp/mutation.*),
# so that the run sees one commit and nothing of a working tree others edit. The compiled
# interior-point method is built there from that commit's sdp_ipm.c. mutmut (install it with
# `pip install -e '.[mutation]'`) then mutates the files of $MUTATE and runs, for each mutant,
# the fast tests of $TESTS that cover the mutated function, one worker (MUTMUT_CHILDREN),
# stopping after $MAX_TIME seconds (0: no limit). The score is
# (killed + timeout + segfault) / (those + survived + suspicious + no tests), mutants not
# reached left out, and is
# printed with the surviving mutants; `cd OUT_DIR && mutmut show NAME` shows one.
# Environment:
#   MUTATE    files to mutate (default: mh_hinf.py lmi.py linearisation.py config.py)
#   TESTS     test files (default below; the slow ones are deselected with -m "not slow")
#   MAX_TIME  seconds (default 0)
#   MUTANTS_FILE  a file of mutant names or fnmatch patterns, one a line (default: every mutant),
#             e.g. the survivors of an earlier run, to see which the tests now kill
#   MUTMUT_CHILDREN  workers (default 1: the machine is shared)
set -euo pipefail
ROOT=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
REV=${1:-HEAD}
OUT=${2:-$(mktemp -d /tmp/mutation.XXXXXX)}
PY=${PYTHON:-/work/venv/bin/python}
MUTATE=${MUTATE:-"fmu_controller/mh_hinf.py fmu_controller/lmi.py fmu_controller/linearisation.py fmu_controller/config.py"}
TESTS=${TESTS:-"tests/test_lmi.py tests/test_ipm.py tests/test_paper_scenario.py tests/test_solver_trouble.py tests/test_theorem1.py tests/test_policy.py tests/test_mh_hinf.py tests/test_linearisation.py tests/test_lmi_form_and_check.py"}
MAX_TIME=${MAX_TIME:-0}
CHILDREN=${MUTMUT_CHILDREN:-1}

mkdir -p "$OUT"
git -C "$ROOT" archive "$REV" | tar -x -C "$OUT"
cd "$OUT"
# as setup.py builds it (-O3 -std=c99), without pip
gcc -O3 -std=c99 -g0 -shared -fPIC -o fmu_controller/_sdp_ipm.abi3.so fmu_controller/sdp_ipm.c -lm
# mutmut runs pytest inside its own process: the suite's os._exit at the end of a session
# that loaded FMUs (tests/conftest.py, pytest_unconfigure) would end mutmut itself
printf '\n\ndef pytest_unconfigure(config):  # mutation run: no os._exit\n    pass\n' >> tests/conftest.py
selected=""
for t in $TESTS; do [ -f "$t" ] && selected="$selected    $t"$'\n'; done
{
  echo "[mutmut]"
  echo "source_paths = fmu_controller/"
  echo "only_mutate ="
  for f in $MUTATE; do echo "    $f"; done
  echo "also_copy ="
  for d in plant_models references fmus cosim scenarios build_fmu.py setup.py; do echo "    $d"; done
  echo "pytest_add_cli_args ="
  echo "    -m"
  echo "    not slow"
  echo "    -p"
  echo "    no:cacheprovider"
  echo "pytest_add_cli_args_test_selection ="
  printf "%s" "$selected"
} > setup.cfg
echo "mutation run of $REV in $OUT: $MUTATE"
names=()
if [ -n "${MUTANTS_FILE:-}" ]; then mapfile -t names < "$MUTANTS_FILE"; fi
start=$(date +%s)
if [ "$MAX_TIME" -gt 0 ]; then
  timeout --signal=INT "$MAX_TIME" "$PY" -m mutmut run --max-children "$CHILDREN" "${names[@]}" >mutmut.log 2>&1 || true
else
  "$PY" -m mutmut run --max-children "$CHILDREN" "${names[@]}" >mutmut.log 2>&1 || true
fi
echo "ran $(( $(date +%s) - start )) s"
"$PY" -m mutmut export-cicd-stats >/dev/null 2>&1 || true
"$PY" - <<'EOF'
import json
from pathlib import Path

stats = json.loads(Path("mutants/mutmut-cicd-stats.json").read_text())
caught = sum(stats.get(k, 0) for k in ("killed", "timeout", "segfault"))
tested = caught + sum(stats.get(k, 0) for k in ("survived", "suspicious", "no_tests"))
print(stats)
print(f"score: {caught} / {tested} = {100.0 * caught / max(tested, 1):.1f} % (not reached: {stats['total'] - tested})")
EOF
"$PY" -m mutmut results 2>/dev/null | grep -E "survived|suspicious" > survivors.txt || true
echo "survivors ($(wc -l < survivors.txt)): $OUT/survivors.txt"
