"""Generate ``fmus/native/controller/lmi_data.h``: the data of the LMI problem (31) for the C
core, derived from the single statement of (31) in :mod:`fmu_controller.lmi`.

Nothing of (31) is retyped here. The maps are found by evaluating the Python code at unit
points, as ``lmi._SolverForm.linear_map`` and ``lmi._ConicForm`` do:

* the conic form of each of the four problems (with (12e) or not, r bounded or not):
  ``_ConicForm._stack`` (the scalar rows and ``_SolverForm.psd_stack`` of
  :func:`fmu_controller.lmi.lmi_matrices`) is affine in the decision vector z, and each
  coefficient is affine in the parameter vector

      θ = (1, β1, β2, β3, β4, c1, …, c5, δ, ρ = 1/r_c, q1, q2)     (14,)

  (β of eq. (1) through ``ErrorModel.from_parameters``, c of (7b), δ = lmi_margin), or, for
  the term A Q + Q Aᵀ of (12b), affine in the entries of A_k. The constant vector b is affine
  in θ and in p = (x_e (5), u_max² (2), r_max, dissipation). The C core evaluates these maps
  for whatever parameters a host sets, with the same floating-point operations that the
  Python probes perform (``L0 = s(e_k) − s(0)``, ``b = b0 + J p``), so that its data equal
  ``_ConicForm.values``/``constant`` bitwise for the parameters tested (tests/test_native_core.py);
* the check of every inequality (``HinfLMI.check_solution``): each entry of each matrix of
  ``lmi_matrices`` is a bilinear form of X = (z (27), x_e (5), u_max² (2), dissipation) and
  Y = (β1, …, β4, c1, …, c5, ρ, A (25)), found by probing, verified at random points;
* the cost c of each problem (from ``HinfLMI`` built with unit q1, q2), the block sizes, the
  compressed-sparse-column pattern of G and the settings of the interior-point method
  (``fmu_controller.ipm.IPMSettings``).

Run ``python fmus/native/generate.py`` to rewrite the header (deterministic output);
``--check`` exits 1 if the committed file differs from a fresh generation.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import astuple
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from fmu_controller import ipm
from fmu_controller.config import MHHinfConfig
from fmu_controller.linearisation import ErrorModel
from fmu_controller.lmi import _IQ, IDX_G, IDX_R, N_VARS, HinfLMI, LMIData, lmi_matrices, unpack
from plant_models.parameters import RobotParameters

HEADER = Path(__file__).resolve().parent / "controller" / "lmi_data.h"

#: θ of the conic maps, in this order (index in the C array th[]).
THETA = ("one", "beta1", "beta2", "beta3", "beta4", "c1", "c2", "c3", "c4", "c5", "margin", "rho", "q1", "q2")
N_THETA = len(THETA)
#: X and Y of the check maps.
N_X = N_VARS + 5 + 2 + 1
Y_NAMES = (
    "beta1",
    "beta2",
    "beta3",
    "beta4",
    "c1",
    "c2",
    "c3",
    "c4",
    "c5",
    "rho",
    *(f"A{i}{j}" for i in range(5) for j in range(5)),
)
N_Y = len(Y_NAMES)
CHECK_NAMES = ("12b", "Q", "31a", "12d_1", "12d_2", "12e")
#: the four problems: index 2·with_12e + bounded in the C table
FORMS = [(False, False), (False, True), (True, False), (True, True)]


def _model(beta: np.ndarray, c: np.ndarray) -> ErrorModel:
    """ErrorModel.from_parameters for β (4,) and c (5,) (any values, zeros included)."""
    p = SimpleNamespace(
        beta1=float(beta[0]), beta2=float(beta[1]), beta3=float(beta[2]), beta4=float(beta[3])
    )
    return ErrorModel.from_parameters(p, [float(x) for x in c])  # type: ignore[arg-type]


def _r_c(rho: float) -> float:
    return math.inf if rho == 0.0 else 1.0 / rho


def _reference_lmi(q1: float = 2.0, q2: float = 1.0) -> HinfLMI:
    cfg = MHHinfConfig()
    model = ErrorModel.from_parameters(RobotParameters(), cfg.c_weights)
    return HinfLMI(model, cfg.r_c, q1, q2, cfg.lmi_margin, cfg.check_tol, native=False)


class _Prober:
    """s(θ, A, p, z) of one _ConicForm, with the HinfLMI's model, margin and r_c swapped."""

    def __init__(self, lmi: HinfLMI, key: tuple[bool, bool]) -> None:
        self.lmi, self.form = lmi, lmi._forms[key]
        self.with_12e, self.bounded = key

    def __call__(self, th: np.ndarray, A: np.ndarray, p: np.ndarray, z: np.ndarray) -> np.ndarray:
        self.lmi.model = _model(th[1:5], th[5:10])
        self.lmi.margin = float(th[10])
        self.lmi.r_c = _r_c(float(th[11]))
        base = LMIData(
            A, np.zeros(5), np.zeros(2), 0.0 if self.with_12e else None, 0.0 if self.bounded else None
        )
        return self.form._stack(self.form._data(base, p), z)


