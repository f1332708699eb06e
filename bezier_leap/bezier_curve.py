"""The plain-float Bézier evaluator of the 4 kHz controller loop: :class:`BezierCurve`.

One scalar curve on ``[0, T]``, evaluated in O(n) float operations without touching numpy per
call. The calculus on coefficients (numbers and CasADi symbols) is :mod:`bezier_leap.bezier`,
which re-exports this class.
"""
from __future__ import annotations

import math
from typing import Any, Sequence, Tuple

import casadi
import numpy as np

__all__ = ["BezierCurve"]

_CASADI_TYPES = (casadi.SX, casadi.MX, casadi.DM)


def _is_casadi(x: Any) -> bool:
    return isinstance(x, _CASADI_TYPES)


def _float_coeffs(coeffs: Any) -> np.ndarray:
    """The control points as a finite float array of shape (n+1,), or TypeError/ValueError."""
    if _is_casadi(coeffs) or (isinstance(coeffs, (list, tuple)) and any(_is_casadi(x) for x in coeffs)):
        raise TypeError("BezierCurve needs float coefficients, got CasADi; use "
                        "evaluate() for symbolic curves")
    if isinstance(coeffs, np.ndarray) and coeffs.dtype == object:
        coeffs = list(coeffs.ravel()) if coeffs.ndim == 1 else coeffs.tolist()
    if isinstance(coeffs, (list, tuple)) and len(coeffs) == 0:
        raise ValueError("coeffs must have at least one control point, got 0")
    try:
        c = np.asarray(coeffs, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"coeffs must be numeric (array-like of floats), got "
                        f"{type(coeffs).__name__}: {exc}") from None
    if c.ndim != 1:
        raise ValueError(f"coeffs must be a 1-D sequence of floats (scalar curve), got "
                         f"shape {c.shape}")
    if c.shape[0] == 0:
        raise ValueError("coeffs must have at least one control point, got 0")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"coeffs must be finite, got {c.tolist()}")
    return c


def _float_duration(duration: Any) -> float:
    """The phase length T [s] as a finite float > 0 (a 1x1 CasADi DM counts as a number)."""
    if isinstance(duration, (casadi.SX, casadi.MX)):
        raise TypeError("BezierCurve needs a numeric duration, got a CasADi symbol")
    if isinstance(duration, casadi.DM):
        if duration.shape != (1, 1):
            raise ValueError(f"duration must be a scalar, got DM of shape {duration.shape}")
        T = float(duration)
    else:
        try:
            arr = np.asarray(duration, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"duration must be a number or a CasADi scalar, got "
                            f"{type(duration).__name__}") from None
        if arr.shape != ():
            raise ValueError(f"duration must be a scalar, got shape {arr.shape}")
        T = float(arr)
    if not math.isfinite(T):
        raise ValueError(f"duration must be finite, got {T}")
    if T <= 0.0:
        raise ValueError(f"duration must be > 0, got {T}")
    return T


