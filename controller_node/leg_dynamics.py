"""Tables the tracking law reads along the planned motion (built with the law; a lookup per tick):
the legs' inverse-dynamics feed-forward and the swing feet's planned positions relative to the CoM.

``τ = −J_legᵀ F`` is the stance law for massless legs. By d'Alembert the joint rows of the
dynamics are ``τ_j = Σ_distal (p_i − p_j) × m_i (a_i − g) + I_i α_i − J_jᵀ F``: the moment about
joint j of the inertial and gravity forces of the links distal to it. This module evaluates the
first part along the *planned* motion, vectorized over a time grid per phase:

* the CoM ``r(t)`` from the closed-form GRF integrals (exact);
* the torso angle and the stance joints from the plan nodes (cubic Hermite through values and
  velocities), the stance joints then corrected by two-link inverse kinematics with the stance feet
  on their contact points (a fixed-point iteration over the CoM offset, to 1e-12 m);
* swing joints from their Bézier curves;
* link accelerations and angular accelerations by central differences (step ``fd_h``).

Where the plan is self-consistent this is the exact leg compensation; it reduces to the leg
gravity torques for a plan at rest.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from bezier_leap import bezier
from bezier_leap.kinematics import LEG_INDEX, LEGS, body_points
from bezier_leap.plan import LEG_JOINTS, Plan
from bezier_leap.robot_params import RobotParams, load_robot_params

from .schedule import PhaseTrack

#: IK iterations at most (the fixed point converges in a few)
_IK_ITERATIONS = 60


def _hermite_batch(t: np.ndarray, nt: np.ndarray, y: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cubic Hermite through (nt, y) with slopes v at the times t (clamped at the ends)."""
    if len(nt) == 1:
        return np.full_like(t, y[0])
    tc = np.clip(t, nt[0], nt[-1])
    i = np.clip(np.searchsorted(nt, tc, side="right") - 1, 0, len(nt) - 2)
    t0, t1 = nt[i], nt[i + 1]
    h = t1 - t0
    safe = np.where(h > 0.0, h, 1.0)
    s = np.where(h > 0.0, (tc - t0) / safe, 1.0)
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * y[i] + (s3 - 2 * s2 + s) * h * v[i]
            + (-2 * s3 + 3 * s2) * y[i + 1] + (s3 - s2) * h * v[i + 1])


