"""The planar five-link legged robot: kinematics, centroidal momentum, dynamics, impact map.

:class:`PlanarModel` builds the model once from ``config/robot.yaml`` as CasADi expressions,
usable symbolically in an NLP (``model.foot_position(q, "front")``) and numerically (the same
names with an ``_np`` suffix, numpy in and out); the float-only kinematics of the controller loop
is :mod:`bezier_leap.kinematics`. Generalized coordinates with the CoM as floating base,
``q = (x_com, z_com, q_tor, q_F1, q_F2, q_H1, q_H2)``; the conventions (angles, cross product,
impact map, torso base) are in ``docs/model.md``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Iterable, Mapping, Sequence, Union

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .robot_params import (  # re-exported
    LinkParams,
    MujocoParams,
    RobotConfigError,
    RobotParams,
    config_dir,
    default_robot_config_path,
    load_robot_params,
)

__all__ = [
    "FEET",
    "Q_NAMES",
    "NQ",
    "LEG_JOINTS",
    "POINT_NAMES",
    "PlanarModel",
    "default_model",
    "normalize_foot",
    "normalize_feet",
    "planar_cross",
    "LinkParams",
    "MujocoParams",
    "RobotConfigError",
    "RobotParams",
    "config_dir",
    "default_robot_config_path",
    "load_robot_params",
]

#: an argument or result of the symbolic API: CasADi SX or MX (DM for numbers)
Symbolic = Union[ca.SX, ca.MX, ca.DM]

NQ = 7
Q_NAMES = ("x_com", "z_com", "q_tor", "q_F1", "q_F2", "q_H1", "q_H2")
FEET = ("front", "hind")
_FOOT_ALIASES = {"front": "front", "hind": "hind", "F": "front", "H": "hind"}
# q indices of (hip, knee) per leg
LEG_JOINTS = {"front": (3, 4), "hind": (5, 6)}
POINT_NAMES = (
    "com", "torso_center", "front_hip", "hind_hip", "front_knee", "hind_knee",
    "front_foot", "hind_foot", "front_thigh_com", "front_shank_com",
    "hind_thigh_com", "hind_shank_com",
)


def normalize_foot(foot: str) -> str:
    """``'front'``/``'F'`` → ``'front'``, ``'hind'``/``'H'`` → ``'hind'``; else ValueError."""
    try:
        return _FOOT_ALIASES[foot]
    except (KeyError, TypeError):
        raise ValueError(f"unknown foot {foot!r}; expected one of {FEET}") from None


def normalize_feet(feet: str | Iterable[str]) -> tuple[str, ...]:
    """A foot name or a collection of them → canonical tuple in FEET order, no duplicates."""
    if isinstance(feet, str):
        feet = (feet,)
    names = {normalize_foot(f) for f in feet}
    return tuple(f for f in FEET if f in names)


def planar_cross(a: Any, b: Any) -> Any:
    """Planar cross product ``a × b = a_x b_z − a_z b_x`` (CCW positive)."""
    return a[0] * b[1] - a[1] * b[0]


def _e(theta):
    return ca.vertcat(ca.cos(theta), ca.sin(theta))


def _np_vec(dm) -> np.ndarray:
    return np.asarray(dm.full(), dtype=float).reshape(-1)


def _np_mat(dm) -> np.ndarray:
    return np.asarray(dm.full(), dtype=float)


class PlanarModel:
    """The planar five-link model (conventions and API shape: ``docs/model.md``).

    Attributes: ``params`` (:class:`RobotParams`), ``mass`` (total), ``gravity``,
    ``functions`` (name → ``casadi.Function``), ``S`` (4×7 numpy selection matrix).
    """

    nq = NQ
    q_names = Q_NAMES
    feet = FEET

    def __init__(self, params: RobotParams | None = None):
        self.params = params if params is not None else load_robot_params()
        p = self.params
        self.mass = p.total_mass
        self.gravity = p.gravity
        self.S = np.hstack([np.zeros((4, 3)), np.eye(4)])
        self.functions: dict[str, ca.Function] = {}
        self._build()

    # ------------------------------------------------------------------ symbolic construction
    def _build(self) -> None:
        p = self.params
        m = self.mass
        l0, l1, l2 = p.l0, p.thigh.length, p.shank.length
        F = self.functions

        q = ca.SX.sym("q", NQ)
        dq = ca.SX.sym("dq", NQ)
        qb = ca.SX.sym("q_b", 5)

        # --- geometry relative to the torso centre, as a function of the body angles q_b
        def rel_points(b):
            th_t = b[0]
            out = {"torso_center": ca.SX.zeros(2)}
            out["front_hip"] = 0.5 * l0 * _e(th_t)
            out["hind_hip"] = -0.5 * l0 * _e(th_t)
            for leg, (i1, i2) in (("front", (1, 2)), ("hind", (3, 4))):
                a1 = th_t + b[i1]
                a2 = a1 + b[i2]
                hip = out[f"{leg}_hip"]
                knee = hip + l1 * _e(a1)
                out[f"{leg}_knee"] = knee
                out[f"{leg}_foot"] = knee + l2 * _e(a2)
                out[f"{leg}_thigh_com"] = hip + 0.5 * l1 * _e(a1)
                out[f"{leg}_shank_com"] = knee + 0.5 * l2 * _e(a2)
            # (name, mass, inertia, CoM point key, absolute angle)
            bodies = [("torso", p.torso.mass, p.torso.inertia, "torso_center", th_t)]
            for leg, (i1, i2) in (("front", (1, 2)), ("hind", (3, 4))):
                bodies.append((f"{leg}_thigh", p.thigh.mass, p.thigh.inertia,
                               f"{leg}_thigh_com", th_t + b[i1]))
                bodies.append((f"{leg}_shank", p.shank.mass, p.shank.inertia,
                               f"{leg}_shank_com", th_t + b[i1] + b[i2]))
            return out, bodies

        rel_b, bodies_b = rel_points(qb)
        c_b = sum((mass * rel_b[key] for _, mass, _, key, _ in bodies_b), ca.SX.zeros(2)) / m
        C_b = ca.jacobian(c_b, qb)
        F["com_offset"] = ca.Function("com_offset", [qb], [c_b], ["q_b"], ["c"])
        F["com_offset_jacobian"] = ca.Function("com_offset_jacobian", [qb], [C_b], ["q_b"], ["C"])

        # --- world positions as functions of q (CoM base)
        rel, bodies = rel_points(q[2:7])
        r = q[0:2]
        c = F["com_offset"](q[2:7])
        t = r - c
        pts = {k: t + v for k, v in rel.items()}
        com_links = sum((mass * pts[key] for _, mass, _, key, _ in bodies), ca.SX.zeros(2)) / m
        pts["com"] = com_links  # equals r identically; kept as an independent check
        F["link_points"] = ca.Function(
            "link_points", [q], [pts[k] for k in POINT_NAMES], ["q"], list(POINT_NAMES))
        for leg in FEET:
            for part in ("foot", "knee", "hip"):
                key = f"{leg}_{part}"
                F[key] = ca.Function(key, [q], [pts[key]], ["q"], ["p"])
        F["torso_center"] = ca.Function("torso_center", [q], [pts["torso_center"]], ["q"], ["p"])

        # --- Jacobians, mass matrix, centroidal momentum matrix
        D = ca.SX.zeros(NQ, NQ)
        A_k = ca.SX.zeros(1, NQ)
        A_l = ca.SX.zeros(2, NQ)
        V = 0
        h_vel = ca.SX.zeros(NQ)
        for _, mass, inertia, key, theta in bodies:
            Jp = ca.jacobian(pts[key], q)
            Jw = ca.jacobian(theta, q)  # constant: link angles are linear in q
            D += mass * ca.mtimes(Jp.T, Jp) + inertia * ca.mtimes(Jw.T, Jw)
            # d'Alembert: Σ m Jᵀ (J q̈ + J̇ q̇) + I Jωᵀ Jω q̈ + ∂V/∂q = Q  ⇒  velocity part of h
            h_vel += mass * ca.mtimes(Jp.T, ca.jtimes(ca.mtimes(Jp, dq), q, dq))
            d = pts[key] - r
            A_k += mass * (d[0] * Jp[1, :] - d[1] * Jp[0, :]) + inertia * Jw
            A_l += mass * Jp
            V += mass * p.gravity * pts[key][1]
        A_G = ca.vertcat(A_k, A_l)
        F["mass_matrix"] = ca.Function("mass_matrix", [q], [D], ["q"], ["D"])
        F["centroidal_matrix"] = ca.Function("centroidal_matrix", [q], [A_G], ["q"], ["A_G"])
        F["centroidal_momentum"] = ca.Function(
            "centroidal_momentum", [q, dq], [ca.mtimes(A_G, dq)], ["q", "dq"], ["h_G"])

        # --- bias forces h = Σ m_i J_iᵀ J̇_i q̇ + ∂V/∂q  (= Ḋ q̇ − ∂T/∂q + ∂V/∂q, Euler–Lagrange;
        #     the equivalence is checked in the tests)
        Tkin = 0.5 * ca.dot(dq, ca.mtimes(D, dq))
        G = ca.gradient(V, q)
        h = h_vel + G
        F["bias_forces"] = ca.Function("bias_forces", [q, dq], [h], ["q", "dq"], ["h"])
        F["gravity_forces"] = ca.Function("gravity_forces", [q], [G], ["q"], ["g"])
        F["kinetic_energy"] = ca.Function("kinetic_energy", [q, dq], [Tkin], ["q", "dq"], ["T"])
        F["potential_energy"] = ca.Function("potential_energy", [q], [V], ["q"], ["V"])

        F["joint_torques"] = self._joint_torques_function(rel_b, bodies_b, qb, C_b)

        # --- foot Jacobians and J̇ q̇
        Jf, Jdf = {}, {}
        for leg in FEET:
            J = ca.jacobian(pts[f"{leg}_foot"], q)
            Jd = ca.jtimes(ca.mtimes(J, dq), q, dq)
            Jf[leg], Jdf[leg] = J, Jd
            F[f"{leg}_foot_jacobian"] = ca.Function(f"{leg}_foot_jacobian", [q], [J], ["q"], ["J"])
            F[f"{leg}_foot_bias_acceleration"] = ca.Function(
                f"{leg}_foot_bias_acceleration", [q, dq], [Jd], ["q", "dq"], ["Jdot_dq"])
        F["dynamics_terms"] = ca.Function(
            "dynamics_terms", [q, dq],
            [D, h, Jf["front"], Jf["hind"], Jdf["front"], Jdf["hind"]],
            ["q", "dq"], ["D", "h", "J_front", "J_hind", "Jdot_dq_front", "Jdot_dq_hind"])
        F["impact_terms"] = ca.Function(
            "impact_terms", [q], [D, Jf["front"], Jf["hind"]], ["q"], ["D", "J_front", "J_hind"])

        # --- CoM base <-> torso base
        q_t = ca.vertcat(t, q[2:7])
        T = ca.jacobian(q_t, q)
        dq_t = ca.mtimes(T, dq)
        Td_dq = ca.jtimes(dq_t, q, dq)
        ddq = ca.SX.sym("ddq", NQ)
        F["com_to_torso"] = ca.Function("com_to_torso", [q, dq], [q_t, dq_t], ["q", "dq"], ["q_t", "dq_t"])
        F["com_to_torso_jacobian"] = ca.Function("com_to_torso_jacobian", [q], [T], ["q"], ["T"])
        F["com_to_torso_acceleration"] = ca.Function(
            "com_to_torso_acceleration", [q, dq, ddq], [ca.mtimes(T, ddq) + Td_dq],
            ["q", "dq", "ddq"], ["ddq_t"])
        qt_s = ca.SX.sym("q_t", NQ)
        dqt_s = ca.SX.sym("dq_t", NQ)
        cb_t = F["com_offset"](qt_s[2:7])
        Cb_t = F["com_offset_jacobian"](qt_s[2:7])
        F["torso_to_com"] = ca.Function(
            "torso_to_com", [qt_s, dqt_s],
            [ca.vertcat(qt_s[0:2] + cb_t, qt_s[2:7]),
             ca.vertcat(dqt_s[0:2] + ca.mtimes(Cb_t, dqt_s[2:7]), dqt_s[2:7])],
            ["q_t", "dq_t"], ["q", "dq"])

        self._q_sym, self._dq_sym = q, dq
        self._impact_cache: dict[tuple[str, ...], ca.Function] = {}
        self._fd_cache: dict[tuple[str, ...], ca.Function] = {}

    def _joint_torques_function(self, rel: dict, bodies: list, qb: ca.SX, C_b: ca.SX) -> ca.Function:
        """Joint rows of ``D q̈ + h − Σ J_fᵀ F_f`` by Newton–Euler on the distal chains.

        Row ``j`` of the Lagrangian form is the virtual work of the inertial, gravity and contact
        forces for a displacement of joint ``j`` at a fixed CoM: the bodies distal of the joint
        turn about it, and every body moves by ``−∂c/∂q_j`` (the torso centre follows the CoM
        offset). So ``τ_j = Σ_distal [I φ̈ + (p − p_j) × m (a + g ẑ)] − Σ_distal feet (p_f − p_j) × F
        − C_jᵀ (m r̈ + m g ẑ − Σ F)``, equal to the Lagrangian form for any ``q̈`` (not only for one
        that satisfies the CoM dynamics), with a graph a fraction of the size of ``D(q) q̈ + h``.
        """
        p = self.params
        m, g = self.mass, p.gravity
        q, dq, ddq = ca.SX.sym("q", NQ), ca.SX.sym("dq", NQ), ca.SX.sym("ddq", NQ)
        f_front, f_hind = ca.SX.sym("f_front", 2), ca.SX.sym("f_hind", 2)
        dqb, ddqb = ca.SX.sym("dq_b", 5), ca.SX.sym("ddq_b", 5)

        def accel(point):  # second time derivative of a body-frame point [2×1]
            vel = ca.jtimes(point, qb, dqb)
            return ca.jtimes(vel, qb, dqb) + ca.jtimes(point, qb, ddqb)

        c_ddot = sum((mass * accel(rel[key]) for _, mass, _, key, _ in bodies), ca.SX.zeros(2)) / m
        r_ddot = ddq[0:2]
        gz = ca.vertcat(0.0, g)
        body = {name: (mass, inertia, rel[key], r_ddot - c_ddot + accel(rel[key]), ca.jtimes(theta, qb, ddqb))
                for name, mass, inertia, key, theta in bodies}
        newton = m * (r_ddot + gz) - f_front - f_hind  # zero when the CoM dynamics hold exactly
        rows = []
        for leg, force in (("front", f_front), ("hind", f_hind)):
            for joint, distal, col in (("hip", ("thigh", "shank"), LEG_JOINTS[leg][0] - 2),
                                       ("knee", ("shank",), LEG_JOINTS[leg][1] - 2)):
                pj = rel[f"{leg}_{joint}"]
                tau = -planar_cross(rel[f"{leg}_foot"] - pj, force) - ca.dot(C_b[:, col], newton)
                for part in distal:
                    mass, inertia, pos, acc, alpha = body[f"{leg}_{part}"]
                    tau += inertia * alpha + planar_cross(pos - pj, mass * (acc + gz))
                rows.append(tau)
        tau = ca.vertcat(*rows)
        tau = ca.substitute(tau, ca.vertcat(qb, dqb, ddqb), ca.vertcat(q[2:7], dq[2:7], ddq[2:7]))
        return ca.Function("joint_torques", [q, dq, ddq, f_front, f_hind], [tau],
                           ["q", "dq", "ddq", "f_front", "f_hind"], ["tau"])

    # ------------------------------------------------------------------ helpers
    def _f(self, name: str) -> ca.Function:
        return self.functions[name]

    @staticmethod
    def _arr(x, n: int | None = None, name: str = "array") -> np.ndarray:
        a = np.asarray(x, dtype=float).reshape(-1)
        if n is not None and a.shape[0] != n:
            raise ValueError(f"{name}: expected {n} values, got shape {np.shape(x)}")
        return a

    def _impact_function(self, feet: tuple[str, ...]) -> ca.Function:
        fn = self._impact_cache.get(feet)
        if fn is None:
            q, dq = self._q_sym, self._dq_sym
            D = self._f("mass_matrix")(q)
            J = ca.vertcat(*[self._f(f"{f}_foot_jacobian")(q) for f in feet])
            nc = J.shape[0]
            K = ca.blockcat([[D, -J.T], [J, ca.SX.zeros(nc, nc)]])
            rhs = ca.vertcat(ca.mtimes(D, dq), ca.SX.zeros(nc))
            sol = ca.solve(K, rhs)
            name = "impact_map_" + "_".join(feet)
            fn = ca.Function(name, [q, dq], [sol[:NQ], sol[NQ:]], ["q", "dq_minus"], ["dq_plus", "impulse"])
            self._impact_cache[feet] = fn
            self.functions[name] = fn
        return fn

    def _fd_function(self, feet: tuple[str, ...]) -> ca.Function:
        fn = self._fd_cache.get(feet)
        if fn is None:
            q, dq = self._q_sym, self._dq_sym
            tau = ca.SX.sym("tau", 4)
            D = self._f("mass_matrix")(q)
            h = self._f("bias_forces")(q, dq)
            rhs_top = ca.mtimes(ca.DM(self.S.T), tau) - h
            if feet:
                J = ca.vertcat(*[self._f(f"{f}_foot_jacobian")(q) for f in feet])
                Jd = ca.vertcat(*[self._f(f"{f}_foot_bias_acceleration")(q, dq) for f in feet])
                nc = J.shape[0]
                K = ca.blockcat([[D, -J.T], [J, ca.SX.zeros(nc, nc)]])
                sol = ca.solve(K, ca.vertcat(rhs_top, -Jd))
                outs = [sol[:NQ], sol[NQ:]]
            else:
                outs = [ca.solve(D, rhs_top), ca.SX.zeros(0, 1)]
            name = "forward_dynamics" + "".join("_" + f for f in feet)
            fn = ca.Function(name, [q, dq, tau], outs, ["q", "dq", "tau"], ["ddq", "forces"])
            self._fd_cache[feet] = fn
            self.functions[name] = fn
        return fn

    # ------------------------------------------------------------------ symbolic API
    def foot_position(self, q: Symbolic, foot: str) -> Symbolic:
        """Foot point (x, z) [2×1]."""
        return self._f(f"{normalize_foot(foot)}_foot")(q)

    def knee_position(self, q: Symbolic, foot: str) -> Symbolic:
        """Knee (x, z) of the leg ``foot`` [2×1]."""
        return self._f(f"{normalize_foot(foot)}_knee")(q)

    def hip_position(self, q: Symbolic, foot: str) -> Symbolic:
        """Hip (x, z) of the leg ``foot`` [2×1]."""
        return self._f(f"{normalize_foot(foot)}_hip")(q)

    def torso_center(self, q: Symbolic) -> Symbolic:
        """Torso centre (x, z) = CoM − c(q_b) [2×1]."""
        return self._f("torso_center")(q)

    def link_points(self, q: Symbolic) -> dict[str, Symbolic]:
        """Dict of named points (see ``POINT_NAMES``): hips, knees, feet, link CoMs, torso centre,
        and ``com`` (recomputed from the link CoMs; equals ``q[0:2]``)."""
        return dict(zip(POINT_NAMES, self._f("link_points")(q)))

    def com_offset(self, q_b: Symbolic) -> Symbolic:
        """CoM relative to the torso centre as a function of the 5 body angles [2×1]."""
        return self._f("com_offset")(q_b)

    def com_offset_jacobian(self, q_b: Symbolic) -> Symbolic:
        """``C = ∂c/∂q_b`` [2×5]."""
        return self._f("com_offset_jacobian")(q_b)

    def foot_jacobian(self, q: Symbolic, foot: str) -> Symbolic:
        """``∂ foot_position / ∂q`` [2×7]."""
        return self._f(f"{normalize_foot(foot)}_foot_jacobian")(q)

    def foot_bias_acceleration(self, q: Symbolic, dq: Symbolic, foot: str) -> Symbolic:
        """``J̇ q̇`` of the foot point [2×1] (foot acceleration = ``J q̈ + J̇ q̇``)."""
        return self._f(f"{normalize_foot(foot)}_foot_bias_acceleration")(q, dq)

    def centroidal_matrix(self, q: Symbolic) -> Symbolic:
        """Centroidal momentum matrix ``A_G`` [3×7], rows (k, l_x, l_z)."""
        return self._f("centroidal_matrix")(q)

    def centroidal_momentum(self, q: Symbolic, dq: Symbolic) -> Symbolic:
        """``(k, l_x, l_z) = A_G(q) dq`` [3×1]."""
        return self._f("centroidal_momentum")(q, dq)

    def mass_matrix(self, q: Symbolic) -> Symbolic:
        """Mass matrix ``D(q)`` [7×7] (block diagonal: ``m I_2`` and the body block)."""
        return self._f("mass_matrix")(q)

    def bias_forces(self, q: Symbolic, dq: Symbolic) -> Symbolic:
        """``h(q, dq)`` [7×1]: Coriolis/centrifugal + gravity, ``D q̈ + h = Sᵀτ + Σ JᵀF``."""
        return self._f("bias_forces")(q, dq)

    def joint_torques(self, q: Symbolic, dq: Symbolic, ddq: Symbolic,
                      f_front: Symbolic, f_hind: Symbolic) -> Symbolic:
        """Joint torques ``[D q̈ + h − Σ J_fᵀ F_f]_joints`` [4×1, N m] (front hip, front knee, hind
        hip, hind knee) for a state, an acceleration and the feet's ground forces (2×1 each, N;
        zeros for a foot in the air), in Newton–Euler form."""
        return self._f("joint_torques")(q, dq, ddq, f_front, f_hind)

    def gravity_forces(self, q: Symbolic) -> Symbolic:
        """Gravity part of ``h`` [7×1] (= (0, m g, 0, …) in CoM coordinates)."""
        return self._f("gravity_forces")(q)

    def kinetic_energy(self, q: Symbolic, dq: Symbolic) -> Symbolic:
        """Kinetic energy ``½ q̇ᵀ D(q) q̇`` [J]."""
        return self._f("kinetic_energy")(q, dq)

    def potential_energy(self, q: Symbolic) -> Symbolic:
        """Gravitational potential energy ``Σ m_i g z_i`` [J]."""
        return self._f("potential_energy")(q)

    def impact_map(self, q: Symbolic, dq_minus: Symbolic, feet: str | Iterable[str]) -> tuple[Symbolic, Symbolic]:
        """Inelastic impact of ``feet`` (paper eq. 19–20 with RHS ``D dq⁻``).

        Returns ``(dq_plus [7×1], impulse [2k×1])``; the impulse is stacked (Λ_x, Λ_z) per foot
        in FEET order (front before hind) for the listed feet.
        """
        return self._impact_function(normalize_feet(feet))(q, dq_minus)

    def forward_dynamics(self, q: Symbolic, dq: Symbolic, tau: Symbolic,
                         contact_feet: str | Iterable[str] = ()) -> tuple[Symbolic, Symbolic]:
        """Symbolic constrained forward dynamics: ``(ddq [7×1], forces [2k×1])`` with the
        contact feet held by ``J q̈ + J̇ q̇ = 0`` (forces in FEET order)."""
        return self._fd_function(normalize_feet(contact_feet))(q, dq, tau)

    def com_to_torso(self, q: Symbolic, dq: Symbolic) -> tuple[Symbolic, Symbolic]:
        """Symbolic CoM-base → torso-base state ``(q_t, dq_t)``."""
        return self._f("com_to_torso")(q, dq)

    def torso_to_com(self, q_t: Symbolic, dq_t: Symbolic) -> tuple[Symbolic, Symbolic]:
        """Symbolic torso-base → CoM-base state ``(q, dq)``."""
        return self._f("torso_to_com")(q_t, dq_t)

    # ------------------------------------------------------------------ numeric API (_np)
    def foot_position_np(self, q: ArrayLike, foot: str) -> np.ndarray:
        return _np_vec(self.foot_position(self._arr(q, NQ, "q"), foot))

    def knee_position_np(self, q: ArrayLike, foot: str) -> np.ndarray:
        return _np_vec(self.knee_position(self._arr(q, NQ, "q"), foot))

    def hip_position_np(self, q: ArrayLike, foot: str) -> np.ndarray:
        return _np_vec(self.hip_position(self._arr(q, NQ, "q"), foot))

    def torso_center_np(self, q: ArrayLike) -> np.ndarray:
        return _np_vec(self.torso_center(self._arr(q, NQ, "q")))

    def link_points_np(self, q: ArrayLike) -> dict[str, np.ndarray]:
        return {k: _np_vec(v) for k, v in self.link_points(self._arr(q, NQ, "q")).items()}

    def com_offset_np(self, q_b: ArrayLike) -> np.ndarray:
        return _np_vec(self.com_offset(self._arr(q_b, 5, "q_b")))

    def com_offset_jacobian_np(self, q_b: ArrayLike) -> np.ndarray:
        return _np_mat(self.com_offset_jacobian(self._arr(q_b, 5, "q_b")))

    def foot_jacobian_np(self, q: ArrayLike, foot: str) -> np.ndarray:
        return _np_mat(self.foot_jacobian(self._arr(q, NQ, "q"), foot))

    def foot_bias_acceleration_np(self, q: ArrayLike, dq: ArrayLike, foot: str) -> np.ndarray:
        return _np_vec(self.foot_bias_acceleration(self._arr(q, NQ, "q"), self._arr(dq, NQ, "dq"), foot))

    def foot_velocity_np(self, q: ArrayLike, dq: ArrayLike, foot: str) -> np.ndarray:
        return self.foot_jacobian_np(q, foot) @ self._arr(dq, NQ, "dq")

    def centroidal_matrix_np(self, q: ArrayLike) -> np.ndarray:
        return _np_mat(self.centroidal_matrix(self._arr(q, NQ, "q")))

    def centroidal_momentum_np(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        return _np_vec(self.centroidal_momentum(self._arr(q, NQ, "q"), self._arr(dq, NQ, "dq")))

    def mass_matrix_np(self, q: ArrayLike) -> np.ndarray:
        return _np_mat(self.mass_matrix(self._arr(q, NQ, "q")))

    def bias_forces_np(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        return _np_vec(self.bias_forces(self._arr(q, NQ, "q"), self._arr(dq, NQ, "dq")))

    def gravity_forces_np(self, q: ArrayLike) -> np.ndarray:
        return _np_vec(self.gravity_forces(self._arr(q, NQ, "q")))

    def kinetic_energy_np(self, q: ArrayLike, dq: ArrayLike) -> float:
        return float(self.kinetic_energy(self._arr(q, NQ, "q"), self._arr(dq, NQ, "dq")))

    def impact_map_np(self, q: ArrayLike, dq_minus: ArrayLike, feet: str | Iterable[str]
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Numeric impact map (dense LU on the KKT system): ``(dq_plus (7,), impulse (2k,))``."""
        feet_t = normalize_feet(feet)
        if not feet_t:
            raise ValueError("impact_map_np: no impacting feet given")
        q = self._arr(q, NQ, "q")
        dqm = self._arr(dq_minus, NQ, "dq_minus")
        D, Jf, Jh = (_np_mat(x) for x in self._f("impact_terms")(q))
        Js = {"front": Jf, "hind": Jh}
        J = np.vstack([Js[f] for f in feet_t])
        nc = J.shape[0]
        K = np.block([[D, -J.T], [J, np.zeros((nc, nc))]])
        sol = np.linalg.solve(K, np.concatenate([D @ dqm, np.zeros(nc)]))
        return sol[:NQ], sol[NQ:]

    def forward_dynamics_np(
        self,
        q: ArrayLike,
        dq: ArrayLike,
        tau: ArrayLike,
        contact_feet: str | Iterable[str] = (),
        foot_forces: Mapping[str, Sequence[float]] | None = None,
        baumgarte: tuple[float, float] = (0.0, 0.0),
        anchors: Mapping[str, Sequence[float]] | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Constrained forward dynamics.

        Solves ``[[D, −Jᵀ], [J, 0]] [q̈; F] = [Sᵀτ − h + Σ J_eᵀ F_e; −J̇q̇ − k_d J q̇ − k_p (p − p*)]``.

        * ``tau`` (4,): joint torques (F1, F2, H1, H2).
        * ``contact_feet``: feet held by the contact constraint (``J q̈ + J̇ q̇ = 0``).
        * ``foot_forces``: optional prescribed external forces ``{foot: (F_x, F_z)}`` on feet
          (e.g. a penalty ground model); they enter as ``J_footᵀ F``.
        * ``baumgarte = (k_p, k_d)``: optional drift stabilization; the position term needs
          ``anchors = {foot: (x, z)}`` (the stance point), else only ``k_d J q̇`` is used.

        Returns ``(ddq (7,), {foot: contact force (2,)})`` for the contact feet (force of the
        ground on the foot, N).
        """
        feet_t = normalize_feet(contact_feet)
        q = self._arr(q, NQ, "q")
        dq = self._arr(dq, NQ, "dq")
        tau = self._arr(tau, 4, "tau")
        D, h, Jf, Jh, Jdf, Jdh = self._f("dynamics_terms")(q, dq)
        D = _np_mat(D)
        Js = {"front": _np_mat(Jf), "hind": _np_mat(Jh)}
        Jds = {"front": _np_vec(Jdf), "hind": _np_vec(Jdh)}
        rhs = self.S.T @ tau - _np_vec(h)
        if foot_forces:
            for f, Fe in foot_forces.items():
                rhs = rhs + Js[normalize_foot(f)].T @ self._arr(Fe, 2, f"foot_forces[{f!r}]")
        if not feet_t:
            return np.linalg.solve(D, rhs), {}
        kp, kd = float(baumgarte[0]), float(baumgarte[1])
        J = np.vstack([Js[f] for f in feet_t])
        gamma = []
        for f in feet_t:
            g = -Jds[f]
            if kd:
                g = g - kd * (Js[f] @ dq)
            if kp and anchors and f in anchors:
                g = g - kp * (self.foot_position_np(q, f) - self._arr(anchors[f], 2, f"anchors[{f!r}]"))
            gamma.append(g)
        nc = J.shape[0]
        K = np.block([[D, -J.T], [J, np.zeros((nc, nc))]])
        sol = np.linalg.solve(K, np.concatenate([rhs, np.concatenate(gamma)]))
        forces = {f: sol[NQ + 2 * i: NQ + 2 * i + 2] for i, f in enumerate(feet_t)}
        return sol[:NQ], forces

    # ------------------------------------------------------------------ base conversions (numeric)
    def com_to_torso_state(self, q: ArrayLike, dq: ArrayLike | None = None
                           ) -> tuple[np.ndarray, np.ndarray | None]:
        """CoM-base ``(q, dq)`` → torso-base ``(q_t, dq_t)`` (numpy; ``dq_t`` None if ``dq`` is)."""
        q = self._arr(q, NQ, "q")
        dqa = np.zeros(NQ) if dq is None else self._arr(dq, NQ, "dq")
        qt, dqt = self._f("com_to_torso")(q, dqa)
        return _np_vec(qt), (None if dq is None else _np_vec(dqt))

    def torso_to_com_state(self, q_t: ArrayLike, dq_t: ArrayLike | None = None
                           ) -> tuple[np.ndarray, np.ndarray | None]:
        """Torso-base ``(q_t, dq_t)`` → CoM-base ``(q, dq)`` (numpy; ``dq`` None if ``dq_t`` is)."""
        q_t = self._arr(q_t, NQ, "q_t")
        dqa = np.zeros(NQ) if dq_t is None else self._arr(dq_t, NQ, "dq_t")
        qc, dqc = self._f("torso_to_com")(q_t, dqa)
        return _np_vec(qc), (None if dq_t is None else _np_vec(dqc))

    def com_to_torso_jacobian_np(self, q: ArrayLike) -> np.ndarray:
        """``T = ∂q_t/∂q`` [7×7]: ``dq_t = T dq``, ``D = Tᵀ D_t T``, ``J = J_t T``."""
        return _np_mat(self._f("com_to_torso_jacobian")(self._arr(q, NQ, "q")))

    def com_to_torso_acceleration_np(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> np.ndarray:
        """``ddq_t = T ddq + Ṫ dq``."""
        return _np_vec(self._f("com_to_torso_acceleration")(
            self._arr(q, NQ, "q"), self._arr(dq, NQ, "dq"), self._arr(ddq, NQ, "ddq")))

    # ------------------------------------------------------------------ postures
    def posture_state(self, name: str = "crouch", x_com: float = 0.0,
                      feet_on_ground: bool = True) -> np.ndarray:
        """CoM-base ``q`` for a named posture; with ``feet_on_ground`` the CoM height is chosen so
        the lower foot point is at z = 0, else ``z_com = 0``."""
        qb = np.asarray(self.params.posture(name), dtype=float)
        q = np.concatenate([[x_com, 0.0], qb])
        if feet_on_ground:
            z = min(self.foot_position_np(q, f)[1] for f in FEET)
            q[1] = -z
        return q


@lru_cache(maxsize=None)
def default_model() -> PlanarModel:
    """The model built from the default ``robot.yaml`` (built once per process)."""
    return PlanarModel(load_robot_params())
