"""The robot replaced by a user's own FMU (``[plant] fmu``): the example of docs/import_guide.md,
examples/user_plant/ (FrictionRobot.py, scenario.toml), built with pythonfmu as the guide says
and run with ``wmr-cosim run``; and what the scenario loader refuses.

With its friction set to zero FrictionRobot is eq. (1), so the loop through it must follow the
loop through WMRPlant (measured: 2.6e-7 m in x, 2.4e-7 m in y over 50 s; the two integrate
the same RK4 with their operations in another order, and the closed loop carries the round-off
on). With its friction the robot lags the path: the run shows the user's robot, not WMRPlant
(measured: x differs by up to 39 mm).
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pythonfmu import FmuBuilder

from cosim.cli import main
from cosim.engine import run_python
from cosim.results.writer import read_results
from cosim.run import ColumnRecorder
from cosim.scenario.format import ScenarioError, load_scenario
from cosim.system import recorded_columns, run_fmu
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "user_plant"
#: |FrictionRobot without friction − WMRPlant| of x and y [m] (measured 3.0e-11, 3.1e-12).
SAME_ROBOT = 1e-6
#: What the friction moves the robot at least [m] (measured 39 mm in x).
FRICTION_SHOWS = 0.01


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """examples/user_plant copied to a folder with FrictionRobot.fmu built beside it; the scenario."""
    folder = tmp_path_factory.mktemp("user_plant")
    for name in ("FrictionRobot.py", "scenario.toml"):
        shutil.copy(EXAMPLE / name, folder / name)
    FmuBuilder.build_FMU(folder / "FrictionRobot.py", dest=folder)  # = pythonfmu build -f FrictionRobot.py
    assert (folder / "FrictionRobot.fmu").is_file()
    return folder / "scenario.toml"


@pytest.fixture(scope="module")
def fmu_dir(built_fmus: dict[str, Path]) -> Path:  # noqa: F811
    return next(iter(built_fmus.values())).parent


def columns_of(scenario_path: Path, fmu_dir: Path) -> dict[str, np.ndarray]:
    scenario = load_scenario(scenario_path)
    recorder = ColumnRecorder(recorded_columns(scenario))
    run_fmu(scenario, fmu_dir, observers=(recorder,))
    return recorder.columns()


def variant(example: Path, name: str, old: str, new: str) -> Path:
    """The example scenario with ``old`` replaced by ``new``, beside it as ``name``.toml."""
    text = example.read_text()
    assert old in text
    path = example.with_name(f"{name}.toml")
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.slow
def test_the_example_runs_and_is_the_users_robot(example: Path, fmu_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["run", str(example), "--out", str(out), "--fmu-dir", str(fmu_dir), "--no-figures", "--quiet"]
    assert main(args) == 0
    friction = read_results(out)
    builtin = columns_of(variant(example, "builtin", 'fmu = "FrictionRobot.fmu"', ""), fmu_dir)
    assert np.max(np.abs(friction["plant.x"] - builtin["plant.x"])) > FRICTION_SHOWS
    assert np.max(np.abs(friction["plant.tau1_applied"])) <= 4.0  # the user's saturation
    frictionless = variant(example, "frictionless", "[plant.initial_state]",
                           "[plant.parameters]\nc_v = 0.0\nc_w = 0.0\n\n[plant.initial_state]")
    same = columns_of(frictionless, fmu_dir)
    for var in ("x", "y"):
        difference = np.max(np.abs(same[f"plant.{var}"] - builtin[f"plant.{var}"]))
        assert difference < SAME_ROBOT, f"{var}: {difference:.3g} m"


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ('fmu = "FrictionRobot.fmu"', 'fmu = "Missing.fmu"', "plant.fmu"),
        ("tau_max = 4.0      # N·m\n", "tau_max = 4.0\nintegration_step = 0.001\n", "plant.integration_step"),
        ("[plant.initial_state]", "[plant.parameters]\nfriction = 1.0\n\n[plant.initial_state]",
         "plant.parameters.friction"),
        ("[plant.initial_state]", "[plant.parameters]\nm = 90.0\n\n[plant.initial_state]",
         "plant.parameters.m"),
        ("[plant.initial_state]", "[plant.parameters]\nx0 = 5.0\n\n[plant.initial_state]",
         "plant.parameters.x0"),  # the initial state is [plant.initial_state]'s, not overridden
    ],
)
def test_a_bad_robot_fmu_is_refused_naming_the_key(example: Path, old: str, new: str, key: str) -> None:
    path = variant(example, "bad", old, new)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"{path}: {key}: expected"), message


def test_an_fmu_without_the_robots_interface_is_refused(example: Path, fmu_dir: Path) -> None:
    shutil.copy(fmu_dir / "SignalSource.fmu", example.with_name("NotARobot.fmu"))
    path = variant(example, "not_a_robot", 'fmu = "FrictionRobot.fmu"', 'fmu = "NotARobot.fmu"')
    with pytest.raises(ScenarioError, match=r"plant\.fmu: expected a robot FMU .* lacks tau1 \(input\)"):
        load_scenario(path)


def test_the_python_engine_refuses_a_robot_fmu(example: Path) -> None:
    scenario = replace(load_scenario(example), stop_time=1.0)
    with pytest.raises(ValueError, match="its robot is an FMU: use --engine fmu"):
        run_python(scenario)


def test_the_ssp_export_gives_the_users_robot_its_own_parameters(
    example: Path, fmu_dir: Path, tmp_path: Path
) -> None:
    """The exported SSD sets only parameters the user's robot FMU has (WMRPlant's
    integration_step it lacks), with ξ(0), and the [plant.parameters] values."""
    from cosim.export.ecos import SSV_NS
    from cosim.export.ssp import export_ssp
    from cosim.scenario.wiring import fmu_variables_of
    from tests.test_ssp import read_ssd

    path = variant(example, "friction", "[plant.initial_state]",
                   "[plant.parameters]\nc_v = 1.5\n\n[plant.initial_state]")
    scenario = load_scenario(path)
    archive = export_ssp(scenario, fmu_dir, tmp_path / "user.ssp")
    components = [c for c in read_ssd(archive).iter() if c.tag.endswith("Component")]
    plant = next(c for c in components if c.get("name") == "plant")
    values = {p.get("name"): float(next(iter(p)).get("value")) for p in plant.iter(f"{{{SSV_NS}}}Parameter")}
    own = {n for n, kind in fmu_variables_of(scenario.plant.fmu).items() if kind in ("parameter", "tunable")}
    assert set(values) <= own and "integration_step" not in values
    assert values["c_v"] == 1.5 and {"x0", "y0", "phi0", "v0", "omega0"} <= set(values)


def test_the_robot_fmus_description_is_read_once_at_load(example: Path, monkeypatch: pytest.MonkeyPatch):
    """Loading a scenario with ``[plant] fmu`` reads that FMU's modelDescription.xml once: the
    loader's check of the interface and the wiring's names share it."""
    import fmpy

    read = fmpy.read_model_description
    paths: list[str] = []

    def counting(filename, *args, **kwargs):
        paths.append(str(filename))
        return read(filename, *args, **kwargs)

    monkeypatch.setattr(fmpy, "read_model_description", counting)
    scenario = load_scenario(example)
    assert scenario.plant.fmu is not None
    assert paths.count(str(scenario.plant.fmu)) == 1, paths
    assert scenario.plant.fmu_variables["tau1"] == "input" and scenario.plant.fmu_variables["x"] == "output"
