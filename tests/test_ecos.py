"""Each FMU run in a third-party FMI tool: the Ecos command-line simulator, not fmpy.

Skipped, with the reason, only where Ecos cannot run here (ecospy not installed, no
``libtbb12`` or ``unzip``, or a Python without a shared libpython). Ecos prints reals with
six decimals, so values are compared to 1e-6 (plus relative 1e-6 for large ones).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.export.ecos import read_ecos_csv, run_ecos, why_unavailable
from fmu_controller.config import DFL_GAIN_SETS, MHHinfConfig
from fmu_controller.dfl import DFLController
from fmu_controller.mh_hinf import MovingHorizonHinf
from plant_models import Robot, RobotParameters
from references.flat import EightReference
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture

pytestmark = pytest.mark.skipif(why_unavailable() is not None, reason=why_unavailable() or "")

P = RobotParameters()
STATE = ("x", "y", "phi", "v", "omega")
XI_E0 = np.array([0.0, -1.0, np.pi / 10, 0.6, 0.4])


def close(a: list[float], b: np.ndarray) -> bool:
    return np.allclose(np.asarray(a, dtype=float), b, rtol=1e-6, atol=1.5e-6)


def test_plant_in_ecos_integrates_model_1(built_fmus: dict[str, Path], tmp_path: Path) -> None:  # noqa: F811
    xi0 = [0.0, 0.0, 0.3, 0.2, 0.0]
    start = {f"{s}0": x for s, x in zip(STATE, xi0, strict=True)} | {"tau1": 6.0, "tau2": 1.0, "w2": 0.5}
    cols = read_ecos_csv(run_ecos(built_fmus["WMRPlant"], 2.0, 0.01, tmp_path, start))
    robot = Robot(P, xi0)
    robot.set_inputs(np.array([6.0, 1.0]), np.array([0.0, 0.5]))
    expected = []
    for _ in cols["time"]:
        expected.append(robot.xi.copy())
        robot.do_step(0.01)
    expected_arr = np.array(expected)
    assert len(cols["time"]) == 201
    for i, s in enumerate(STATE):
        assert close(cols[f"instance::{s}"], expected_arr[:, i]), s
    assert set(cols["instance::tau1_applied"]) == {4.0}  # saturated at tau_max


def test_mh_hinf_controller_in_ecos_gives_algorithm_1(built_fmus: dict[str, Path], tmp_path: Path) -> None:  # noqa: F811
    """A constant measurement from the paper's initial error: torque, γ and status at every
    sampling instant equal the Python object's, and the torque stays within 4 N·m."""
    reference = EightReference(P)
    xi = reference.at(0.0)[0] + XI_E0
    cols = read_ecos_csv(
        run_ecos(built_fmus["MHHinfController"], 2.0, 0.2, tmp_path, dict(zip(STATE, xi, strict=True)))
    )
    ctrl = MovingHorizonHinf(MHHinfConfig(), reference, P)
    outs = [ctrl.evaluate(t, xi) for t in cols["time"]]
    assert len(outs) == 11
    assert close(cols["instance::tau1"], np.array([o.tau[0] for o in outs]))
    assert close(cols["instance::tau2"], np.array([o.tau[1] for o in outs]))
    assert close(cols["instance::gamma"], np.array([o.gamma for o in outs]))
    assert cols["instance::status"] == [o.status for o in outs]
    assert max(abs(v) for v in cols["instance::tau1"] + cols["instance::tau2"]) <= 4.0


def test_dfl_controller_in_ecos_gives_eq_34(built_fmus: dict[str, Path], tmp_path: Path) -> None:  # noqa: F811
    reference = EightReference(P)
    xi = reference.at(0.0)[0] + XI_E0
    cols = read_ecos_csv(
        run_ecos(built_fmus["DFLController"], 1.0, 0.01, tmp_path, dict(zip(STATE, xi, strict=True)))
    )
    ctrl = DFLController(DFL_GAIN_SETS["A"], reference, P)
    outs = [ctrl.evaluate(t, xi) for t in cols["time"]]
    assert close(cols["instance::tau1"], np.array([o.tau[0] for o in outs]))
    assert close(cols["instance::tau2"], np.array([o.tau[1] for o in outs]))


FAKE_ECOS = """#!/bin/sh
# a stand-in for the ecos CLI: writes its CSV, reports, then dies as told
printf 'iterations, time, instance::y[REAL]\\n0, 0, 1.000000\\n' > Dummy.csv
echo "[ecos] [info] Wrote CSV data to file: 'Dummy.csv'"
[ "$FAKE_STAGE" = early ] && kill -ABRT $$
echo "[2026-01-01 00:00:00.000] [ecos] [debug] Terminated."
kill -ABRT $$
"""


@pytest.mark.parametrize("stage", ["late", "early"])
def test_a_crash_after_ecos_finished_is_a_warning_before_it_an_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, stage: str
) -> None:
    """pythonfmu's exit-time destructors may kill the host after it wrote its results: that is
    reported as a warning with the complete CSV; a crash before the end stays an error."""
    from cosim.export.ecos import EcosError

    fake = tmp_path / "ecos"
    fake.write_text(FAKE_ECOS)
    fake.chmod(0o755)
    (tmp_path / "Dummy.fmu").write_bytes(b"")
    monkeypatch.setenv("ECOS_BIN", str(fake))
    monkeypatch.setenv("FAKE_STAGE", stage)
    if stage == "late":
        with pytest.warns(RuntimeWarning, match="while exiting"):
            csv_path = run_ecos(tmp_path / "Dummy.fmu", 0.1, 0.01, tmp_path / "out")
        assert read_ecos_csv(csv_path)["instance::y"] == [1.0]
    else:
        with pytest.raises(EcosError, match="SIGABRT"):
            run_ecos(tmp_path / "Dummy.fmu", 0.1, 0.01, tmp_path / "out")
