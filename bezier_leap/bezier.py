"""Bézier polynomials in time, on numbers *and* on CasADi symbols: the one Bézier calculus.

A phase of duration ``T`` [s] carries curves ``x(t) = Σ_i c_i B_{n,i}(t/T)`` with the
Bernstein basis ``B_{n,i}(s) = C(n,i) s^i (1-s)^(n-i)`` on normalized time ``s ∈ [0, 1]``.
GRFs [N] are such curves; integrating once gives linear momentum (or velocity), twice the CoM
position, all in closed form. The planner needs the same algebra on CasADi expressions, with
the phase duration itself a decision variable, so every function here accepts either kind.

Coefficient conventions (all functions)
---------------------------------------
Control points run along axis 0:

* numpy: shape ``(n+1,)`` for a scalar curve or ``(n+1, d)`` for a d-dimensional curve;
  a list/tuple of floats (or of lists of floats) is converted to numpy.
* CasADi: an ``(n+1) x 1`` column (or ``(n+1) x d`` matrix, one row per control point);
  a list/tuple containing CasADi scalars is stacked with ``vertcat``.

Results have the kind of the inputs: all-numeric inputs give numpy arrays; if the coefficients
or any parameter (``t``, ``duration``, ``s``, ``initial``...) is a CasADi SX/MX symbol, the
result is a CasADi matrix (coefficient results ``(rows) x d``; point values such as
:func:`evaluate` and :func:`definite_integral` are ``d x 1`` columns). CasADi ``DM`` scalars
passed as parameters count as numbers.

Units: ``duration`` and ``t`` in seconds, ``s`` dimensionless; coefficient units are the
curve's units (derivatives gain 1/s, integrals gain s).

Corrections to the paper's printed formulas (verified by tests against quadrature): the
integration factor is ``(n+1)/T`` with ``n`` the degree of the *integrand*
(the printed ``M/T`` is wrong), and the product formula indexes ``a_j b_{i-j}``.

:class:`BezierCurve` (:mod:`bezier_leap.bezier_curve`, re-exported here) is the plain-float
evaluator for the 4 kHz controller loop.
"""
from __future__ import annotations

import functools
import math
from functools import lru_cache
from typing import Any, Callable, Sequence, Tuple, Union

import casadi
import numpy as np

from bezier_leap.bezier_curve import BezierCurve

__all__ = [
    "Coeffs",
    "BezierCurve",
    "add",
    "bernstein",
    "bernstein_basis",
    "control_point_bounds",
    "definite_integral",
    "degree",
    "derivative",
    "elevate",
    "evaluate",
    "integrate",
    "integration_matrix",
    "product",
    "scale",
    "shift",
    "subdivide",
]

#: Anything accepted as a coefficient set (see module docstring).
Coeffs = Union[np.ndarray, Sequence[Any], casadi.SX, casadi.MX, casadi.DM]
#: A scalar parameter: a number or a 1x1 CasADi expression.
Scalar = Union[float, int, np.floating, casadi.SX, casadi.MX, casadi.DM]

_CASADI_TYPES = (casadi.SX, casadi.MX, casadi.DM)
_SYMBOLIC_TYPES = (casadi.SX, casadi.MX)

# Numeric t may overshoot [0, T] by floating-point noise (t = t0 + k*dt sums); this much is
# accepted silently, anything beyond is almost certainly a caller bug (wrong phase / units).
_T_RANGE_RTOL = 1e-9


# --------------------------------------------------------------------------------------------
# internal helpers: kind detection and argument normalization
# --------------------------------------------------------------------------------------------
def _is_casadi(x: Any) -> bool:
    return isinstance(x, _CASADI_TYPES)


def _is_symbolic(x: Any) -> bool:
    return isinstance(x, _SYMBOLIC_TYPES)


def _check_int(value: Any, name: str, minimum: int = 0) -> int:
    # bool is an int subclass but passing True as a degree is always a bug.
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    value = int(value)
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return value


