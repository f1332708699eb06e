"""Float kinematics of the planar robot for the 4 kHz loop: one module, used by the controller's
tracking law, post-plan laws, schedule, leg dynamics and executor.

Everything here takes the torso-base state of ``/joint_states``::

    q_t  = (x_t, z_t, q_tor, q_F1, q_F2, q_H1, q_H2)   torso centre [m], angles [rad]
    dq_t = its time derivative

and works on plain floats (no numpy, no CasADi: both cost microseconds per call); only
:func:`body_points` is vectorized (numpy), for build-time tables and recorded series. Leg
vectors are foot − hip in world axes; a leg's Jacobian is ``∂(foot − hip)/∂(q_hip, q_knee)``, so
``ṗ = J (q̇_tor + q̇_hip, q̇_knee)``. The symbolic model (:mod:`bezier_leap.model`) is the reference
these are tested against.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from bezier_leap.robot_params import RobotParams

#: q indices (CoM base and torso base alike) of (hip, knee) per leg
LEG_INDEX = {"front": (3, 4), "hind": (5, 6)}
#: legs in command order (front leg first: q_F1, q_F2, q_H1, q_H2)
LEGS = ("front", "hind")

#: One leg's kinematics at a tick (:func:`leg_state`): ``(cos a1, sin a1, l2 cos a2, l2 sin a2,
#: x, z, vx, vz, cos a2, sin a2, ω_thigh, ω_shank)`` with ``a1`` the absolute thigh angle, ``a2``
#: the absolute shank angle, ``(x, z)`` foot − hip [m], ``(vx, vz)`` its velocity [m/s] and the
#: absolute link angular velocities [rad/s].
LegState = tuple


class RobotGeometry:
    """Lengths [m], masses [kg], inertias [kg m²] and gravity [m/s²] of the robot as plain floats
    (from :class:`~bezier_leap.robot_params.RobotParams`), with the leg-weight moment arms."""

    __slots__ = ("l0h", "l1", "l2", "m", "g", "mt", "ms", "mtor", "mA", "mB", "itor", "ith", "ish")

    def __init__(self, p: RobotParams):
        self.l0h = 0.5 * p.l0
        self.l1 = p.thigh.length
        self.l2 = p.shank.length
        self.mt = p.thigh.mass
        self.ms = p.shank.mass
        self.mtor = p.torso.mass
        self.itor, self.ith, self.ish = p.torso.inertia, p.thigh.inertia, p.shank.inertia
        self.m = p.total_mass
        self.g = p.gravity
        # leg "weight" moments under a specific force e = (ex, ez) [m/s^2]:
        #   tau_hip  = mA (cos a1 ez - sin a1 ex) + mB (cos a2 ez - sin a2 ex)
        #   tau_knee = mB (cos a2 ez - sin a2 ex)
        # (gravity: e = (0, g); thigh CoM at l1/2, shank CoM at l1 + l2/2 along the leg)
        self.mA = self.mt * 0.5 * self.l1 + self.ms * self.l1
        self.mB = self.ms * 0.5 * self.l2



def leg_point(q_tor: float, q_hip: float, q_knee: float, l1: float, l2: float):
    """Foot − hip in world axes, and ``J_leg = ∂(foot − hip)/∂(q_hip, q_knee)`` (floats)."""
    a1 = q_tor + q_hip
    a2 = a1 + q_knee
    c2 = l2 * math.cos(a2)
    s2 = l2 * math.sin(a2)
    x = l1 * math.cos(a1) + c2
    z = l1 * math.sin(a1) + s2
    return x, z, ((-z, -s2), (x, c2))


def leg_state(q_tor: float, w_tor: float, q_hip: float, q_knee: float, dq_hip: float, dq_knee: float,
              l1: float, l2: float) -> LegState:
    """One leg's :data:`LegState` from the torso angle and rate and the leg's joint angles and rates."""
    a1 = q_tor + q_hip
    a2 = a1 + q_knee
    c1 = math.cos(a1)
    s1 = math.sin(a1)
    ca2 = math.cos(a2)
    sa2 = math.sin(a2)
    c2 = l2 * ca2
    s2 = l2 * sa2
    x = l1 * c1 + c2
    z = l1 * s1 + s2
    wh = w_tor + dq_hip
    return (c1, s1, c2, s2, x, z, -z * wh - s2 * dq_knee, x * wh + c2 * dq_knee, ca2, sa2, wh, wh + dq_knee)


def impedance_joint_gains(kp: float, kd: float, x: float, z: float, l2: float) -> tuple[float, float, float, float]:
    """``(k_hip, k_knee, d_hip, d_knee)``: the diagonal of the joint stiffness ``kp JᵀJ``
    [N m/rad] and damping ``kd JᵀJ`` [N m s/rad] of a Cartesian foot impedance (``kp`` [N/m],
    ``kd`` [N s/m]) on a leg whose foot is at ``(x, z)`` [m] from its hip (world axes): the hip's
    Jacobian column is ``(−z, x)``, the knee's has the shank's length ``l2`` [m]. The
    off-diagonal coupling is not in it."""
    rh = x * x + z * z
    rk = l2 * l2
    return kp * rh, kp * rk, kd * rh, kd * rk


def foot_heights(q: Sequence[float], robot: RobotGeometry) -> tuple[float, float]:
    """World z of the (front, hind) foot points from the torso-base state (floats)."""
    z_t, q_tor = q[1], q[2]
    s = robot.l0h * math.sin(q_tor)
    l1, l2 = robot.l1, robot.l2
    a1 = q_tor + q[3]
    zf = z_t + s + l1 * math.sin(a1) + l2 * math.sin(a1 + q[4])
    a1 = q_tor + q[5]
    zh = z_t - s + l1 * math.sin(a1) + l2 * math.sin(a1 + q[6])
    return zf, zh


def com_estimate(q: Sequence[float], robot: RobotGeometry) -> tuple[float, float]:
    """CoM (x, z) from the torso-base state (floats; the link CoMs at the link midpoints)."""
    x_t, z_t, q_tor = q[0], q[1], q[2]
    ct, st = math.cos(q_tor), math.sin(q_tor)
    l1, l2, mt, ms = robot.l1, robot.l2, robot.mt, robot.ms
    sx = sz = 0.0
    for sign, ih in ((1.0, 3), (-1.0, 5)):
        hx, hz = sign * robot.l0h * ct, sign * robot.l0h * st
        a1 = q_tor + q[ih]
        a2 = a1 + q[ih + 1]
        c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
        sx += mt * (hx + 0.5 * l1 * c1) + ms * (hx + l1 * c1 + 0.5 * l2 * c2)
        sz += mt * (hz + 0.5 * l1 * s1) + ms * (hz + l1 * s1 + 0.5 * l2 * s2)
    return x_t + sx / robot.m, z_t + sz / robot.m


def com_state(q: Sequence[float], dq: Sequence[float], robot: RobotGeometry) -> tuple[float, float, float, float]:
    """CoM (x, z) and its velocity (vx, vz) from the torso-base state (floats)."""
    q_tor, w_tor = q[2], dq[2]
    ct, st = math.cos(q_tor), math.sin(q_tor)
    l1, l2, mt, ms = robot.l1, robot.l2, robot.mt, robot.ms
    h1, h2 = 0.5 * l1, 0.5 * l2
    sx = sz = svx = svz = 0.0
    for sign, ih in ((1.0, 3), (-1.0, 5)):
        hx, hz = sign * robot.l0h * ct, sign * robot.l0h * st
        hvx, hvz = -hz * w_tor, hx * w_tor
        a1 = q_tor + q[ih]
        a2 = a1 + q[ih + 1]
        w1 = w_tor + dq[ih]
        w2 = w1 + dq[ih + 1]
        c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
        sx += (mt + ms) * hx + (mt * h1 + ms * l1) * c1 + ms * h2 * c2
        sz += (mt + ms) * hz + (mt * h1 + ms * l1) * s1 + ms * h2 * s2
        svx += (mt + ms) * hvx - (mt * h1 + ms * l1) * s1 * w1 - ms * h2 * s2 * w2
        svz += (mt + ms) * hvz + (mt * h1 + ms * l1) * c1 * w1 + ms * h2 * c2 * w2
    im = 1.0 / robot.m
    return q[0] + sx * im, q[1] + sz * im, dq[0] + svx * im, dq[1] + svz * im


def centroidal_from_legs(r: RobotGeometry, ct: float, st: float, w_tor: float,
                         kin: Sequence[LegState]) -> tuple[float, float, float, float, float]:
    """``(cx, cz, cvx, cvz, k)``: the CoM relative to the torso centre [m], its velocity relative to
    the torso centre's [m/s], and the angular momentum about the CoM [kg m²/s], from the torso
    angle's ``cos``/``sin``, the torso rate ``w_tor`` [rad/s] and the tick's :data:`LegState` of
    both legs (front, hind) — the tick's trigonometry is reused, nothing is evaluated twice."""
    l0h, l1, mt, ms = r.l0h, r.l1, r.mt, r.ms
    h1 = 0.5 * l1
    h2 = 0.5 * r.l2
    M = r.m
    # link CoMs (m, px, pz, vx, vz, I, ω) relative to the torso centre
    kf, kh = kin[0], kin[1]
    hxf, hzf = l0h * ct, l0h * st
    hvxf, hvzf = -hzf * w_tor, hxf * w_tor
    c1, s1, ca2, sa2, w1, w2 = kf[0], kf[1], kf[8], kf[9], kf[10], kf[11]
    tfx, tfz = hxf + h1 * c1, hzf + h1 * s1
    tfvx, tfvz = hvxf - h1 * s1 * w1, hvzf + h1 * c1 * w1
    sfx, sfz = hxf + l1 * c1 + h2 * ca2, hzf + l1 * s1 + h2 * sa2
    sfvx, sfvz = hvxf - l1 * s1 * w1 - h2 * sa2 * w2, hvzf + l1 * c1 * w1 + h2 * ca2 * w2
    wtf, wsf = w1, w2
    c1, s1, ca2, sa2, w1, w2 = kh[0], kh[1], kh[8], kh[9], kh[10], kh[11]
    thx, thz = -hxf + h1 * c1, -hzf + h1 * s1
    thvx, thvz = -hvxf - h1 * s1 * w1, -hvzf + h1 * c1 * w1
    shx, shz = -hxf + l1 * c1 + h2 * ca2, -hzf + l1 * s1 + h2 * sa2
    shvx, shvz = -hvxf - l1 * s1 * w1 - h2 * sa2 * w2, -hvzf + l1 * c1 * w1 + h2 * ca2 * w2
    cx = (mt * (tfx + thx) + ms * (sfx + shx)) / M
    cz = (mt * (tfz + thz) + ms * (sfz + shz)) / M
    cvx = (mt * (tfvx + thvx) + ms * (sfvx + shvx)) / M
    cvz = (mt * (tfvz + thvz) + ms * (sfvz + shvz)) / M
    # k = Σ m (p − c) × (v − v_c) + I ω   (the torso CoM is the torso centre, p = v = 0)
    k = (r.mtor * ((-cx) * (-cvz) - (-cz) * (-cvx))
         + mt * ((tfx - cx) * (tfvz - cvz) - (tfz - cz) * (tfvx - cvx))
         + mt * ((thx - cx) * (thvz - cvz) - (thz - cz) * (thvx - cvx))
         + ms * ((sfx - cx) * (sfvz - cvz) - (sfz - cz) * (sfvx - cvx))
         + ms * ((shx - cx) * (shvz - cvz) - (shz - cz) * (shvx - cvx))
         + r.itor * w_tor + r.ith * (wtf + w1) + r.ish * (wsf + w2))
    return cx, cz, cvx, cvz, k