def conic_maps(lmi: HinfLMI, key: tuple[bool, bool]) -> dict[str, object]:
    """The maps of one problem: pattern, value terms, b terms, c terms, block sizes."""
    s = _Prober(lmi, key)
    form = lmi._forms[key]
    n, zero_A, zero_p = form.n_vars, np.zeros((5, 5)), np.zeros(9)
    th0 = np.zeros(N_THETA)
    unit_th = np.eye(N_THETA)
    unit_z = np.eye(n)
    unit_A = np.eye(25)
    unit_p = np.eye(9)
    S0 = s(th0, zero_A, zero_p, np.zeros(n))
    m = S0.size
    # ∂s/∂z: literal part, θ part (δ = 0 in every probe: then the differences are exact), A part
    lit = np.stack([s(th0, zero_A, zero_p, unit_z[k]) - S0 for k in range(n)], axis=1)  # (m, n)
    dth = np.zeros((N_THETA, m, n))
    for j in range(1, 10):  # β, c (δ, ρ, q do not enter G: checked below)
        S0j = s(unit_th[j], zero_A, zero_p, np.zeros(n))
        dth[j] = np.stack([s(unit_th[j], zero_A, zero_p, unit_z[k]) - S0j for k in range(n)], axis=1) - lit
    dA = np.zeros((25, m, n))
    for q in range(25):
        A = unit_A[q].reshape(5, 5)
        S0q = s(th0, A, zero_p, np.zeros(n))
        dA[q] = np.stack([s(th0, A, zero_p, unit_z[k]) - S0q for k in range(n)], axis=1) - lit
    for j in (10, 11):  # δ and ρ leave ∂s/∂z alone
        S0j = s(unit_th[j], zero_A, zero_p, np.zeros(n))
        D = np.stack([s(unit_th[j], zero_A, zero_p, unit_z[k]) - S0j for k in range(n)], axis=1)
        assert np.array_equal(D, lit), f"θ[{THETA[j]}] enters ∂s/∂z"
    mask = (lit != 0) | np.any(dth != 0, axis=0) | np.any(dA != 0, axis=0)
    z_col, s_row = np.nonzero(mask.T)  # column-major, rows increasing: as _ConicForm
    colptr = np.searchsorted(z_col, np.arange(n + 1))
    assert np.array_equal(colptr, form.indptr) and np.array_equal(s_row, form.indices), "pattern differs"
    lin_terms, a_terms = [], []
    for e, (r, k) in enumerate(zip(s_row, z_col, strict=True)):
        if lit[r, k] != 0:
            lin_terms.append((e, 0, float(lit[r, k])))
        for j in range(1, 10):
            if dth[j, r, k] != 0:
                lin_terms.append((e, j, float(dth[j, r, k])))
        for q in range(25):
            if dA[q, r, k] != 0:
                a_terms.append((e, q, float(dA[q, r, k])))
    # b = s(z = 0): literal, θ part (δ, β3, β4 …), and p part (J), whose coefficients may carry ρ
    b_terms = [(r, 0, float(S0[r])) for r in range(m) if S0[r] != 0]
    for j in range(1, 12):
        d = s(unit_th[j], zero_A, zero_p, np.zeros(n)) - S0
        b_terms += [(r, j, float(d[r])) for r in range(m) if d[r] != 0]
    b_terms.sort(key=lambda t: (t[0], t[1]))
    j_terms = []
    for q in range(9):
        d0 = s(th0, zero_A, unit_p[q], np.zeros(n)) - S0
        th_rho = unit_th[11]
        d1 = s(th_rho, zero_A, unit_p[q], np.zeros(n)) - s(th_rho, zero_A, zero_p, np.zeros(n)) - d0
        for r in range(m):
            if d0[r] != 0:
                j_terms.append((r, q, 0, float(d0[r])))
            if d1[r] != 0:
                j_terms.append((r, q, 11, float(d1[r])))
    j_terms.sort(key=lambda t: (t[0], t[1], t[2]))
    # the cost: HinfLMI with (q1, q2) = (0, 0), (1, 0), (0, 1)
    c0 = _reference_lmi(0.0, 0.0)._forms[key].c
    c1 = _reference_lmi(1.0, 0.0)._forms[key].c - c0
    c2 = _reference_lmi(0.0, 1.0)._forms[key].c - c0
    c_terms = [(k, 0, float(c0[k])) for k in range(n) if c0[k] != 0]
    c_terms += [(k, 12, float(c1[k])) for k in range(n) if c1[k] != 0]
    c_terms += [(k, 13, float(c2[k])) for k in range(n) if c2[k] != 0]
    c_terms.sort(key=lambda t: (t[0], t[1]))
    n_rows = int(key[0]) + int(key[1])
    return {
        "m": m,
        "n": n,
        "sizes": [1] * n_rows + list(lmi.form.sizes),
        "colptr": [int(x) for x in colptr],
        "rowidx": [int(x) for x in s_row],
        "lin": lin_terms,
        "ta": a_terms,
        "b0": b_terms,
        "j": j_terms,
        "c": c_terms,
    }


