"""The rooms of the project and the one-way imports between them (the package docstrings state
them; this test holds them).

Every ``import`` and ``from … import`` of every module is read from its syntax tree, at any
depth (a function-level import counts as much as a top-level one).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: The project's packages outside ``cosim``, bottom first: each may import those before it.
BASE = ("plant_models", "references", "fmu_controller", "fmus")

#: The cosim top-level modules besides cli.py (run, system, engine, fmu_build, reference_check).
COSIM_TOP = "cosim.<top>"

#: What each room may import of the project, besides itself.
ALLOWED: dict[str, set[str]] = {
    "plant_models": set(),
    "references": {"plant_models"},
    "fmu_controller": {"plant_models", "references"},
    "fmus": {"plant_models", "references", "fmu_controller"},
    "cosim.master": set(BASE),
    "cosim.results": set(BASE),
    "cosim.scenario": {*BASE, "cosim.master", "cosim.results"},
    COSIM_TOP: {*BASE, "cosim.master", "cosim.results", "cosim.scenario"},
    "cosim.export": {*BASE, "cosim.master", "cosim.results", "cosim.scenario", COSIM_TOP},
    "cosim.campaign": {*BASE, "cosim.master", "cosim.results", "cosim.scenario", COSIM_TOP},
    "cosim.cli": {*BASE, "cosim.master", "cosim.results", "cosim.scenario", COSIM_TOP, "cosim.export",
                  "cosim.campaign"},
}

COSIM_ROOMS = ("cosim.master", "cosim.results", "cosim.scenario", "cosim.export", "cosim.campaign")


def room_of(module: str) -> str | None:
    """The room a dotted module name belongs to, or None outside the project."""
    top = module.split(".")[0]
    if top in BASE:
        return top
    if top != "cosim":
        return None
    if module == "cosim":
        return COSIM_TOP  # the package docstring only
    for room in COSIM_ROOMS:
        if module == room or module.startswith(room + "."):
            return room
    return "cosim.cli" if module == "cosim.cli" else COSIM_TOP


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(path: Path) -> set[str]:
    """The absolute module names a file imports."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)  # `from cosim import x`
    return names


def project_modules() -> list[Path]:
    return sorted(
        p for top in (*BASE, "cosim") for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts
    )


@pytest.mark.parametrize("path", project_modules(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_imports_run_one_way(path: Path) -> None:
    room = room_of(module_name(path))
    assert room is not None
    bad = sorted(
        name for name in imported(path)
        if (other := room_of(name)) is not None and other != room and other not in ALLOWED[room]
    )
    assert not bad, f"{path.relative_to(ROOT)} ({room}) may not import {', '.join(bad)}"


def test_the_rules_catch_a_backward_import(tmp_path: Path) -> None:
    """The check itself: the master importing the scenario format, or a controller importing an
    FMU adapter, is refused."""
    probe = tmp_path / "probe.py"
    probe.write_text("from cosim.scenario.format import load_scenario\nimport fmus.guard\n")
    names = imported(probe)
    assert "cosim.scenario" not in ALLOWED[room_of("cosim.master.execution")]
    assert {room_of(n) for n in names} == {"cosim.scenario", "fmus"}
    assert "fmus" not in ALLOWED[room_of("fmu_controller.mh_hinf")]
    assert room_of("cosim.cli") == "cosim.cli" and room_of("cosim.run") == COSIM_TOP


def test_every_package_states_its_role_and_imports() -> None:
    for init in sorted(p for p in project_modules() if p.name == "__init__.py"):
        if "native" in init.relative_to(ROOT).parts:
            continue
        doc = ast.get_docstring(ast.parse(init.read_text())) or ""
        where = init.relative_to(ROOT)
        assert "import" in doc.lower(), f"{where}: the docstring does not say what it may import"
