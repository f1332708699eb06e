"""Tests for bezier_leap.bezier.

References are independent of the implementation wherever possible: direct Bernstein sums
with math.comb, exact rational de Casteljau (fractions), numpy monomial polynomials, scipy
quadrature and finite differences.
"""
from __future__ import annotations

import math
from fractions import Fraction

import casadi
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from bezier_leap import bezier as bz

RNG_SEED = 20240611
G = 9.81


# --------------------------------------------------------------------------------------------
# independent references
# --------------------------------------------------------------------------------------------
def bern_sum(c, s):
    """Direct Σ c_i C(n,i) s^i (1-s)^(n-i) in plain Python (scalar curve, scalar s)."""
    n = len(c) - 1
    return sum(float(c[i]) * math.comb(n, i) * s ** i * (1 - s) ** (n - i) for i in range(n + 1))


def exact_value(c, s):
    """Exact rational de Casteljau at s (a float, taken exactly), returned as float."""
    pts = [Fraction(float(x)) for x in c]
    sf = Fraction(float(s))
    while len(pts) > 1:
        pts = [(1 - sf) * p + sf * q for p, q in zip(pts[:-1], pts[1:])]
    return float(pts[0])


def monomial_coeffs(c):
    """Exact power-basis coefficients in s (lowest first, Fractions) by expanding each
    Bernstein polynomial: Σ_i c_i C(n,i) s^i Σ_k C(n-i,k) (-s)^k."""
    n = len(c) - 1
    out = [Fraction(0)] * (n + 1)
    for i in range(n + 1):
        ci = Fraction(float(c[i]))
        for k in range(n - i + 1):
            out[i + k] += ci * math.comb(n, i) * math.comb(n - i, k) * (-1) ** k
    return out


def printed_paper_integrate(c, T, initial=0.0):
    """The integration as printed in the paper (factor M/T, M = integrand degree): WRONG."""
    M = len(c) - 1
    a = [initial]
    for ci in c:
        a.append(a[-1] + T / M * ci)
    return np.array(a)


@pytest.fixture
def rng():
    return np.random.default_rng(RNG_SEED)


def close(a, b, tol):
    return np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=0, atol=tol)


# --------------------------------------------------------------------------------------------
# basis and evaluation
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [0, 1, 2, 5, 9])
def test_bernstein_basis_matches_definition_and_sums_to_one(n):
    s = np.linspace(0.0, 1.0, 13)
    B = bz.bernstein_basis(n, s)
    assert B.shape == (13, n + 1)
    for i in range(n + 1):
        ref = [math.comb(n, i) * x ** i * (1 - x) ** (n - i) for x in s]
        assert close(B[:, i], ref, 1e-15)
        assert close(bz.bernstein(n, i, s), ref, 1e-15)
    assert close(B.sum(axis=1), 1.0, 1e-14)
    assert bz.bernstein_basis(n, 0.3).shape == (n + 1,)


@pytest.mark.parametrize("n", [0, 1, 3, 7, 12])
@pytest.mark.parametrize("T", [0.05, 0.37, 2.0])
def test_evaluate_matches_direct_bernstein_sum(rng, n, T):
    c = rng.normal(size=n + 1)
    ts = np.linspace(0.0, T, 17)
    vals = bz.evaluate(c, ts, T)
    assert vals.shape == (17,)
    for tk, v in zip(ts, vals):
        ref = bern_sum(c, tk / T)
        assert abs(v - ref) < 1e-13
        assert abs(bz.evaluate(c, float(tk), T) - ref) < 1e-13
    # Endpoint interpolation: first and last control points.
    assert bz.evaluate(c, 0.0, T) == pytest.approx(c[0], abs=1e-15)
    assert bz.evaluate(c, T, T) == pytest.approx(c[-1], abs=1e-15)


def test_evaluate_vector_curve_and_shapes(rng):
    c = rng.normal(size=(5, 2))
    assert bz.evaluate(c, 0.1, 0.5).shape == (2,)
    assert bz.evaluate(c, np.zeros((3, 4)), 0.5).shape == (3, 4, 2)
    v = bz.evaluate(c, 0.2, 0.5)
    assert close(v, [bern_sum(c[:, 0], 0.4), bern_sum(c[:, 1], 0.4)], 1e-14)
    assert close(bz.evaluate(c, 0.0, 0.5), c[0], 0)
    assert close(bz.evaluate(c, 0.5, 0.5), c[-1], 1e-15)
    # Lists of floats behave like numpy.
    assert bz.evaluate([1.0, 2.0, 4.0], 0.5, 1.0) == pytest.approx(2.25)


