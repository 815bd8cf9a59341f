"""ctypes binding of the native controller core (mhhinf.c), for tests and benchmarks.

:func:`build` compiles the core into a shared library (``cc -std=c99 -O3 -fPIC -shared``,
libc and libm only); :class:`NativeCore` drives it with the interface of
``fmu_controller.mh_hinf.MovingHorizonHinf`` (``evaluate``, ``reset``, ``get_state``,
``set_state``).
"""

from __future__ import annotations

import ctypes
import math
import os
import subprocess
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fmu_controller.base import ControllerOutput
from fmu_controller.config import MHHinfConfig

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
SOURCE = HERE / "mhhinf.c"
IPM_DIR = REPO / "fmu_controller"
WARNINGS = ("-Wall", "-Wextra", "-pedantic")

#: return codes of mhhinf.h
MH_OK, MH_BAD_PARAMETER, MH_BAD_INPUT, MH_OUT_OF_MEMORY, MH_SKIPPED_INSTANT = range(5)


def build(out_dir: Path, extra: Sequence[str] = (), cc: str | None = None) -> Path:
    """Compile mhhinf.c (with fmu_controller/sdp_ipm.c included) into out_dir; the library's path.

    Raises:
        RuntimeError: the compiler failed or warned (the message has its output).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / ("libmhhinf" + ("_" + str(abs(hash(tuple(extra)))) if extra else "") + ".so")
    cmd = [
        cc or os.environ.get("CC", "cc"),
        "-std=c99",
        "-O3",
        "-fPIC",
        "-shared",
        *WARNINGS,
        *extra,
        "-I",
        str(IPM_DIR),
        str(SOURCE),
        "-o",
        str(lib),
        "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0 or proc.stderr.strip():
        raise RuntimeError(f"{' '.join(cmd)} failed or warned:\n{proc.stderr}")
    return lib


class Config(ctypes.Structure):
    """mh_config of mhhinf.h."""

    _fields_ = [
        ("m", ctypes.c_double),
        ("I", ctypes.c_double),
        ("b", ctypes.c_double),
        ("l", ctypes.c_double),
        ("a1", ctypes.c_double),
        ("a2", ctypes.c_double),
        ("a3", ctypes.c_double),
        ("reference", ctypes.c_char_p),
        ("Ts", ctypes.c_double),
        ("r_c", ctypes.c_double),
        ("q1", ctypes.c_double),
        ("q2", ctypes.c_double),
        ("tau_max", ctypes.c_double),
        ("c", ctypes.c_double * 5),
        ("umax_grid", ctypes.c_int),
        ("lmi_margin", ctypes.c_double),
        ("eps_margin", ctypes.c_double),
        ("check_tol", ctypes.c_double),
        ("start_time", ctypes.c_double),
        ("relaxation", ctypes.c_char_p),
        ("eps_step", ctypes.c_double),
        ("ladder_steps", ctypes.c_int),
    ]


class Output(ctypes.Structure):
    """mh_output of mhhinf.h."""

    _fields_ = [
        ("tau", ctypes.c_double * 2),
        ("xi_d", ctypes.c_double * 5),
        ("status", ctypes.c_int),
        ("gamma", ctypes.c_double),
        ("eps", ctypes.c_double),
        ("lyapunov_ratio", ctypes.c_double),
        ("solve_time", ctypes.c_double),
        ("solves", ctypes.c_int),
        ("iterations", ctypes.c_int),
    ]


_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)
#: The leading arguments of the tools entry points of mhhinf.h: the core, the problem's form and
#: one instance (A, x_e, u_max, r_max, dissipation).
_INSTANCE = [ctypes.c_void_p, ctypes.c_int, _D, _D, _D, ctypes.c_double, ctypes.c_double]


def load(path: Path) -> ctypes.CDLL:
    """The library with the prototypes of mhhinf.h set."""
    lib = ctypes.CDLL(str(path))
    lib.mh_config_default.argtypes = [ctypes.POINTER(Config)]
    lib.mh_config_default.restype = None
    lib.mh_config_check.argtypes = [ctypes.POINTER(Config), ctypes.c_char_p, ctypes.c_size_t]
    lib.mh_create.argtypes = [
        ctypes.POINTER(Config),
        ctypes.POINTER(ctypes.c_void_p),
        ctypes.c_char_p,
        ctypes.c_size_t,
    ]
    lib.mh_free.argtypes = [ctypes.c_void_p]
    lib.mh_free.restype = None
    lib.mh_reset.argtypes = [ctypes.c_void_p]
    lib.mh_reset.restype = None
    lib.mh_evaluate.argtypes = [
        ctypes.c_void_p,
        ctypes.c_double,
        _D,
        ctypes.POINTER(Output),
        ctypes.c_char_p,
        ctypes.c_size_t,
    ]
    lib.mh_reference_at.argtypes = [ctypes.c_void_p, ctypes.c_double, _D, _D]
    lib.mh_next_sample_time.argtypes = [ctypes.c_void_p]
    lib.mh_next_sample_time.restype = ctypes.c_double
    lib.mh_state_size.argtypes = [ctypes.c_void_p]
    lib.mh_state_size.restype = ctypes.c_size_t
    lib.mh_get_state.argtypes = [ctypes.c_void_p, _D]
    lib.mh_get_state.restype = None
    lib.mh_set_state.argtypes = [ctypes.c_void_p, _D, ctypes.c_char_p, ctypes.c_size_t]
    lib.mh_conic_data_of.argtypes = [*_INSTANCE, _D, _D, _D, _I, _I, _I]
    lib.mh_solve_instance.argtypes = [*_INSTANCE, _D, _D, _D, _I]
    lib.mh_certifies_infeasible.argtypes = [*_INSTANCE, _D, ctypes.c_int, _I]
    lib.mh_solver_verdicts.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_long)]
    lib.mh_solver_verdicts.restype = None
    lib.mh_check_point.argtypes = [
        ctypes.c_void_p,
        _D,
        _D,
        _D,
        ctypes.c_int,
        ctypes.c_double,
        ctypes.c_int,
        ctypes.c_double,
        _D,
    ]
    return lib


def _p(a: np.ndarray) -> ctypes._Pointer:
    return a.ctypes.data_as(_D)


class NativeError(ValueError):
    """A call of the core returned an error code; ``code`` is it."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


