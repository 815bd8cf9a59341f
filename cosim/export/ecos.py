"""Run pythonfmu FMUs and SSP systems in the Ecos command-line simulator (ecospy 0.7.2).

Used by the tests and by anyone who wants to check the FMUs outside fmpy. Nothing here is
hard-coded to one venv:
the environment that makes the FMU's embedded interpreter work is derived from
the *calling* interpreter (``sys.executable`` + ``sysconfig``), so the FMU sees
exactly the packages the test process sees.

Key facts this relies on (see RECIPE.md for evidence):
  * pythonfmu's binary does not link libpython; the host must provide the
    symbols -> LD_PRELOAD=<LIBDIR>/<INSTSONAME>.
  * the embedded interpreter picks its venv from PYTHONEXECUTABLE (or from the
    first ``python3`` on PATH) -> PYTHONEXECUTABLE=sys.executable.
  * ecos writes ``<stem of --path>.csv`` into its working directory.
  * ecos needs ``unzip`` on PATH; .fmu/.ssp are extracted below $TMPDIR and
    not always cleaned up -> we point TMPDIR at a scratch dir we delete.
  * ecos 0.7.2 dies with SIGFPE when a run has fewer than 10 steps, and drops
    the last step to float round-off -> we pass stopTime = N*h + h/2 and, for
    N < 10, run 10 steps and cut the CSV back to t <= stop.
  * ecos ignores the status of fmi2DoStep (Discard/Error/Fatal); FMU log
    messages only appear with --debugLogging -> we turn that on and fail on
    fmi2Discard/fmi2Error/fmi2Fatal lines.
  * pythonfmu 0.7.0 finalizes its interpreter from the FMU library's exit handler; with scipy
    loaded (cvxpy imports it) scipy's vendored ``_uarray`` module frees memory that Py_FinalizeEx
    still touches -> SIGSEGV *after* the CSV was written (~60-95 % of runs with --noParallel).
    We inject a ``sitecustomize`` (via PYTHONPATH, chaining to any existing one) whose atexit
    hook keeps that module alive, which removed the crash in every run we tried (see RECIPE.md).
  * a lone FMU is instantiated as ``instance``; it has no start-value option.
    Start values are given by wrapping the FMU in a one-component SSP (component
    named ``instance``) with an inline ssv:ParameterSet, applied with
    --parameterSet.  For an SSP, the set is injected into a scratch copy.
"""

from __future__ import annotations

import csv
import importlib.util
import os
import shutil
import signal
import stat
import subprocess
import sys
import sysconfig
import tempfile
import warnings
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
# ecos' XML reader (pugixml) matches the literal prefixes "ssd:", "ssc:", "ssv:".
for _prefix, _uri in (("ssd", SSD_NS), ("ssc", SSC_NS), ("ssv", SSV_NS)):
    ET.register_namespace(_prefix, _uri)

START_SET = "run_ecos_start_values"
LONE_INSTANCE = "instance"  # name ecos gives a lone FMU
MIN_STEPS = 10  # ecos 0.7.2: <10 steps -> SIGFPE (progress callback divides by numSteps//10)
FMU_FAILURE_MARKERS = ("fmi2Discard", "fmi2Error", "fmi2Fatal")


def why_unavailable() -> str | None:
    """Why Ecos cannot run pythonfmu FMUs here (what to install), or None if it can."""
    import ctypes.util

    if importlib.util.find_spec("ecospy") is None:
        return "ecospy is not installed (pip install ecospy)"
    if ctypes.util.find_library("tbb") is None:
        return "Ecos needs libtbb12 (apt-get install libtbb12)"
    if shutil.which("unzip") is None:
        return "Ecos extracts FMUs with unzip (apt-get install unzip)"
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return "this Python has no shared libpython for a pythonfmu FMU to run on outside Python"
    return None


class EcosError(RuntimeError):
    def __init__(self, message: str, returncode: int | None = None, output: str = ""):
        super().__init__(message)
        self.returncode = returncode
        self.output = output