# --------------------------------------------------------------------------------------------
# derivative
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [1, 2, 4, 8])
@pytest.mark.parametrize("T", [0.1, 1.3])
def test_derivative_vs_finite_differences(rng, n, T):
    c = rng.normal(size=n + 1)
    dc = bz.derivative(c, T)
    assert dc.shape == (n,)
    h = 1e-6 * T
    for tk in np.linspace(0.1 * T, 0.9 * T, 7):
        fd = (bz.evaluate(c, tk + h, T) - bz.evaluate(c, tk - h, T)) / (2 * h)
        assert bz.evaluate(dc, tk, T) == pytest.approx(fd, rel=1e-6, abs=1e-6 / T)


@pytest.mark.parametrize("n", [1, 3, 6, 10])
def test_derivative_vs_monomial_form(rng, n):
    T = 0.7
    c = rng.normal(size=n + 1)
    mono = monomial_coeffs(c)
    dmono = [k * mono[k] for k in range(1, n + 1)]        # d/ds, exact
    dc = bz.derivative(c, T)
    for s in np.linspace(0, 1, 9):
        sf = Fraction(float(s))
        ref = float(sum(a * sf ** k for k, a in enumerate(dmono)) / Fraction(T))  # ds/dt = 1/T
        assert bz.evaluate(dc, s * T, T) == pytest.approx(ref, abs=1e-12 * (1 + abs(ref)))


def test_derivative_of_constant_is_zero_curve():
    assert close(bz.derivative([3.0], 0.5), [0.0], 0)
    assert bz.derivative(np.ones((1, 2)), 0.5).shape == (1, 2)


# --------------------------------------------------------------------------------------------
# integration (the corrected factor)
# --------------------------------------------------------------------------------------------
def _quad(c, t, T):
    val, _ = quad(lambda x: bz.evaluate(c, x, T), 0.0, t, epsabs=1e-12, epsrel=1e-13, limit=200)
    return val


@pytest.mark.parametrize("n", [0, 1, 3, 6, 10])
@pytest.mark.parametrize("T", [0.05, 0.37, 2.0])
def test_integrate_vs_quadrature(rng, n, T):
    c = rng.normal(size=n + 1) * 10.0
    a0 = 0.25
    a = bz.integrate(c, T, initial=a0)
    assert a.shape == (n + 2,)
    assert a[0] == a0
    for tk in (0.0, 0.3 * T, 0.71 * T, T):
        assert abs(bz.evaluate(a, tk, T) - (a0 + _quad(c, tk, T))) < 1e-10
    assert abs(bz.definite_integral(c, T) - _quad(c, T, T)) < 1e-10


def test_paper_printed_factor_would_fail():
    """Guard: the printed factor M/T is off; the implemented (M+1)/T matches quadrature."""
    T, M = 0.5, 3
    c = np.array([20.0, 25.0, 15.0, 10.0])     # a plausible F_z profile [N]
    ref = _quad(c, T, T)
    good = bz.integrate(c, T)
    bad = printed_paper_integrate(c, T)
    assert abs(good[-1] - ref) < 1e-10
    assert abs(bad[-1] - ref) > 1e-3
    # Same via the matrix: the printed Φ (M/T) solves to the wrong antiderivative.
    phi_printed = np.vstack([(M / T) * np.diff(np.eye(M + 2), axis=0), np.eye(M + 2)[:1]])
    a_bad = np.linalg.solve(phi_printed, np.r_[c, 0.0])
    assert abs(a_bad[-1] - ref) > 1e-3
    assert abs(np.linalg.solve(bz.integration_matrix(M, T), np.r_[c, 0.0])[-1] - ref) < 1e-10


@pytest.mark.parametrize("n", [0, 2, 5, 9])
@pytest.mark.parametrize("T", [0.05, 1.0, 2.0])
def test_integration_matrix_solution_equals_integrate(rng, n, T):
    c = rng.normal(size=n + 1)
    phi = bz.integration_matrix(n, T)
    assert phi.shape == (n + 2, n + 2)
    a = np.linalg.solve(phi, np.r_[c, -0.4])
    assert close(a, bz.integrate(c, T, initial=-0.4), 1e-12)
    assert close(phi @ bz.integrate(c, T, -0.4), np.r_[c, -0.4], 1e-10)


