"""Run an SSP archive in OMSimulator's command line and read its result.

OMSimulator (OpenModelica's FMI/SSP co-simulation tool) is not installable from PyPI on a
machine without internet access to its binaries; build it from source (``docs/import_guide.md``
says how) and name the binary in ``$OMSIMULATOR`` or put ``OMSimulator`` on the PATH. Used by the
tests and by anyone who wants to check an export against this project's master.

:func:`run_omsimulator` runs ``OMSimulator --stopTime=T --resultFile=result.mat SSP`` in a
folder of its own, with an environment of ``PATH`` (the binary's folder, /usr/bin, /bin) and
``HOME`` (that folder) alone, and what the caller adds: no Python variable, which the native
FMUs do not need, and
:func:`read_mat` reads the result: OpenModelica's MAT v4 ``binTrans`` layout
(``name``, ``dataInfo``, ``data_1`` for parameters, ``data_2`` for the signals over time).
OMSimulator writes a row before and a row after the exchange at each communication point;
:func:`read_mat` keeps the last row of each time. Its CSV has 12 significant digits; the MAT file
has the doubles.

What OMSimulator's importer does with an SSP: ``cosim.export.ssp``'s docstring; it sets no String
parameter (``Values::importStartValuesHelper`` takes Real, Integer and Boolean), which is why the
native exports carry their disturbances as tables and every export its Strings as the starts of
configured copies of the FMUs (``cosim.export.fmu_copy``). The pythonfmu FMUs need their host
set up (:func:`pythonfmu_environment`).
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from cosim.export.ecos import ecos_env
from cosim.export.tools import find_binary

#: How long a run may take [s] (the paper's 50 s run with the native FMUs: about 1.4 s here).
TIMEOUT = 600.0


class OMSimulatorError(RuntimeError):
    """OMSimulator failed on the archive: the message has its last words."""


def binary() -> Path | None:
    """The OMSimulator binary: ``$OMSIMULATOR``, else ``OMSimulator`` on the PATH, else None."""
    return find_binary("OMSIMULATOR", "OMSimulator")


def why_unavailable() -> str | None:
    """Why OMSimulator cannot run here, or None if it can."""
    if binary() is None:
        return "no OMSimulator: build it from source and set $OMSIMULATOR (docs/import_guide.md)"
    return None


def pythonfmu_environment() -> dict[str, str]:
    """What a C host needs to load this project's pythonfmu FMUs (docs/import_guide.md): the
    variables of :func:`cosim.export.ecos.ecos_env` alone (this interpreter's libpython
    preloaded, this interpreter as PYTHONEXECUTABLE, its folder first on PATH)."""
    return ecos_env(base={})


def run_omsimulator(
    ssp: Path, stop: float, folder: Path, environment: Mapping[str, str] | None = None
) -> Path:
    """Run ``ssp`` to ``stop`` [s] in ``folder`` (created); returns the result file (MAT).
    ``environment``: variables besides PATH and HOME (a PATH given goes first on the PATH).

    Raises:
        OMSimulatorError: no binary, a non-zero exit, an error in its log, or no result.
    """
    exe = binary()
    if exe is None:
        raise OMSimulatorError(why_unavailable() or "")
    folder.mkdir(parents=True, exist_ok=True)
    result = folder / "result.mat"
    extra = dict(environment or {})
    done = subprocess.run(
        [str(exe), f"--stopTime={float(stop)!r}", f"--resultFile={result.name}", "--tempDir=tmp",
         str(Path(ssp).resolve())],
        cwd=folder, capture_output=True, text=True, timeout=TIMEOUT,
        env={**extra, "HOME": str(folder),
             "PATH": os.pathsep.join(p for p in (extra.get("PATH"), str(exe.parent), "/usr/bin:/bin") if p)},
    )
    log = (done.stdout + done.stderr).strip()
    errors = [line for line in log.splitlines() if line.startswith("error:")]
    if done.returncode != 0 or errors or not result.is_file():
        last = "; ".join(errors) or log[-1000:] or f"exit status {done.returncode}"
        raise OMSimulatorError(f"OMSimulator could not run {Path(ssp).name}: {last}")
    return result


def read_mat(path: Path) -> dict[str, np.ndarray]:
    """{signal name: values over time} and "time" of an OMSimulator MAT result, one value per
    time (the last row of each; times closer than 1e-9 relative are one time)."""
    from scipy.io import loadmat

    mat = loadmat(str(path), chars_as_strings=False)
    chars = mat["name"]  # (longest name, n): one name per column (binTrans)
    names = ["".join(chars[:, j]).rstrip("\x00 ") for j in range(chars.shape[1])]
    info, data_1, data_2 = mat["dataInfo"], mat["data_1"], mat["data_2"]
    time = data_2[0]
    # the last row of each time (its master sums its steps: times of one point may differ in ulps)
    keep = np.append(np.diff(time) > 1e-9 * np.maximum(1.0, np.abs(time[1:])), True)
    out: dict[str, np.ndarray] = {"time": time[keep]}
    for j, name in enumerate(names):
        which, column = int(info[0, j]), int(info[1, j])
        if name == "time" or which == 0:
            continue
        data = data_2 if which == 2 else data_1
        values = np.sign(column) * data[abs(column) - 1]
        out[name] = values[keep] if which == 2 else np.full(int(keep.sum()), values[0])
    return out