# --------------------------------------------------------------------------- binary + environment
def find_ecos_binary() -> Path:
    """The `ecos` CLI shipped inside the ecospy wheel (env ECOS_BIN overrides)."""
    override = os.environ.get("ECOS_BIN")
    if override:
        return Path(override)
    spec = importlib.util.find_spec("ecospy")  # does not import it (import would dlopen libecosc.so)
    if spec is None or not spec.submodule_search_locations:
        on_path = shutil.which("ecos")
        if on_path:
            return Path(on_path)
        raise EcosError(
            "ecospy is not installed in this interpreter (pip install ecospy), and ECOS_BIN is unset"
        )
    binary = Path(next(iter(spec.submodule_search_locations))) / "binaries" / "ecos"
    if not binary.is_file():
        raise EcosError(f"ecos executable not found at {binary}")
    if not os.access(binary, os.X_OK):
        # The wheel ships it as 0644.  chmod in place, or use a private copy if site-packages is read-only.
        try:
            binary.chmod(binary.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        except OSError:
            cache = Path(tempfile.gettempdir()) / f"run_ecos_bin_{os.getuid()}"
            cache.mkdir(exist_ok=True)
            copy = cache / "ecos"
            shutil.copy2(binary, copy)
            copy.chmod(0o755)
            binary = copy
    return binary


def libpython_path() -> Path:
    """Shared libpython of the running interpreter (what the FMU binary needs)."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        raise EcosError(
            f"{sys.executable} was built without --enable-shared; there is no libpython to preload, "
            "so pythonfmu FMUs cannot run in a non-Python host such as ecos"
        )
    libdir = Path(sysconfig.get_config_var("LIBDIR"))
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if name and (libdir / name).is_file():
            return libdir / name
    raise EcosError(f"shared libpython not found in {libdir}")


def ecos_env(
    tmpdir: Path | None = None, base: Mapping[str, str] | None = None, hook_dir: Path | None = None
) -> dict[str, str]:
    """Environment for ecos so that pythonfmu FMUs run on *this* interpreter and its site-packages."""
    env = dict(os.environ if base is None else base)
    lib = str(libpython_path())
    preload = [p for p in env.get("LD_PRELOAD", "").split(":") if p]
    env["LD_PRELOAD"] = ":".join([lib] + [p for p in preload if p != lib])
    # Makes the embedded interpreter compute sys.executable=<venv python>, find pyvenv.cfg and use the
    # venv's site-packages (VIRTUAL_ENV alone has no effect; PYTHONHOME=<venv> is fatal: no 'encodings').
    env["PYTHONEXECUTABLE"] = sys.executable
    # Belt and braces for interpreters that ignore PYTHONEXECUTABLE: the embedded interpreter otherwise
    # takes the first `python3` on PATH as sys.executable.
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", os.defpath)])
    env.pop("PYTHONHOME", None)  # a PYTHONHOME pointing at a venv is fatal ("No module named 'encodings'")
    if hook_dir is not None:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(hook_dir), env.get("PYTHONPATH", "")) if p)
    if tmpdir is not None:
        env["TMPDIR"] = str(tmpdir)  # ecos extracts FMUs/SSPs to $TMPDIR/ecos_<name>_<uuid>
    return env


# Modules whose teardown during Py_FinalizeEx is known to corrupt memory in an embedded interpreter.
PIN_AT_EXIT = ("scipy._lib._uarray._uarray",)

_SITECUSTOMIZE = """\
# Generated by cosim.export.ecos for one ecos run.  Keeps modules listed below alive at interpreter
# shutdown (pythonfmu calls Py_FinalizeEx when the host process exits), then hands over to
# whatever sitecustomize this file shadows.
import atexit as _atexit, os as _os, sys as _sys

_PIN = {pin!r}

def _run_ecos_pin_modules():
    import ctypes
    for name in _PIN:
        mod = _sys.modules.get(name)
        if mod is not None:
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(mod))  # never released -> no module_dealloc

_atexit.register(_run_ecos_pin_modules)

_here = _os.path.dirname(_os.path.abspath(__file__))
def _run_ecos_chain():
    import importlib.machinery, importlib.util
    path = [p for p in _sys.path if _os.path.abspath(p or ".") != _here]
    spec = importlib.machinery.PathFinder.find_spec("sitecustomize", path)
    if spec is not None and spec.loader is not None:
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)

