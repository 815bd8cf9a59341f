"""Draw the rooms of the project (docs/rooms.png) and the one-way import rule between them.

Run from the repository's root: ``python docs/rooms.py`` (matplotlib only). The layers are
those of ``ALLOWED`` in ``tests/test_layout.py``: a room may import every room drawn below it
and none beside or above it; that test, not this picture, is what enforces the rule, and the
script refuses to draw a picture that disagrees with it.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

#: Layers bottom first; each entry is (room, its modules, its role).
LAYERS: list[list[tuple[str, str, str]]] = [
    [("plant_models/", "parameters, robot, timing", "the robot model (1)–(2), RK4")],
    [("references/", "flat, paths, library, feasibility, time_scaling",
      "reference trajectories (33), their feasibility")],
    [("fmu_controller/", "lmi, ipm + sdp_ipm.c, mh_hinf, dfl, linearisation, config, base",
      "the controllers as plain objects: (8), (31), Algorithm 1, DFL (34)–(35)")],
    [("fmus/", "guard, plant, controller, mhhinf, dfl;  native/ (C sources)",
      "the FMU adapters: no control law here")],
    [("cosim/master/", "slave, execution, manipulators, signals, pool", "the FMI master"),
     ("cosim/results/", "writer, metrics, plots, compare", "what a run leaves")],
    [("cosim/scenario/", "format, toml_table, wiring, overrides, reference_table, expect",
      "the scenario files")],
    [("cosim/ (top level)", "run, system, engine, fmu_build, reference_check",
      "one run, the Python engine, the FMU build")],
    [("cosim/export/", "ssp, osp, crosscheck, ecos, libcosim, signal_source",
      "the scenario for other tools"),
     ("cosim/campaign/", "spec, sweep, report, cli", "many runs of one scenario")],
    [("cosim/cli.py", "wmr-cosim", "the command line")],
]

#: Fill colours: the model and controller rooms, the FMUs, the co-simulation rooms.
COLOURS = {"plant_models/": "#dbe9f6", "references/": "#dbe9f6", "fmu_controller/": "#dbe9f6",
           "fmus/": "#fde5c8"}
COSIM_COLOUR = "#dcefd9"

WIDTH, HEIGHT, GAP = 10.0, 0.82, 0.28  # figure units: a layer's width, a box's height, between layers


def room_name(label: str) -> str:
    """The name ``tests/test_layout.py`` gives the room drawn as ``label``."""
    if label.startswith("cosim/ "):
        return "cosim.<top>"
    return label.removesuffix(".py").rstrip("/").replace("/", ".")


def check_against_layout_test() -> None:
    """Fail unless every room may import exactly the rooms drawn below it, as ``ALLOWED`` says."""
    import sys

    root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root / "tests"))
    from test_layout import ALLOWED

    below: set[str] = set()
    for layer in LAYERS:
        names = [room_name(room) for room, _, _ in layer]
        for name in names:
            if ALLOWED[name] != below:
                raise SystemExit(f"docs/rooms.py: {name} may import {sorted(ALLOWED[name])} by "
                                 f"tests/test_layout.py, the picture says {sorted(below)}")
        below |= set(names)
    if below != set(ALLOWED):
        raise SystemExit(f"docs/rooms.py: rooms not drawn: {sorted(set(ALLOWED) - below)}")


def draw(out: Path) -> None:
    fig, ax = plt.subplots(figsize=(9.0, 8.6))
    y = 0.0
    centres: list[float] = []
    for layer in LAYERS:
        n = len(layer)
        box_w = (WIDTH - 0.3 * (n - 1)) / n
        for i, (room, modules, role) in enumerate(layer):
            x = i * (box_w + 0.3)
            ax.add_patch(FancyBboxPatch((x, y), box_w, HEIGHT, boxstyle="round,pad=0.02,rounding_size=0.08",
                                        facecolor=COLOURS.get(room, COSIM_COLOUR), edgecolor="#444444",
                                        linewidth=1.0))
            ax.text(x + 0.12, y + HEIGHT - 0.2, room, fontsize=10.5, fontweight="bold", va="center",
                    family="monospace")
            ax.text(x + 0.12, y + HEIGHT / 2 - 0.06, role, fontsize=8.5, va="center")
            ax.text(x + 0.12, y + 0.14, modules, fontsize=7.5, va="center", color="#333333",
                    family="monospace")
        centres.append(y + HEIGHT / 2)
        y += HEIGHT + GAP
    top = y - GAP
    ax.add_patch(FancyArrowPatch((WIDTH + 0.45, top - 0.2), (WIDTH + 0.45, 0.2), arrowstyle="-|>",
                                 mutation_scale=18, linewidth=1.6, color="#8a1c1c"))
    ax.text(WIDTH + 0.65, top / 2, "imports run downward only\n(tests/test_layout.py)", rotation=90,
            va="center", ha="center", fontsize=9, color="#8a1c1c")
    ax.text(0.0, top + 0.2, "Rooms of wmr-mhhinf: each may import the rooms below it, none beside or above",
            fontsize=10.5, va="bottom")
    ax.set_xlim(-0.2, WIDTH + 1.1)
    ax.set_ylim(-0.2, top + 0.6)
    ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    check_against_layout_test()
    draw(Path(__file__).resolve().parent / "rooms.png")