def test_integrate_vector_curve_with_vector_initial(rng):
    c = rng.normal(size=(4, 2))
    a = bz.integrate(c, 0.8, initial=np.array([1.0, -2.0]))
    assert a.shape == (5, 2)
    assert close(a[0], [1.0, -2.0], 0)
    for k in range(2):
        assert close(a[:, k], bz.integrate(c[:, k], 0.8, initial=[1.0, -2.0][k]), 1e-15)


def test_double_integration_of_constant_force_gives_exact_com_height():
    """CoM from GRF: z(t) = z0 + v0 t + (F/m - g) t^2 / 2 exactly."""
    m = 31 / 30 * 1.9                      # Table 1 total mass [kg]
    F, z0, v0, T, M = 25.0, 0.0918, 0.3, 0.5, 5
    acc = np.full(M + 1, F / m - G)        # degree-M constant acceleration [m/s^2]
    vz = bz.integrate(acc, T, initial=v0)  # degree M+1 [m/s]
    z = bz.integrate(vz, T, initial=z0)    # degree M+2 [m]
    assert len(z) == M + 3
    ts = np.linspace(0.0, T, 11)
    exact = z0 + v0 * ts + 0.5 * (F / m - G) * ts ** 2
    assert close(bz.evaluate(z, ts, T), exact, 1e-12)
    assert close(bz.evaluate(vz, ts, T), v0 + (F / m - G) * ts, 1e-12)
    # The same through linear momentum l = m v (the planner's route).
    lz = bz.integrate(np.full(M + 1, F - m * G), T, initial=m * v0)
    z_from_l = bz.integrate(lz / m, T, initial=z0)
    assert close(bz.evaluate(z_from_l, ts, T), exact, 1e-12)


# --------------------------------------------------------------------------------------------
# algebra
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("m,n", [(0, 0), (0, 3), (2, 5), (5, 2), (6, 6)])
def test_product_vs_pointwise_multiplication(rng, m, n):
    a, b = rng.normal(size=m + 1), rng.normal(size=n + 1)
    p = bz.product(a, b)
    assert p.shape == (m + n + 1,)
    T = 0.6
    for tk in rng.uniform(0, T, size=10):
        assert bz.evaluate(p, tk, T) == pytest.approx(
            bz.evaluate(a, tk, T) * bz.evaluate(b, tk, T), abs=1e-12)


def test_product_vector_and_scalar_times_vector(rng):
    a, b = rng.normal(size=(3, 2)), rng.normal(size=(4, 2))
    lever = rng.normal(size=5)            # scalar curve, e.g. a moment arm
    p = bz.product(a, b)
    q = bz.product(lever, b)
    assert p.shape == (6, 2) and q.shape == (8, 2)
    for s in (0.0, 0.37, 1.0):
        assert close(bz.evaluate(p, s, 1.0), bz.evaluate(a, s, 1.0) * bz.evaluate(b, s, 1.0),
                     1e-12)
        assert close(bz.evaluate(q, s, 1.0), bz.evaluate(lever, s, 1.0) * bz.evaluate(b, s, 1.0),
                     1e-12)
    with pytest.raises(ValueError, match="dimension"):
        bz.product(a, rng.normal(size=(4, 3)))


@pytest.mark.parametrize("n,r", [(0, 1), (0, 4), (3, 1), (4, 3), (9, 2)])
def test_elevate_leaves_values_unchanged(rng, n, r):
    c = rng.normal(size=(n + 1, 2))
    e = bz.elevate(c, r)
    assert e.shape == (n + r + 1, 2)
    ts = np.linspace(0, 1.5, 11)
    assert close(bz.evaluate(e, ts, 1.5), bz.evaluate(c, ts, 1.5), 1e-13)
    assert close(bz.elevate(c, 0), c, 0)
    assert close(e[0], c[0], 1e-15) and close(e[-1], c[-1], 1e-15)