_run_ecos_chain()
"""


def _write_exit_hook(directory: Path, pin: Sequence[str]) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "sitecustomize.py").write_text(_SITECUSTOMIZE.format(pin=tuple(pin)))
    return directory


# --------------------------------------------------------------------------- start values
def fmu_variable_types(fmu: Path) -> dict[str, str]:
    """name -> 'Real'|'Integer'|'Boolean'|'String'|'Enumeration' from an FMI 2 modelDescription.xml."""
    with zipfile.ZipFile(fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    types: dict[str, str] = {}
    for sv in root.iter("ScalarVariable"):
        for child in sv:
            if child.tag in ("Real", "Integer", "Boolean", "String", "Enumeration"):
                types[sv.get("name", "")] = child.tag
    return types


def _format_value(type_name: str, value: Any) -> tuple[str, str]:
    if type_name == "Real":
        return "Real", repr(float(value))
    if type_name in ("Integer", "Enumeration"):
        if isinstance(value, float) and not value.is_integer():
            raise ValueError(f"non-integer value {value!r} for an Integer variable")
        return "Integer", str(int(value))
    if type_name == "Boolean":
        return "Boolean", "true" if value else "false"
    if type_name == "String":
        return "String", str(value)
    raise ValueError(f"unsupported variable type {type_name}")


def add_parameter_set(
    component: ET.Element, set_name: str, values: Mapping[str, Any], types: Mapping[str, str], where: str
) -> None:
    bindings = component.find(f"{{{SSD_NS}}}ParameterBindings")
    if bindings is None:  # ecos reads only the first ssd:ParameterBindings, so reuse an existing one
        bindings = ET.SubElement(component, f"{{{SSD_NS}}}ParameterBindings")
    binding = ET.SubElement(bindings, f"{{{SSD_NS}}}ParameterBinding")
    pvalues = ET.SubElement(binding, f"{{{SSD_NS}}}ParameterValues")
    pset = ET.SubElement(pvalues, f"{{{SSV_NS}}}ParameterSet", {"version": "1.0", "name": set_name})
    params = ET.SubElement(pset, f"{{{SSV_NS}}}Parameters")
    for var, value in values.items():
        if var not in types:
            raise KeyError(f"{where}: no variable named {var!r} (has: {sorted(types)})")
        tag, text = _format_value(types[var], value)
        p = ET.SubElement(params, f"{{{SSV_NS}}}Parameter", {"name": var})
        ET.SubElement(p, f"{{{SSV_NS}}}{tag}", {"value": text})


def _split_ids(start_values: Mapping[str, Any], default_component: str | None) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for key, value in start_values.items():
        comp, sep, var = key.partition("::")
        if not sep:
            if default_component is None:
                raise KeyError(f"start value {key!r}: use 'component::variable' for an SSP")
            comp, var = default_component, key
        out.setdefault(comp, {})[var] = value
    return out


def _wrap_fmu_in_ssp(fmu: Path, dest: Path, start_values: Mapping[str, Any]) -> None:
    (dest / "resources").mkdir(parents=True)
    shutil.copy2(fmu, dest / "resources" / fmu.name)
    root = ET.Element(f"{{{SSD_NS}}}SystemStructureDescription", {"name": fmu.stem, "version": "1.0"})
    system = ET.SubElement(root, f"{{{SSD_NS}}}System", {"name": fmu.stem})
    elements = ET.SubElement(system, f"{{{SSD_NS}}}Elements")
    comp = ET.SubElement(
        elements, f"{{{SSD_NS}}}Component", {"name": LONE_INSTANCE, "source": f"resources/{fmu.name}"}
    )
    ET.SubElement(system, f"{{{SSD_NS}}}Connections")
    per_comp = _split_ids(start_values, LONE_INSTANCE)
    unknown = set(per_comp) - {LONE_INSTANCE}
    if unknown:
        raise KeyError(f"a lone FMU is instance {LONE_INSTANCE!r}; got components {sorted(unknown)}")
    add_parameter_set(comp, START_SET, per_comp[LONE_INSTANCE], fmu_variable_types(fmu), fmu.name)
    ET.ElementTree(root).write(dest / "SystemStructure.ssd", encoding="UTF-8", xml_declaration=True)


def _copy_ssp_with_start_values(
    ssp: Path, dest: Path, start_values: Mapping[str, Any], set_name: str
) -> None:
    if ssp.is_dir():
        shutil.copytree(ssp, dest)
    else:
        with zipfile.ZipFile(ssp) as zf:
            zf.extractall(dest)
    ssd_path = dest / "SystemStructure.ssd"
    tree = ET.parse(ssd_path)
    components = {c.get("name", ""): c for c in tree.getroot().iter(f"{{{SSD_NS}}}Component")}
    for comp_name, values in _split_ids(start_values, None).items():
        if comp_name not in components:
            raise KeyError(f"SSP has no component {comp_name!r} (has: {sorted(components)})")
        comp = components[comp_name]
        types = fmu_variable_types(dest / comp.get("source", ""))
        # Appended after any existing binding of the same set name, so these values win.
        add_parameter_set(comp, set_name, values, types, comp_name)
    tree.write(ssd_path, encoding="UTF-8", xml_declaration=True)


# --------------------------------------------------------------------------- CSV
def _finished(output: str) -> bool:
    """Whether ecos's log says it wrote its CSV and terminated the simulation."""
    lines = output.splitlines()
    return any("Wrote CSV data to file" in ln for ln in lines) and any("] Terminated." in ln for ln in lines)


