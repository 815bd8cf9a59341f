"""Campaigns: overrides, campaign files, case expansion and seeds, and `wmr-cosim sweep`.

The runs are short (1-2 s of simulated time) and few; the worker-count test runs the same
campaign on the FMUs with 1 and with 2 worker processes and compares every case record.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
from pathlib import Path

import pytest

from cosim import engine
from cosim.campaign.report import collect
from cosim.campaign.spec import expand, load_campaign
from cosim.campaign.sweep import Pool, local_pool, run_cases
from cosim.cli import main
from cosim.scenario.format import ScenarioError
from cosim.scenario.overrides import OverrideError, apply_overrides, parse_path, set_value
from tests.fmu_support import built_fmus  # noqa: F401  (fixture)

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_fig4.toml"

SHORT = f"""
[campaign]
name = "short"
base = "{PAPER}"
seed = 11
samples = 2

[set]
"scenario.stop_time" = 1.0
"metrics.window" = [{{ name = "all", start = 0.0, stop = 1.0 }}]
"disturbance[0].start" = 0.2
"disturbance[1].start" = 0.2
"disturbance[1].stop" = 0.8
"controller.model.m" = 80.0

[grid]
"controller.r_c" = [0.5, 2.0]

[random]
"disturbance[0].amplitude" = {{ uniform = [0.0, 40.0] }}
"disturbance[0].stop" = {{ uniform = [0.2, 0.6], plus = "disturbance[0].start" }}
"plant.m" = {{ uniform = [70.0, 95.0] }}

