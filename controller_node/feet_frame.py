"""What the executor measures on the robot's feet (ROS-free): the offset of the measured feet from
a phase's contact points (the plan's frame, ``law.plan_frame``), and the running mean over an
armed hold that the plan's frame and the weight calibration are taken over."""
from __future__ import annotations

from typing import Sequence

from bezier_leap.kinematics import LEGS, RobotGeometry, foot_positions


class HoldMean:
    """A running mean over the states of an armed hold: a plain mean over the first ``horizon``
    states, then an exponential one over that many (the latest hold counts, not where the robot
    stood long before its start). ``value`` (the mean per component), ``n`` (states folded)."""

    def __init__(self, size: int, horizon: int):
        self.size = size
        self.horizon = horizon
        self.reset()

    def reset(self) -> None:
        self.value = [0.0] * self.size
        self.n = 0

    def add(self, *sample: float) -> None:
        self.n += 1
        w = 1.0 / min(self.n, self.horizon)
        v = self.value
        for i, x in enumerate(sample):
            v[i] += w * (x - v[i])


def feet_offset(q: Sequence[float], robot: RobotGeometry,
                contacts: dict) -> tuple[float, float] | None:
    """Mean (x, z) offset [m] of the measured feet (torso-base state ``q``) from the contact points
    ``contacts`` (foot -> (2,), a phase's stance feet), None without contacts."""
    feet = foot_positions(q, robot)
    n = 0
    dx = dz = 0.0
    for foot, (fx, fz) in zip(LEGS, feet):
        c = contacts.get(foot)
        if c is not None:
            dx += fx - float(c[0])
            dz += fz - float(c[1])
            n += 1
    return (dx / n, dz / n) if n else None