def read_ecos_csv(path: Path) -> dict[str, list[float | int | str]]:
    """Columns of an ecos CSV ('iterations, time, inst::var[REAL], ...'); keys without the [TYPE] suffix.

    Note: ecos prints reals with 6 decimals (printf %f) -- |x| < 5e-7 reads as 0.
    """
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh, skipinitialspace=True))
    header, body = rows[0], rows[1:]
    cols: dict[str, list] = {}
    for j, name in enumerate(header):
        base, _, typ = name.partition("[")
        typ = typ.rstrip("]")
        converters: dict[str, Callable[[str], object]] = {
            "REAL": float,
            "INT": int,
            "BOOL": lambda s: s.strip().lower() in ("1", "true"),
            "STR": str,
        }
        conv = converters.get(typ, float if base == "time" else int if base == "iterations" else str)
        cols[base] = [conv(r[j]) if j < len(r) else None for r in body]
    return cols


def write_csv_config(path: Path, variables: Mapping[str, Sequence[str]]) -> Path:
    """An Ecos CSV configuration (``--csvConfig``, a ``.xml`` file) logging only ``variables``
    ({component: [variable, ...]}). Ecos writes String values unquoted, so a String holding a
    comma (the JSON parameters of a SignalSource) breaks its CSV unless it is left out."""
    root = ET.Element("ecos:CsvConfig")
    components = ET.SubElement(root, "ecos:components")
    for component, names in variables.items():
        element = ET.SubElement(components, "ecos:component", {"name": component})
        for name in names:
            ET.SubElement(element, "ecos:variable", {"name": name})
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)
    return path


def _truncate_csv(path: Path, stop: float, step: float) -> None:
    with open(path, newline="") as fh:
        lines = fh.read().splitlines(keepends=True)
    keep = [lines[0]] + [ln for ln in lines[1:] if float(ln.split(",")[1]) <= stop + step / 2]
    path.write_text("".join(keep))


