"""The [expect] table: bounds on metrics, checked with messages that name metric, value and bound."""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.scenario.expect import Expectation, check
from cosim.scenario.format import ScenarioError, load_scenario

METRICS = {
    "peak_tau_commanded": 4.2,
    "limit_held": False,
    "windows": {"settled": {"rms_position_error": 0.012, "gamma": {"max": None}}},
}


def test_failures_name_the_metric_its_value_and_its_bound() -> None:
    failures = check(
        METRICS,
        [
            Expectation("peak_tau_commanded", maximum=4.0),
            Expectation("windows.settled.rms_position_error", minimum=0.0, maximum=0.01),
            Expectation("limit_held", equals=True),
            Expectation("windows.settled.gamma.max", maximum=1.0),
            Expectation("windows.transient.rms_position_error", maximum=1.0),
        ],
    )
    assert failures == [
        "peak_tau_commanded = 4.2 is above its bound max = 4",
        "windows.settled.rms_position_error = 0.012 is above its bound max = 0.01",
        "limit_held = False, expected = true",
        "windows.settled.gamma.max = None is not a number (expected max = 1)",
        "windows.transient.rms_position_error: not in the metrics (expected max = 1)",
    ]
    assert check(METRICS, [Expectation("peak_tau_commanded", minimum=4.0, maximum=5.0)]) == []


BASE = """[scenario]
stop_time = 1.0
[controller]
kind = "dfl"
[[metrics.window]]
name = "late"
start = 0.5
[expect]
"""


@pytest.mark.parametrize(
    ("entry", "key"),
    [
        ("nonsense = { max = 1 }", "expect.nonsense"),
        ('"windows.early.rms_position_error" = { max = 1 }', "expect.windows.early.rms_position_error"),
        ("peak_tau_commanded = 4.0", "expect.peak_tau_commanded"),
        ('peak_tau_commanded = { max = "4" }', "expect.peak_tau_commanded.max"),
        ("peak_tau_commanded = { min = 5, max = 4 }", "expect.peak_tau_commanded.max"),
        ("peak_tau_commanded = { maximum = 4 }", "expect.peak_tau_commanded"),
    ],
)
def test_bad_expectations_are_refused_on_load(tmp_path: Path, entry: str, key: str) -> None:
    path = tmp_path / "s.toml"
    path.write_text(BASE + entry + "\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value).startswith(f"{path}: {key}: expected ")


def test_good_expectations_load(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(BASE + '"windows.late.rms_position_error" = { max = 0.1 }\nlimit_held = true\n')
    assert load_scenario(path).expectations == (
        Expectation("windows.late.rms_position_error", maximum=0.1),
        Expectation("limit_held", equals=True),
    )
