"""The controller and robot FMUs laid out by the FMI cross-check rules, with the paper's run.

    wmr-cosim export-crosscheck --out DIR [--scenario scenarios/paper_fig4.toml]

writes, for each model of :data:`MODELS` (MHHinfController, WMRPlant)::

    DIR/fmus/2.0/cs/<platform>/<tool>/<version>/<Model>/
        <Model>.fmu       built with the scenario's parameter values as its start values
        <Model>_in.csv    the inputs the FMU received in the scenario's run, at its own step
        <Model>_ref.csv   the outputs it gave there
        <Model>_ref.opt   StartTime, StopTime, StepSize (the FMU's communication step), RelTol
        ReadMe.txt        what the files are and what an importer needs

``<platform>`` is fmpy's name of this platform (linux64), ``<tool>/<version>`` the exporting
tool of the FMU's ``generationTool`` (``PythonFMU/0.7.0``). An importer of the cross-check
simulates the FMU with no start values of its own, so the FMUs here carry the scenario's
values (ξ(0) of the paper, the controller's tuning) as their defaults; the run that gives the
CSVs is the Python master's run of the scenario on exactly these FMU files. Every model
folder is then checked with fmpy's own check of a vendor repository's test FMU
(:func:`fmpy.cross_check.validate_vendor_repo.validate_test_fmu`); a problem fails the export.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.engine import initial_state, make_reference
from cosim.scenario.format import Scenario
from cosim.system import FMU_NAMES, controller_parameters, plant_parameters, recorded_columns

#: The FMI version and type of the folders (FMI 2.0 co-simulation).
FMI_VERSION, FMI_TYPE = "2.0", "cs"
#: The scenario the export runs unless told otherwise (relative to the repository).
DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper_fig4.toml"
#: The relative tolerance written into every _ref.opt (a co-simulation FMU's own solver
#: uses none; the rules require the entry).
REL_TOL = 1e-6


@dataclass(frozen=True)
class Model:
    """One FMU of the cross-check: its instance in the scenario, inputs and outputs recorded."""

    name: str
    instance: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]


#: The models exported, with the columns of their CSVs. The controller's γ is not among them:
#: fmpy's cross-check replays with simulate_fmu, which reads the outputs of a sampling instant
#: before it sets that instant's measurement, so its γ is that of an LMI solved for the
#: measurement one step old. With the joint relaxation policy γ moves by up to a factor of three
#: between instants (0.06–0.18 on the paper's run), and 32 % of the replayed γ left fmpy's band
#: (the torques, which the measurement of the step before also drives, stay within it).
MODELS = (
    Model(
        "MHHinfController",
        "controller",
        ("x", "y", "phi", "v", "omega"),
        ("tau1", "tau2", "x_d", "y_d", "phi_d", "v_d", "omega_d"),
    ),
    Model(
        "WMRPlant",
        "plant",
        ("tau1", "tau2", "w1", "w2"),
        ("x", "y", "phi", "v", "omega", "tau1_applied", "tau2_applied"),
    ),
)


class CrossCheckError(Exception):
    """The export failed; the message says which model and why."""


def model_folder(out: Path, platform: str, tool: str, version: str, model: str) -> Path:
    """``out/fmus/2.0/cs/<platform>/<tool>/<version>/<model>``."""
    return Path(out) / "fmus" / FMI_VERSION / FMI_TYPE / platform / tool / version / model


def exporting_tool(fmu: Path) -> tuple[str, str]:
    """(tool, version) from the FMU's generationTool, e.g. ("PythonFMU", "0.7.0")."""
    from fmpy import read_model_description

    tool = read_model_description(str(fmu)).generationTool or "unknown"
    name, _, version = tool.strip().rpartition(" ")
    return (name, version) if name and version else (tool.replace(" ", "_"), "unknown")


def start_values(scenario: Scenario) -> dict[str, dict[str, float | str]]:
    """{model name: {parameter: value}}: the scenario's values the FMUs are built with."""
    reference = make_reference(scenario.reference, scenario.controller.model)
    xi0 = initial_state(scenario, reference)
    plant: dict[str, float | str] = dict(plant_parameters(scenario, xi0))
    return {
        FMU_NAMES["plant"]: plant,
        FMU_NAMES[scenario.controller.kind]: controller_parameters(scenario),
    }


def write_csv(path: Path, names: Sequence[str], columns: Sequence[np.ndarray]) -> None:
    """A cross-check CSV: a header of names, one row per time, shortest round-trip numbers."""
    lines = [",".join(names)]
    lines += [",".join(repr(float(x)) for x in row) for row in zip(*columns, strict=True)]
    path.write_text("\n".join(lines) + "\n")