class BezierCurve:
    """Plain-float evaluator of one scalar Bézier curve on [0, T], for the 4 kHz loop.

    Evaluation uses the scaled-Bernstein Horner scheme: with ``u = 1-s``,
    ``x(s) = u^n Σ_i C(n,i) c_i (s/u)^i`` for s <= 1/2 and the mirrored form
    ``s^n Σ_i C(n,i) c_i (u/s)^(n-i)`` for s > 1/2, so the Horner variable is always in
    [0, 1]. That is O(n) float operations on precomputed ``C(n,i) c_i`` and, unlike a
    conversion to the monomial basis (whose coefficients grow like 3^n and cancel), keeps the
    error within ~(n+1)·eps·max|c| (the tests compare it with exact de Casteljau). No numpy is
    touched per call.

    Time outside [0, T] is clamped: ``curve(t)`` for t < 0 is ``curve(0)`` and for t > T is
    ``curve(T)``; the same holds for :meth:`derivative_at` (the derivative *at the clamped
    time*, not zero). NaN time raises ``ValueError``.

    Args:
        coeffs: the n+1 control points (finite floats; sequence or 1-D array), units U.
        duration: phase length T > 0 [s].
    """

    __slots__ = ("_coeffs", "_n", "_T", "_inv_T",
                 "_v_lo0", "_v_lo", "_v_hi0", "_v_hi",
                 "_d_n", "_d_lo0", "_d_lo", "_d_hi0", "_d_hi")

    def __init__(self, coeffs: Sequence[float], duration: float) -> None:
        c = _float_coeffs(coeffs)
        T = _float_duration(duration)
        self._coeffs = tuple(float(x) for x in c)
        self._n = n = len(self._coeffs) - 1
        self._T = T
        self._inv_T = 1.0 / T
        self._v_lo0, self._v_lo, self._v_hi0, self._v_hi = self._horner_tables(self._coeffs)
        if n == 0:
            dcoef: Tuple[float, ...] = (0.0,)
        else:
            k = n / T
            dcoef = tuple(k * (self._coeffs[i + 1] - self._coeffs[i]) for i in range(n))
        self._d_n = len(dcoef) - 1
        self._d_lo0, self._d_lo, self._d_hi0, self._d_hi = self._horner_tables(dcoef)

    @staticmethod
    def _horner_tables(c: Sequence[float]) -> Tuple[float, Tuple[float, ...], float,
                                                     Tuple[float, ...]]:
        n = len(c) - 1
        b = [math.comb(n, i) * c[i] for i in range(n + 1)]
        # s <= 1/2: Horner in r = s/u from the highest index down; s > 1/2: mirrored.
        return b[n], tuple(b[n - 1::-1]) if n else (), b[0], tuple(b[1:])

    # -- properties ---------------------------------------------------------------------
    @property
    def coeffs(self) -> Tuple[float, ...]:
        """Control points (units U)."""
        return self._coeffs

    @property
    def degree(self) -> int:
        return self._n

    @property
    def duration(self) -> float:
        """Phase length T [s]."""
        return self._T

    def derivative(self) -> "BezierCurve":
        """The time-derivative curve (units U/s); a constant gives the zero curve."""
        n, c, T = self._n, self._coeffs, self._T
        if n == 0:
            return BezierCurve((0.0,), T)
        return BezierCurve([n / T * (c[i + 1] - c[i]) for i in range(n)], T)

    def __repr__(self) -> str:
        return f"BezierCurve(coeffs={list(self._coeffs)!r}, duration={self._T!r})"

    # -- evaluation ---------------------------------------------------------------------
    def _s(self, t: float) -> float:
        # Clamp without min/max calls; NaN fails both comparisons and is rejected.
        if t > 0.0:
            return t * self._inv_T if t < self._T else 1.0
        if t <= 0.0:
            return 0.0
        raise ValueError(f"t must not be NaN, got {t}")

    def __call__(self, t: float) -> float:
        """Value at local time t [s] (clamped to [0, T]), a Python float."""
        if t > 0.0:
            s = t * self._inv_T if t < self._T else 1.0
        elif t <= 0.0:
            s = 0.0
        else:
            raise ValueError(f"t must not be NaN, got {t}")
        if s <= 0.5:
            u = 1.0 - s
            r = s / u
            acc = self._v_lo0
            for b in self._v_lo:
                acc = acc * r + b
            return acc * u ** self._n
        r = (1.0 - s) / s
        acc = self._v_hi0
        for b in self._v_hi:
            acc = acc * r + b
        return acc * s ** self._n

    def derivative_at(self, t: float) -> float:
        """Time derivative [U/s] at local time t (clamped to [0, T]), a Python float."""
        s = self._s(t)
        if s <= 0.5:
            u = 1.0 - s
            r = s / u
            acc = self._d_lo0
            for b in self._d_lo:
                acc = acc * r + b
            return acc * u ** self._d_n
        r = (1.0 - s) / s
        acc = self._d_hi0
        for b in self._d_hi:
            acc = acc * r + b
        return acc * s ** self._d_n

    def value_and_derivative(self, t: float) -> Tuple[float, float]:
        """(value [U], derivative [U/s]) at local time t (clamped), sharing the set-up."""
        s = self._s(t)
        if s <= 0.5:
            u = 1.0 - s
            r = s / u
            v = self._v_lo0
            for b in self._v_lo:
                v = v * r + b
            d = self._d_lo0
            for b in self._d_lo:
                d = d * r + b
            w = u ** self._d_n
            # Degree-0 curves have d_n = 0 = n: the value needs u^0, not u^1.
            return (v * w * u if self._n else v), d * w
        r = (1.0 - s) / s
        v = self._v_hi0
        for b in self._v_hi:
            v = v * r + b
        d = self._d_hi0
        for b in self._d_hi:
            d = d * r + b
        w = s ** self._d_n
        # Degree-0 curves have d_n = 0 = n: the value needs s^0, not s^1.
        return (v * w * s if self._n else v), d * w