def _check_eval(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Every matrix of lmi_matrices, flattened and concatenated (313,), at X, Y."""
    model = _model(Y[0:4], Y[4:9])
    r_c = _r_c(float(Y[9]))
    data = LMIData(Y[10:35].reshape(5, 5), X[27:32], np.sqrt(X[32:34]), float(X[34]), None)
    Q, Yk, g, r = unpack(X[:N_VARS])
    mats = lmi_matrices(model, r_c, data, Q, Yk, g, r)
    return np.concatenate([mats[name].ravel() for name in CHECK_NAMES])


def check_maps() -> list[tuple[int, int, int, float]]:
    """(entry of the concatenated matrices, x index or −1, y index or −1, coefficient) terms."""
    uX, uY = np.eye(N_X), np.eye(N_Y)
    F00 = _check_eval(np.zeros(N_X), np.zeros(N_Y))
    Fx = [_check_eval(uX[k], np.zeros(N_Y)) for k in range(N_X)]
    Fy = [_check_eval(np.zeros(N_X), uY[j]) for j in range(N_Y)]
    terms = [(e, -1, -1, float(F00[e])) for e in np.flatnonzero(F00)]
    for k in range(N_X):
        d = Fx[k] - F00
        terms += [(e, k, -1, float(d[e])) for e in np.flatnonzero(d)]
    for j in range(N_Y):
        d = Fy[j] - F00
        terms += [(e, -1, j, float(d[e])) for e in np.flatnonzero(d)]
    for k in range(N_X):
        for j in range(N_Y):
            d = _check_eval(uX[k], uY[j]) - Fx[k] - Fy[j] + F00
            terms += [(e, k, j, float(d[e])) for e in np.flatnonzero(d)]
    terms.sort(key=lambda t: (t[0], t[1], t[2]))
    rng = np.random.default_rng(1)  # the bilinear model reproduces lmi_matrices
    for _ in range(5):
        X, Y = rng.uniform(0.5, 2.0, N_X), rng.uniform(0.5, 2.0, N_Y)
        want = _check_eval(X, Y)
        got = np.zeros_like(want)
        for e, k, j, c in terms:
            got[e] += c * (1.0 if k < 0 else X[k]) * (1.0 if j < 0 else Y[j])
        assert np.allclose(got, want, rtol=1e-13, atol=1e-13), "lmi_matrices is not bilinear in (X, Y)"
    return terms


def _fmt(x: float) -> str:
    return repr(float(x)) if x != int(x) or abs(x) > 1e15 else f"{x:.1f}"


def _int_array(name: str, values: list[int]) -> str:
    body = ", ".join(str(v) for v in values)
    return f"static const int {name}[{max(1, len(values))}] = {{{body or '0'}}};\n"


def _terms(name: str, terms: list[tuple], kind: str) -> str:
    rows = [f"    {{{', '.join(str(x) for x in t[:-1])}, {_fmt(t[-1])}}}," for t in terms]
    if not rows:
        rows = ["    {0}"]
    return f"static const {kind} {name}[{max(1, len(terms))}] = {{\n" + "\n".join(rows) + "\n};\n"


def generate() -> str:
    """The text of lmi_data.h."""
    lmi = _reference_lmi()
    forms = [conic_maps(lmi, key) for key in FORMS]
    checks = check_maps()
    sizes = {"12b": 12, "Q": 5, "31a": 6, "12d_1": 6, "12d_2": 6, "12e": 6}
    offsets, off = {}, 0
    for name in CHECK_NAMES:
        offsets[name] = off
        off += sizes[name] ** 2
    out = [
        "/* GENERATED by fmus/native/generate.py from fmu_controller/lmi.py (lmi_matrices, _SolverForm,\n"
        " * _ConicForm) and fmu_controller/ipm.py: do not edit; rerun the generator.\n"
        " *\n"
        " * θ (th[], 14): 1, β1..β4 of (1), c1..c5 of (7b), δ = lmi_margin, ρ = 1/r_c, q1, q2.\n"
        " * Conic form of (31) per problem (index 2·with_12e + bounded): s = b − G z ∈ K, minimise cᵀz;\n"
        " *   L0_e = (s0_e + lin_e) − s0_e with lin_e = Σ coef·th[k] over lin terms {e, k, coef} and\n"
        " *   s0 the constant b0 of the entry's row; T_eq = ((s0 + (lin_e + t_eq)) − s0) − L0_e over\n"
        " *   ta terms {e, q, coef} (q = 5i + j of A_k); G values = −(L0 + Σ_q T_eq A_q);\n"
        " *   b0_r = Σ coef·th[k] (b0 terms {r, k, coef}), J_rq = (b0_r + Σ coef·th[k]) − b0_r\n"
        " *   (j terms {r, q, k, coef}), b = b0 + Σ_q J_rq p_q with p = (x_e, u_max², r_max, diss.);\n"
        " *   c_v = Σ coef·th[k] (c terms {v, k, coef}).\n"
        " * Check matrices of lmi_matrices (12b 12x12, Q 5x5, 31a, 12d_1, 12d_2, 12e 6x6, row-major,\n"
        " *   concatenated): entry += coef·X[x]·Y[y] (x, y = −1: factor 1), X = (z (27), x_e (5),\n"
        " *   u_max² (2), dissipation), Y = (β1..β4, c1..c5, ρ, A_k (25)). */\n",
        "#ifndef MHHINF_LMI_DATA_H\n#define MHHINF_LMI_DATA_H\n\n",
        "typedef struct { int e, k; double coef; } lmi_term;\n",
        "typedef struct { int r, q, k; double coef; } lmi_jterm;\n",
        "typedef struct { int e, x, y; double coef; } lmi_cterm;\n",
        "typedef struct {\n    int m, n, nblocks, nnz, n_lin, n_ta, n_b0, n_j, n_c;\n"
        "    const int *sizes, *colptr, *rowidx;\n"
        "    const lmi_term *lin, *ta, *b0, *c;\n    const lmi_jterm *j;\n} lmi_form_def;\n\n",
        f"#define LMI_N_THETA {N_THETA}\n#define LMI_N_Z {N_VARS}\n#define LMI_IDX_G {IDX_G}\n"
        f"#define LMI_IDX_R {IDX_R}\n#define LMI_N_VARS {forms[0]['n']}\n"
        f"#define LMI_MAX_M {max(f['m'] for f in forms)}\n"
        f"#define LMI_MAX_NNZ {max(len(f['rowidx']) for f in forms)}\n"
        f"#define LMI_CHECK_X {N_X}\n#define LMI_CHECK_Y {N_Y}\n#define LMI_CHECK_SIZE {off}\n",
    ]
    for name in CHECK_NAMES:
        cname = name.replace("_", "")
        out.append(f"#define LMI_CHECK_OFF_{cname} {offsets[name]}\n")
    cfg, robot = MHHinfConfig(), RobotParameters()
    from fmu_controller import mh_hinf

    out.append(
        "\n/* defaults: fmu_controller.config.MHHinfConfig, plant_models.parameters.RobotParameters, "
        "fmu_controller.mh_hinf */\n"
    )
    for name in ("Ts", "r_c", "q1", "q2", "tau_max", "lmi_margin", "eps_margin", "check_tol"):
        out.append(f"#define MH_DEFAULT_{name.upper()} {_fmt(getattr(cfg, name))}\n")
    out.append(f"#define MH_DEFAULT_UMAX_GRID {cfg.umax_grid}\n")
    out.append(f"#define MH_DEFAULT_C {{{', '.join(_fmt(c) for c in cfg.c_weights)}}}\n")
    for name in ("m", "I", "b", "l"):
        out.append(f"#define MH_DEFAULT_ROBOT_{name.upper()} {_fmt(getattr(robot, name))}\n")
    out.append(f'#define MH_DEFAULT_RELAXATION "{getattr(cfg, "relaxation", "least_r")}"\n')
    out.append(f"#define MH_DEFAULT_EPS_STEP {_fmt(getattr(cfg, 'eps_step', 0.1))}\n")
    out.append(f"#define MH_DEFAULT_LADDER_STEPS {getattr(cfg, 'ladder_steps', 100)}\n")
    out.append(f"#define MH_JOINT_R_BOUND {_fmt(getattr(mh_hinf, 'JOINT_R_BOUND', 1e4))}\n")
    out.append(f"#define MH_U_MAX_FLOOR {_fmt(mh_hinf.U_MAX_FLOOR)}\n")
    out.append("\n/* entry (i, j) of Q is z[lmi_iq[5 i + j]]; Y row by row from z[15] */\n")
    out.append(_int_array("lmi_iq", [int(x) for x in _IQ.ravel()]))
    settings = astuple(ipm.IPMSettings())
    out.append(
        "/* fmu_controller.ipm.IPMSettings: tol_gap_abs, tol_gap_rel, tol_feas, max_iter, step "
        "fraction, regularisation */\n"
    )
    out.append(
        f"static const double lmi_ipm_settings[6] = {{{', '.join(_fmt(float(x)) for x in settings)}}};\n\n"
    )
    for i, f in enumerate(forms):
        out.append(f"/* problem {i}: with_12e = {int(FORMS[i][0])}, bounded = {int(FORMS[i][1])} */\n")
        out.append(_int_array(f"lmi_f{i}_sizes", f["sizes"]))
        out.append(_int_array(f"lmi_f{i}_colptr", f["colptr"]))
        out.append(_int_array(f"lmi_f{i}_rowidx", f["rowidx"]))
        out.append(_terms(f"lmi_f{i}_lin", f["lin"], "lmi_term"))
        out.append(_terms(f"lmi_f{i}_ta", f["ta"], "lmi_term"))
        out.append(_terms(f"lmi_f{i}_b0", f["b0"], "lmi_term"))
        out.append(_terms(f"lmi_f{i}_j", f["j"], "lmi_jterm"))
        out.append(_terms(f"lmi_f{i}_c", f["c"], "lmi_term"))
        out.append("\n")
    out.append("static const lmi_form_def lmi_forms[4] = {\n")
    for i, f in enumerate(forms):
        out.append(
            f"    {{{f['m']}, {f['n']}, {len(f['sizes'])}, {len(f['rowidx'])}, {len(f['lin'])}, "
            f"{len(f['ta'])}, {len(f['b0'])}, {len(f['j'])}, {len(f['c'])}, "
            f"lmi_f{i}_sizes, lmi_f{i}_colptr, lmi_f{i}_rowidx, "
            f"lmi_f{i}_lin, lmi_f{i}_ta, lmi_f{i}_b0, lmi_f{i}_c, lmi_f{i}_j}},\n"
        )
    out.append("};\n\n")
    out.append(f"#define LMI_N_CHECK_TERMS {len(checks)}\n")
    out.append(_terms("lmi_check_terms", checks, "lmi_cterm"))
    out.append("\n#endif\n")
    return "".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the header is not up to date")
    args = parser.parse_args(argv)
    text = generate()
    if args.check:
        current = HEADER.read_text(encoding="utf-8") if HEADER.exists() else ""
        if current != text:
            print(f"{HEADER} is not up to date: run python fmus/native/generate.py", file=sys.stderr)
            return 1
        return 0
    HEADER.write_text(text, encoding="utf-8")
    print(f"wrote {HEADER}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