# --------------------------------------------------------------------------- main entry point
def run_ecos(
    fmu_or_ssp: Path,
    stop: float,
    step: float,
    out_dir: Path,
    start_values: dict | None = None,
    *,
    parameter_set: str | None = None,
    timeout: float = 600.0,
    parallel: bool = False,
    fail_on: Sequence[str] = FMU_FAILURE_MARKERS,
    extra_args: Sequence[str] = (),
    pin_at_exit: Sequence[str] = PIN_AT_EXIT,
    keep_scratch: bool = False,
    logged: Mapping[str, Sequence[str]] | None = None,
    python: bool = True,
) -> Path:
    """Simulate an .fmu, an .ssp archive or an unpacked SSP directory with the ecos CLI.

    start_values: {"var": v} for a lone FMU (or "instance::var"), {"component::var": v} for an SSP.
        Applied in initialization mode via an SSP parameter set (works for inputs and parameters).
    parameter_set: name of a parameter set already defined in the SSP (merged with start_values).
    logged: {component: [variable, ...]} to write to the CSV (default: every variable).
    python: give Ecos the environment a pythonfmu FMU needs (libpython preloaded, the
        interpreter, the exit hook); False: only PATH (for unzip) and TMPDIR, nothing of Python,
        as for the native FMUs.
    Returns the path of the CSV (out_dir/<stem>.csv).  Raises EcosError on a non-zero exit, on a
    signal (ecos segfaults on many FMU errors), or when the FMU logged one of `fail_on`.
    """
    src = Path(fmu_or_ssp).resolve()
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    if not src.exists():
        raise FileNotFoundError(src)
    if step <= 0 or stop <= 0:
        raise ValueError("stop and step must be positive")
    n = round(stop / step)
    if abs(n * step - stop) > 1e-9 * max(1.0, abs(stop)):
        raise ValueError(f"stop={stop} is not an integer multiple of step={step}")
    n_run = max(n, MIN_STEPS)

    scratch = Path(tempfile.mkdtemp(prefix=".ecos_run_", dir=out_dir))
    tmpdir = scratch / "tmp"
    tmpdir.mkdir()
    try:
        is_fmu = src.suffix == ".fmu"
        stem = src.stem  # ecos uses path.stem for files *and* directories ("a.b/" -> "a.csv")
        target = src
        set_name = parameter_set
        if start_values:
            target = scratch / stem  # ecos names the CSV after this directory -> <stem>.csv
            if is_fmu:
                _wrap_fmu_in_ssp(src, target, start_values)
                set_name = START_SET
            else:
                set_name = parameter_set or START_SET
                _copy_ssp_with_start_values(src, target, start_values, set_name)
        elif parameter_set and is_fmu:
            raise ValueError("parameter_set only makes sense for an SSP")

        binary = find_ecos_binary()
        if python:
            hook = _write_exit_hook(scratch / "pyhook", pin_at_exit) if pin_at_exit else None
            env = ecos_env(tmpdir, hook_dir=hook)
        else:  # no variable of Python's: what a host without Python gives
            env = {"PATH": os.environ.get("PATH", os.defpath), "TMPDIR": str(tmpdir)}
        if shutil.which("unzip", path=env["PATH"]) is None:
            raise EcosError(
                "ecos extracts FMUs with the external `unzip` command; install it (apt-get install unzip)"
            )

        csv_stem = Path(target).stem  # what ecos will use
        csv_path = out_dir / f"{csv_stem}.csv"
        csv_path.unlink(missing_ok=True)
        cmd = [
            str(binary),
            "simulate",
            "--path",
            str(target),
            "--stepSize",
            repr(float(step)),
            # + step/2: ecos loops `while t + h <= stopTime` on an accumulated t, which otherwise
            # loses the last step to round-off (e.g. stop=2.3, h=0.1 ended at 2.2).
            "--stopTime",
            repr(n_run * step + step / 2),
            "--debugLogging",
            "-l",
            "debug",
        ]  # FMU log lines are emitted at debug level
        if not parallel:
            cmd.append("--noParallel")
        if set_name:
            cmd += ["--parameterSet", set_name]
        if logged is not None:
            cmd += ["--csvConfig", str(write_csv_config(scratch / "csv_config.xml", logged))]
        cmd += list(extra_args)

        proc = subprocess.Popen(
            cmd,
            cwd=out_dir,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        try:
            output, _ = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # only the group we created
            output, _ = proc.communicate()
            raise EcosError(f"ecos timed out after {timeout}s", None, output) from None
        (out_dir / f"{csv_stem}.ecos.log").write_text(output)

        rc = proc.returncode
        bad = [ln for ln in output.splitlines() if any(m in ln for m in fail_on)]
        if rc < 0 and _finished(output) and csv_path.is_file():
            # The simulation ended and its CSV is complete; the host then died while exiting.
            # pythonfmu 0.7's library destructors run after its interpreter has finalised and
            # corrupt the heap now and then ("corrupted double-linked list"); not the run's fault.
            warnings.warn(
                f"ecos died with signal {signal.Signals(-rc).name} while exiting, after it wrote "
                f"{csv_path.name} (pythonfmu's exit-time destructors); the results are complete",
                RuntimeWarning,
                stacklevel=2,
            )
            rc = 0
        if rc != 0:
            why = f"signal {signal.Signals(-rc).name}" if rc < 0 else f"exit code {rc}"
            hint = {
                -signal.SIGSEGV: " (ecos 0.7.2 segfaults when an FMU fails to load/instantiate or after an "
                "fmi2Error/fmi2Fatal, e.g. a Python exception or ImportError inside the FMU)",
                -signal.SIGFPE: " (ecos 0.7.2: fewer than 10 steps)",
                -signal.SIGABRT: " (uncaught exception, e.g. scenario variable not found)",
            }.get(rc, "")
            fmu_msgs = ("FMU messages:\n" + "\n".join(bad[:20]) + "\n") if bad else ""
            raise EcosError(
                f"ecos failed with {why}{hint}\n{fmu_msgs}cmd: {' '.join(cmd)}\n"
                f"--- output tail ---\n{output[-4000:]}",
                rc,
                output,
            )
        if bad:
            raise EcosError(
                "FMU reported failure status (ecos ignores it and carries on):\n" + "\n".join(bad[:20]),
                rc,
                output,
            )
        if not csv_path.is_file():
            raise EcosError(f"ecos exited 0 but wrote no {csv_path}\n{output[-4000:]}", rc, output)
        if n_run != n:
            _truncate_csv(csv_path, stop, step)
        return csv_path
    finally:
        if not keep_scratch:
            shutil.rmtree(scratch, ignore_errors=True)