class _PhaseMotion:
    """The planned configuration of one phase as a function of local time, vectorized:
    :meth:`q` gives the CoM-base states (N, 7) at the times (N,)."""

    def __init__(self, plan: Plan, k: int, tr: PhaseTrack, params: RobotParams):
        ph = plan.phases[k]
        self.ph, self.tr, self.p = ph, tr, params
        self.l0h, self.l1, self.l2 = 0.5 * params.l0, params.thigh.length, params.shank.length
        self.T = ph.duration
        self.com = tr.com_coeffs
        self.swing = {leg: (ph.swing[LEG_JOINTS[leg][0]], ph.swing[LEG_JOINTS[leg][1]]) for leg in tr.swing_legs}
        self.nt = np.asarray(ph.node_t, float) - ph.t_start
        self.nq, self.ndq = np.asarray(ph.node_q, float), np.asarray(ph.node_dq, float)
        self.knee_sign = {leg: (-1.0 if (len(self.nq) == 0 or self.nq[0][LEG_INDEX[leg][1]] <= 0) else 1.0)
                          for leg in LEGS}

    def _nodes(self, t: np.ndarray, i: int) -> np.ndarray:
        if len(self.nt) == 0:
            return np.zeros_like(t)
        return _hermite_batch(t, self.nt, self.nq[:, i], self.ndq[:, i])

    def q(self, t: np.ndarray) -> np.ndarray:
        t = np.clip(np.asarray(t, float), 0.0, self.T)
        q = np.zeros((len(t), 7))
        q[:, 0] = bezier.evaluate(self.com[0], t, self.T)
        q[:, 1] = bezier.evaluate(self.com[1], t, self.T)
        q[:, 2] = self._nodes(t, 2)
        for leg in LEGS:
            ih, ik = LEG_INDEX[leg]
            if leg in self.swing:
                q[:, ih] = bezier.evaluate(self.swing[leg][0], t, self.T)
                q[:, ik] = bezier.evaluate(self.swing[leg][1], t, self.T)
            else:
                q[:, ih], q[:, ik] = self._nodes(t, ih), self._nodes(t, ik)
        if self.tr.stance:
            self._stance_ik(q)
        return q

    def _stance_ik(self, q: np.ndarray) -> None:
        """Stance joints with the feet on their contact points, the hips placed by the closed-form
        CoM, the torso angle and the CoM offset of the body (fixed point, in place)."""
        l1, l2 = self.l1, self.l2
        ref = {leg: q[:, LEG_INDEX[leg][0]].copy() for leg in self.tr.stance}   # branch of the node angles
        rel = np.zeros_like(q)
        for _ in range(_IK_ITERATIONS):
            rel[:, 2:] = q[:, 2:]
            c = body_points(rel, self.p)["com"]       # CoM relative to the torso centre
            tx, tz = q[:, 0] - c[:, 0], q[:, 1] - c[:, 1]
            prev = q[:, 3:7].copy()
            for leg in self.tr.stance:
                ih, ik = LEG_INDEX[leg]
                sgn = 1.0 if leg == "front" else -1.0
                cx, cz = (float(v) for v in self.ph.contacts[leg])
                dx = cx - (tx + sgn * self.l0h * np.cos(q[:, 2]))
                dz = cz - (tz + sgn * self.l0h * np.sin(q[:, 2]))
                cosk = np.clip((dx * dx + dz * dz - l1 * l1 - l2 * l2) / (2.0 * l1 * l2), -1.0, 1.0)
                qk = self.knee_sign[leg] * np.arccos(cosk)
                qh = np.arctan2(dz, dx) - np.arctan2(l2 * np.sin(qk), l1 + l2 * np.cos(qk)) - q[:, 2]
                qh += 2 * math.pi * np.round((ref[leg] - qh) / (2 * math.pi))
                q[:, ih], q[:, ik] = qh, qk
            if np.max(np.abs(q[:, 3:7] - prev)) < 1e-12:
                break


def _grid(T: float, dt: float, max_points: int) -> np.ndarray:
    """Uniform grid on [0, T] with spacing >= dt and at most max_points points."""
    n = max(2, min(int(math.ceil(T / dt)) + 1, max_points))
    return np.linspace(0.0, T, n)


