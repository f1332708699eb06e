"""Contact estimation from the measured state (no simulator ground truth on the control path).

Per leg, each tick, from the torso-base state and the joint torques the controller commanded:

* kinematics: the foot point's height above the ground reference (the feet's height when the plan
  was armed: a robot that starts on a raised or lowered floor measures against that floor) and
  its vertical velocity, low-pass filtered over ``velocity_tau_s`` (encoder noise);
* effort: the quasi-static ground force the leg's torques imply, ``F = −J⁻ᵀ τ`` (in stance with
  the leg's own weight removed) — in stance it is the ground reaction, in the air only the small
  force that moves the light leg, so a foot blocked by the ground shows as a load.

A foot **touches down** when it is within ``touch_height_m`` of the ground reference and has
stopped (filtered vertical speed above ``-stop_speed_m_s``), or — a floor higher than the
reference — within ``loaded_height_m``, stopped and carrying more than ``load_n`` (a fast swing
also needs force, a blocked foot does not move); it **lifts off** when it is above
``release_height_m``, or above ``touch_height_m`` and rising faster than ``stop_speed_m_s``. Between
the two the previous estimate holds (hysteresis).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from bezier_leap.kinematics import RobotGeometry, leg_point, leg_weight_torques


def _vertical_force(x: float, z: float, c2: float, s2: float, th: float, tk: float) -> float:
    """Vertical ground force on a foot [N] whose leg (foot − hip ``(x, z)``, ``(c2, s2)`` = l2 (cos,
    sin) of the shank's world angle) applies the torques ``(th, tk)`` [N m] beyond its weight:
    ``F = −J⁻ᵀ τ``, ``J = ((−z, −s2), (x, c2))``, its z component (0 at a singular leg)."""
    det = -z * c2 + s2 * x
    if abs(det) <= 1e-6:
        return 0.0
    # J^T f = -tau  ->  f = -(J^T)^-1 tau;  (J^T)^-1 = 1/det [[c2, -x], [s2, -z]]
    return -(s2 * th - z * tk) / det


def stance_vertical_forces(q: Sequence[float], tau: Sequence[float], robot: RobotGeometry) -> tuple[float, float]:
    """Vertical ground forces [N] on the (front, hind) feet that the joint torques ``tau`` (4,
    [N m]) imply with both legs standing, from the torso-base state ``q`` (7): each leg's torques
    less its own weight's, through ``F = −J⁻ᵀ τ``."""
    out = []
    for i, ih in enumerate((3, 5)):
        x, z, ((_, neg_s2), (_, c2)) = leg_point(q[2], q[ih], q[ih + 1], robot.l1, robot.l2)
        gh, gk = leg_weight_torques(robot, q[2], q[ih], q[ih + 1])
        out.append(_vertical_force(x, z, c2, -neg_s2, tau[2 * i] - gh, tau[2 * i + 1] - gk))
    return out[0], out[1]


@dataclass
class ContactThresholds:
    """Thresholds of :class:`ContactEstimator` (SI units)."""

    touch_height_m: float = 0.006    # a stopped foot within this of the ground reference is down
    loaded_height_m: float = 0.025   # a loaded foot within this of the ground reference is down
    release_height_m: float = 0.03   # foot above this: in the air
    stop_speed_m_s: float = 0.25     # |filtered vertical foot speed| below this: stopped
    load_n: float = 4.0              # vertical ground force above this: loaded
    velocity_tau_s: float = 0.002    # low-pass time constant of the foot speed [s]


class ContactEstimator:
    """Front and hind foot contact from the measured state (see the module docstring)."""

    def __init__(self, robot: RobotGeometry, thresholds: ContactThresholds | None = None, dt: float = 0.00025):
        self.robot = robot
        self.th = thresholds or ContactThresholds()
        self.dt = dt
        self.ground_z = 0.0
        self.reset((True, True))

    def reset(self, contact: tuple[bool, bool], ground_z: float | None = None) -> None:
        """Start from known contacts (e.g. both feet down when the plan is armed) and, if given, the
        ground reference height [m]."""
        self.contact = [bool(contact[0]), bool(contact[1])]
        self.vz = [0.0, 0.0]
        self.height = [0.0, 0.0]
        self.load = [0.0, 0.0]
        if ground_z is not None:
            self.ground_z = float(ground_z)

    def update(self, q: Sequence[float], dq: Sequence[float], tau: Sequence[float] | None) -> tuple[bool, bool]:
        """Advance one tick with the torso-base state and the joint torques last commanded (4, or
        None when unknown: kinematics only). Returns (front, hind) contact."""
        r, th = self.robot, self.th
        q_tor, w_tor = q[2], dq[2]
        ct, st = math.cos(q_tor), math.sin(q_tor)
        alpha = self.dt / (self.dt + th.velocity_tau_s)
        for i, (sgn, ih) in enumerate(((1.0, 3), (-1.0, 5))):
            a1 = q_tor + q[ih]
            a2 = a1 + q[ih + 1]
            c1, s1 = math.cos(a1), math.sin(a1)
            c2, s2 = r.l2 * math.cos(a2), r.l2 * math.sin(a2)
            x, z = r.l1 * c1 + c2, r.l1 * s1 + s2
            wh = w_tor + dq[ih]
            vz_leg = x * wh + c2 * dq[ih + 1]
            h = q[1] + sgn * r.l0h * st + z - self.ground_z
            vz = dq[1] + sgn * r.l0h * ct * w_tor + vz_leg
            self.vz[i] += alpha * (vz - self.vz[i])
            self.height[i] = h
            load = 0.0
            if tau is not None:
                # F = -J^-T (tau - tau_weight), J = ((-z, -s2), (x, c2)); only its z component. The
                # leg's weight is carried by the torques only while it stands (in the air the leg
                # falls with the body), so it is removed only then.
                th_, tk_ = tau[2 * i], tau[2 * i + 1]
                if self.contact[i]:
                    gh, gk = leg_weight_torques(r, q_tor, q[ih], q[ih + 1])
                    th_, tk_ = th_ - gh, tk_ - gk
                load = _vertical_force(x, z, c2, s2, th_, tk_)
            self.load[i] = load
            down = self.contact[i]
            if down:
                # the load is left out here: it is estimated from the torques the controller commands,
                # which push on the ground whenever the law believes the foot is down
                if h > th.release_height_m or (h > th.touch_height_m and self.vz[i] > th.stop_speed_m_s):
                    down = False
            elif ((h <= th.touch_height_m and self.vz[i] > -th.stop_speed_m_s)
                  or (h <= th.loaded_height_m and load > th.load_n and abs(self.vz[i]) < th.stop_speed_m_s)):
                down = True
            self.contact[i] = down
        return self.contact[0], self.contact[1]