[expect]
limit_held = true
"""


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def records_without_timing(out: Path) -> dict[str, dict]:
    out_records = {}
    for path in sorted((out / "cases").glob("*.json")):
        record = json.loads(path.read_text())
        record.pop("timing")
        out_records[path.name] = record
    return out_records


# -- overrides -----------------------------------------------------------------------------------------
def test_paths_are_parsed_into_keys_and_indexes():
    assert parse_path("disturbance[0].amplitude") == ("disturbance", 0, "amplitude")
    assert parse_path("plant.initial_state.value[1]") == ("plant", "initial_state", "value", 1)
    for bad in ("", "a..b", "a[x]", "1a", "a.[0]"):
        with pytest.raises(OverrideError):
            parse_path(bad)


def test_overrides_copy_create_tables_and_refuse_what_cannot_be_followed():
    data = {"controller": {"r_c": 1.0}, "disturbance": [{"amplitude": 1.0}], "plant": {"m": 80.0}}
    out = apply_overrides(data, {"controller.model.m": 90.0, "disturbance[0].amplitude": 5.0})
    assert out["controller"]["model"] == {"m": 90.0} and out["disturbance"][0]["amplitude"] == 5.0
    assert data == {"controller": {"r_c": 1.0}, "disturbance": [{"amplitude": 1.0}], "plant": {"m": 80.0}}
    with pytest.raises(OverrideError, match="1 element"):
        set_value(out, "disturbance[3].amplitude", 1.0)
    with pytest.raises(OverrideError, match="not a table"):
        set_value(out, "plant.m.x", 1.0)
    with pytest.raises(OverrideError, match="not an array"):
        set_value(out, "plant[0]", 1.0)


# -- campaign files ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("change", "message"),
    [
        (('"controller.r_c" = [0.5, 2.0]', '"controller.r_c" = [0.5, -2.0]'),
         r"c\.toml: grid\.controller\.r_c: expected a value that makes a valid scenario in case-00002, "
         r"got controller\.r_c = -2\.0 \(base paper_fig4\.toml: controller\.r_c: expected a positive "
         r"number, got -2\.0\)"),
        (('"controller.model.m" = 80.0', '"controller.model.m" = 0.0'),
         r"c\.toml: set\.controller\.model\.m: expected a value that makes a valid scenario in case-00000, "
         r"got controller\.model\.m = 0\.0"),
        (('"controller.r_c" = [0.5, 2.0]', '"controller.rc" = [0.5]'),
         r"c\.toml: grid\.controller\.rc: .*unknown key 'rc'"),
        (('seed = 11', 'seed = -1'), r"c\.toml: campaign\.seed: expected an integer ≥ 0, got -1"),
        (('seed = 11', ''),
         r"c\.toml: campaign\.seed: expected an integer ≥ 0 \(the campaign has \[random\]"),
        (('name = "short"', 'name = "short"\nworkers = 3'), r"c\.toml: campaign\.workers: expected one of"),
        (('{ uniform = [0.0, 40.0] }', '{ uniform = [40.0, 0.0] }'),
         r"random\.disturbance\[0\]\.amplitude\.uniform: expected \[lo, hi\] with lo ≤ hi"),
        (('{ uniform = [0.0, 40.0] }', '{ gauss = [0.0, 1.0] }'),
         r"random\.disturbance\[0\]\.amplitude: expected a table with one of uniform"),
        (('"plant.m" =', '"disturbance[4].amplitude" = { uniform = [1.0, 2.0] }\n"x" ='),
         r"c\.toml: random\.disturbance\[4\]\.amplitude: expected a path the base scenario has"),
        (('"controller.r_c" = [0.5, 2.0]', '"controller.r_c" = []'),
         r"grid\.controller\.r_c: expected a non-empty array"),
        (('limit_held = true', 'limit_hold = true'), r"expect\.limit_hold: expected a metric path"),
    ],
)
def test_a_bad_campaign_is_one_line_naming_the_file_and_the_key(tmp_path, change, message):
    old, new = change
    assert old in SHORT
    path = write(tmp_path, SHORT.replace(old, new))
    with pytest.raises(ScenarioError, match=message) as err:
        expand(load_campaign(path))
    assert "\n" not in str(err.value)


def test_cases_are_the_grid_times_the_samples_with_paired_seeded_draws(tmp_path):
    cases = expand(load_campaign(write(tmp_path, SHORT)))
    assert [c.case_id for c in cases] == ["case-00000", "case-00001", "case-00002", "case-00003"]
    assert [c.inputs["controller.r_c"] for c in cases] == [0.5, 0.5, 2.0, 2.0]
    drawn = [{k: v for k, v in c.inputs.items() if k != "controller.r_c"} for c in cases]
    assert drawn[0] == drawn[2] and drawn[1] == drawn[3]  # every grid point sees the same draws
    assert drawn[0] != drawn[1]
    for c in cases:
        assert 0.0 <= c.inputs["disturbance[0].amplitude"] <= 40.0
        assert 0.4 <= c.inputs["disturbance[0].stop"] <= 0.8  # start 0.2 + [0.2, 0.6]
        assert c.scenario.plant.robot.m == c.inputs["plant.m"] and c.scenario.controller.model.m == 80.0
    # the draws of a sample depend on the seed, the sample and the key only: not on the grid or order
    more = SHORT.replace('"controller.r_c" = [0.5, 2.0]', '"controller.q1" = [1.0, 2.0, 4.0]')
    more = more.replace('"plant.m" = { uniform = [70.0, 95.0] }\n', "")
    reordered = more.replace('"disturbance[0].amplitude" = { uniform = [0.0, 40.0] }\n', "") + (
        '\n[random."disturbance[0].amplitude"]\nuniform = [0.0, 40.0]\n'
    )
    other = expand(load_campaign(write(tmp_path, reordered, "d.toml")))
    assert len(other) == 6
    assert other[5].inputs["disturbance[0].amplitude"] == cases[1].inputs["disturbance[0].amplitude"]
    reseeded = expand(load_campaign(write(tmp_path, SHORT.replace("seed = 11", "seed = 12"), "e.toml")))
    assert reseeded[0].inputs["plant.m"] != cases[0].inputs["plant.m"]


def test_shipped_campaigns_are_valid_and_the_robustness_one_has_200_cases():
    tradeoff = expand(load_campaign(ROOT / "campaigns" / "tradeoff_rc_q.toml"))
    robustness = load_campaign(ROOT / "campaigns" / "robustness.toml")
    cases = expand(robustness)
    assert len(cases) >= 200 and len({json.dumps(c.inputs, sort_keys=True) for c in cases}) == len(cases)
    assert {"controller.r_c", "controller.q1", "controller.q2"} <= set(tradeoff[0].inputs)
    assert all(c.scenario.controller.model.m == 80.0 for c in cases)
    assert any(e.metric == "limit_held" and e.equals for e in robustness.expectations)


# -- running ----------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_results_do_not_depend_on_the_number_of_workers_and_reruns_skip_done_cases(tmp_path, built_fmus):  # noqa: F811
    fmu_dir = built_fmus["WMRPlant"].parent
    campaign = load_campaign(write(tmp_path, SHORT))
    cases = expand(campaign)
    one = run_cases(campaign, cases, tmp_path / "one", local_pool(1), "fmu", fmu_dir)
    two = run_cases(campaign, cases[::-1], tmp_path / "two", local_pool(2), "fmu", fmu_dir)
    assert (one.ran, one.failed, two.ran, two.failed) == (4, 0, 4, 0)
    a, b = records_without_timing(tmp_path / "one"), records_without_timing(tmp_path / "two")
    assert a == b and len(a) == 4
    assert all(r["status"] == "ok" and r["metrics"]["limit_held"] is True for r in a.values())
    workers = {json.loads(p.read_text())["timing"]["worker"] for p in (tmp_path / "one" / "cases").iterdir()}
    assert len(workers) == 1  # one process ran all four: three of them on reset FMU instances
    # a re-run skips what is done; a case whose stored inputs differ is run again
    stale = tmp_path / "one" / "cases" / "case-00001.json"
    record = json.loads(stale.read_text())
    record["identity"]["overrides"]["plant.m"] = 1.0
    stale.write_text(json.dumps(record))
    again = run_cases(campaign, cases, tmp_path / "one", local_pool(1), "fmu", fmu_dir)
    assert (again.skipped, again.ran) == (3, 1)
    assert records_without_timing(tmp_path / "one") == a


def _threads() -> Pool:
    return Pool(lambda: cf.ThreadPoolExecutor(max_workers=1), 1, "one thread", 1)


def _failing_for_r_c_2(real):
    def run(scenario, *args, **kwargs):
        if scenario.controller.config.r_c == 2.0:
            raise RuntimeError("solver exploded")
        return real(scenario, *args, **kwargs)

    return run


def test_a_failed_case_is_recorded_and_the_campaign_goes_on(tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "run_python", _failing_for_r_c_2(engine.run_python))
    campaign = load_campaign(write(tmp_path, SHORT))
    cases = expand(campaign)
    report = run_cases(campaign, cases, tmp_path / "out", _threads(), "python", None)
    assert (report.ran, report.failed) == (4, 2)
    records = {r["case"]: r for r in collect(campaign, cases, tmp_path / "out", "python")}
    assert [records[f"case-0000{i}"]["status"] for i in range(4)] == ["ok", "ok", "failed", "failed"]
    assert records["case-00002"]["error"] == "RuntimeError: solver exploded"
    skipped = run_cases(campaign, cases, tmp_path / "out", _threads(), "python", None)
    assert (skipped.skipped, skipped.ran) == (4, 0)
    monkeypatch.undo()
    retried = run_cases(campaign, cases, tmp_path / "out", _threads(), "python", None, retry_failed=True)
    assert (retried.skipped, retried.ran, retried.failed) == (2, 2, 0)


def _exit_for_r_c_2(real):
    def run(scenario, *args, **kwargs):
        if scenario.controller.config.r_c == 2.0 and scenario.plant.robot.m > 0:
            os._exit(3)
        return real(scenario, *args, **kwargs)

    return run


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork")
def test_a_case_that_kills_its_worker_is_recorded_and_the_others_run(tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "run_python", _exit_for_r_c_2(engine.run_python))
    context = multiprocessing.get_context("fork")  # the workers inherit the patched engine
    sizes: list[int] = []

    def make(size: int) -> cf.Executor:
        sizes.append(size)
        return cf.ProcessPoolExecutor(max_workers=size, mp_context=context)

    pool = Pool(lambda: make(2), 2, "fork", 2, lambda: make(1))
    campaign = load_campaign(write(tmp_path, SHORT))
    cases = expand(campaign)
    report = run_cases(campaign, cases, tmp_path / "out", pool, "python", None)
    assert report.ran == 4
    records = {r["case"]: r for r in collect(campaign, cases, tmp_path / "out", "python")}
    assert [records[f"case-0000{i}"]["status"] for i in range(4)] == ["ok", "ok", "failed", "failed"]
    assert records["case-00003"]["error"] == "the worker process running this case died"
    # the cases running when a worker died were retried one by one, each on a one-worker pool
    assert sizes[0] == 2 and 1 in sizes and all(size in (1, 2) for size in sizes)


# -- the command ------------------------------------------------------------------------------------------
def test_sweep_refuses_bad_input_with_status_2_and_writes_nothing(tmp_path, capsys):
    bad = write(tmp_path, SHORT.replace("[0.5, 2.0]", "[0.5, -2.0]"))
    out = tmp_path / "out"
    assert main(["sweep", str(bad), "--out", str(out), "--engine", "python"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"wmr-cosim: {bad}: grid.controller.r_c:") and "\n" not in err
    assert not out.exists()
    good = write(tmp_path, SHORT, "good.toml")
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert main(["sweep", str(good), "--out", str(foreign), "--engine", "python"]) == 2
    assert "choose another --out" in capsys.readouterr().err
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", str(good), "--out", str(out), "--workers", "0"])
    assert exit_.value.code == 2


@pytest.mark.slow
def test_sweep_on_a_dask_cluster_writes_the_same_cases_table_and_summary(tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    campaign = write(tmp_path, SHORT.replace('"controller.r_c" = [0.5, 2.0]', '"controller.r_c" = [2.0]'))
    local = tmp_path / "local"
    assert main(["sweep", str(campaign), "--out", str(local), "--engine", "python", "--workers", "1",
                 "--quiet"]) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        out = tmp_path / "dask"
        assert main(["sweep", str(campaign), "--out", str(out), "--engine", "python",
                     "--scheduler", cluster.scheduler_address]) == 0
    assert records_without_timing(out) == records_without_timing(local)
    summary = (out / "summary.md").read_text()
    assert "| succeeded | 2 |" in summary and "| torque limit held | 2 of 2 |" in summary
    assert "Dask scheduler tcp://127.0.0.1" in summary
    header = (out / "cases.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["case", "status", "error", "expect_failures"]
    assert {"controller.r_c", "plant.m", "peak_tau_commanded", "limit_held"} <= set(header)
    assert {p.name for p in out.glob("*.png")} == {"vs_inputs.png", "tradeoff.png", "worst_cases.png"}
    assert "2 of 2 case(s) done" in capsys.readouterr().out


def test_a_pooled_slave_is_reset_between_runs_and_replaced_when_the_reset_fails(built_fmus):  # noqa: F811
    from fmpy.fmi1 import FMICallException

    from cosim.master.pool import SlavePool

    pool = SlavePool()
    slave = pool(built_fmus["WMRPlant"], "plant")
    assert pool(built_fmus["WMRPlant"], "plant") is slave

    def one_run() -> list[float]:
        slave.instantiate()
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        slave.set(["x0", "v0"], [1.0, 0.5])
        slave.exit_initialization_mode()
        slave.set(["tau1", "tau2"], [1.0, -0.5])
        assert slave.do_step(0.0, 0.01) == 0
        values = slave.get(["x", "y", "phi", "v", "omega"])
        slave.free()
        return values

    first = one_run()
    assert one_run() == first and (slave.instantiations, slave.resets) == (1, 1)

    def failing_reset() -> None:
        raise FMICallException("fmi2Reset", 4)

    slave._fmu.reset = failing_reset  # an instance that cannot be reset is replaced by a new one
    assert one_run() == first and (slave.instantiations, slave.resets) == (2, 1)
    pool.close()
    assert pool.slaves() == []