def centroidal_state(q: Sequence[float], dq: Sequence[float], robot: RobotGeometry):
    """``(x, z, vx, vz, k)``: CoM [m], CoM velocity [m/s] and the angular momentum about the CoM
    [kg m²/s] (counter-clockwise positive) from the torso-base state."""
    q_tor, w_tor = q[2], dq[2]
    ct, st = math.cos(q_tor), math.sin(q_tor)
    l1, l2, mt, ms = robot.l1, robot.l2, robot.mt, robot.ms
    h1, h2 = 0.5 * l1, 0.5 * l2
    # link CoMs relative to the torso centre, their velocities relative to its velocity
    pts = []   # (m, px, pz, vx, vz, inertia, omega)
    pts.append((robot.mtor, 0.0, 0.0, 0.0, 0.0, robot.itor, w_tor))
    for sign, ih in ((1.0, 3), (-1.0, 5)):
        hx, hz = sign * robot.l0h * ct, sign * robot.l0h * st
        hvx, hvz = -hz * w_tor, hx * w_tor
        a1 = q_tor + q[ih]
        a2 = a1 + q[ih + 1]
        w1 = w_tor + dq[ih]
        w2 = w1 + dq[ih + 1]
        c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
        pts.append((mt, hx + h1 * c1, hz + h1 * s1, hvx - h1 * s1 * w1, hvz + h1 * c1 * w1, robot.ith, w1))
        kx, kz = hx + l1 * c1, hz + l1 * s1
        kvx, kvz = hvx - l1 * s1 * w1, hvz + l1 * c1 * w1
        pts.append((ms, kx + h2 * c2, kz + h2 * s2, kvx - h2 * s2 * w2, kvz + h2 * c2 * w2, robot.ish, w2))
    M = robot.m
    cx = sum(p[0] * p[1] for p in pts) / M
    cz = sum(p[0] * p[2] for p in pts) / M
    cvx = sum(p[0] * p[3] for p in pts) / M
    cvz = sum(p[0] * p[4] for p in pts) / M
    k = 0.0
    for mi, px, pz, vx, vz, ii, wi in pts:
        k += mi * ((px - cx) * (vz - cvz) - (pz - cz) * (vx - cvx)) + ii * wi
    return q[0] + cx, q[1] + cz, dq[0] + cvx, dq[1] + cvz, k


