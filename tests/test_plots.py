"""Tests of cosim.results.plots: the expected PNG files are written, fig5 only with a γ."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.results.plots import write_figures, write_overlay
from cosim.results.writer import COLUMNS

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _columns(with_gamma: bool) -> dict[str, np.ndarray]:
    n = 200
    t = np.arange(n) * 0.01
    cols = {name: np.zeros(n) for name in COLUMNS}
    cols["time"] = t
    cols["reference.x_d"], cols["reference.y_d"] = np.cos(t), np.sin(t)
    cols["reference.phi_d"] = t + np.pi / 2
    cols["plant.x"], cols["plant.y"] = np.cos(t) + 0.1 * np.exp(-t), np.sin(t)
    cols["plant.phi"] = cols["reference.phi_d"] + 0.1
    cols["controller.tau1"] = 5.0 * np.sin(5 * t)
    cols["plant.tau1_applied"] = np.clip(cols["controller.tau1"], -4.0, 4.0)
    cols["controller.gamma"] = np.where(t > 0.5, 2.0, np.nan) if with_gamma else np.full(n, np.nan)
    cols["controller.lyapunov_ratio"] = np.exp(-t)
    return cols


def _is_png(path: Path) -> bool:
    data = path.read_bytes()
    return len(data) > 1000 and data.startswith(PNG_SIGNATURE)


@pytest.mark.slow
def test_write_figures_with_and_without_gamma(tmp_path: Path) -> None:
    full, nogamma = tmp_path / "full", tmp_path / "nogamma"
    full.mkdir()
    nogamma.mkdir()
    paths = write_figures(_columns(True), full, 4.0, "paper")
    names = ["fig3_trajectory.png", "fig4_errors_torques.png", "fig5_gamma_lyapunov.png"]
    assert [p.name for p in paths] == names
    assert sorted(p.name for p in full.iterdir()) == names
    assert all(_is_png(p) for p in paths)

    paths = write_figures(_columns(False), nogamma, 4.0, "dfl")
    assert [p.name for p in paths] == names[:2]
    assert not (nogamma / "fig5_gamma_lyapunov.png").exists()
    assert all(_is_png(p) for p in paths)


def test_write_overlay(tmp_path: Path) -> None:
    paths = write_overlay({"a": _columns(True), "b": _columns(False)}, tmp_path, 4.0)
    assert paths == [tmp_path / "compare_errors_torques.png"]
    assert _is_png(paths[0])


def test_import_is_cheap() -> None:
    code = "import sys, cosim.results.plots; sys.exit('matplotlib' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parent.parent, check=False)
    assert done.returncode == 0