def _coeffs(coeffs: Coeffs, name: str = "coeffs") -> Tuple[Any, bool]:
    """Normalize a coefficient set. Returns ``(c, is_casadi)``.

    ``c`` is a float ndarray of ndim 1 or 2, or a CasADi matrix with >= 1 row.
    """
    if _is_casadi(coeffs):
        if coeffs.size1() == 0 or coeffs.size2() == 0:
            raise ValueError(f"{name} must have at least one control point, got shape "
                             f"{coeffs.shape}")
        return coeffs, True
    if isinstance(coeffs, np.ndarray) and coeffs.dtype == object:
        coeffs = list(coeffs.ravel()) if coeffs.ndim == 1 else coeffs.tolist()
    if isinstance(coeffs, (list, tuple)):
        if len(coeffs) == 0:
            raise ValueError(f"{name} must have at least one control point, got 0")
        if any(_is_casadi(x) for x in coeffs):
            return casadi.vertcat(*coeffs), True
    try:
        arr = np.asarray(coeffs, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be numeric (array-like of floats) or CasADi, got "
                        f"{type(coeffs).__name__}: {exc}") from None
    if arr.ndim not in (1, 2):
        raise ValueError(f"{name} must have shape (n+1,) or (n+1, d), got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} must have at least one control point, got 0")
    return arr, False


def _to_casadi(c: Any) -> Any:
    """numpy coefficients -> DM with control points as rows (1-D becomes a column)."""
    return c if _is_casadi(c) else casadi.DM(c)


def _scalar(x: Any, name: str) -> Any:
    """A scalar parameter as float, or as a 1x1 SX/MX (symbolic stays symbolic)."""
    if _is_symbolic(x):
        if x.shape != (1, 1):
            raise ValueError(f"{name} must be a scalar (1x1) CasADi expression, got shape "
                             f"{x.shape}")
        return x
    if isinstance(x, casadi.DM):
        if x.shape != (1, 1):
            raise ValueError(f"{name} must be a scalar, got DM of shape {x.shape}")
        return float(x)
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number or a CasADi scalar, got "
                        f"{type(x).__name__}") from None
    if arr.shape != ():
        raise ValueError(f"{name} must be a scalar, got shape {arr.shape}")
    return float(arr)


def _duration(duration: Any) -> Any:
    """Validate a phase duration [s]: numbers must be finite and > 0; symbols pass through."""
    T = _scalar(duration, "duration")
    if not _is_symbolic(T):
        if not math.isfinite(T):
            raise ValueError(f"duration must be finite, got {T}")
        if T <= 0.0:
            raise ValueError(f"duration must be > 0, got {T}")
    return T


def _rows(c: Any, is_ca: bool) -> list:
    """Control points as a list of rows (numpy: scalars or (d,) arrays; CasADi: 1 x d)."""
    if is_ca:
        return [c[i, :] for i in range(c.size1())]
    return list(c)


def _stack(rows: list, is_ca: bool) -> Any:
    return casadi.vertcat(*rows) if is_ca else np.stack(rows)


def _matmul(M: np.ndarray, c: Any, is_ca: bool) -> Any:
    """Apply a numeric linear map to the control points (works for both kinds)."""
    return casadi.mtimes(casadi.DM(M), c) if is_ca else M @ c


def _ipow(x: Any, k: int) -> Any:
    # Skip x**0: keeps CasADi graphs small and avoids 0**0 and 0*x**-1 (NaN gradients) at s=0.
    if k == 0:
        return 1.0
    if k == 1:
        return x
    return x ** k


def _point_row_to_column(v: Any) -> Any:
    """CasADi point values are returned as d x 1 columns (transpose of a 1 x d row)."""
    return v if v.size2() == 1 else v.T


def _trailing_shape(c: Any, is_ca: bool) -> Tuple[int, ...]:
    if is_ca:
        return (c.size2(),)
    return c.shape[1:] if c.ndim == 2 else (1,)


# --------------------------------------------------------------------------------------------
# cached numeric matrices (pure functions of the degree)
# --------------------------------------------------------------------------------------------
def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


#: matrices of degrees up to this are cached, at most _CACHE_ENTRIES per function: a plan's curves
#: have degree <= 32 (bezier_leap.plan_bounds) and the planner's products and integrals at most
#: about twice that. Higher degrees are computed on every call and never kept, so no input can make
#: a cache grow beyond a few tens of MB (one degree-20000 elevation matrix alone is 3 GB).
_MAX_CACHED_DEGREE = 72
_CACHE_ENTRIES = 64