@pytest.mark.parametrize("n", [0, 1, 4, 8])
@pytest.mark.parametrize("s", [0.0, 0.25, 0.5, 0.9, 1.0])
def test_subdivide_halves_reproduce_curve(rng, n, s):
    c = rng.normal(size=n + 1)
    left, right = bz.subdivide(c, s)
    assert left.shape == right.shape == (n + 1,)
    for u in np.linspace(0, 1, 9):
        assert bz.evaluate(left, u, 1.0) == pytest.approx(bern_sum(c, s * u), abs=1e-13)
        assert bz.evaluate(right, u, 1.0) == pytest.approx(bern_sum(c, s + (1 - s) * u),
                                                            abs=1e-13)
    assert left[0] == c[0] and right[-1] == c[-1]


def test_control_point_bounds_contain_samples(rng):
    for n in (0, 2, 5, 11):
        c = rng.normal(size=n + 1) * 5
        lo, hi = bz.control_point_bounds(c)
        v = bz.evaluate(c, np.linspace(0, 1, 401), 1.0)
        assert lo <= v.min() + 1e-12 and v.max() <= hi + 1e-12
        assert lo == c.min() and hi == c.max()
    c2 = rng.normal(size=(6, 2))
    lo, hi = bz.control_point_bounds(c2)
    v = bz.evaluate(c2, np.linspace(0, 1, 201), 1.0)
    assert np.all(v >= lo - 1e-12) and np.all(v <= hi + 1e-12)
    with pytest.raises(TypeError, match="numeric"):
        bz.control_point_bounds(casadi.SX.sym("c", 3))


def test_add_scale_shift(rng):
    a, b = rng.normal(size=3), rng.normal(size=6)
    s = bz.add(a, b)
    assert s.shape == (6,)
    assert close(bz.add(b, a), s, 1e-15)
    ts = np.linspace(0, 0.4, 7)
    assert close(bz.evaluate(s, ts, 0.4), bz.evaluate(a, ts, 0.4) + bz.evaluate(b, ts, 0.4),
                 1e-13)
    assert close(bz.evaluate(bz.scale(a, -2.5), ts, 0.4), -2.5 * bz.evaluate(a, ts, 0.4), 1e-14)
    assert close(bz.evaluate(bz.shift(a, 1.75), ts, 0.4), bz.evaluate(a, ts, 0.4) + 1.75, 1e-14)
    v = rng.normal(size=(4, 2))
    assert close(bz.shift(v, [1.0, 2.0]) - v, np.tile([1.0, 2.0], (4, 1)), 1e-15)
    with pytest.raises(ValueError, match="dimension"):
        bz.add(a, rng.normal(size=(3, 2)))


def test_degree():
    assert bz.degree([1.0]) == 0
    assert bz.degree(np.zeros((6, 2))) == 5
    assert bz.degree(casadi.SX.sym("c", 4)) == 3


# --------------------------------------------------------------------------------------------
# CasADi: same functions on symbols, including a symbolic duration
# --------------------------------------------------------------------------------------------
def _numpy_reference(c, a, tt, T, s_split):
    left, right = bz.subdivide(c, s_split)
    return [
        bz.evaluate(c, tt, T),
        bz.derivative(c, T),
        bz.integrate(c, T, initial=0.3),
        bz.definite_integral(c, T),
        bz.product(c, a),
        bz.elevate(c, 2),
        left, right,
        bz.add(c, a),
        bz.integration_matrix(len(c) - 1, T),
        bz.evaluate(bz.integrate(bz.integrate(c, T, 0.1), T, 0.2), tt, T),
        bz.scale(c, T),
        bz.shift(c, T),
    ]


def _symbolic_outputs(cs, a_sym, t, T, sym_split):
    left, right = bz.subdivide(cs, sym_split)
    n = cs.size1() - 1
    return [
        bz.evaluate(cs, t, T),
        bz.derivative(cs, T),
        bz.integrate(cs, T, initial=0.3),
        bz.definite_integral(cs, T),
        bz.product(cs, a_sym),
        bz.elevate(cs, 2),
        left, right,
        bz.add(cs, a_sym),
        bz.integration_matrix(n, T),
        bz.evaluate(bz.integrate(bz.integrate(cs, T, 0.1), T, 0.2), t, T),
        bz.scale(cs, T),
        bz.shift(cs, T),
    ]