def foot_positions(q: Sequence[float], robot: RobotGeometry) -> tuple[tuple[float, float], tuple[float, float]]:
    """World (x, z) of the (front, hind) foot points from the torso-base state."""
    out = []
    for sign, ih in ((1.0, 3), (-1.0, 5)):
        hx = q[0] + sign * robot.l0h * math.cos(q[2])
        hz = q[1] + sign * robot.l0h * math.sin(q[2])
        x, z, _ = leg_point(q[2], q[ih], q[ih + 1], robot.l1, robot.l2)
        out.append((hx + x, hz + z))
    return out[0], out[1]




def leg_weight_torques(robot: RobotGeometry, q_tor: float, qh: float, qk: float, ex: float = 0.0,
                       ez: float | None = None) -> tuple[float, float]:
    """(hip, knee) torques that carry the leg's own links under the specific force (ex, ez)
    [m/s²] (default: gravity, (0, g))."""
    if ez is None:
        ez = robot.g
    a1 = q_tor + qh
    a2 = a1 + qk
    gk = robot.mB * (math.cos(a2) * ez - math.sin(a2) * ex)
    return robot.mA * (math.cos(a1) * ez - math.sin(a1) * ex) + gk, gk



def body_points(q_t: np.ndarray, p: RobotParams, shank_end_m: float | None = None) -> dict[str, np.ndarray]:
    """Points of a series of torso-base states ``q_t`` (N, 7), vectorized (numpy; for build-time
    tables and recorded runs, not the tick): world (N, 2) arrays ``<leg>_hip``, ``<leg>_knee``,
    ``<leg>_foot``, ``<leg>_thigh_com``, ``<leg>_shank_com``, ``com``; (N,) absolute link angles
    ``<leg>_thigh_angle``, ``<leg>_shank_angle``; with ``shank_end_m`` also ``<leg>_shank_end``, the
    point that far from the knee along the shank."""
    x, z, th = q_t[:, 0], q_t[:, 1], q_t[:, 2]
    l0h, l1, l2 = 0.5 * p.l0, p.thigh.length, p.shank.length
    mt, ms, mtor = p.thigh.mass, p.shank.mass, p.torso.mass
    M = mtor + 2 * mt + 2 * ms
    out = {}
    com = np.stack([mtor * x, mtor * z], axis=1)
    for leg, sgn, ih in (("front", 1.0, 3), ("hind", -1.0, 5)):
        hip = np.stack([x + sgn * l0h * np.cos(th), z + sgn * l0h * np.sin(th)], axis=1)
        a1 = th + q_t[:, ih]
        a2 = a1 + q_t[:, ih + 1]
        e1 = np.stack([np.cos(a1), np.sin(a1)], axis=1)
        e2 = np.stack([np.cos(a2), np.sin(a2)], axis=1)
        knee = hip + l1 * e1
        foot = knee + l2 * e2
        out[f"{leg}_hip"], out[f"{leg}_knee"], out[f"{leg}_foot"] = hip, knee, foot
        if shank_end_m is not None:
            out[f"{leg}_shank_end"] = knee + shank_end_m * e2
        thigh_com, shank_com = hip + 0.5 * l1 * e1, knee + 0.5 * l2 * e2
        out[f"{leg}_thigh_com"], out[f"{leg}_shank_com"] = thigh_com, shank_com
        out[f"{leg}_thigh_angle"], out[f"{leg}_shank_angle"] = a1, a2
        com = com + mt * thigh_com + ms * shank_com
    out["com"] = com / M
    return out
