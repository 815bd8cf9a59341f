"""The native FMUs where there is no Python (issue 16, item 7): the paper's run, disturbance
included, exported as an SSP of WMRPlantNative, MHHinfControllerNative and SampledSignalNative
(the disturbance's table), in Ecos with no variable of Python's set, and in libcosim from an
interpreter that has libcosimpy and nothing else (no numpy). (The C host of examples/c_host under
``env -i``: tests/test_native_fmus.py.)

Both masters are of the Jacobi kind; the export sets the controller's ``sample_hold`` (see
tests/test_libcosim.py), so both follow the fmpy master's run of the scenario as it is within
:data:`JACOBI_BOUND`.
"""
# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim.export import ecos, libcosim
from cosim.export.ssp import PARAMETER_SET, export_fmus, export_ssp
from cosim.fmu_build import build
from cosim.run import ColumnRecorder
from cosim.scenario.format import load_scenario
from cosim.system import recorded_columns, run_fmu
from tests.fmu_support import built_fmus  # noqa: F401

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
#: max |master − fmpy master| of x and y [m] over the paper's 50 s, for a Jacobi master on the
#: exported SSP (libcosim measured 0.38e-3 and 0.41e-3 with these FMUs and the disturbance; the
#: pythonfmu SSP gives the same).
JACOBI_BOUND = 0.5e-3
#: Ecos prints 6 decimals.
PRINTED = 5.0e-7

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def native_setup(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory):
    scenario = replace(load_scenario(SCENARIOS / "paper_fig4.toml"), fmu_kind="native")
    assert scenario.disturbances
    fmu_dir = built_fmus["WMRPlant"].parent
    build(export_fmus(scenario), fmu_dir, log=lambda _m: None)
    archive = export_ssp(scenario, fmu_dir, tmp_path_factory.mktemp("native_ssp") / "paper_native.ssp")
    recorder = ColumnRecorder(recorded_columns(scenario))
    run_fmu(scenario, fmu_dir, observers=(recorder,))
    return scenario, archive, recorder.columns()


def test_the_archive_holds_native_fmus_only(native_setup) -> None:
    _, archive, _ = native_setup
    with zipfile.ZipFile(archive) as ssp:
        fmus = sorted(n for n in ssp.namelist() if n.endswith(".fmu"))
        assert fmus == ["resources/MHHinfControllerNative.fmu", "resources/SampledSignalNative.fmu",
                        "resources/WMRPlantNative.fmu"]
        for name in fmus:
            with zipfile.ZipFile(ssp.open(name)) as fmu:
                assert not any(n.startswith("resources/wmr_") for n in fmu.namelist())  # no Python inside


@pytest.mark.skipif(ecos.why_unavailable() is not None, reason=ecos.why_unavailable() or "")
def test_ecos_runs_the_native_loop_with_no_python_variable(native_setup, tmp_path: Path) -> None:
    scenario, archive, fmpy = native_setup
    csv = ecos.run_ecos(archive, scenario.stop_time, scenario.step, tmp_path, parameter_set=PARAMETER_SET,
                        logged={"plant": ["x", "y"]}, python=False)
    got = ecos.read_ecos_csv(csv)
    assert len(got["time"]) == len(fmpy["time"])
    for var in ("x", "y"):
        a = np.asarray(got[f"plant::{var}"], dtype=float)
        gap = float(np.max(np.abs(a - fmpy[f"plant.{var}"])))
        assert gap < JACOBI_BOUND + PRINTED, f"{var}: {gap:.3g} m from the fmpy master"
    assert np.max(np.abs(np.asarray(got["plant::x"], dtype=float))) > 1.9  # the eight was driven


#: The child of the libcosim test: libcosimpy alone, stdlib only, the rows as JSON on stdout.
CHILD = r"""
import json, sys
sys.path.insert(0, sys.argv[1])  # the folder that holds libcosimpy and nothing else
try:
    import numpy  # noqa: F401
except ImportError:
    pass
else:
    raise SystemExit("numpy is importable: not the environment this test wants")
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
path, stop, out = sys.argv[2], float(sys.argv[3]), sys.argv[4]
execution = CosimExecution.from_ssp_file(path)
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
plant = execution.slave_index_from_instance_name("plant")
refs = {v.name.decode(): v.reference for v in execution.slave_variables(plant)}
rows = []
while execution.status().current_time * 1e-9 < stop - 1e-9:
    if not execution.step():
        raise SystemExit("a step failed")
    x, y = observer.last_real_values(plant, [refs["x"], refs["y"]])
    rows.append([execution.status().current_time * 1e-9, x, y])
with open(out, "w") as f:
    json.dump(rows, f)
"""


@pytest.mark.skipif(libcosim.why_unavailable() is not None, reason=libcosim.why_unavailable() or "")
def test_libcosim_without_numpy_runs_the_native_loop(native_setup, tmp_path: Path) -> None:
    scenario, archive, fmpy = native_setup
    import libcosimpy

    only = tmp_path / "only_libcosimpy"
    shutil.copytree(Path(libcosimpy.__file__).parent, only / "libcosimpy")
    (tmp_path / "child.py").write_text(CHILD)
    out = tmp_path / "rows.json"
    done = subprocess.run(  # -S: no site-packages; -E: no PYTHON* variables; the copy alone on the path
        [sys.executable, "-S", "-E", str(tmp_path / "child.py"), str(only), str(archive),
         repr(scenario.stop_time), str(out)],
        capture_output=True, text=True, timeout=600, env={"PATH": "/usr/bin:/bin"}, cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-2000:] + done.stdout[-2000:]
    rows = np.array(json.loads(out.read_text()))
    assert len(rows) == round(scenario.stop_time / scenario.step)
    for j, var in ((1, "x"), (2, "y")):
        gap = float(np.max(np.abs(rows[:, j] - fmpy[f"plant.{var}"][1:])))
        assert gap < JACOBI_BOUND, f"{var}: {gap:.3g} m from the fmpy master"