@pytest.mark.parametrize("sym", [casadi.SX, casadi.MX])
@pytest.mark.parametrize("n", [0, 3, 7])
def test_casadi_symbolic_coeffs_and_duration_match_numpy(rng, sym, n):
    c = rng.normal(size=n + 1)
    a = rng.normal(size=3)
    T, tt, s_split = 0.43, 0.31, 0.6
    cs, a_sym = sym.sym("c", n + 1), sym.sym("a", 3)
    t_sym, T_sym, s_sym = sym.sym("t"), sym.sym("T"), sym.sym("s")
    outs = _symbolic_outputs(cs, a_sym, t_sym, T_sym, s_sym)
    for o in outs:
        assert isinstance(o, sym), type(o)
    f = casadi.Function("f", [cs, a_sym, t_sym, T_sym, s_sym], outs)
    got = f(c, a, tt, T, s_split)
    ref = _numpy_reference(c, a, tt, T, s_split)
    assert len(got) == len(ref)
    for k, (g, r) in enumerate(zip(got, ref)):
        g = np.asarray(g.full())
        r = np.asarray(r, dtype=float)
        g = g.reshape(r.shape) if r.ndim < 2 else g
        assert g.shape == r.shape, (k, g.shape, r.shape)
        assert np.max(np.abs(g - r)) < 1e-12, (k, g, r)


def test_casadi_list_of_scalars_numpy_coeffs_with_symbolic_T_and_vector_curves(rng):
    n = 4
    c = rng.normal(size=n + 1)
    x = casadi.SX.sym("x", n + 1)
    T = casadi.SX.sym("T")
    as_list = [x[i] for i in range(n + 1)]
    e_list = bz.evaluate(as_list, 0.2, T)
    e_np = bz.evaluate(c, 0.2, T)                      # numpy coefficients, symbolic T
    assert isinstance(e_list, casadi.SX) and isinstance(e_np, casadi.SX)
    f = casadi.Function("f", [x, T], [e_list, e_np])
    v_list, v_np = f(c, 0.9)
    assert abs(float(v_list) - bz.evaluate(c, 0.2, 0.9)) < 1e-12
    assert abs(float(v_np) - bz.evaluate(c, 0.2, 0.9)) < 1e-12

    # (n+1) x 2 CasADi matrix: GRF (F_x, F_z) as one curve; point values are 2 x 1 columns.
    c2 = rng.normal(size=(n + 1, 2))
    X2 = casadi.SX.sym("X", n + 1, 2)
    outs = [bz.evaluate(X2, 0.3, T), bz.integrate(X2, T, initial=np.array([1.0, 2.0])),
            bz.product(x, X2), bz.definite_integral(X2, T), bz.derivative(X2, T),
            bz.evaluate(X2, [0.0, 0.3, 0.9], T)]
    g = casadi.Function("g", [x, X2, T], outs)(c, c2, 0.9)
    assert close(g[0].full().ravel(), bz.evaluate(c2, 0.3, 0.9), 1e-12)
    assert g[0].shape == (2, 1)
    assert close(g[1].full(), bz.integrate(c2, 0.9, [1.0, 2.0]), 1e-12)
    assert close(g[2].full(), bz.product(c, c2), 1e-12)
    assert close(g[3].full().ravel(), bz.definite_integral(c2, 0.9), 1e-12)
    assert close(g[4].full(), bz.derivative(c2, 0.9), 1e-12)
    assert close(g[5].full(), bz.evaluate(c2, [0.0, 0.3, 0.9], 0.9), 1e-12)

    # DM coefficients stay CasADi (numeric).
    dm = bz.integrate(casadi.DM(c), 0.9)
    assert isinstance(dm, casadi.DM) and close(dm.full().ravel(), bz.integrate(c, 0.9), 1e-15)


def test_casadi_duration_gradient_is_exact(rng):
    """d/dT of the closed-form integral: the NLP differentiates through the phase duration."""
    c = rng.normal(size=6)
    T = casadi.SX.sym("T")
    x = casadi.SX.sym("x")                   # normalized time, t = x T
    z = bz.evaluate(bz.integrate(c, T), x * T, T)
    dzdT = casadi.Function("d", [x, T], [casadi.jacobian(z, T)])
    # z(x T; T) = T ∫_0^x curve(u) du  =>  dz/dT = z / T.
    for xv, Tv in ((0.0, 0.3), (0.4, 0.3), (1.0, 1.7)):
        ref = bz.evaluate(bz.integrate(c, Tv), xv * Tv, Tv) / Tv
        assert abs(float(dzdT(xv, Tv)) - ref) < 1e-12
    # Gradients at s = 0 and s = 1 are finite (no 0**0 / 0*inf in the graph).
    t = casadi.SX.sym("t")
    g = casadi.Function("g", [t, T], [casadi.gradient(bz.evaluate(c, t, T), t)])
    for tv in (0.0, 0.5):
        assert np.isfinite(float(g(tv, 0.5)))
        assert abs(float(g(tv, 0.5)) - bz.evaluate(bz.derivative(c, 0.5), tv, 0.5)) < 1e-12


