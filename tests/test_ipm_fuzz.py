"""The compiled interior-point method (fmu_controller/sdp_ipm.c) under AddressSanitizer and
UBSan on seeded random SDPs: tests/fuzz/ipm_fuzz.c (its comment lists the four kinds of
instance and the checks) is compiled with sdp_ipm.c into a temporary folder and run over a
small fixed set of seeds. The long run is benchmarks/ipm_fuzz.sh."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-g", "-O1", "-fno-omit-frame-pointer",
         "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]


@pytest.fixture(scope="module")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("no gcc")
    exe = tmp_path_factory.mktemp("ipm_fuzz") / "ipm_fuzz"
    subprocess.run([gcc, *FLAGS, str(ROOT / "tests" / "fuzz" / "ipm_fuzz.c"),
                    str(ROOT / "fmu_controller" / "sdp_ipm.c"), "-lm", "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    return exe


def run(exe: Path, first: int, count: int) -> subprocess.CompletedProcess[str]:
    env = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0", "UBSAN_OPTIONS": "print_stacktrace=1"}
    return subprocess.run([str(exe), str(first), str(count)], capture_output=True, text=True, env=env,
                          timeout=120)


@pytest.mark.slow  # the sanitised build takes ~10 s on a loaded 2-core machine
def test_seeded_random_sdps_under_the_sanitisers(harness: Path) -> None:
    """2000 seeds (≈ 2 s unloaded): no sanitiser report, every claim of the method checked. The run
    meets each outcome (solved, iteration limit, likely infeasible, bad input), so that the
    seeds cover the paths that the checks are about."""
    out = run(harness, 0, 2000)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "ERROR: AddressSanitizer" not in out.stderr and "runtime error" not in out.stderr
    summary = out.stdout.strip().splitlines()[-1]
    counts = dict(part.rsplit(" ", 1) for part in summary.split(": ", 1)[1].split("; ")[0].split(", "))
    for outcome in ("solved", "iteration limit", "infeasible", "bad input"):
        assert int(counts[outcome]) > 0, summary
    assert summary.endswith("0 failed checks"), summary


@pytest.mark.slow
def test_the_harness_catches_an_out_of_bounds_read(harness: Path, tmp_path: Path) -> None:
    """The set-up is live: a copy of sdp_ipm.c that reads one entry past h must abort under
    the sanitiser on the first seed."""
    src = (ROOT / "fmu_controller" / "sdp_ipm.c").read_text()
    needle = "for (int i = 0; i < m; i++)\n        if (!isfinite(h[i])) return IPM_BAD_INPUT;"
    assert needle in src
    broken = tmp_path / "sdp_ipm_broken.c"
    broken.write_text(src.replace(needle, needle.replace("i < m", "i <= m"), 1))
    exe = tmp_path / "broken"
    subprocess.run(["gcc", *FLAGS, str(ROOT / "tests" / "fuzz" / "ipm_fuzz.c"), str(broken), "-lm", "-o",
                    str(exe)], check=True, capture_output=True)
    out = run(exe, 0, 5)
    assert out.returncode != 0 and "heap-buffer-overflow" in out.stderr
