"""The reference library: every kind against finite differences and open-loop (1), waypoints
passed through, C^3 joins, time-scaling, the feasibility check, and impossible requests."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.scenario.format import ScenarioError, load_scenario
from plant_models import RobotParameters
from references.feasibility import FeasibilityLimits, along_path_profile, check, scale_uniformly
from references.flat import EightReference, FlatReference
from references.library import build_reference, from_json, to_json
from references.paths import CircleReference, PolylineReference, WaypointReference
from references.time_scaling import scaled
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture
from tests.test_reference import assert_open_loop_follows

ROBOT = RobotParameters()
ROOT = Path(__file__).resolve().parent.parent
SLALOM = [[0.0, 0.0], [1.0, 0.6], [2.0, -0.6], [3.0, 0.6], [4.0, -0.6], [5.0, 0.6], [6.0, 0.0]]
LIMITS = FeasibilityLimits(ROBOT.tau_max, margin=0.5, min_speed=0.05)


def _slalom() -> WaypointReference:
    return WaypointReference(ROBOT, SLALOM, speed=1.0)


def _references() -> dict[str, FlatReference]:
    slalom = _slalom()
    profile, factor, _ = along_path_profile(slalom, LIMITS, 20.0)
    return {
        "circle": CircleReference(ROBOT, radius=1.0, speed=0.3),
        "circle_cw": CircleReference(ROBOT, radius=0.5, speed=0.4, clockwise=True),
        "polyline_open": PolylineReference(ROBOT, [[0, 0], [3, 0], [3, 2], [5, 3]], 0.3, 0.5),
        "polyline_closed": PolylineReference(ROBOT, [[0, 0], [4, 0], [4, 2], [0, 2]], 0.3, 0.5, closed=True),
        "waypoints_open": WaypointReference(ROBOT, [[0, 0], [1.5, 0.5], [3, 0], [4, 1], [3, 2]], 0.25),
        "waypoints_closed": WaypointReference(ROBOT, [[0, 0], [2, 0], [2, 1.5], [0, 1.5]], 0.3, closed=True),
        "slalom_uniform": scaled(slalom, 2.0),
        "slalom_along_path": scaled(slalom, factor, profile),
    }


REFERENCES = _references()
KINDS = sorted(REFERENCES)


@pytest.mark.parametrize("name", KINDS)
def test_flat_derivatives_match_finite_differences(name: str) -> None:
    ref = REFERENCES[name]
    t = np.linspace(0.0517, 39.9317, 797)  # not within h of the pieces' joins
    h = 1e-5
    f0, fp, fm = ref.flat_outputs(t), ref.flat_outputs(t + h), ref.flat_outputs(t - h)
    for rows_0, rows_p, rows_m in ((f0.x, fp.x, fm.x), (f0.y, fp.y, fm.y)):
        for order in range(3):
            fd = (rows_p[order] - rows_m[order]) / (2 * h)
            assert np.allclose(fd, rows_0[order + 1], atol=1e-7, rtol=1e-6), (name, order)


@pytest.mark.parametrize("name", KINDS)
def test_state_and_input_match_finite_differences(name: str) -> None:
    """φ̇_d = ω_d, ẋ_d = v_d cos φ_d …, and β1 s1 = v̇_d, β2 s2 = ω̇_d: u_d is the torque of (1)."""
    ref = REFERENCES[name]
    t = np.linspace(0.0517, 39.9317, 797)
    h = 1e-5
    s0, sp, sm = ref.sample(t), ref.sample(t + h), ref.sample(t - h)
    d_xi = (sp.xi_d - sm.xi_d) / (2 * h)
    x0 = s0.xi_d
    assert np.allclose(d_xi[:, 0], x0[:, 3] * np.cos(x0[:, 2]), atol=1e-6)
    assert np.allclose(d_xi[:, 1], x0[:, 3] * np.sin(x0[:, 2]), atol=1e-6)
    assert np.allclose(d_xi[:, 2], x0[:, 4], atol=1e-5)
    assert np.allclose(d_xi[:, 3], ROBOT.beta1 * s0.u_d.sum(axis=1), atol=1e-6)
    assert np.allclose(d_xi[:, 4], ROBOT.beta2 * (s0.u_d[:, 0] - s0.u_d[:, 1]), atol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("name", KINDS)
def test_open_loop_u_d_reproduces_xi_d(name: str) -> None:
    """u_d(t) fed to the model (1) from ξ_d(0) stays on ξ_d (across the joins of the pieces)."""
    assert_open_loop_follows(REFERENCES[name], 25.0)


@pytest.mark.parametrize("name", ["polyline_open", "polyline_closed", "waypoints_open", "waypoints_closed"])
def test_pieces_join_three_times_differentiably(name: str) -> None:
    """At every join (and at the end of an open path, where it goes on straight) the position
    and its first three derivatives agree from both sides."""
    ref = REFERENCES[name]
    joins = ref.curve.starts[1:]  # type: ignore[attr-defined]
    eps = 1e-9
    left, right = ref.curve.evaluate(joins - eps), ref.curve.evaluate(joins + eps)  # type: ignore[attr-defined]
    scale = np.array([1.0, 1.0, 10.0, 100.0])[:, None, None]  # a third derivative changes by ~1e-8 here
    assert np.all(np.abs(left - right) < 1e-6 * scale)


@pytest.mark.parametrize("closed", [False, True])
def test_waypoint_path_passes_through_its_waypoints(closed: bool) -> None:
    points = [[0.0, 0.0], [1.5, 0.5], [3.0, 0.0], [4.0, 1.0], [3.0, 2.0]]
    ref = WaypointReference(ROBOT, points, 0.25, closed=closed)
    at_times = ref.sample(ref.times).xi_d[:, :2]
    expected = np.vstack((points, points[:1])) if closed else np.array(points)
    assert np.allclose(at_times, expected, atol=1e-9)
    chords = np.hypot(*np.diff(expected, axis=0).T)
    assert np.allclose(np.diff(ref.times), chords / 0.25)  # times from the nominal speed


def test_polyline_lines_are_straight_at_the_speed() -> None:
    ref = REFERENCES["polyline_closed"]
    s = ref.sample(np.linspace(0.0, 5.0, 51))  # the first line: 0.5 m after the corner at (0, 0)
    assert np.allclose(s.xi_d[:, 1], 0.0) and np.allclose(s.xi_d[:, 3], 0.3)
    assert np.allclose(s.xi_d[:, 0], 0.5 + 0.3 * s.t) and np.allclose(s.u_d, 0.0, atol=1e-12)


def test_circle_needs_no_torque_and_closes() -> None:
    ref = REFERENCES["circle"]
    period = 2 * math.pi * 1.0 / 0.3
    s = ref.sample(np.array([0.0, period / 2, period]))
    assert np.allclose(s.xi_d[:, :2], [[0, 0], [0, 2], [0, 0]], atol=1e-12)
    assert np.allclose(s.u_d, 0.0, atol=1e-12)


def test_uniform_scaling_divides_u_d_by_the_factor_squared() -> None:
    base = _slalom()
    c = 1.7
    t = np.linspace(0.0, 9.0, 301)
    slow, fast = scaled(base, c).sample(c * t), base.sample(t)
    assert np.allclose(slow.xi_d[:, :3], fast.xi_d[:, :3], atol=1e-12)  # the same path and heading
    assert np.allclose(slow.xi_d[:, 3:], fast.xi_d[:, 3:] / c)
    assert np.allclose(slow.u_d, fast.u_d / c**2)


def test_infeasible_slalom_becomes_feasible_by_time_scaling() -> None:
    base = _slalom()
    as_given = check(base, LIMITS, 20.0)
    assert not as_given.torque_ok and as_given.peak_u > ROBOT.tau_max
    factor, uniform = scale_uniformly(base, LIMITS, 20.0)
    assert uniform.feasible and uniform.factor == factor
    assert factor == pytest.approx(math.sqrt(as_given.peak_u / LIMITS.torque_bound), rel=1e-3)
    profile, extra, along = along_path_profile(base, LIMITS, 20.0)
    assert along.feasible and along.peak_u <= LIMITS.torque_bound
    assert min(profile.rates) < 1.0 and along.slowest_rate < 1.0
    # along the path only the turns are slowed: the slalom's end is reached sooner than uniformly
    end = base.duration
    along_ref = scaled(base, extra, profile)
    assert along_ref.time_map(np.array([end * factor]))[0][0] > end  # type: ignore[attr-defined]


def test_definitions_round_trip_through_json() -> None:
    base = {"kind": "waypoints", "points": SLALOM, "speed": 1.0, "closed": False}
    profile, factor, _ = along_path_profile(_slalom(), LIMITS, 20.0)
    definition = {
        **base,
        "time_scale": {"factor": factor, "knots": list(profile.knots), "rates": list(profile.rates)},
    }
    direct, via_json = build_reference(definition, ROBOT), from_json(to_json(definition), ROBOT)
    t = np.linspace(0.0, 20.0, 401)
    a, b = direct.sample(t), via_json.sample(t)
    assert np.array_equal(a.xi_d, b.xi_d) and np.array_equal(a.u_d, b.u_d)  # to the bit


def test_the_eight_is_unchanged() -> None:
    t = np.arange(0.0, 60.0, 0.01)
    old = EightReference(ROBOT, 2.0, 0.5, 7.0).sample(t)
    new = build_reference({"kind": "eight", "a1": 2.0, "a2": 0.5, "a3": 7.0}, ROBOT).sample(t)
    assert type(build_reference({"kind": "eight", "a1": 2.0, "a2": 0.5, "a3": 7.0}, ROBOT)) is EightReference
    assert np.array_equal(old.xi_d, new.xi_d) and np.array_equal(old.u_d, new.u_d)


# -- the scenario: impossible requests are one-line errors, before any run ----------------------------
HEAD = """
[scenario]
stop_time = 10.0
[controller]
kind = "mh_hinf"
"""


def _load(tmp_path: Path, reference: str) -> object:
    path = tmp_path / "s.toml"
    path.write_text(HEAD + reference)
    return load_scenario(path)


@pytest.mark.parametrize(
    ("reference", "key", "words"),
    [
        (
            '[reference]\nkind = "waypoints"\npoints = [[0, 0], [1, 1], [1, 1], [2, 0]]\n',
            "reference.points",
            "point 2 equal to point 1",
        ),
        (
            '[reference]\nkind = "waypoints"\npoints = [[0, 0], [1, 1], [2, 0], [0, 0]]\nclosed = true\n',
            "reference.points",
            "closed path returns to its first point",
        ),
        (
            '[reference]\nkind = "polyline"\npoints = [[0, 0], [3, 0], [0, 0]]\n',
            "reference.feasibility.min_speed",
            "singular where the robot stops",
        ),
        (
            '[reference]\nkind = "polyline"\npoints = [[0, 0], [3, 0], [3, 0.4]]\nturn_distance = 0.5\n',
            "reference.turn_distance",
            "line 1",
        ),
        (
            '[reference]\nkind = "waypoints"\npoints = [[0, 0], [1, 0.6], [2, -0.6], [3, 0.6]]\nspeed = 1.0\n'
            '[reference.feasibility]\nmin_speed = 0.6\ntime_scaling = "uniform"\n',
            "reference.feasibility.margin",
            "would then become",
        ),
        (
            '[reference]\nkind = "circle"\n[reference.feasibility]\nmargin = 1.0\n',
            "reference.feasibility.margin",
            "[0, 1)",
        ),
        ('[reference]\nkind = "waypoints"\nfile = "nope.csv"\n', "reference.file", "cannot read"),
        ('[reference]\nkind = "waypoints"\n', "reference.points", "either points or file"),
        ('[reference]\nkind = "circle"\npoints = [[0, 0], [1, 1]]\n', "reference.points", "unknown key"),
    ],
    ids=[
        "repeat",
        "closed-repeat",
        "stops",
        "turn-too-long",
        "no-scale-meets",
        "margin-1",
        "no-file",
        "no-points",
        "wrong-key",
    ],
)
def test_impossible_requests_are_one_line_errors(
    tmp_path: Path, reference: str, key: str, words: str
) -> None:
    with pytest.raises(ScenarioError) as info:
        _load(tmp_path, reference)
    message = str(info.value)
    assert message.startswith(f"{tmp_path / 's.toml'}: {key}: expected "), message
    assert words in message and "\n" not in message


def test_waypoints_from_a_csv_file(tmp_path: Path) -> None:
    (tmp_path / "w.csv").write_text("x,y\n0,0\n1.5,0.5\n\n3,0\n")
    s = _load(tmp_path, '[reference]\nkind = "waypoints"\nfile = "w.csv"\nspeed = 0.5\n')
    assert s.reference.params["points"] == [[0.0, 0.0], [1.5, 0.5], [3.0, 0.0]]  # type: ignore[attr-defined]
    (tmp_path / "w.csv").write_text("x,z\n0,0\n")
    with pytest.raises(ScenarioError, match=r"reference\.file: .*columns 'x' and 'y'"):
        _load(tmp_path, '[reference]\nkind = "waypoints"\nfile = "w.csv"\n')


def test_scaled_scenario_resolves_feasible(tmp_path: Path) -> None:
    s = load_scenario(ROOT / "scenarios" / "reference_waypoints_scaled.toml")
    ref = s.reference
    assert ref.report is not None and ref.report.feasible
    assert "time_scale" in ref.definition  # type: ignore[operator]
    json.dumps(ref.definition)  # JSON-ready, as the FMU receives it


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cosim.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"},
    )


@pytest.mark.slow
def test_reference_command_prints_the_check_and_draws_it(tmp_path: Path) -> None:
    done = _cli(
        "reference",
        str(ROOT / "scenarios" / "reference_waypoints_scaled.toml"),
        "--out",
        "figs",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert "peak |u_d|" in done.stdout and "NOT MET" in done.stdout  # as given it is not feasible
    assert (tmp_path / "figs" / "reference_waypoints_scaled_reference.png").stat().st_size > 10_000
    (tmp_path / "fast.toml").write_text(
        HEAD
        + '[reference]\nkind = "waypoints"\npoints = [[0, 0], [1, 0.6], [2, -0.6], [3, 0.6]]\nspeed = 1.0\n'
    )
    done = _cli("reference", "fast.toml", "--out", "figs", cwd=tmp_path)
    assert done.returncode == 1 and "feasible             no" in done.stdout


def test_run_refuses_an_impossible_request_and_writes_nothing(tmp_path: Path) -> None:
    (tmp_path / "bad.toml").write_text(
        HEAD + '[reference]\nkind = "polyline"\npoints = [[0, 0], [3, 0], [0, 0]]\n'
    )
    done = _cli("run", "bad.toml", "--engine", "python", "--out", "out", cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert not (tmp_path / "out").exists()


def test_controller_fmu_takes_a_reference_definition_and_refuses_a_bad_one(
    built_fmus: dict[str, Path],  # noqa: F811
) -> None:
    from cosim.master.slave import Slave

    circle = {"kind": "circle", "radius": 0.8, "speed": 0.35, "clockwise": True}
    cases = [
        (to_json(circle), None),
        (
            to_json({"kind": "waypoints", "points": [[0, 0], [0, 0], [1, 1]], "speed": 1.0}),
            "point 1 equal to",
        ),
        ("not json", "not JSON"),
        (to_json({"kind": "eight"})[:-1] + ', "time_scale": 2}', "time_scale must be an object"),
    ]
    for text, refusal in cases:
        slave = Slave(built_fmus["DFLController"], "c")
        try:
            slave.instantiate()
            slave.setup_experiment(0.0)
            slave.enter_initialization_mode()
            slave.set(["reference"], [text])
            slave.exit_initialization_mode()
            status = slave.do_step(0.0, 0.01)
            if refusal is None:
                assert status == 0
                got = slave.get(["x_d", "y_d", "phi_d", "v_d", "omega_d"])
                expected = CircleReference(ROBOT, 0.8, 0.35, clockwise=True).at(0.01)[0]
                assert np.array_equal(np.array(got), expected)
            else:
                assert status == 2  # fmi2Discard, the reason logged at error level
                assert any(e.status == 3 and refusal in e.message for e in slave.log), slave.log
        finally:
            slave.free()


EIGHT_LIMITS = FeasibilityLimits(ROBOT.tau_max, margin=0.5, min_speed=0.01)
RESOLVE_CASES = [
    ({"kind": "eight", "a1": 2.0, "a2": 0.5, "a3": 7.0}, "none", EIGHT_LIMITS, 30.0),
    ({"kind": "eight", "a1": 2.0, "a2": 0.5, "a3": 7.0}, "uniform", EIGHT_LIMITS, 30.0),  # factor 1
    ({"kind": "circle", "radius": 1.0, "speed": 0.3, "clockwise": False}, "along_path", LIMITS, 20.0),
    ({"kind": "waypoints", "points": SLALOM, "speed": 1.0, "closed": False}, "uniform", LIMITS, 20.0),
    ({"kind": "waypoints", "points": SLALOM, "speed": 1.0, "closed": False}, "along_path", LIMITS, 20.0),
]


@pytest.mark.parametrize(("definition", "scaling", "limits", "horizon"), RESOLVE_CASES,
                         ids=[f"{d['kind']}-{s}" for d, s, _, _ in RESOLVE_CASES])
def test_resolve_samples_each_reference_once_and_reports_the_resolved_one(
    definition: dict, scaling: str, limits: FeasibilityLimits, horizon: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """At load a reference is checked for a stop and for the limits from one sampling of the
    check's grid (it was sampled for each), and the along-path profile found is not sampled
    again for its check, nor a scaling by 1: no two evaluations of the path on the grid are
    at the same times. The report is the check of the resolved definition, to the bit (but
    where along-path scaling found nothing to slow: the report is then of the profile of rates
    1, the plain reference to round-off, as before)."""
    from references.feasibility import check_grid
    from references.library import resolve

    n = check_grid(horizon).size
    sampled: list[bytes] = []
    for cls in (EightReference, CircleReference, WaypointReference):
        def counting(self, t, original=cls.flat_outputs):
            if np.size(t) == n:  # the check's grid (the heading grids have other sizes)
                sampled.append(np.asarray(t, dtype=float).tobytes())
            return original(self, t)

        monkeypatch.setattr(cls, "flat_outputs", counting)
    resolved, report = resolve(definition, ROBOT, limits, horizon, scaling)
    assert sampled and len(set(sampled)) == len(sampled), f"{len(sampled) - len(set(sampled))} repeated"
    monkeypatch.undo()
    assert report.feasible
    if scaling == "along_path" and "time_scale" not in resolved:
        return
    fresh = check(build_reference(resolved, ROBOT), limits, horizon, report.factor, report.slowest_rate)
    assert report == fresh