# --------------------------------------------------------------------------------------------
# property-based
# --------------------------------------------------------------------------------------------
coeff_lists = st.integers(min_value=0, max_value=10).flatmap(
    lambda n: st.lists(st.floats(-100, 100, allow_nan=False), min_size=n + 1, max_size=n + 1))
durations = st.floats(0.05, 2.0)


@settings(max_examples=60, deadline=None)
@given(c=coeff_lists, T=durations, a0=st.floats(-10, 10))
def test_property_integrate_derivative_round_trip(c, T, a0):
    c = np.array(c)
    scale_ = 1.0 + np.max(np.abs(c))
    # d/dt ∫ c = c exactly (up to rounding) ...
    assert np.max(np.abs(bz.derivative(bz.integrate(c, T, a0), T) - c)) < 1e-11 * scale_
    # ... and ∫ d/dt c with initial c(0) is c again (degree n for n >= 1; elevated for n = 0).
    back = bz.integrate(bz.derivative(c, T), T, initial=c[0])
    ref = c if len(c) > 1 else bz.elevate(c, 1)
    assert np.max(np.abs(back - ref)) < 1e-11 * scale_


@settings(max_examples=60, deadline=None)
@given(a=coeff_lists, b=coeff_lists)
def test_property_product_commutes(a, b):
    pa, pb = bz.product(a, b), bz.product(b, a)
    scale_ = 1.0 + max(map(abs, a)) * max(map(abs, b))
    assert pa.shape == (len(a) + len(b) - 1,)
    assert np.max(np.abs(pa - pb)) <= 1e-13 * scale_


@settings(max_examples=60, deadline=None)
@given(c=coeff_lists, r=st.integers(0, 5), T=durations, x=st.floats(0.0, 1.0))
def test_property_elevation_invariance(c, r, T, x):
    e = bz.elevate(c, r)
    scale_ = 1.0 + max(map(abs, c))
    assert len(e) == len(c) + r
    assert abs(bz.evaluate(e, x * T, T) - bz.evaluate(c, x * T, T)) < 1e-12 * scale_


# --------------------------------------------------------------------------------------------
# BezierCurve (controller-loop evaluator)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [0, 1, 3, 8, 12])
def test_bezier_curve_equals_evaluate(rng, n):
    c = rng.normal(size=n + 1) * 20
    T = 0.37
    curve = bz.BezierCurve(c, T)
    dc = bz.derivative(c, T)
    for tk in np.linspace(0.0, T, 41):
        v = curve(float(tk))
        assert type(v) is float
        assert abs(v - bz.evaluate(c, tk, T)) < 1e-12 * (1 + np.abs(c).max())
        d = curve.derivative_at(float(tk))
        assert type(d) is float
        assert abs(d - bz.evaluate(dc, tk, T)) < 1e-12 * (1 + np.abs(dc).max())
        vd = curve.value_and_derivative(float(tk))
        assert vd == pytest.approx((v, d), abs=1e-14 * (1 + abs(d)))
    assert curve.degree == n and curve.duration == T and curve.coeffs == tuple(c)
    assert close(curve.derivative().coeffs, dc if n else [0.0], 1e-15)


@pytest.mark.parametrize("n", list(range(13)))
def test_bezier_curve_accurate_vs_exact_de_casteljau(rng, n):
    """1e-12 relative to max|c| up to degree 12, including alternating control points
    (worst case for cancellation: a monomial/power-basis evaluator loses ~1e-11 here)."""
    cases = [rng.normal(size=n + 1), [(-1.0) ** i * 1e3 for i in range(n + 1)],
             rng.uniform(1e4, 1e4 + 1, size=n + 1)]
    for c in cases:
        curve = bz.BezierCurve(list(c), 1.0)
        ref_scale = max(abs(float(x)) for x in c)
        for s in list(np.linspace(0, 1, 23)) + [0.5, 0.5 - 1e-12, 0.5 + 1e-12, 1e-9, 1 - 1e-9]:
            assert abs(curve(float(s)) - exact_value(c, s)) <= 1e-12 * ref_scale


