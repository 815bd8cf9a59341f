"""The C host of examples/c_host/ (fmi2_host.c) for the tests that run an FMU outside Python:
compiled with a given compiler, its command-line arguments, and its CSV output as an array.

The host takes ``DIR MODEL GUID STEP N [VR=VALUE ...] -- [VR ...]`` and prints one row per
communication point: the time, then the Real outputs asked for.
"""

from __future__ import annotations

import subprocess
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).resolve().parent.parent / "examples" / "c_host" / "fmi2_host.c"


def compile_host(compiler: str, out: Path, *extra: str) -> Path:
    """fmi2_host.c compiled warning-free into ``out`` (``extra``: libraries or objects to link)."""
    subprocess.run([compiler, "-O2", "-Wall", "-Werror", "-o", str(out), str(SOURCE), *extra], check=True)
    return out


def host_arguments(
    model: str,
    guid: str,
    vr: Mapping[str, int | str],
    step: float,
    n: int,
    settings: Mapping[str, float],
    outputs: Iterable[str],
) -> list[str]:
    """The arguments after DIR: ``settings`` and ``outputs`` by name, given by value reference (``vr``)."""
    return [model, guid, repr(step), str(n), *(f"{vr[k]}={v!r}" for k, v in settings.items()), "--",
            *(str(vr[k]) for k in outputs)]


def host_rows(stdout: str) -> np.ndarray:
    """The host's CSV rows, (N + 1, 1 + outputs): the time, then the outputs."""
    return np.array([[float(v) for v in line.split(",")] for line in stdout.splitlines()])
