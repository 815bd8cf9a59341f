"""When two times are the same instant."""

from __future__ import annotations

#: Relative tolerance [-] under which two times are the same instant: a host's time and
#: a time accumulated step by step differ by round-off.
TIME_TOL = 1e-9


def same_instant(a: float, b: float) -> bool:
    """Whether times ``a`` and ``b`` [s] are the same instant, to TIME_TOL·max(1, min(|a|, |b|))."""
    return abs(a - b) <= TIME_TOL * max(1.0, min(abs(a), abs(b)))
