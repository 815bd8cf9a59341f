"""The controller FMU in a C host (examples/c_host/fmi2_host.c, compiled here with cc): with the
environment docs/import_guide.md gives it computes what it computes under fmpy, and without
libpython in the process it cannot load, as the guide says.

Skipped, with the reason, where there is no C compiler or no shared libpython.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description

from cosim.export.ecos import ecos_env, libpython_path
from tests.c_host_support import compile_host, host_arguments, host_rows
from tests.fmu_support import OK, Slave, built_fmus  # noqa: F401 - the session fixture

COMPILER = shutil.which("cc") or shutil.which("gcc")
#: A measurement held for the whole run: ξ_d(0) + [0, −1, π/10, 0.6, 0.4] of the paper, rounded.
MEASUREMENT = {"x": 0.0, "y": -1.0, "phi": 0.44, "v": 0.89, "omega": 0.4}
OUTPUTS = ("tau1", "tau2", "gamma", "x_d")
STEP, N = 0.2, 5


def _unavailable() -> str | None:
    import sysconfig

    if COMPILER is None:
        return "no C compiler (cc) here"
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return "this Python has no shared libpython for a C host to load"
    return None


pytestmark = pytest.mark.skipif(_unavailable() is not None, reason=_unavailable() or "")


@pytest.fixture(scope="module")
def host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return compile_host(COMPILER or "cc", tmp_path_factory.mktemp("c_host") / "fmi2_host", "-ldl")


def host_command(host: Path, fmu: Path, unzipped: Path) -> list[str]:
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return [str(host), str(unzipped),
            *host_arguments(md.coSimulation.modelIdentifier, md.guid, vr, STEP, N, MEASUREMENT, OUTPUTS)]


def test_the_c_host_computes_what_fmpy_computes(
    host: Path, built_fmus: dict[str, Path], tmp_path: Path  # noqa: F811
) -> None:
    fmu = built_fmus["MHHinfController"]
    unzipped = Path(extract(str(fmu), str(tmp_path / "unzipped")))
    env = ecos_env(tmp_path)  # LD_PRELOAD=libpython, PYTHONEXECUTABLE=this interpreter
    run = subprocess.run(host_command(host, fmu, unzipped), env=env, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    from_c = host_rows(run.stdout)
    assert from_c.shape == (N + 1, 1 + len(OUTPUTS))

    rows = []
    with Slave(fmu) as slave:
        slave.initialize(0.0, MEASUREMENT)
        for k in range(N + 1):
            rows.append([k * STEP, *slave.get_many(OUTPUTS)])
            if k < N:
                assert slave.do_step(k * STEP, STEP) == OK
    from_fmpy = np.array(rows)
    np.testing.assert_allclose(from_c, from_fmpy, rtol=1e-12, atol=0)
    assert np.any(from_fmpy[:, 1] != 0.0)  # a torque was computed, not the start value


def test_without_libpython_the_fmu_does_not_load(
    host: Path, built_fmus: dict[str, Path], tmp_path: Path  # noqa: F811
) -> None:
    fmu = built_fmus["MHHinfController"]
    unzipped = Path(extract(str(fmu), str(tmp_path / "unzipped")))
    env = ecos_env(tmp_path)
    preload = [p for p in env["LD_PRELOAD"].split(":") if p and p != str(libpython_path())]
    env["LD_PRELOAD"] = ":".join(preload)
    run = subprocess.run(host_command(host, fmu, unzipped), env=env, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 1 and "undefined symbol: _Py" in run.stderr, run.stderr
    assert run.stdout == "" and os.path.isdir(unzipped)