def test_bezier_curve_clamps_outside_phase():
    c = [1.0, -2.0, 3.0, 5.0]
    T = 0.5
    curve = bz.BezierCurve(c, T)
    assert curve(-0.1) == curve(0.0) == 1.0
    assert curve(0.7) == curve(T) == 5.0
    assert curve(float("inf")) == 5.0 and curve(float("-inf")) == 1.0
    d_end = bz.evaluate(bz.derivative(c, T), T, T)
    assert curve.derivative_at(10.0) == pytest.approx(d_end)
    assert curve.value_and_derivative(-3.0) == pytest.approx(
        (1.0, bz.evaluate(bz.derivative(c, T), 0.0, T)))


def test_bezier_curve_rejects_bad_input():
    with pytest.raises(ValueError, match="coeffs must be finite"):
        bz.BezierCurve([1.0, float("nan")], 1.0)
    with pytest.raises(ValueError, match="coeffs must be finite"):
        bz.BezierCurve([1.0, float("inf")], 1.0)
    with pytest.raises(ValueError, match="at least one control point"):
        bz.BezierCurve([], 1.0)
    with pytest.raises(ValueError, match="1-D"):
        bz.BezierCurve(np.zeros((3, 2)), 1.0)
    with pytest.raises(ValueError, match=r"duration must be > 0, got -1.0"):
        bz.BezierCurve([1.0], -1.0)
    with pytest.raises(TypeError, match="CasADi"):
        bz.BezierCurve(casadi.SX.sym("c", 3), 1.0)
    with pytest.raises(ValueError, match="NaN"):
        bz.BezierCurve([1.0, 2.0], 1.0)(float("nan"))
    with pytest.raises(ValueError, match="NaN"):
        bz.BezierCurve([1.0, 2.0], 1.0).value_and_derivative(float("nan"))


# --------------------------------------------------------------------------------------------
# argument checks
# --------------------------------------------------------------------------------------------
def test_argument_checks_name_the_argument():
    c = [1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match=r"^duration must be > 0, got -1.0$"):
        bz.evaluate(c, 0.0, -1.0)
    with pytest.raises(ValueError, match="duration must be > 0, got 0.0"):
        bz.integrate(c, 0.0)
    with pytest.raises(ValueError, match="duration must be finite"):
        bz.derivative(c, float("nan"))
    with pytest.raises(ValueError, match="duration must be > 0"):
        bz.integration_matrix(2, -0.5)
    with pytest.raises(ValueError, match="coeffs must have at least one control point"):
        bz.evaluate([], 0.0, 1.0)
    with pytest.raises(ValueError, match="coeffs must have at least one control point"):
        bz.derivative(np.zeros(0), 1.0)
    with pytest.raises(ValueError, match="coeffs must have shape"):
        bz.elevate(np.zeros((2, 2, 2)))
    with pytest.raises(TypeError, match="coeffs must be numeric"):
        bz.evaluate(["a", "b"], 0.0, 1.0)
    with pytest.raises(ValueError, match=r"t must lie in \[0, duration"):
        bz.evaluate(c, 1.5, 1.0)
    with pytest.raises(ValueError, match="t must be finite"):
        bz.evaluate(c, float("nan"), 1.0)
    assert bz.evaluate(c, 1.0 + 1e-12, 1.0) == pytest.approx(3.0)       # float noise is fine
    assert bz.evaluate(c, 2.0, 1.0, extrapolate=True) == pytest.approx(bern_sum(c, 2.0))
    with pytest.raises(ValueError, match=r"s must be in \[0, 1\]"):
        bz.subdivide(c, 1.5)
    with pytest.raises(ValueError, match="r must be >= 0"):
        bz.elevate(c, -1)
    with pytest.raises(TypeError, match="n must be an int"):
        bz.bernstein_basis(2.5, 0.1)
    with pytest.raises(ValueError, match="i must be <= n"):
        bz.bernstein(2, 3, 0.1)
    with pytest.raises(ValueError, match="initial must be a scalar or have shape"):
        bz.integrate(c, 1.0, initial=[1.0, 2.0])
    with pytest.raises(ValueError, match="duration must be a scalar"):
        bz.evaluate(c, 0.0, casadi.SX.sym("T", 2))
