"""Edges of the native controller core (fmus/native/controller/mhhinf.c) that the runs against
the Python controller do not reach, each found by a mutant of the core that survived the other
tests (benchmarks/mutation_c.py; docs/control_quality.md):

- the check of (31) counts the same violations as HinfLMI.check_solution, one by one (γ² = 0
  exactly, Q with one eigenvalue just below 0, r beyond its bound, and none);
- relaxation NULL is MHHinfConfig's default policy and "" is refused, as MHHinfConfig refuses it;
- the state of a core that never evaluated (k = 0, status 0) is a state set_state takes;
- conic_data takes the four forms only;
- a sampling instant is t_k to the tolerance of plant_models.timing, no wider.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from fmu_controller.config import MHHinfConfig
from fmu_controller.lmi import LMISolution, unpack
from fmus.native.controller import binding
from plant_models import RobotParameters
from plant_models.timing import same_instant
from tests.test_native_core import _core, _instance, _python_lmi

#: The paper's first measurement (ξ_d(0) + [0, −1, π/10, 0.6, 0.4], rounded), held.
XI0 = np.array([0.0, -1.0, 0.44, 0.89, 0.4])


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory):
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    return binding.load(binding.build(tmp_path_factory.mktemp("native_core_edges")))


def test_the_check_counts_each_violation_as_python_does(lib) -> None:
    rng = np.random.default_rng(11)
    cfg, robot = MHHinfConfig(), RobotParameters()
    core, lmi = _core(lib, cfg, robot), _python_lmi(cfg, robot)
    seen: set[int] = set()
    for _ in range(8):
        data = _instance(rng, (True, True), dense=False)
        data = type(data)(data.A, 0.3 * data.x_e, data.u_max + 1.0, 50.0, 40.0)
        sol = lmi.solve(data)
        assert sol.ok
        z = np.concatenate([sol.Q[np.triu_indices(5)], sol.Y.ravel(), [sol.g, sol.r]])
        for spoil in (None, "g zero", "g negative", "r", "Q", "Q and r", "Q one negative"):
            zz = z.copy()
            if spoil == "g zero":
                zz[25] = 0.0
            elif spoil == "g negative":
                zz[25] = -1.0
            if spoil in ("r", "Q and r"):
                zz[26] = data.r_max + 1.0
            if spoil in ("Q", "Q and r"):
                zz[:15] = -zz[:15]  # Q negative definite: Q ≻ 0 and every bordered block fail
            if spoil == "Q one negative":  # its least eigenvalue moved just below 0
                w, v = np.linalg.eigh(sol.Q)
                shifted = sol.Q - (w[0] + 1e-3 * w[-1]) * np.outer(v[:, 0], v[:, 0])
                zz[:15] = shifted[np.triu_indices(5)]
            Q, Y, g, r = unpack(zz)
            py_bad = lmi.check_solution(data, LMISolution("optimal", Q, Y, g, r, 0, 0.0, ""))
            c_bad = core.check_point(data.A, data.x_e, data.u_max, data.r_max, data.dissipation, zz)
            assert c_bad == len(py_bad), (spoil, py_bad, c_bad)
            seen.add(c_bad)
    assert {0, 1} <= seen and max(seen) >= 3  # none, one alone, several


def test_relaxation_null_is_the_default_policy_and_empty_is_refused(lib) -> None:
    default = MHHinfConfig().relaxation
    outputs = {}
    for name, relaxation in (("default", default.encode()), ("NULL", None), ("least_r", b"least_r")):
        core = _core(lib, relaxation=relaxation)
        outputs[name] = [core.evaluate(0.2 * k, XI0) for k in range(6)]
    assert any(o.status & 1 for o in outputs["default"])  # ε relaxed: the policy acts here
    for a, b in zip(outputs["NULL"], outputs["default"], strict=True):
        assert np.array_equal(a.tau, b.tau) and a.eps == b.eps and a.status == b.status
    assert any(a.eps != b.eps for a, b in zip(outputs["least_r"], outputs["default"], strict=True))
    with pytest.raises(binding.NativeError, match="relaxation must be one of"):
        _core(lib, relaxation=b"")


def test_the_state_of_a_core_that_never_evaluated_is_taken(lib) -> None:
    core = _core(lib)
    fresh = core.get_state()
    core.set_state(fresh)  # k = 0 and status 0 are states, not errors
    first = core.evaluate(0.0, XI0)
    core.reset()
    core.set_state(fresh)
    again = core.evaluate(0.0, XI0)
    assert np.array_equal(first.tau, again.tau) and first.status == again.status


def test_conic_data_takes_the_four_forms_only(lib) -> None:
    core = _core(lib)
    A, x_e, u_max = np.eye(5), np.full(5, 0.1), np.array([2.0, 2.0])
    for form in range(4):
        r_max, dissipation = 1.0 if form % 2 else None, 0.5 if form > 1 else None
        values, h, c = core.conic_data(form, A, x_e, u_max, r_max, dissipation)
        assert values.size > 0 and h.size > 0 and c.size > 0
    for form in (-1, 4, 5):
        with pytest.raises(binding.NativeError, match="bad form"):
            core.conic_data(form, A, x_e, u_max, None, None)


def test_a_sampling_instant_is_the_same_instant_to_plant_models_timing(lib) -> None:
    """Times within TIME_TOL·max(1, |t|) of t_k are t_k (plant_models.timing.same_instant); a time
    just beyond is past t_k, which skipped the instant: refused."""
    for late, same in ((0.5e-9, True), (1.5e-9, False)):
        assert same_instant(0.2 + late, 0.2) is same
        core = _core(lib)
        core.evaluate(0.0, XI0)
        if same:
            out = core.evaluate(0.2 + late, XI0)
            assert out.solves >= 1  # the LMI of the instant t_1 was solved
        else:
            with pytest.raises(binding.NativeError, match=r"sampling instant t_1 = 0.2 s was skipped"):
                core.evaluate(0.2 + late, XI0)
