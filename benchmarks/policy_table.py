"""The relaxation policies of S3 (MHHinfConfig.relaxation) measured side by side (issue 18).

    python benchmarks/policy_table.py [--samples N] [--out FILE.json]

Runs, with the Python engine, each policy below on the paper's run (scenarios/paper_fig4.toml),
every shipped MH-H∞ fault scenario and step_disturbance, and the first N cases (default 20) of
the robustness campaign (campaigns/robustness.toml), and prints Markdown tables: γ̄ = max γ(t),
RMS e_p per window, peak commanded torque, LMI solves per instant (mean and max), solve time per
instant (median, max) and the wall time, plus Theorem 1's inequality (30) (its margin). Only the
policy of each run changes; everything else is the scenario's.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cosim.campaign.spec import expand, load_campaign  # noqa: E402
from cosim.engine import build_objects, run_python  # noqa: E402
from cosim.run import ColumnRecorder, scenario_metrics  # noqa: E402
from cosim.scenario.format import Scenario, load_scenario  # noqa: E402
from fmu_controller.config import MHHinfConfig  # noqa: E402

#: (label, overrides of MHHinfConfig)
POLICIES: list[tuple[str, dict[str, object]]] = [
    ("least_r, eps_margin 1e-4", {"relaxation": "least_r", "eps_margin": 1e-4}),
    ("least_r, eps_margin 0.01", {"relaxation": "least_r", "eps_margin": 0.01}),
    ("least_r, eps_margin 0.05", {"relaxation": "least_r", "eps_margin": 0.05}),
    ("least_r, eps_margin 0.2", {"relaxation": "least_r", "eps_margin": 0.2}),
    ("joint", {"relaxation": "joint"}),
    ("ladder, eps_step 0.1", {"relaxation": "ladder", "eps_step": 0.1}),
]

SCENARIOS = [
    "paper_fig4", "step_disturbance", "fault_disturbance_2x", "fault_disturbance_5x",
    "fault_frozen_measurement", "fault_half_torque", "fault_heading_sensor", "fault_heavy_robot",
]


def with_policy(scenario: Scenario, overrides: dict[str, object]) -> Scenario:
    """``scenario`` with its MH-H∞ controller's config changed by ``overrides``."""
    config = scenario.controller.config
    assert isinstance(config, MHHinfConfig)
    return replace(scenario, controller=replace(scenario.controller, config=replace(config, **overrides)))


def measure(scenario: Scenario) -> dict[str, object]:
    """metrics.json of one in-process run, with per-instant solve counts and times."""
    recorder = ColumnRecorder()
    objects = build_objects(scenario)
    start = time.perf_counter()
    stats = run_python(scenario, observers=(recorder,), objects=objects)
    wall = time.perf_counter() - start
    metrics = scenario_metrics(scenario, recorder.columns(), stats, "python")
    records = objects.controller.records  # type: ignore[attr-defined]
    times = np.array([sum(s.solve_time for s in r.solutions) for r in records])
    metrics["solve_time_per_instant"] = {"median": float(np.median(times)), "max": float(times.max())}
    metrics["solves_max"] = max(len(r.solutions) for r in records)
    metrics["wall"] = wall
    return metrics


def fmt(value: object, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    if isinstance(value, float):
        return f"{value:.{digits}g}" if math.isfinite(value) else "–"
    return str(value)


def get(metrics: dict, path: str) -> object:
    value: object = metrics
    for part in path.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=20, help="robustness cases per policy (0: none)")
    parser.add_argument("--scenarios", nargs="*", default=SCENARIOS)
    parser.add_argument("--out", type=Path, default=None, help="write every metric to this JSON file")
    args = parser.parse_args()
    results: dict[str, dict[str, dict]] = {}
    for name in args.scenarios:
        base = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        for label, overrides in POLICIES:
            results.setdefault(name, {})[label] = measure(with_policy(base, overrides))
            print(f"{name:<26} {label:<26} γ̄ {fmt(get(results[name][label], 'gamma.max'))}", file=sys.stderr)
    campaign_rows: dict[str, list[dict]] = {}
    if args.samples > 0:
        cases = expand(load_campaign(ROOT / "campaigns" / "robustness.toml"))[: args.samples]
        for label, overrides in POLICIES:
            campaign_rows[label] = [measure(with_policy(case.scenario, overrides)) for case in cases]
            print(f"robustness {args.samples} cases  {label}", file=sys.stderr)

    for name, by_policy in results.items():
        windows = list(next(iter(by_policy.values()))["windows"])
        print(f"\n### {name}\n")
        head = ["policy", "γ̄", *[f"RMS e_p {w} [m]" for w in windows], "peak τ [N·m]", "relaxed",
                "solves/instant (mean, max)", "solve time/instant median, max [ms]", "(30) margin",
                "wall [s]"]
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for label, m in by_policy.items():
            st = m["solve_time_per_instant"]
            cells = [label, fmt(get(m, "gamma.max"))]
            cells += [fmt(get(m, f"windows.{w}.rms_position_error")) for w in windows]
            cells += [fmt(m["peak_tau_commanded"]), fmt(m["steps_relaxed"]),
                      f"{fmt(m['solves_per_instant'], 3)}, {fmt(m['solves_max'])}",
                      f"{fmt(1e3 * st['median'], 3)}, {fmt(1e3 * st['max'], 3)}" if st["median"] else "–",
                      fmt(get(m, "theorem1.margin_30")), fmt(m["wall"], 3)]
            print("| " + " | ".join(cells) + " |")
    if campaign_rows:
        print(f"\n### robustness campaign, first {args.samples} cases\n")
        head = ["policy", "γ̄ median", "γ̄ max", "RMS e_p settled median [m]", "RMS e_p settled max [m]",
                "peak τ max [N·m]", "limit held", "solves/instant mean", "(30) holds", "wall total [s]"]
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for label, rows in campaign_rows.items():
            g = np.array([get(m, "gamma.max") for m in rows], dtype=float)
            e = np.array([get(m, "windows.settled.rms_position_error") for m in rows], dtype=float)
            cells = [label, fmt(float(np.median(g))), fmt(float(g.max())), fmt(float(np.median(e))),
                     fmt(float(e.max())), fmt(max(m["peak_tau_commanded"] for m in rows)),
                     f"{sum(bool(m['limit_held']) for m in rows)}/{len(rows)}",
                     fmt(float(np.mean([m["solves_per_instant"] for m in rows])), 3),
                     f"{sum(bool(get(m, 'theorem1.holds_30')) for m in rows)}/{len(rows)}",
                     fmt(sum(m["wall"] for m in rows), 3)]
            print("| " + " | ".join(cells) + " |")
    if args.out is not None:
        everything = {"scenarios": results, "robustness": campaign_rows}
        args.out.write_text(json.dumps(everything, indent=1, default=str))


if __name__ == "__main__":
    main()
