"""Leg inverse-dynamics feed-forward along the planned motion (build time; table lookup per tick).

``τ = −J_legᵀ F`` is the stance law for massless legs. The exact joint rows of the torso-base
dynamics are ``τ_j = Q_t,j − J_legᵀ F`` with ``Q_t = D_t(q_t) q̈_t + h_t(q_t, q̇_t)`` — the moments
about joint j of the inertial and gravity forces of the links distal to it (the leg's own links).
This module evaluates ``Q_t,j`` along the *planned* trajectory, once, when a plan is accepted:

* the CoM ``r(t)`` and its acceleration from the closed-form GRF integrals (exact);
* the torso angle from the nodes: a cubic Hermite curve through ``(q_tor,i, q̇_tor,i)``;
* swing joints from their Bézier curves (exact derivatives);
* stance joints from analytic two-link inverse kinematics with the stance foot on its contact
  point, the hip placed by the CoM, the torso angle and the CoM offset of the whole body
  (a fixed-point iteration, converged to 1e-12 m);
* velocities and accelerations of the stance joints and the torso by central differences.

``Q`` is computed with the model's CasADi functions in the CoM base (mass matrix, bias forces)
and mapped to the torso base: with ``q_t = (r − c(q_b), q_b)``, generalized forces transform as
``Q_t = T⁻ᵀ Q`` and ``T⁻ᵀ = [[I, 0], [Cᵀ, I]]``, so ``Q_t,b = Q_b + Cᵀ Q_r`` with
``Q_r = m r̈ + (0, m g)``. The result is a table of the four joint torques every ``dt`` (1 ms,
at most 400 points per phase: long phases are slow) per phase; the loop interpolates linearly. Where the plan is self-consistent this is the exact leg
compensation; it reduces to the leg gravity torques for a plan at rest.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from bezier_leap.bezier import BezierCurve
from bezier_leap.kinematics import LEG_INDEX, LEGS, RobotGeometry, com_estimate, foot_positions
from bezier_leap.model import PlanarModel, default_model
from bezier_leap.plan import LEG_JOINTS, Plan

from .schedule import NodeCurve, PhaseTrack, grf_sum_curves


def _two_link_ik(dx: float, dz: float, l1: float, l2: float, knee_sign: float) -> tuple[float, float]:
    """Absolute thigh angle and knee angle placing the foot at (dx, dz) from the hip."""
    L2 = dx * dx + dz * dz
    c = (L2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    c = min(max(c, -1.0), 1.0)
    qk = knee_sign * math.acos(c)
    a1 = math.atan2(dz, dx) - math.atan2(l2 * math.sin(qk), l1 + l2 * math.cos(qk))
    return a1, qk


class _PhaseMotion:
    """The planned configuration q(t) (CoM base) of one phase, as a function of local time."""

    def __init__(self, plan: Plan, k: int, tr: PhaseTrack, model: PlanarModel):
        ph = plan.phases[k]
        self.ph, self.tr, self.model = ph, tr, model
        p = model.params
        self.l0h, self.l1, self.l2 = 0.5 * p.l0, p.thigh.length, p.shank.length
        self.T = ph.duration
        cx, cz = tr.com_coeffs
        self.cx, self.cz = BezierCurve(cx, ph.duration), BezierCurve(cz, ph.duration)
        self.swing = {}
        for leg in tr.swing_legs:
            jh, jk = LEG_JOINTS[leg]
            self.swing[leg] = (BezierCurve(ph.swing[jh], ph.duration), BezierCurve(ph.swing[jk], ph.duration))
        nt = [float(t) - ph.t_start for t in ph.node_t]
        self.nq = ph.node_q
        # node coordinates between the nodes (cubic Hermite through values and velocities)
        self._nodes = [NodeCurve(nt, ph.node_q[:, i], ph.node_dq[:, i]) for i in range(7)] if nt else None
        self._robot = RobotGeometry(p)
        self.knee_sign = {leg: (-1.0 if (len(self.nq) == 0 or self.nq[0][LEG_INDEX[leg][1]] <= 0) else 1.0)
                          for leg in LEGS}

    def _node_interp(self, t: float, i: int) -> float:
        return self._nodes[i].at(t)[0] if self._nodes is not None else 0.0

    def q(self, t: float) -> np.ndarray:
        t = min(max(t, 0.0), self.T)
        q = np.zeros(7)
        q[0], q[1] = self.cx(t), self.cz(t)
        q[2] = self._node_interp(t, 2)
        for leg in LEGS:
            ih, ik = LEG_INDEX[leg]
            if leg in self.swing:
                q[ih], q[ik] = self.swing[leg][0](t), self.swing[leg][1](t)
            else:
                q[ih], q[ik] = self._node_interp(t, ih), self._node_interp(t, ik)
        if self.tr.stance:
            # stance joints by IK: feet on their contact points, CoM from the closed form
            for _ in range(50):
                c = com_estimate((0.0, 0.0, q[2], q[3], q[4], q[5], q[6]), self._robot)
                tx, tz = q[0] - c[0], q[1] - c[1]
                prev = q[3:7].copy()
                for leg in self.tr.stance:
                    ih, ik = LEG_INDEX[leg]
                    sgn = 1.0 if leg == "front" else -1.0
                    hx = tx + sgn * self.l0h * math.cos(q[2])
                    hz = tz + sgn * self.l0h * math.sin(q[2])
                    cxz = self.ph.contacts[leg]
                    a1, qk = _two_link_ik(cxz[0] - hx, cxz[1] - hz, self.l1, self.l2, self.knee_sign[leg])
                    qh = a1 - q[2]
                    # keep the branch of the node angles (angles are not wrapped)
                    ref = self._node_interp(t, ih)
                    qh += 2 * math.pi * round((ref - qh) / (2 * math.pi))
                    q[ih], q[ik] = qh, qk
                if np.max(np.abs(q[3:7] - prev)) < 1e-12:
                    break
        return q


def _grid(T: float, dt: float, max_points: int) -> np.ndarray:
    """Uniform grid on [0, T] with spacing >= dt and at most max_points points."""
    n = max(2, min(int(math.ceil(T / dt)) + 1, max_points))
    return np.linspace(0.0, T, n)


def leg_dynamics_tables(plan: Plan, tracks: Sequence[PhaseTrack], model: PlanarModel | None = None, dt: float = 0.001,
                        fd_h: float = 2e-4, max_points: int = 400) -> list[tuple[list[float], list[tuple[float, float, float, float]]]]:
    """Per phase: (local times, [(τ_F1, τ_F2, τ_H1, τ_H2), ...]) of ``Q_t`` at the joints."""
    model = model if model is not None else default_model()
    m, g = model.mass, model.gravity
    out = []
    for k, tr in enumerate(tracks):
        mot = _PhaseMotion(plan, k, tr, model)
        T = tr.duration
        ts = _grid(T, dt, max_points)
        sfx, sfz = grf_sum_curves(plan.phases[k], T)
        rows = []
        for t in ts:
            h = min(fd_h, 0.25 * T)
            ta, tb = max(t - h, 0.0), min(t + h, T)
            qa, q0, qb = mot.q(ta), mot.q(t), mot.q(tb)
            # one-sided at the phase ends (second differences need three distinct points)
            if tb - ta < 1.5 * h:
                if t <= 0.0:
                    ta, tb = t + h, t + 2 * h
                    qa, qb = mot.q(ta), mot.q(tb)
                    dq = (-3 * q0 + 4 * qa - qb) / (2 * h)
                    ddq = (q0 - 2 * qa + qb) / (h * h)
                else:
                    ta, tb = t - 2 * h, t - h
                    qa, qb = mot.q(ta), mot.q(tb)
                    dq = (3 * q0 - 4 * qb + qa) / (2 * h)
                    ddq = (q0 - 2 * qb + qa) / (h * h)
            else:
                dq = (qb - qa) / (tb - ta)
                ddq = (qb - 2 * q0 + qa) / (0.25 * (tb - ta) ** 2)
            # exact CoM velocity / acceleration from the closed form
            dq[0], dq[1] = mot.cx.derivative_at(t), mot.cz.derivative_at(t)
            ax = (sfx(t) if sfx is not None else 0.0) / m
            az = (sfz(t) if sfz is not None else 0.0) / m - g
            ddq[0], ddq[1] = ax, az
            D = model.mass_matrix_np(q0)
            hq = model.bias_forces_np(q0, dq)
            Q = D @ ddq + hq
            C = model.com_offset_jacobian_np(q0[2:7])          # 2 x 5 (q_tor, joints)
            Qr = np.array([m * ax, m * (az + g)])
            Qt = Q[2:7] + C.T @ Qr
            rows.append(tuple(float(v) for v in Qt[1:5]))
        out.append(([float(t) for t in ts], rows))
    return out


class LegTable:
    """Linear interpolation in a uniform table (floats only; clamped at the ends)."""

    __slots__ = ("t0", "inv_dt", "n", "rows")

    def __init__(self, ts: Sequence[float], rows: Sequence[tuple[float, float, float, float]]):
        self.t0 = ts[0]
        self.n = len(ts)
        self.inv_dt = (self.n - 1) / (ts[-1] - ts[0]) if self.n > 1 and ts[-1] > ts[0] else 0.0
        self.rows = list(rows)

    def at(self, t: float) -> tuple[float, float, float, float]:
        u = (t - self.t0) * self.inv_dt
        if u <= 0.0:
            return self.rows[0]
        if u >= self.n - 1:
            return self.rows[-1]
        i = int(u)
        w = u - i
        a, b = self.rows[i], self.rows[i + 1]
        v = 1.0 - w
        return (v * a[0] + w * b[0], v * a[1] + w * b[1], v * a[2] + w * b[2], v * a[3] + w * b[3])


def swing_com_tables(plan: Plan, tracks: Sequence[PhaseTrack], model: PlanarModel | None = None, dt: float = 0.001,
                     fd_h: float = 2e-4, max_points: int = 400) -> list[dict[str, "LegTable"]]:
    """Per phase, per swing leg: the planned foot position relative to the CoM (world axes) and
    its velocity, ``(px, pz, vx, vz)`` every ``dt`` (for ``swing_frame: com``)."""
    model = model if model is not None else default_model()
    robot = RobotGeometry(model.params)
    out = []
    for k, tr in enumerate(tracks):
        if not tr.swing_legs:
            out.append({})
            continue
        mot = _PhaseMotion(plan, k, tr, model)
        T = tr.duration
        ts = [float(t) for t in _grid(T, dt, max_points)]

        def rel(t: float) -> dict[str, tuple[float, float]]:
            q = mot.q(t)
            qt = (0.0, 0.0, q[2], q[3], q[4], q[5], q[6])
            cx, cz = com_estimate(qt, robot)
            pf, ph_ = foot_positions(qt, robot)
            return {"front": (pf[0] - cx, pf[1] - cz), "hind": (ph_[0] - cx, ph_[1] - cz)}

        rows: dict[str, list] = {leg: [] for leg in tr.swing_legs}
        for t in ts:
            h = min(fd_h, 0.25 * T)
            ta, tb = max(t - h, 0.0), min(t + h, T)
            a, b, c = rel(ta), rel(t), rel(tb)
            for leg in tr.swing_legs:
                vx = (c[leg][0] - a[leg][0]) / (tb - ta)
                vz = (c[leg][1] - a[leg][1]) / (tb - ta)
                rows[leg].append((b[leg][0], b[leg][1], vx, vz))
        out.append({leg: LegTable(ts, rows[leg]) for leg in tr.swing_legs})
    return out