def _degree_cache(fn: Callable[..., Any]) -> Callable[..., Any]:
    """lru_cache for a pure function of degrees, bounded in entries and in the degrees it keeps."""
    cached = lru_cache(maxsize=_CACHE_ENTRIES)(fn)

    @functools.wraps(fn)
    def wrapper(*degrees: int) -> Any:
        return cached(*degrees) if max(degrees) <= _MAX_CACHED_DEGREE else fn(*degrees)

    wrapper.cache_info = cached.cache_info    # type: ignore[attr-defined]
    wrapper.cache_clear = cached.cache_clear  # type: ignore[attr-defined]
    return wrapper


@_degree_cache
def _binomials(n: int) -> np.ndarray:
    return _readonly(np.array([math.comb(n, i) for i in range(n + 1)], dtype=float))


@_degree_cache
def _difference_matrix(n: int) -> np.ndarray:
    """(n, n+1) forward difference: row i = c[i+1] - c[i]."""
    D = np.zeros((n, n + 1))
    idx = np.arange(n)
    D[idx, idx] = -1.0
    D[idx, idx + 1] = 1.0
    return _readonly(D)


@_degree_cache
def _cumsum_matrix(n: int) -> np.ndarray:
    """(n+2, n+1) with row i+1 = sum of c[0..i], row 0 = 0 (antiderivative without factor)."""
    return _readonly(np.tril(np.ones((n + 2, n + 1)), k=-1))


@_degree_cache
def _elevation_matrix(n: int, r: int) -> np.ndarray:
    """(n+r+1, n+1): degree-n control points -> the same curve as degree n+r.

    ``e_i = Σ_j C(n,j) C(r,i-j) / C(n+r,i) c_j`` (the product with the constant 1 of
    degree r). Weights are exact integer ratios rounded once.
    """
    E = np.zeros((n + r + 1, n + 1))
    for i in range(n + r + 1):
        for j in range(max(0, i - r), min(n, i) + 1):
            E[i, j] = math.comb(n, j) * math.comb(r, i - j) / math.comb(n + r, i)
    return _readonly(E)


@_degree_cache
def _product_weights(m: int, n: int) -> tuple:
    """For each output index i: tuple of (j, k=i-j, weight) of the product formula."""
    out = []
    for i in range(m + n + 1):
        den = math.comb(m + n, i)
        out.append(tuple((j, i - j, math.comb(m, j) * math.comb(n, i - j) / den)
                         for j in range(max(0, i - n), min(m, i) + 1)))
    return tuple(out)


# --------------------------------------------------------------------------------------------
# basis
# --------------------------------------------------------------------------------------------
def degree(coeffs: Coeffs) -> int:
    """Polynomial degree n of a coefficient set (number of control points minus one)."""
    c, is_ca = _coeffs(coeffs)
    return (c.size1() if is_ca else c.shape[0]) - 1


def _bernstein_row_ca(n: int, s: Any) -> Any:
    """1 x (n+1) CasADi row of B_{n,i}(s) for a scalar (symbolic or float) s."""
    return casadi.horzcat(*[math.comb(n, i) * _ipow(s, i) * _ipow(1 - s, n - i)
                            for i in range(n + 1)])


def bernstein(n: int, i: int, s: Any) -> Any:
    """Bernstein polynomial ``B_{n,i}(s) = C(n,i) s^i (1-s)^(n-i)``.

    Args:
        n: degree >= 0.
        i: index, 0 <= i <= n.
        s: normalized time (dimensionless), a float, a numpy array of any shape, or a CasADi
            SX/MX expression (evaluated elementwise).

    Returns:
        numpy (same shape as ``s``) for numeric s, a CasADi expression for symbolic s.
    """
    n = _check_int(n, "n")
    i = _check_int(i, "i")
    if i > n:
        raise ValueError(f"i must be <= n={n}, got {i}")
    if _is_symbolic(s):
        return math.comb(n, i) * _ipow(s, i) * _ipow(1 - s, n - i)
    s = np.asarray(s.full() if isinstance(s, casadi.DM) else s, dtype=float)
    return math.comb(n, i) * s ** i * (1.0 - s) ** (n - i)


