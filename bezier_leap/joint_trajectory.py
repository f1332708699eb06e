"""A plan as joint-space samples for ``trajectory_msgs/JointTrajectory`` users (ROS-free).

:func:`joint_samples` samples a :class:`~bezier_leap.plan.Plan` at a fixed rate into plain
arrays for the four actuated joints (the ``/joint_states`` names of
:data:`bezier_leap.topics.ACTUATED_JOINTS`): positions [rad], velocities [rad/s] and
feedforward efforts [N m] at times from the plan's start [s]. :func:`samples_to_dict` gives the
same samples as plain data in the layout of a ``JointTrajectory`` message (the planner node
builds the message from it; ``bezier_leap export --joint-trajectory`` writes it).

What is sampled, per phase at the local time ``τ = t − t_start``:

* a swing joint: its Bézier curve and the curve's derivative (the plan's own joint curve);
* a stance joint: the cubic Hermite interpolation of the plan's node states ``q`` with the
  node velocities ``dq`` as slopes, and its derivative (the curve through the node states the
  controller also interpolates); at the node times it is exactly the node state;
* the effort of a stance leg: ``τ_leg = −J_legᵀ F(τ)`` with ``F`` the foot's GRF Bézier curve and
  ``J_leg = ∂(foot − hip)/∂(q_hip, q_knee)`` at the sampled posture (:func:`bezier_leap.kinematics.leg_point`):
  the joint torque that makes the leg push on the ground with the planned GRF. This is the
  feedforward the controller's tracking law applies. A full inverse dynamics
  ``D q̈ + h − Σ JᵀF`` would add the legs' own inertia and weight, but needs ``q̈`` of the torso
  and stance joints, which the plan fixes only at node resolution (forward-Euler node states),
  so it would put the transcription's discretization error into the feedforward; the legs'
  mass is left to the tracking controller's compensation. A swing leg's effort is zero (its
  motion is the position/velocity target).

Samples are at ``t_start + i / rate_hz`` and at the plan's end; a sample on a phase boundary
belongs to the phase that starts there (the last one to the last phase).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bezier_leap import bezier
from bezier_leap.kinematics import LEG_INDEX, leg_point
from bezier_leap.plan import JOINT_NAMES, Plan
from bezier_leap.robot_params import RobotParams, load_robot_params
from bezier_leap.topics import ACTUATED_JOINTS

#: default sample rate [Hz]
DEFAULT_RATE_HZ = 200.0
#: the sample rate is bounded to this range [Hz]
RATE_RANGE_HZ = (1.0, 10000.0)
#: a plan sampled into more points than this is refused
MAX_SAMPLES = 200_000


@dataclass
class JointSamples:
    """A plan's joint-space samples. ``t``: (N,) seconds from the plan's start (``t_start``, on
    the plan's time axis [s]); ``positions`` [rad], ``velocities`` [rad/s], ``efforts`` [N m]:
    (N, 4) in the order of ``joint_names``."""

    joint_names: tuple[str, ...]
    t_start: float
    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    efforts: np.ndarray


def sample_times(plan: Plan, rate_hz: float) -> np.ndarray:
    """Absolute sample times [s] on the plan's time axis: every ``1 / rate_hz`` from the first
    phase's start, plus the plan's end. Raises ValueError for a rate outside :data:`RATE_RANGE_HZ`
    or more than :data:`MAX_SAMPLES` samples."""
    lo, hi = RATE_RANGE_HZ
    if not (isinstance(rate_hz, (int, float)) and lo <= rate_hz <= hi):
        raise ValueError(f"rate_hz: {rate_hz!r} is outside [{lo:g}, {hi:g}] Hz")
    if not plan.phases:
        raise ValueError("plan: no phases to sample")
    t0, t1 = plan.phases[0].t_start, plan.duration
    n = int(math.floor((t1 - t0) * rate_hz + 1e-9)) + 1
    if n + 1 > MAX_SAMPLES:
        raise ValueError(f"rate_hz: {n + 1} samples exceed the bound {MAX_SAMPLES}")
    t = t0 + np.arange(n) / float(rate_hz)
    if t1 - t[-1] > 1e-9:
        t = np.append(t, t1)
    return t


def hermite(t: np.ndarray, nt: np.ndarray, y: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Hermite interpolation through ``(nt, y)`` with slopes ``v`` and its derivative at
    the times ``t`` (clamped to ``[nt[0], nt[-1]]``). ``t``: (K,); ``nt``, ``y``, ``v``: (N,)."""
    if len(nt) == 1:
        return np.full(len(t), y[0]), np.zeros(len(t))
    tc = np.clip(t, nt[0], nt[-1])
    i = np.clip(np.searchsorted(nt, tc, side="right") - 1, 0, len(nt) - 2)
    h = nt[i + 1] - nt[i]
    safe = np.where(h > 0.0, h, 1.0)
    s = np.where(h > 0.0, (tc - nt[i]) / safe, 1.0)
    s2, s3 = s * s, s * s * s
    y0, y1, v0, v1 = y[i], y[i + 1], v[i], v[i + 1]
    pos = (2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * v0 + (-2 * s3 + 3 * s2) * y1 + (s3 - s2) * h * v1
    vel = ((6 * s2 - 6 * s) * y0 + (3 * s2 - 4 * s + 1) * h * v0 + (-6 * s2 + 6 * s) * y1
           + (3 * s2 - 2 * s) * h * v1) / safe
    return pos, vel


def joint_samples(plan: Plan, rate_hz: float = DEFAULT_RATE_HZ, params: RobotParams | None = None) -> JointSamples:
    """Sample ``plan`` at ``rate_hz`` [Hz] (see the module docstring). ``params``: the robot's
    link lengths (default: ``config/robot.yaml``)."""
    return joint_samples_at(plan, sample_times(plan, rate_hz), params)


def joint_samples_at(plan: Plan, t: np.ndarray, params: RobotParams | None = None) -> JointSamples:
    """The samples of ``plan`` at the absolute times ``t`` (K,) [s], ascending, on the plan's
    time axis (clamped to its phases). ``params``: as for :func:`joint_samples`."""
    p = params or load_robot_params()
    l1, l2 = p.thigh.length, p.shank.length
    t = np.asarray(t, dtype=float)
    n = len(t)
    pos, vel, eff = np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4))
    tor = np.zeros(n)
    ends = np.array([ph.t_end for ph in plan.phases])
    ks = np.minimum(np.searchsorted(ends, t, side="right"), len(plan.phases) - 1)
    for k, ph in enumerate(plan.phases):
        rows = np.flatnonzero(ks == k)
        if rows.size == 0:
            continue
        T = ph.duration
        tau = np.clip(t[rows] - ph.t_start, 0.0, T)
        nt = np.asarray(ph.node_t, float)
        nq, ndq = np.asarray(ph.node_q, float), np.asarray(ph.node_dq, float)
        if len(nt):
            tor[rows] = hermite(t[rows], nt, nq[:, 2], ndq[:, 2])[0]
        for j, name in enumerate(JOINT_NAMES):
            if name in ph.swing:
                c = np.asarray(ph.swing[name], float)
                pos[rows, j] = bezier.evaluate(c, tau, T)
                vel[rows, j] = bezier.evaluate(bezier.derivative(c, T), tau, T)
            elif len(nt):
                pos[rows, j], vel[rows, j] = hermite(t[rows], nt, nq[:, 3 + j], ndq[:, 3 + j])
            elif rows[0] > 0:  # no nodes and no curve: hold the previous sample
                pos[rows, j] = pos[rows[0] - 1, j]
        for foot, g in ph.grf.items():
            ih, ik = (i - 3 for i in LEG_INDEX[foot])
            fx = bezier.evaluate(np.asarray(g.fx, float), tau, T)
            fz = bezier.evaluate(np.asarray(g.fz, float), tau, T)
            for r, i in enumerate(rows):
                _, _, ((j11, j12), (j21, j22)) = leg_point(float(tor[i]), float(pos[i, ih]), float(pos[i, ik]), l1, l2)
                eff[i, ih] = -(j11 * fx[r] + j21 * fz[r])
                eff[i, ik] = -(j12 * fx[r] + j22 * fz[r])
    t_start = float(plan.phases[0].t_start)
    return JointSamples(tuple(ACTUATED_JOINTS), t_start, t - t_start, pos, vel, eff)


def samples_to_dict(s: JointSamples) -> dict[str, Any]:
    """The samples as plain data in the layout of a ``trajectory_msgs/JointTrajectory``:
    ``joint_names``, ``t_start`` [s] (on the plan's time axis) and ``points``, each with
    ``time_from_start`` [s], ``positions``, ``velocities`` and ``effort`` (lists of 4)."""
    return {
        "joint_names": list(s.joint_names),
        "t_start": s.t_start,
        "points": [{"time_from_start": float(t), "positions": p.tolist(), "velocities": v.tolist(),
                    "effort": e.tolist()}
                   for t, p, v, e in zip(s.t, s.positions, s.velocities, s.efforts)],
    }
