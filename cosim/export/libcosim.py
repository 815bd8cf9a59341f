"""Run an SSP archive or an OSP system structure in libcosim (libcosimpy 0.0.6, libcosim 0.11.2).

libcosim is the co-simulation library of DNV's Open Simulation Platform; ``pip install
libcosimpy`` brings it with its C API. Used by the tests and by anyone who wants to check the
exports (:mod:`cosim.export.ssp`, :mod:`cosim.export.osp`) outside this project's master.

libcosim runs in a child process (``python -m cosim.export.libcosim``): a pythonfmu FMU that
fails to load, or libcosim itself, may end the process with a signal (libcosimpy 0.0.6
dereferences a null execution when an SSP names no step size), and that must surface as an
error of the caller, not end it. :func:`run_libcosim` raises :class:`LibcosimError` with the
child's last words: libcosim's own error message, or the signal that ended it.

The child runs the FMUs on the interpreter that calls :func:`run_libcosim` (``sys.executable``),
so a pythonfmu FMU finds the packages the caller has; it needs no ``LD_PRELOAD``, as the
interpreter already holds libpython.

What libcosim's fixed-step algorithm does (``fixed_step_algorithm.cpp``): at every base step
each slave due steps, all of them, then the outputs of the slaves that stepped are copied to
the inputs they feed, which are set before the next step (a Jacobi master; a slave of step
k·h is due every k base steps, and a connection is copied every lcm of its two ends' k). An
output is read right after its slave's step, before its inputs of that instant are set: the
controller's torque that the robot applies over [t, t + h) is the one computed from the
measurement of t − h (of t − k·h at a controller step k·h).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: How long a child may run [s] before it is stopped (the paper's 50 s run takes about 10 s here).
TIMEOUT = 600.0


class LibcosimError(RuntimeError):
    """libcosim could not load or run the system: the message says why (its error, or the signal)."""


def why_unavailable() -> str | None:
    """Why libcosim cannot run here (what to install), or None if it can."""
    if importlib.util.find_spec("libcosimpy") is None:
        return "libcosimpy is not installed (pip install libcosimpy)"
    return None


def run_libcosim(
    path: Path,
    stop: float,
    observed: Mapping[str, Sequence[str]],
    step: float | None = None,
    timeout: float = TIMEOUT,
) -> dict[str, np.ndarray]:
    """Run ``path`` in libcosim from its start until ``stop`` [s]; the Real values ``observed``.

    ``path``: an ``.ssp`` archive, a folder holding ``SystemStructure.ssd``, or an
    ``OspSystemStructure.xml``. ``observed``: {instance: [variable, …]}. ``step``: the base step
    [s] to impose on an SSP (None: the one the SSP names, libcosim's ``osp:FixedStepAlgorithm``;
    an OSP structure always names its own).

    Returns {"time": (n,), "<instance>.<variable>": (n,)}, one row after each base step
    (t = h, 2h, … up to ``stop``).

    Raises:
        LibcosimError: libcosim refused the system or a step, the child ended with a signal,
            or it ran longer than ``timeout`` [s]; the message says which, with libcosim's words.
    """
    path = Path(path).resolve()
    with tempfile.TemporaryDirectory(prefix="libcosim_") as tmp:
        out = Path(tmp) / "run.npz"
        request = {"path": str(path), "stop": float(stop), "step": step,
                   "observed": {k: list(v) for k, v in observed.items()}, "out": str(out)}
        command = [sys.executable, "-m", "cosim.export.libcosim", json.dumps(request)]
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])  # this checkout's packages, first
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env, cwd=tmp)
        except subprocess.TimeoutExpired as exc:
            raise LibcosimError(f"libcosim ran {path.name} for more than {timeout:g} s; stopped") from exc
        if done.returncode != 0:
            raise LibcosimError(_why_failed(path, done.returncode, done.stderr))
        with np.load(out) as data:
            return {name: data[name] for name in data.files}


def _why_failed(path: Path, returncode: int, stderr: str) -> str:
    """One message for a child that did not finish: its own last line, or the signal."""
    lines = [line for line in stderr.strip().splitlines() if line.strip()]
    said = lines[-1] if lines else "(nothing on stderr)"
    if returncode < 0:
        name = signal.Signals(-returncode).name
        return f"libcosim crashed running {path.name} (signal {name}); its last words: {said}"
    return f"libcosim could not run {path.name} (exit status {returncode}): {said}"


# ----------------------------------------------------------------------------- in the child process
def _child(request: dict) -> None:
    """Load, step and record as :func:`run_libcosim` asks; write the rows into ``request["out"]``."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    path, stop, step = Path(request["path"]), float(request["stop"]), request["step"]
    execution = _load(CosimExecution, path, step)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    reads = []
    for instance, names in request["observed"].items():
        index = execution.slave_index_from_instance_name(instance)
        if index is None:
            raise SystemExit(f"{path.name} has no instance {instance!r}")
        described = {v.name.decode(): v for v in execution.slave_variables(index)}
        real = CosimVariableType.REAL.value
        missing = [n for n in names if n not in described or described[n].type != real]
        if missing:
            raise SystemExit(f"{instance} has no Real variables {missing}")
        reads.append((instance, list(names), index, [described[n].reference for n in names]))
    times: list[float] = []
    rows: dict[str, list[float]] = {f"{i}.{n}": [] for i, names, _, _ in reads for n in names}
    while True:
        now = execution.status().current_time * 1e-9
        if now >= stop - 1e-9:
            break
        if not execution.step():
            raise SystemExit(f"a step from t = {now:g} s failed: {_last_error()}")
        times.append(execution.status().current_time * 1e-9)
        for instance, names, index, refs in reads:
            for name, value in zip(names, observer.last_real_values(index, refs), strict=True):
                rows[f"{instance}.{name}"].append(value)
    columns: dict[str, Any] = {"time": np.array(times), **{k: np.array(v) for k, v in rows.items()}}
    np.savez(request["out"], **columns)


def _load(execution_class, path: Path, step: float | None):
    """The execution of an SSP or an OSP structure (SystemExit with libcosim's message if refused)."""
    if path.name.endswith(".xml"):
        if step is not None:
            raise SystemExit("an OSP system structure names its own step sizes; pass no step")
        make = lambda: execution_class.from_osp_config_file(str(path))  # noqa: E731
    elif step is None:
        make = lambda: execution_class.from_ssp_file(str(path))  # noqa: E731
    else:
        make = lambda: execution_class.from_ssp_file(str(path), step_size=round(step * 1e9))  # noqa: E731
    try:
        return make()
    except AssertionError as exc:  # libcosimpy asserts on a null execution
        raise SystemExit(f"loading {path.name} failed: {_last_error() or exc}") from None


def _last_error() -> str:
    from libcosimpy._internal import get_last_error_message

    return get_last_error_message()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Run one libcosim request (used by run_libcosim).")
    parser.add_argument("request", help="the request as JSON (see run_libcosim)")
    request = json.loads(parser.parse_args(argv).request)
    status = 0
    try:
        _child(request)
    except SystemExit as exc:  # a refusal, already worded
        print(exc.code, file=sys.stderr)
        status = 1
    except Exception as exc:  # libcosimpy's own errors
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        status = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)  # pythonfmu's library destructors after finalisation can crash a normal exit


if __name__ == "__main__":
    sys.exit(main())
