"""The controller's joint command (temporary home until the shared command class lands)."""
from __future__ import annotations

from typing import Sequence

MODE_TORQUE = 0
MODE_DAMPING = 1
_ZERO4 = (0.0, 0.0, 0.0, 0.0)


class Command:
    """One joint command, ACTUATED_JOINTS order. ``tau`` is the torque the bridge will apply
    (before its clamp) computed on the state the command answers (for reporting)."""

    __slots__ = ("mode", "effort", "position", "velocity", "kp", "kd", "tau", "phase", "t")

    def __init__(self, mode: int, effort: Sequence[float], position: Sequence[float] = _ZERO4,
                 velocity: Sequence[float] = _ZERO4, kp: Sequence[float] = _ZERO4,
                 kd: Sequence[float] = _ZERO4, tau: Sequence[float] | None = None,
                 phase: int = -1, t: float = 0.0):
        self.mode = mode
        self.effort = effort
        self.position = position
        self.velocity = velocity
        self.kp = kp
        self.kd = kd
        self.tau = effort if tau is None else tau
        self.phase = phase
        self.t = t

    def __repr__(self) -> str:
        return (f"Command(mode={self.mode}, effort={tuple(round(x, 4) for x in self.effort)}, "
                f"tau={tuple(round(x, 4) for x in self.tau)}, phase={self.phase}, t={self.t:.4f})")


def damping_command(dq: Sequence[float] | None, kd: float, reason_phase: int = -1) -> Command:
    kds = (kd, kd, kd, kd)
    tau = _ZERO4 if dq is None else tuple(-kd * float(dq[i]) for i in range(3, 7))
    return Command(MODE_DAMPING, _ZERO4, _ZERO4, _ZERO4, _ZERO4, kds, tau, reason_phase)
