"""The compiled interior-point method (fmu_controller/sdp_ipm.c) on seeded random SDPs:
tests/fuzz/ipm_fuzz.c (its comment lists the four kinds of instance and the checks) is compiled
with sdp_ipm.c into a temporary folder and run over a fixed set of seeds, as the FMUs compile it
(fast: every claim checked, and how often the method solves what it should) and under
AddressSanitizer and UBSan (slow). The long run is benchmarks/ipm_fuzz.sh."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from fmus.native.build import CFLAGS

ROOT = Path(__file__).resolve().parent.parent
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-g", "-O1", "-fno-omit-frame-pointer",
         "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]


def build(folder: Path, flags: list[str], solver: Path = ROOT / "fmu_controller" / "sdp_ipm.c") -> Path:
    """tests/fuzz/ipm_fuzz.c and ``solver`` compiled with gcc and ``flags`` into ``folder``."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("no gcc")
    exe = folder / "ipm_fuzz"
    harness = ROOT / "tests" / "fuzz" / "ipm_fuzz.c"
    subprocess.run([gcc, *flags, str(harness), str(solver), "-lm", "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    return exe


@pytest.fixture(scope="module")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The harness under AddressSanitizer and UBSan."""
    return build(tmp_path_factory.mktemp("ipm_fuzz"), FLAGS)


@pytest.fixture(scope="module")
def plain_harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The harness built as the native FMUs build sdp_ipm.c (fmus.native.build.CFLAGS)."""
    return build(tmp_path_factory.mktemp("ipm_fuzz_plain"), [*CFLAGS, "-Werror"])


def outcomes(text: str) -> dict[str, int]:
    """{outcome: count} of the harness's "solved 5, iteration limit 2, …"."""
    return {name: int(n) for name, n in (part.rsplit(" ", 1) for part in text.split(", "))}


def by_kind(stdout: str) -> dict[int, dict[str, int]]:
    """{kind: {outcome: count}} of the harness's lines for the instances at the default limit."""
    found = re.findall(r"^kind (\d) at the default limit: (.*)$", stdout, re.MULTILINE)
    return {int(kind): outcomes(rest) for kind, rest in found}


def run(exe: Path, first: int, count: int) -> subprocess.CompletedProcess[str]:
    env = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0", "UBSAN_OPTIONS": "print_stacktrace=1"}
    return subprocess.run([str(exe), str(first), str(count)], capture_output=True, text=True, env=env,
                          timeout=120)


def test_seeded_random_sdps_claims_and_what_is_solved(plain_harness: Path) -> None:
    """3000 seeds (≈ 0.6 s): every claim of the method checked (the harness's checks, bad inputs
    refused among them). At the default limit of 50 iterations, every strictly feasible,
    bounded instance (kind 0) is solved, 566 of 566 here (in 20 000 seeds 3780 of 3781: seed
    18528 ends in a numerical failure), and nearly every primal infeasible one (kind 1) is
    called likely infeasible, the verdict whose certificate the native core checks: 548 of 559
    here, the other 11 numerical failures. A method that still converges but loses its
    accuracy or its regularisation fails here first (a wrong Sturm count in the step to the
    boundary: 271 numerical failures of kind 0; δ added off the diagonal of ĜᵀĜ: 1; a wrong
    second-order term of the corrector: 1)."""
    out = run(plain_harness, 0, 3000)
    assert out.returncode == 0, out.stdout[-2000:]
    assert re.search(r"; 0 failed checks$", out.stdout.strip()), out.stdout[-2000:]
    kinds = by_kind(out.stdout)
    feasible, infeasible = kinds[0], kinds[1]
    assert sum(feasible.values()) > 500 and feasible["solved"] == sum(feasible.values()), feasible
    assert infeasible["solved"] == 0, infeasible
    assert infeasible["infeasible"] >= 0.95 * sum(infeasible.values()), infeasible


@pytest.mark.slow  # the sanitised build takes ~10 s on a loaded 2-core machine
def test_seeded_random_sdps_under_the_sanitisers(harness: Path) -> None:
    """2000 seeds (≈ 2 s unloaded): no sanitiser report, every claim of the method checked. The run
    meets each outcome (solved, iteration limit, likely infeasible, bad input), so that the
    seeds cover the paths that the checks are about."""
    out = run(harness, 0, 2000)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "ERROR: AddressSanitizer" not in out.stderr and "runtime error" not in out.stderr
    summary = out.stdout.strip().splitlines()[-1]
    counts = outcomes(summary.split(": ", 1)[1].split("; ")[0])
    for outcome in ("solved", "iteration limit", "infeasible", "bad input"):
        assert counts[outcome] > 0, summary
    assert re.search(r"; 0 failed checks$", summary), summary


@pytest.mark.slow
def test_the_harness_catches_an_out_of_bounds_read(harness: Path, tmp_path: Path) -> None:
    """The set-up is live: a copy of sdp_ipm.c that reads one entry past h must abort under
    the sanitiser on the first seed."""
    src = (ROOT / "fmu_controller" / "sdp_ipm.c").read_text()
    needle = "for (int i = 0; i < m; i++)\n        if (!isfinite(h[i])) return IPM_BAD_INPUT;"
    assert needle in src
    broken = tmp_path / "sdp_ipm_broken.c"
    broken.write_text(src.replace(needle, needle.replace("i < m", "i <= m"), 1))
    out = run(build(tmp_path, FLAGS, broken), 0, 5)
    assert out.returncode != 0 and "heap-buffer-overflow" in out.stderr