def bernstein_basis(n: int, s: Any) -> Any:
    """All degree-n Bernstein basis values at normalized time s.

    Args:
        n: degree >= 0.
        s: float or numpy array of shape S (values in [0, 1]), or a scalar CasADi SX/MX.

    Returns:
        numpy array of shape ``S + (n+1,)`` (``(n+1,)`` for scalar s), or an ``(n+1) x 1``
        CasADi column. The entries sum to 1 for every s (partition of unity).
    """
    n = _check_int(n, "n")
    if _is_symbolic(s):
        return _bernstein_row_ca(n, _scalar(s, "s")).T
    s = np.asarray(s.full().ravel() if isinstance(s, casadi.DM) else s, dtype=float)
    s = s[..., None]
    i = np.arange(n + 1)
    # Direct product form: all terms are non-negative on [0, 1], so there is no cancellation.
    return _binomials(n) * s ** i * (1.0 - s) ** (n - i)


# --------------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------------
def _numeric_times(t: Any, T: Any, extrapolate: bool) -> np.ndarray:
    """Numeric local times [s] as an ndarray, checked finite and (numeric T) in [0, T]."""
    if isinstance(t, casadi.DM):
        t = t.full().ravel() if t.numel() != 1 else float(t)
    try:
        arr = np.asarray(t, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"t must be numeric or a CasADi scalar, got "
                        f"{type(t).__name__}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"t must be finite, got {t}")
    if not _is_symbolic(T) and not extrapolate:
        tol = _T_RANGE_RTOL * T
        if np.any(arr < -tol) or np.any(arr > T + tol):
            raise ValueError(f"t must lie in [0, duration={T}] (use extrapolate=True to "
                             f"extend the polynomial), got {t}")
    return arr


def evaluate(coeffs: Coeffs, t: Any, duration: Scalar, *, extrapolate: bool = False) -> Any:
    """Value of the curve at local time t [s] of a phase of length ``duration`` [s].

    Args:
        coeffs: control points, (n+1,) / (n+1, d) numpy or CasADi (see module docstring).
        t: local time in [0, duration]: a float, a numpy array of times (any shape for the
            all-numeric case, 1-D otherwise), or a scalar CasADi expression.
        duration: phase length T > 0 [s], a number or a scalar CasADi expression.
        extrapolate: numeric t outside [0, T] (beyond 1e-9·T of floating-point noise) raises
            ``ValueError`` unless this is True, in which case the polynomial is extended.

    Returns:
        numpy: a float (numpy float64) for scalar t and (n+1,) coefficients; shape
        ``t.shape + (d,)`` in general. CasADi: a ``d x 1`` column for scalar t, or a
        ``len(t) x d`` matrix for a 1-D array of numeric times.
    """
    c, is_ca = _coeffs(coeffs)
    T = _duration(duration)
    n = (c.size1() if is_ca else c.shape[0]) - 1
    t = _scalar(t, "t") if _is_symbolic(t) else _numeric_times(t, T, extrapolate)

    if not (is_ca or _is_symbolic(t) or _is_symbolic(T)):
        # Pure numpy path, vectorized over any shape of t.
        out = np.tensordot(bernstein_basis(n, t / T), c, axes=([-1], [0]))
        return out[()] if out.ndim == 0 else out

    c = _to_casadi(c)
    if _is_symbolic(t) or t.ndim == 0:
        tt = t if _is_symbolic(t) else float(t)   # never numpy scalars next to CasADi
        return _point_row_to_column(casadi.mtimes(_bernstein_row_ca(n, tt / T), c))
    if t.ndim != 1:
        raise ValueError(f"with CasADi coefficients or duration, t must be a scalar or a 1-D "
                         f"array of times, got shape {t.shape}")
    if _is_symbolic(T):
        B = casadi.vertcat(*[_bernstein_row_ca(n, float(tk) / T) for tk in t])
    else:
        B = casadi.DM(bernstein_basis(n, t / T))
    return casadi.mtimes(B, c)


# --------------------------------------------------------------------------------------------
# calculus
# --------------------------------------------------------------------------------------------
def derivative(coeffs: Coeffs, duration: Scalar) -> Any:
    """Time derivative d/dt of the curve: degree n-1 control points ``n/T (c[i+1] - c[i])``.

    Args:
        coeffs: degree-n control points (units U).
        duration: phase length T > 0 [s], number or CasADi scalar.

    Returns:
        (n, ...) control points in U/s. The derivative of a constant (n = 0) is returned as
        the degree-0 zero curve (one control point) so that results are never empty.
    """
    c, is_ca = _coeffs(coeffs)
    T = _duration(duration)
    is_ca = is_ca or _is_symbolic(T)
    if is_ca:
        c = _to_casadi(c)
    n = (c.size1() if is_ca else c.shape[0]) - 1
    if n == 0:
        return type(c).zeros(*c.shape) if is_ca else np.zeros_like(c)
    return (n / T) * _matmul(_difference_matrix(n), c, is_ca)


def _initial_value(initial: Any, c: Any, is_ca: bool, name: str = "initial") -> Any:
    """Validate a constant (``initial``/``offset``) against the curve's dimension.

    Returns a float, a (d,) ndarray (numpy curves), or a 1x1 / 1 x d CasADi row.
    """
    d_shape = _trailing_shape(c, is_ca)
    if isinstance(initial, casadi.DM):
        initial = initial.full().ravel()
    if _is_symbolic(initial):
        if initial.numel() == 1:
            return initial
        v = initial if initial.size1() == 1 else initial.T
        if v.shape != (1, d_shape[0]):
            raise ValueError(f"{name} must be a scalar or have {d_shape[0]} entries, got "
                             f"shape {initial.shape}")
        return v
    try:
        arr = np.asarray(initial, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be numeric or CasADi, got "
                        f"{type(initial).__name__}") from None
    if arr.size == 1:
        return float(arr.ravel()[0])
    if arr.shape != d_shape or (not is_ca and c.ndim != 2):
        raise ValueError(f"{name} must be a scalar or have shape {d_shape} matching the "
                         f"curve dimension, got shape {arr.shape}")
    return casadi.DM(arr).T if is_ca else arr


def integrate(coeffs: Coeffs, duration: Scalar, initial: Any = 0.0) -> Any:
    """Antiderivative over time: the degree n+1 curve ``A`` with ``A(0) = initial``,
    ``A'(t) = curve(t)``.

    ``a[0] = initial``, ``a[i+1] = a[i] + T/(n+1) · c[i]`` (corrected factor: n+1 is the
    degree of the *result*; the paper's printed ``M/T`` is wrong).

    Args:
        coeffs: degree-n control points (units U), e.g. a GRF [N] or an acceleration.
        duration: phase length T > 0 [s], number or CasADi scalar.
        initial: value at t=0 [U·s]: scalar or (d,) (CasADi: scalar, 1 x d or d x 1).

    Returns:
        (n+2, ...) control points in U·s.
    """
    c, is_ca = _coeffs(coeffs)
    T = _duration(duration)
    is_ca = is_ca or _is_symbolic(T) or _is_symbolic(initial)
    if is_ca:
        c = _to_casadi(c)
    n = (c.size1() if is_ca else c.shape[0]) - 1
    a0 = _initial_value(initial, c, is_ca)
    # Cumulative sums (one linear map) are the recurrence unrolled: a[i+1] - a[0] = h Σ_{j<=i} c_j.
    a = (T / (n + 1)) * _matmul(_cumsum_matrix(n), c, is_ca)
    if is_ca:
        if _is_casadi(a0) and a0.numel() != 1:
            return a + casadi.repmat(a0, n + 2, 1)
        return a + a0
    return a + a0


def integration_matrix(n: int, duration: Scalar) -> Any:
    """The (n+2) x (n+2) matrix Φ of paper eq. 6, in its corrected form.

    ``Φ @ a_int = [c; initial]`` where ``a_int`` are the degree n+1 antiderivative control
    points of the degree-n curve ``c`` and ``initial = a_int[0]``: rows 0..n are
    ``(n+1)/T (a_int[i+1] - a_int[i]) = c[i]`` (the derivative, factor ``(n+1)/T``), the
    last row picks ``a_int[0]``. Solving it reproduces :func:`integrate`.

    Args:
        n: degree of the integrand, >= 0.
        duration: phase length T > 0 [s], number (numpy result) or CasADi scalar (CasADi
            matrix result).
    """
    n = _check_int(n, "n")
    T = _duration(duration)
    D = _difference_matrix(n + 1)                    # (n+1, n+2)
    e0 = np.zeros((1, n + 2))
    e0[0, 0] = 1.0
    if _is_symbolic(T):
        return casadi.vertcat(((n + 1) / T) * casadi.DM(D), casadi.DM(e0))
    return np.vstack([((n + 1) / T) * D, e0])


def definite_integral(coeffs: Coeffs, duration: Scalar) -> Any:
    """∫_0^T curve(t) dt = T/(n+1) Σ c_i (each Bernstein basis integrates to T/(n+1)).

    Returns:
        numpy: float for (n+1,) coefficients, (d,) otherwise; CasADi: a d x 1 column.
        Units U·s.
    """
    c, is_ca = _coeffs(coeffs)
    T = _duration(duration)
    is_ca = is_ca or _is_symbolic(T)
    if is_ca:
        c = _to_casadi(c)
        n = c.size1() - 1
        return _point_row_to_column((T / (n + 1)) * casadi.sum1(c))
    n = c.shape[0] - 1
    out = (T / (n + 1)) * c.sum(axis=0)
    return out[()] if np.ndim(out) == 0 else out


# --------------------------------------------------------------------------------------------
# algebra
# --------------------------------------------------------------------------------------------
def elevate(coeffs: Coeffs, r: int = 1) -> Any:
    """Degree elevation by r >= 0: the same curve with n+r+1 control points.

    Shape preserved apart from axis 0: (n+1,) -> (n+r+1,), (n+1, d) -> (n+r+1, d).
    """
    c, is_ca = _coeffs(coeffs)
    r = _check_int(r, "r")
    n = (c.size1() if is_ca else c.shape[0]) - 1
    if r == 0:
        return c if is_ca else c.copy()
    return _matmul(_elevation_matrix(n, r), c, is_ca)


def _align(a: Coeffs, b: Coeffs, names: Tuple[str, str]) -> Tuple[Any, Any, bool]:
    """Bring two coefficient sets to the same kind (numpy, or CasADi if either is)."""
    ca, a_ca = _coeffs(a, names[0])
    cb, b_ca = _coeffs(b, names[1])
    is_ca = a_ca or b_ca
    if is_ca:
        ca, cb = _to_casadi(ca), _to_casadi(cb)
    return ca, cb, is_ca


def product(a: Coeffs, b: Coeffs) -> Any:
    """Pointwise product of two curves on the same phase: degree m+n control points.

    ``c_i = Σ_j C(m,j) C(n,i-j) / C(m+n,i) · a_j b_{i-j}``, ``j = max(0,i-n) … min(m,i)``
    (the corrected indexing). Independent of the duration. Multi-dimensional curves
    multiply elementwise; a scalar curve ((n+1,) or (n+1) x 1) times a d-dimensional curve
    scales it (e.g. lever arm × force components).
    """
    ca, cb, is_ca = _align(a, b, ("a", "b"))
    da, db = _trailing_shape(ca, is_ca), _trailing_shape(cb, is_ca)
    if da != db and da != (1,) and db != (1,):
        raise ValueError(f"a and b must have the same dimension (or one be scalar), got "
                         f"{da} and {db}")
    if not is_ca and ca.ndim != cb.ndim:
        # Make a scalar curve broadcast over the other's components, not over control points.
        ca = ca[:, None] if ca.ndim == 1 else ca
        cb = cb[:, None] if cb.ndim == 1 else cb
    ra, rb = _rows(ca, is_ca), _rows(cb, is_ca)
    m, n = len(ra) - 1, len(rb) - 1
    out = []
    for terms in _product_weights(m, n):
        acc = 0.0
        for j, k, w in terms:
            acc = acc + w * (ra[j] * rb[k])
        out.append(acc)
    return _stack(out, is_ca)


def add(a: Coeffs, b: Coeffs) -> Any:
    """Sum of two curves on the same phase; the lower-degree one is elevated first.

    Both must have the same dimension (use :func:`shift` to add a constant).
    """
    ca, cb, is_ca = _align(a, b, ("a", "b"))
    da, db = _trailing_shape(ca, is_ca), _trailing_shape(cb, is_ca)
    if da != db or (not is_ca and ca.ndim != cb.ndim):
        shape_a = ca.shape if is_ca else ca.shape[1:]
        shape_b = cb.shape if is_ca else cb.shape[1:]
        raise ValueError(f"a and b must have the same dimension, got {shape_a} and {shape_b}")
    na = (ca.size1() if is_ca else ca.shape[0]) - 1
    nb = (cb.size1() if is_ca else cb.shape[0]) - 1
    if na < nb:
        ca = elevate(ca, nb - na)
    elif nb < na:
        cb = elevate(cb, na - nb)
    return ca + cb


def scale(coeffs: Coeffs, factor: Any) -> Any:
    """The curve multiplied by a constant (number or CasADi scalar): ``factor · c``."""
    c, is_ca = _coeffs(coeffs)
    k = _scalar(factor, "factor")
    if _is_symbolic(k) and not is_ca:
        c = _to_casadi(c)
    return k * c


def shift(coeffs: Coeffs, offset: Any) -> Any:
    """The curve plus a constant: adds ``offset`` to every control point (the Bernstein
    basis sums to 1). ``offset`` is a scalar or a (d,) vector (CasADi: 1 x d or d x 1)."""
    c, is_ca = _coeffs(coeffs)
    is_ca = is_ca or _is_symbolic(offset)
    if is_ca:
        c = _to_casadi(c)
    off = _initial_value(offset, c, is_ca, "offset")
    if is_ca and _is_casadi(off) and off.numel() != 1:
        return c + casadi.repmat(off, c.size1(), 1)
    return c + off


def subdivide(coeffs: Coeffs, s: Any) -> Tuple[Any, Any]:
    """Split the curve at normalized time s (de Casteljau).

    Args:
        coeffs: degree-n control points.
        s: split point in [0, 1] (number or CasADi scalar).

    Returns:
        ``(left, right)``, each degree n, each reparameterized on its own [0, 1]:
        ``left(u) = curve(s·u)``, ``right(u) = curve(s + (1-s)·u)``. With time: the left
        piece has duration ``s·T`` and the right ``(1-s)·T``.
    """
    c, is_ca = _coeffs(coeffs)
    s = _scalar(s, "s")
    if _is_symbolic(s):
        is_ca = True
        c = _to_casadi(c)
    elif not 0.0 <= s <= 1.0:
        raise ValueError(f"s must be in [0, 1], got {s}")
    level = _rows(c, is_ca)
    n = len(level) - 1
    left, right_rev = [level[0]], [level[-1]]
    # Each de Casteljau level is a convex combination of neighbours: stable for s in [0, 1].
    for _ in range(n):
        level = [(1 - s) * p + s * q for p, q in zip(level[:-1], level[1:])]
        left.append(level[0])
        right_rev.append(level[-1])
    return _stack(left, is_ca), _stack(right_rev[::-1], is_ca)


def control_point_bounds(coeffs: Coeffs) -> Tuple[Any, Any]:
    """(min, max) over the control points: a bound on the whole curve over [0, T]
    (convex-hull property). Numeric coefficients only (numpy, lists, or CasADi DM).

    Returns:
        floats for a scalar curve, (d,) arrays for (n+1, d) coefficients.
    """
    if isinstance(coeffs, casadi.DM):
        coeffs = coeffs.full()
        if coeffs.shape[1] == 1:
            coeffs = coeffs[:, 0]
    c, is_ca = _coeffs(coeffs)
    if is_ca:
        raise TypeError("control_point_bounds needs numeric coefficients, got a symbolic "
                        "CasADi expression (bound the control points in the NLP instead)")
    lo, hi = c.min(axis=0), c.max(axis=0)
    return (lo[()], hi[()]) if c.ndim == 1 else (lo, hi)
