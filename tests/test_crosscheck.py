"""``wmr-cosim export-crosscheck``: the controller and robot FMUs by the FMI cross-check rules,
replayed from their ``_in.csv`` with fmpy alone and checked against ``_ref.csv``.

Two replays per model. ``fmpy.simulate_fmu`` is what fmpy's cross-check runs: it samples the
outputs after each doStep, before it sets the inputs of the next instant, so an output with
direct feedthrough is recorded for the inputs of the instant before; fmpy's result
validation judges that. A replay in the order the FMUs document (set the inputs of an
instant, read the outputs, doStep; tests/fmu_support.Slave over fmpy's FMU2Slave) must give
the reference itself.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
from fmpy.util import read_csv, read_ref_opt_file, validate_result

from cosim.cli import main
from cosim.export.crosscheck import MODELS
from tests.fmu_support import OK, Slave

pytestmark = pytest.mark.slow  # the export writes and replays both FMUs' cross-check runs

#: fmpy's cross-check marks a result "passed" when fewer than this share of samples of every
#: output leaves its band (fmpy.cross_check.cross_check: rel_out < 0.1).
PASSED = 0.1
#: |replay − reference| of outputs that are not read before their inputs (measured ≤ 4.2e-12).
EXACT = 1e-9


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The folders the command writes: {model name: folder}."""
    out = tmp_path_factory.mktemp("crosscheck")
    assert main(["export-crosscheck", "--out", str(out)]) == 0
    found = {p.name: p for p in out.glob("fmus/2.0/cs/*/*/*/*") if p.is_dir()}
    assert set(found) == {m.name for m in MODELS}
    return found


def files(folder: Path) -> dict[str, Path]:
    name = folder.name
    return {
        kind: folder / f"{name}{suffix}"
        for kind, suffix in (("fmu", ".fmu"), ("in", "_in.csv"), ("ref", "_ref.csv"), ("opt", "_ref.opt"))
    }


@pytest.mark.parametrize("model", [m.name for m in MODELS])
def test_the_layout_follows_the_rules(model: str, folders: dict[str, Path]) -> None:
    folder = folders[model]
    fmi_version, fmi_type, platform, tool, version = folder.parts[-6:-1]
    md = read_model_description(str(files(folder)["fmu"]))
    assert (fmi_version, fmi_type, platform) == ("2.0", "cs", "linux64")
    assert f"{tool} {version}" == md.generationTool
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [*(p.name for p in files(folder).values()), "ReadMe.txt"]
    )
    assert validate_test_fmu(str(folder)) == []  # fmpy's own check of a vendor's test FMU
    causality = {v.name: v.causality for v in md.modelVariables}
    spec = next(m for m in MODELS if m.name == model)
    for kind, names, wanted in (("in", spec.inputs, "input"), ("ref", spec.outputs, "output")):
        table = read_csv(files(folder)[kind])
        assert table.dtype.names == ("time", *names)
        assert {causality[n] for n in names} == {wanted}
        assert table["time"][0] == 0.0 and table["time"][-1] == 50.0
    opt = read_ref_opt_file(str(files(folder)["opt"]))
    assert (opt["StartTime"], opt["StopTime"]) == (0.0, 50.0)
    assert opt["StepSize"] == {"WMRPlant": 0.01, "MHHinfController": 0.2}[model]
    assert np.allclose(np.diff(read_csv(files(folder)["ref"])["time"]), opt["StepSize"])
    # The FMU starts where the paper's run starts: ξ(0) = ξ_d(0) + [0, -1, π/10, 0.6, 0.4].
    if model == "WMRPlant":
        ref = read_csv(files(folder)["ref"])
        phi_d0 = np.arctan2(0.5 / 14.0, 2.0 / 7.0)  # the eight's heading at t = 0
        assert (ref["x"][0], ref["y"][0]) == (0.0, -1.0)
        assert abs(ref["phi"][0] - (phi_d0 + np.pi / 10)) < 1e-12


def replay_with_simulate_fmu(folder: Path) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """(result, reference, options) of fmpy.simulate_fmu fed with _in.csv, as fmpy's cross-check runs it."""
    paths = files(folder)
    opt = read_ref_opt_file(str(paths["opt"]))
    reference = read_csv(paths["ref"])
    result = simulate_fmu(
        str(paths["fmu"]),
        stop_time=opt["StopTime"],
        step_size=opt["StepSize"],
        output_interval=opt["StepSize"],
        input=read_csv(paths["in"]),
        output=list(reference.dtype.names[1:]),
    )
    return result, reference, opt


def test_the_robot_replays_within_fmpys_validation(folders: dict[str, Path]) -> None:
    result, reference, opt = replay_with_simulate_fmu(folders["WMRPlant"])
    assert validate_result(result, reference, stop_time=opt["StopTime"]) == 0  # no sample out of band
    np.testing.assert_array_equal(result["time"], reference["time"])
    for name in ("x", "y", "phi", "v", "omega"):  # no direct feedthrough: the reference itself
        np.testing.assert_allclose(result[name], reference[name], rtol=0, atol=EXACT, err_msg=name)
    for name in ("tau1_applied", "tau2_applied"):  # read before the inputs of the instant were set
        np.testing.assert_array_equal(result[name][1:], reference[name][:-1], err_msg=name)


def test_the_controller_replays_within_fmpys_validation(folders: dict[str, Path]) -> None:
    result, reference, opt = replay_with_simulate_fmu(folders["MHHinfController"])
    rel_out = validate_result(result, reference, stop_time=opt["StopTime"])
    assert rel_out < PASSED, f"{100 * rel_out:.1f} % of the samples of an output out of fmpy's band"
    for name in ("x_d", "y_d", "phi_d", "v_d", "omega_d"):  # functions of time: exact
        np.testing.assert_array_equal(result[name], reference[name], err_msg=name)


@pytest.mark.parametrize("model", [m.name for m in MODELS])
def test_set_then_get_replays_the_reference(model: str, folders: dict[str, Path]) -> None:
    paths = files(folders[model])
    inputs, reference = read_csv(paths["in"]), read_csv(paths["ref"])
    h = read_ref_opt_file(str(paths["opt"]))["StepSize"]
    in_names, out_names = inputs.dtype.names[1:], reference.dtype.names[1:]
    got = []
    with Slave(paths["fmu"]) as fmu:
        fmu.initialize(0.0)  # no start values: the FMU's own are the scenario's
        for k, t in enumerate(inputs["time"]):
            fmu.set({n: float(inputs[n][k]) for n in in_names})
            got.append(fmu.get_many(out_names))
            if k + 1 < inputs.size:
                assert fmu.do_step(float(t), h) == OK
        assert not fmu.logged(3)
    table = np.array(got)
    for j, name in enumerate(out_names):
        np.testing.assert_allclose(table[:, j], reference[name], rtol=0, atol=EXACT, err_msg=name)


def test_a_bad_scenario_is_one_line_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[scenario]\nstop_time = -1.0\n[controller]\nkind = "mh_hinf"\n')
    assert main(["export-crosscheck", "--out", str(tmp_path / "out"), "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.toml" in err and "stop_time" in err
    assert not (tmp_path / "out").exists()