class NativeCore:
    """The C core with MovingHorizonHinf's interface.

    Args:
        lib: from :func:`load`.
        config: the tuning (MHHinfConfig).
        robot: m, I, b, l of the prediction model, as a mapping or an object with those attributes.
        eight: (a1, a2, a3) of the eight.
        reference: the ``reference`` string parameter (None: the eight).
        start_time: t_0 [s].
    """

    def __init__(
        self,
        lib: ctypes.CDLL,
        config: MHHinfConfig,
        robot: object,
        eight=(2.0, 2.0 / 4.0, 7.0),
        reference: str | None = None,
        start_time: float = 0.0,
        **overrides: float,
    ) -> None:
        self.lib = lib
        cfg = Config()
        lib.mh_config_default(ctypes.byref(cfg))
        for name in ("m", "I", "b", "l"):
            setattr(cfg, name, float(getattr(robot, name)))
        cfg.a1, cfg.a2, cfg.a3 = (float(x) for x in eight)
        self._ref = None if reference is None else reference.encode()
        cfg.reference = self._ref
        for name in ("Ts", "r_c", "q1", "q2", "tau_max", "lmi_margin", "eps_margin", "check_tol"):
            setattr(cfg, name, float(getattr(config, name)))
        cfg.c[:] = [float(x) for x in config.c_weights]
        cfg.umax_grid = int(config.umax_grid)
        self._relaxation = getattr(config, "relaxation", "least_r").encode()  # the policy, where it exists
        cfg.relaxation = self._relaxation
        cfg.eps_step = float(getattr(config, "eps_step", cfg.eps_step))
        cfg.ladder_steps = int(getattr(config, "ladder_steps", cfg.ladder_steps))
        cfg.start_time = float(start_time)
        for name, value in overrides.items():
            setattr(cfg, name, value)
        self.config = config
        msg = ctypes.create_string_buffer(512)
        handle = ctypes.c_void_p()
        code = lib.mh_create(ctypes.byref(cfg), ctypes.byref(handle), msg, 512)
        if code != MH_OK:
            raise NativeError(code, msg.value.decode())
        self.handle = handle
        self._out = Output()
        self._xi = np.zeros(5)
        self._msg = msg

    def close(self) -> None:
        if getattr(self, "handle", None):
            self.lib.mh_free(self.handle)
            self.handle = ctypes.c_void_p()

    def __del__(self) -> None:
        self.close()

    def reset(self) -> None:
        self.lib.mh_reset(self.handle)

    def evaluate(self, t: float, xi: np.ndarray) -> ControllerOutput:
        self._xi[:] = xi
        code = self.lib.mh_evaluate(
            self.handle, float(t), _p(self._xi), ctypes.byref(self._out), self._msg, 512
        )
        if code != MH_OK:
            raise NativeError(code, self._msg.value.decode())
        o = self._out
        return ControllerOutput(
            tau=np.array(o.tau[:]),
            xi_d=np.array(o.xi_d[:]),
            status=int(o.status),
            gamma=o.gamma,
            eps=o.eps,
            lyapunov_ratio=o.lyapunov_ratio,
            solve_time=o.solve_time,
            solves=int(o.solves),
            iterations=int(o.iterations),
        )

    def reference_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        xi_d, u_d = np.zeros(5), np.zeros(2)
        code = self.lib.mh_reference_at(self.handle, float(t), _p(xi_d), _p(u_d))
        if code != MH_OK:
            raise NativeError(code, f"reference at t = {t!r} refused")
        return xi_d, u_d

    def next_sample_time(self) -> float:
        return float(self.lib.mh_next_sample_time(self.handle))

    def get_state(self) -> np.ndarray:
        state = np.zeros(self.lib.mh_state_size(self.handle))
        self.lib.mh_get_state(self.handle, _p(state))
        return state

    def set_state(self, state: np.ndarray) -> None:
        state = np.ascontiguousarray(state, dtype=float)
        code = self.lib.mh_set_state(self.handle, _p(state), self._msg, 512)
        if code != MH_OK:
            raise NativeError(code, self._msg.value.decode())

    def _instance(
        self,
        form: int,
        A: np.ndarray,
        x_e: np.ndarray,
        u_max: np.ndarray,
        r_max: float | None,
        dissipation: float | None,
    ) -> tuple:
        """The leading arguments of the tools entry points (_INSTANCE): None is NaN, as the core
        reads a missing r_max or dissipation."""
        A, x_e, u_max = (np.ascontiguousarray(a, dtype=float) for a in (A, x_e, u_max))
        return (
            self.handle,
            form,
            _p(A),  # data_as keeps a reference to its array
            _p(x_e),
            _p(u_max),
            math.nan if r_max is None else r_max,
            math.nan if dissipation is None else dissipation,
        )

    def conic_data(
        self,
        form: int,
        A: np.ndarray,
        x_e: np.ndarray,
        u_max: np.ndarray,
        r_max: float | None,
        dissipation: float | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G's values, h, c) of problem ``form`` as the C core builds them."""
        values, h, c = np.zeros(1024), np.zeros(1024), np.zeros(64)
        nnz, m, n = ctypes.c_int(), ctypes.c_int(), ctypes.c_int()
        code = self.lib.mh_conic_data_of(
            *self._instance(form, A, x_e, u_max, r_max, dissipation),
            _p(values),
            _p(h),
            _p(c),
            ctypes.byref(nnz),
            ctypes.byref(m),
            ctypes.byref(n),
        )
        if code != MH_OK:
            raise NativeError(code, "bad form")
        return values[: nnz.value].copy(), h[: m.value].copy(), c[: n.value].copy()

    def solve_instance(
        self,
        form: int,
        A: np.ndarray,
        x_e: np.ndarray,
        u_max: np.ndarray,
        r_max: float | None,
        dissipation: float | None,
        first: Sequence[float] | None = None,
        retry: Sequence[float] | None = None,
    ) -> np.ndarray | None:
        """One solve of problem ``form`` as the core's evaluate makes it, with sdp_ipm's settings
        for its two runs (6 each, as fmu_controller.ipm's; None: the core's own): the point taken,
        z (27,) of fmu_controller.lmi.unpack, or None (mh_solve_instance)."""
        runs = [None if r is None else np.ascontiguousarray(r, dtype=float) for r in (first, retry)]
        if any(r is not None and r.shape != (6,) for r in runs):
            raise ValueError("first and retry take the 6 settings of sdp_ipm")
        z, taken = np.zeros(27), ctypes.c_int(-1)
        code = self.lib.mh_solve_instance(
            *self._instance(form, A, x_e, u_max, r_max, dissipation),
            *(None if r is None else _p(r) for r in runs),
            _p(z),
            ctypes.byref(taken),
        )
        if code != MH_OK:
            raise NativeError(code, "bad form")
        return z if taken.value == 1 else None

    def certifies_infeasible(
        self,
        form: int,
        A: np.ndarray,
        x_e: np.ndarray,
        u_max: np.ndarray,
        r_max: float | None,
        dissipation: float | None,
        y: np.ndarray,
    ) -> bool:
        """Whether the core takes y (m,) as a certificate that problem ``form`` is infeasible
        (mh_certifies_infeasible)."""
        y = np.ascontiguousarray(y, dtype=float)
        certified = ctypes.c_int(-1)
        code = self.lib.mh_certifies_infeasible(
            *self._instance(form, A, x_e, u_max, r_max, dissipation),
            _p(y),
            y.size,
            ctypes.byref(certified),
        )
        if code != MH_OK:
            raise NativeError(code, "bad form or length of y")
        return certified.value == 1

    def verdicts(self) -> dict[str, int]:
        """How the core's solves ended since it was made: optimum, checked last iterate, certified
        infeasible, no point (mh_solver_verdicts)."""
        counts = (ctypes.c_long * 4)()
        self.lib.mh_solver_verdicts(self.handle, counts)
        return dict(
            zip(("optimal", "checked_iterate", "infeasible", "none"), (int(x) for x in counts), strict=True)
        )

    def check_point(
        self,
        A: np.ndarray,
        x_e: np.ndarray,
        u_max: np.ndarray,
        r_max: float | None,
        dissipation: float | None,
        z: np.ndarray,
    ) -> int:
        """The number of inequalities of (31) the C check finds violated at z (27,)."""
        A, x_e, u_max, z = (np.ascontiguousarray(a, dtype=float) for a in (A, x_e, u_max, z[:27]))
        return int(
            self.lib.mh_check_point(
                self.handle,
                _p(A),
                _p(x_e),
                _p(u_max),
                int(r_max is not None),
                r_max or 0.0,
                int(dissipation is not None),
                dissipation or 0.0,
                _p(z),
            )
        )


def native_reference(definition: dict, robot: object) -> str:
    """The ``reference`` string for the native core from a references/library.py definition.

    "eight" and "circle" pass as they are (the core evaluates them in closed form); "polyline"
    and "waypoints" become the "piecewise" form (references.paths.PiecewisePolynomial: starts,
    end, closed, ascending coefficients), which the core evaluates; a time scale keeps its
    factor, and an along-path profile gets its prepared "pieces" (the σ, ρ, ρ', ρ'' PPoly of
    references.time_scaling.TimeMap). ``robot``: RobotParameters (u_d is not part of the form).
    """
    import json

    from references.library import base_reference
    from references.time_scaling import TimeMap, profile_from

    plain = {k: v for k, v in definition.items() if k != "time_scale"}
    if plain.get("kind") in ("eight", "circle"):
        out: dict = dict(plain)
    else:
        curve = base_reference(plain, robot).curve  # type: ignore[attr-defined]
        out = {
            "kind": "piecewise",
            "starts": [float(s) for s in curve.starts],
            "end": float(curve.end),
            "closed": bool(curve.closed),
            "coefficients": curve._coef[0].tolist(),
        }
    scale = definition.get("time_scale")
    if scale is not None:
        factor = float(scale.get("factor", 1.0))
        ts: dict = {"factor": factor}
        if "knots" in scale:
            tm = TimeMap(factor, profile_from(scale["knots"], scale["rates"]))
            xs = [p.x for p in tm._pieces]
            if any(not np.array_equal(x, xs[0]) for x in xs):
                raise ValueError("the pieces of the time map have different breakpoints")
            ts["pieces"] = {
                "x": [float(v) for v in xs[0]],
                "end": tm._end,
                "sigma_end": tm._sigma_end,
                "rate_end": tm._rate_end,
                "c": [p.c[::-1, :].T.tolist() for p in tm._pieces],
            }
        out["time_scale"] = ts
    return json.dumps(out, separators=(",", ":"))
