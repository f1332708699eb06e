"""The joint command: what the controller sends and the bridge applies (ROS-free).

:class:`ActuatorCommand` is the one in-process form of ``bezier_leap_msgs/JointCommand``: the
controller's output and the input of the command guard (:mod:`bezier_leap.sim.command_guard`).
Joint order everywhere: (q_F1, q_F2, q_H1, q_H2).
"""
from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

__all__ = ["MODE_TORQUE", "MODE_DAMPING", "ActuatorCommand", "JointGains", "NO_GAINS", "TARGET_ADVANCE_MAX_S",
           "joint_law"]

# The same values as JointCommand.MODE_* and the wire protocol's command modes.
MODE_TORQUE = 0    # tau = effort + kp (position + velocity a - q) + kd (velocity - dq): joint_law
MODE_DAMPING = 1   # damp the joints (the bridge applies -kd_safe dq)

_ZERO4 = (0.0, 0.0, 0.0, 0.0)

#: [s] how long after its state a command's position target keeps advancing at its velocity
#: target; later it holds. Advancing by ``a`` takes ``kp·a`` off the joint's net velocity
#: feedback ``kd``: the bound keeps that a fraction of it for leg gains with ``kd/kp`` of a few
#: ms, and a stalled command from driving the joints on by extrapolation.
TARGET_ADVANCE_MAX_S = 0.002


class JointGains(NamedTuple):
    """A torque's stiffness and damping about the state it was computed on, for a driver that
    applies them on each of its own steps: at joint positions ``q`` and rates ``q̇`` a joint
    gets ``τ + kp (position − q) + kd (velocity − q̇)`` (the targets held). 4 values each, in
    joint order:
    ``position`` [rad], ``velocity`` [rad/s], ``kp`` [N m/rad], ``kd`` [N m s/rad]."""

    position: Sequence[float]
    velocity: Sequence[float]
    kp: Sequence[float]
    kd: Sequence[float]


#: no stiffness and no damping: the torque as it is
NO_GAINS = JointGains(_ZERO4, _ZERO4, _ZERO4, _ZERO4)


def joint_law(effort: Sequence[float], position: Sequence[float], velocity: Sequence[float],
              kp: Sequence[float], kd: Sequence[float], q: Sequence[float], dq: Sequence[float],
              age_s: float = 0.0) -> list:
    """The joint command's law, per joint: ``effort + kp (position + velocity·a − q)
    + kd (velocity − dq)`` [N m] (4 values each; before any clamp) — what the bridge applies of a
    command (with its age) and a driver of a torque with its :class:`JointGains` (``age_s`` 0).

    ``age_s`` [s] is how long before ``q``/``dq`` the state the command answers was measured: the
    position target moves on at the velocity target, ``a = min(age_s, TARGET_ADVANCE_MAX_S)``, so
    that a joint which keeps moving as it did is not pulled back to where it was (0 or less: no
    advance)."""
    if age_s > 0.0:
        a = min(age_s, TARGET_ADVANCE_MAX_S)
        position = [position[j] + velocity[j] * a for j in range(4)]
    return [effort[j] + kp[j] * (position[j] - q[j]) + kd[j] * (velocity[j] - dq[j]) for j in range(4)]


class ActuatorCommand:
    """One joint command.

    Per joint (4 values each, q_F1, q_F2, q_H1, q_H2): ``effort`` [N m], ``position`` [rad],
    ``velocity`` [rad/s], ``kp`` [N m/rad], ``kd`` [N m s/rad]; ``mode`` (``MODE_TORQUE`` or
    ``MODE_DAMPING``); ``stamp_ns`` the stamp of the state the command answers [ns];
    ``sequence`` a counter of the sender.

    Reporting fields of the controller (not sent on the wire): ``tau`` the torque the command
    gives on the state it answers, before the bridge's clamp [N m] (default: ``effort``);
    ``phase`` the plan phase index (-1: none); ``t`` the controller time it was computed at [s].

    The arrays are stored as given (any sequence of 4 floats, not copied): the command is built
    at the control rate, so construction does no work beyond the assignments.
    """

    __slots__ = ("mode", "effort", "position", "velocity", "kp", "kd", "stamp_ns", "sequence",
                 "tau", "phase", "t")

    def __init__(self, effort: Sequence[float] = _ZERO4, position: Sequence[float] = _ZERO4,
                 velocity: Sequence[float] = _ZERO4, kp: Sequence[float] = _ZERO4,
                 kd: Sequence[float] = _ZERO4, mode: int = MODE_TORQUE, stamp_ns: int = 0,
                 sequence: int = 0, tau: Optional[Sequence[float]] = None, phase: int = -1,
                 t: float = 0.0):
        self.mode = mode
        self.effort = effort
        self.position = position
        self.velocity = velocity
        self.kp = kp
        self.kd = kd
        self.stamp_ns = stamp_ns
        self.sequence = sequence
        self.tau = effort if tau is None else tau
        self.phase = phase
        self.t = t

    def __repr__(self) -> str:
        return (f"ActuatorCommand(mode={self.mode}, effort={list(self.effort)}, "
                f"position={list(self.position)}, velocity={list(self.velocity)}, kp={list(self.kp)}, "
                f"kd={list(self.kd)}, stamp_ns={self.stamp_ns}, sequence={self.sequence}, "
                f"tau={list(self.tau)}, phase={self.phase}, t={self.t})")