def readme(model: Model, scenario: Scenario, step: float, tool: str, version: str) -> str:
    """The ReadMe.txt of one model folder."""
    direct = {
        "MHHinfController": (
            "tau1, tau2, gamma depend directly on the inputs of the same instant (direct\n"
            "feedthrough, declared in ModelStructure): the reference values are those read after the\n"
            "inputs of the instant were set. An importer that reads the outputs before it sets the\n"
            "inputs of an instant (fmpy.simulate_fmu does) gets the outputs for the previous\n"
            "measurement there; x_d ... omega_d depend on time only.\n"
        ),
        "WMRPlant": (
            "x ... omega depend on no input of the same instant; tau1_applied, tau2_applied are the\n"
            "saturated tau1, tau2 of the same instant (direct feedthrough).\n"
        ),
    }[model.name]
    return (
        f"{model.name}: {scenario.description or scenario.name}\n\n"
        f"Exported by wmr-cosim export-crosscheck ({tool} {version}), FMI {FMI_VERSION} co-simulation.\n"
        f"The reference is the run of the scenario {scenario.name!r} by the project's fmpy master:\n"
        f"plant stepped every {scenario.step:g} s, controller every {scenario.controller.step:g} s,\n"
        f"0 <= t <= {scenario.stop_time:g} s. {model.name}_in.csv holds the inputs this FMU received\n"
        f"at its communication points (every {step:g} s, held over each step), {model.name}_ref.csv\n"
        f"the outputs it gave there. The FMU's start values are the scenario's parameters.\n\n"
        f"{direct}\n"
        "The FMU runs Python inside its host (pythonfmu): the host must load the shared libpython\n"
        "of a Python 3.11 whose packages include numpy (and for the controller scipy and\n"
        "clarabel; resources/requirements.txt lists them). A Python host (fmpy) has it already;\n"
        "another host needs LD_PRELOAD=<libpython3.11.so.1.0> and PYTHONEXECUTABLE=<that python>.\n"
        "See docs/import_guide.md of the project.\n"
    )


def export_crosscheck(
    scenario: Scenario, out: Path, models: Sequence[Model] = MODELS, log=print
) -> dict[str, Path]:
    """Build, run and lay out the cross-check folders of ``models`` under ``out``.

    Returns {model name: its folder}. Raises CrossCheckError (nothing left under ``out`` for
    a model that failed) when a build, the run or fmpy's check of a folder fails.
    """
    from fmpy import platform as fmpy_platform
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu

    from cosim.fmu_build import FMUS, BuildError, build_one, content_hash
    from cosim.run import ColumnRecorder
    from cosim.system import reference_parameters, run_fmu

    eight = "reference" not in reference_parameters(scenario)  # a1 … a3, not a JSON definition
    plain = not scenario.fmus and scenario.plant.fmu is None and eight
    if not plain or scenario.controller.kind != "mh_hinf":
        raise CrossCheckError(
            f"{scenario.path}: the cross-check exports the project's MH-H∞ controller and robot "
            "FMUs from a scenario with the eight-shaped reference (not time-scaled) and no FMUs of its own"
        )
    out = Path(out)
    starts = start_values(scenario)
    folders: dict[str, Path] = {}
    with tempfile.TemporaryDirectory(prefix="crosscheck_") as tmp:
        stage = Path(tmp)
        package = f"wmr_{content_hash()}"
        for model in models:
            try:
                build_one(FMUS[model.name], stage, package, starts[model.name])
            except BuildError as exc:
                raise CrossCheckError(f"building {model.name} failed: {exc}") from exc
        recorder = ColumnRecorder(recorded_columns(scenario))
        run_fmu(scenario, stage, observers=(recorder,))
        columns = recorder.columns()
        time = columns["time"]
        for model in models:
            fmu = stage / f"{model.name}.fmu"
            tool, version = exporting_tool(fmu)
            step = scenario.step if model.instance == "plant" else scenario.controller.step
            every = round(step / scenario.step)
            rows = np.arange(0, time.size, every)  # the model's communication points
            folder = model_folder(out, fmpy_platform, tool, version, model.name)
            partial = folder.with_name(f".{model.name}.partial")
            shutil.rmtree(partial, ignore_errors=True)
            partial.mkdir(parents=True)
            shutil.copyfile(fmu, partial / fmu.name)
            for suffix, names in (("_in", model.inputs), ("_ref", model.outputs)):
                data = [time[rows], *(columns[f"{model.instance}.{n}"][rows] for n in names)]
                write_csv(partial / f"{model.name}{suffix}.csv", ["time", *names], data)
            (partial / f"{model.name}_ref.opt").write_text(
                f"StartTime,0.0\nStopTime,{scenario.stop_time!r}\nStepSize,{step!r}\nRelTol,{REL_TOL!r}\n"
            )
            (partial / "ReadMe.txt").write_text(readme(model, scenario, step, tool, version))
            shutil.rmtree(folder, ignore_errors=True)
            partial.rename(folder)
            problems = validate_test_fmu(str(folder))  # it reads the model and version from the path
            if problems:
                shutil.rmtree(folder, ignore_errors=True)
                raise CrossCheckError(f"{model.name}: fmpy's cross-check validation: " + "; ".join(problems))
            folders[model.name] = folder
            log(f"{model.name}: wrote {folder}")
    return folders