def _difference_times(ts: np.ndarray, T: float, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_a, t_b, kind) per grid time: the two neighbours for the difference quotients, central
    inside the phase and one-sided (forward at 0, backward at T) where the phase ends."""
    ta, tb = ts - h, ts + h
    kind = np.zeros(len(ts), dtype=int)              # 0 central, 1 forward, 2 backward
    fwd = ta < 0.0
    bwd = tb > T
    ta = np.where(fwd, ts + h, np.where(bwd, ts - 2 * h, ta))
    tb = np.where(fwd, ts + 2 * h, np.where(bwd, ts - h, tb))
    kind[fwd], kind[bwd & ~fwd] = 1, 2
    return ta, tb, kind


def _derivatives(x0, xa, xb, kind, h):
    """First and second time derivatives from the samples at t, t_a, t_b (see _difference_times)."""
    central = kind == 0
    shape = (-1,) + (1,) * (x0.ndim - 1)
    c, f = central.reshape(shape), (kind == 1).reshape(shape)   # else backward
    d1 = np.where(c, (xb - xa) / (2 * h),
                  np.where(f, (-3 * x0 + 4 * xa - xb) / (2 * h), (3 * x0 - 4 * xb + xa) / (2 * h)))
    d2 = np.where(c, (xb - 2 * x0 + xa) / (h * h),
                  np.where(f, (x0 - 2 * xa + xb) / (h * h), (x0 - 2 * xb + xa) / (h * h)))
    return d1, d2


def _torso_base(q: np.ndarray, p: RobotParams) -> np.ndarray:
    """Torso-base states of CoM-base states (N, 7): the torso centre is the CoM minus the offset."""
    rel = q.copy()
    rel[:, :2] = 0.0
    c = body_points(rel, p)["com"]
    out = q.copy()
    out[:, :2] = q[:, :2] - c
    return out


def leg_dynamics_tables(plan: Plan, tracks: Sequence[PhaseTrack], params: RobotParams | None = None,
                        dt: float = 0.002, fd_h: float = 2e-4, max_points: int = 200,
                        ) -> list[tuple[list[float], list[tuple[float, float, float, float]]]]:
    """Per phase: (local times, [(τ_F1, τ_F2, τ_H1, τ_H2), ...]) [N m] of the legs' inertial and
    gravity joint torques along the planned motion."""
    p = params or load_robot_params()
    g = p.gravity
    inertia = {"thigh": p.thigh.inertia, "shank": p.shank.inertia}
    mass = {"thigh": p.thigh.mass, "shank": p.shank.mass}
    out = []
    for k, tr in enumerate(tracks):
        mot = _PhaseMotion(plan, k, tr, p)
        T = tr.duration
        ts = _grid(T, dt, max_points)
        h = min(fd_h, 0.25 * T)
        ta, tb, kind = _difference_times(ts, T, h)
        n = len(ts)
        qs = _torso_base(mot.q(np.concatenate([ts, ta, tb])), p)
        pts = body_points(qs, p)
        cols = []
        for leg in LEGS:
            hip, knee = pts[f"{leg}_hip"][:n], pts[f"{leg}_knee"][:n]
            tau_h = np.zeros(n)
            tau_k = np.zeros(n)
            for link in ("thigh", "shank"):
                pos = pts[f"{leg}_{link}_com"]
                ang = pts[f"{leg}_{link}_angle"]
                _, acc = _derivatives(pos[:n], pos[n:2 * n], pos[2 * n:], kind, h)
                _, alpha = _derivatives(ang[:n], ang[n:2 * n], ang[2 * n:], kind, h)
                fx, fz = mass[link] * acc[:, 0], mass[link] * (acc[:, 1] + g)   # m (a - g)
                for joint, tau in ((hip, tau_h), (knee, tau_k)):
                    if joint is knee and link == "thigh":
                        continue
                    rx, rz = pos[:n, 0] - joint[:, 0], pos[:n, 1] - joint[:, 1]
                    tau += rx * fz - rz * fx + inertia[link] * alpha
            cols += [tau_h, tau_k]
        rows = [tuple(float(v) for v in r) for r in np.stack(cols, axis=1)]
        out.append(([float(t) for t in ts], rows))
    return out


class LegTable:
    """Linear interpolation in a uniform table (floats only; clamped at the ends)."""

    __slots__ = ("t0", "inv_dt", "n", "rows")

    def __init__(self, ts: Sequence[float], rows: Sequence[tuple[float, ...]]):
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


def swing_com_tables(plan: Plan, tracks: Sequence[PhaseTrack], params: RobotParams | None = None,
                     dt: float = 0.002, fd_h: float = 2e-4, max_points: int = 200) -> list[dict[str, LegTable]]:
    """Per phase, per swing leg: the planned foot position relative to the CoM (world axes) and
    its velocity, ``(px, pz, vx, vz)`` [m, m/s] on a grid (for ``swing_frame: com``)."""
    p = params or load_robot_params()
    out = []
    for k, tr in enumerate(tracks):
        if not tr.swing_legs:
            out.append({})
            continue
        mot = _PhaseMotion(plan, k, tr, p)
        T = tr.duration
        ts = _grid(T, dt, max_points)
        h = min(fd_h, 0.25 * T)
        ta, tb = np.maximum(ts - h, 0.0), np.minimum(ts + h, T)
        n = len(ts)
        q = mot.q(np.concatenate([ts, ta, tb]))
        q[:, :2] = 0.0                              # torso centre at the origin: CoM = the offset
        pts = body_points(q, p)
        tables = {}
        for leg in tr.swing_legs:
            rel = pts[f"{leg}_foot"] - pts["com"]
            v = (rel[2 * n:] - rel[n:2 * n]) / (tb - ta)[:, None]
            tables[leg] = LegTable([float(t) for t in ts],
                                   [tuple(float(x) for x in r) for r in np.concatenate([rel[:n], v], axis=1)])
        out.append(tables)
    return out
