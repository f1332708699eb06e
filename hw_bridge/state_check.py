"""Plausibility of the states a remote driver reports, checked before anything is published
(ROS-free).

A state from the wire is authenticated (the MAC) but not necessarily sane: a faulty encoder, a
firmware bug or a misconfigured simulator can still send NaN, absurd rates or a clock that jumps.
:class:`StateEnvelope` bounds the values (finite, joints inside their range plus a margin, rates
and torques below their envelopes, the torso inside a box); :class:`StampCheck` bounds the time
stamps (monotonic; a simulated driver's clock consistent with its step counter and with what the
host asked for; a real driver's clock advancing like the host's). A violation is a driver fault
for the caller (:class:`hw_bridge.udp_driver.UdpDriver`): the state is dropped, the bridge damps
and reports it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import chain
from typing import Optional, Sequence

from bezier_leap.robot_params import RobotParams

__all__ = ["StateEnvelope", "StampCheck", "DRIFT"]

_NAMES = ("root_x", "root_z", "root_pitch", "q_F1", "q_F2", "q_H1", "q_H2")
DRIFT = 1e-3     # relative clock drift allowed between a real driver and the host (1000 ppm)
_TRUTH_BOUND = 1e6   # |value| of any ground-truth number (m, m/s, rad, N): finite and not absurd


@dataclass(frozen=True)
class StateEnvelope:
    """Bounds of one state, torso base (``_NAMES`` order). ``lo``/``hi``: positions [m, rad];
    ``vmax``: rates [m/s, rad/s]; ``tau_max``: joint torques [N m]. NaN fails every bound."""

    lo: tuple
    hi: tuple
    vmax: tuple
    tau_max: float

    @classmethod
    def from_params(cls, params: RobotParams, joint_margin: float = 0.5, max_joint_velocity: float = 300.0,
                    max_base_excursion: float = 50.0, max_base_speed: float = 20.0,
                    max_pitch_turns: float = 4.0, torque_factor: float = 2.0) -> "StateEnvelope":
        """Joints: ``config/robot.yaml`` ranges widened by ``joint_margin`` [rad] (a simulated
        joint limit is soft, an encoder reads a little past a hard stop), rates up to
        ``max_joint_velocity`` [rad/s]; torso centre within ±``max_base_excursion`` [m], its
        speed up to ``max_base_speed`` [m/s], pitch within ±``max_pitch_turns`` turns and its rate
        up to ``max_joint_velocity``; torques up to ``torque_factor`` × the torque limit (a
        measured torque overshoots the commanded clamp a little)."""
        (h_lo, h_hi), (k_lo, k_hi) = params.hip_range, params.knee_range
        m = float(joint_margin)
        pitch = 2.0 * math.pi * float(max_pitch_turns)
        e = float(max_base_excursion)
        lo = (-e, -e, -pitch, h_lo - m, k_lo - m, h_lo - m, k_lo - m)
        hi = (e, e, pitch, h_hi + m, k_hi + m, h_hi + m, k_hi + m)
        v = float(max_base_speed)
        w = float(max_joint_velocity)
        return cls(lo, hi, (v, v, w, w, w, w, w), float(torque_factor) * float(params.torque_limit))

    def __post_init__(self):
        # the 18 bounds in one flat pair of tuples: the common (plausible) case is one loop
        t = self.tau_max
        object.__setattr__(self, "_lo", (*self.lo, *(-w for w in self.vmax), -t, -t, -t, -t))
        object.__setattr__(self, "_hi", (*self.hi, *self.vmax, t, t, t, t))

    def check(self, position: Sequence[float], velocity: Sequence[float], torque: Sequence[float]) -> Optional[str]:
        """None if the state is inside the envelope, else what is not."""
        for x, a, b in zip(chain(position, velocity, torque), self._lo, self._hi):
            if not a <= x <= b:       # also false for NaN
                return self._explain(position, velocity, torque)
        return None

    def _explain(self, position: Sequence[float], velocity: Sequence[float], torque: Sequence[float]) -> str:
        for i, (x, a, b) in enumerate(zip(position, self.lo, self.hi)):
            if not a <= x <= b:       # also false for NaN
                return f"position {_NAMES[i]} = {x!r} outside [{a:.4g}, {b:.4g}]"
        for i, (x, w) in enumerate(zip(velocity, self.vmax)):
            if not -w <= x <= w:
                return f"velocity {_NAMES[i]} = {x!r} outside ±{w:.4g}"
        t = self.tau_max
        for i, x in enumerate(torque):
            if not -t <= x <= t:
                return f"torque {_NAMES[3 + i]} = {x!r} N m outside ±{t:.4g}"
        return "outside the envelope"

    @staticmethod
    def check_truth(values: Sequence[float]) -> Optional[str]:
        """None if every ground-truth number is finite and not absurd."""
        b = _TRUTH_BOUND
        # C-level fast path: a NaN or an infinity makes the sum non-finite, the bound takes the rest
        if math.isfinite(sum(values)) and max(map(abs, values)) <= b:
            return None
        for x in values:
            if not -b <= x <= b:
                return f"ground truth value {x!r} not finite or beyond ±{b:g}"
        return "ground truth not finite"


class StampCheck:
    """Time stamps of one session's states (all in ns).

    Every driver: stamps never decrease (a resent state repeats its stamp). A simulated driver
    (stamps = simulation time): between states of one reset epoch the stamp advances exactly
    ``timestep_ns`` per step counted; lockstep: since the handshake by at most one step per
    stepping datagram (COMMAND, RESET) the host sent in the session (a cumulative bound: resends
    and reordering cannot break it); real time: no faster than the host's clock
    (+ ``tolerance_ns``). A real driver (its own clock, any epoch): its clock's advance since the
    handshake equals the host's within ``tolerance_ns`` + :data:`DRIFT` × elapsed.
    """

    def __init__(self, simulated: bool, lockstep: bool, timestep_ns: int, tolerance_ns: int,
                 anchor_driver_ns: int, anchor_host_ns: int):
        self.simulated = bool(simulated)
        self.lockstep = bool(lockstep)
        self.dt = int(timestep_ns)
        self.tol = int(tolerance_ns)
        self.anchor_driver = int(anchor_driver_ns)
        self.anchor_host = int(anchor_host_ns)
        self.last_stamp: Optional[int] = None
        self.last_step = 0

    def check(self, stamp: int, step: int, reset_ack: bool, host_ns: int, stepping_sent: int,
              reset_sent: bool) -> Optional[str]:
        """None if ``stamp``/``step`` are consistent, else why not. ``host_ns``: the host's clock
        at reception; ``stepping_sent``: COMMAND + RESET datagrams sent in this session;
        ``reset_sent``: a RESET was sent and no reset state has been seen since."""
        last = self.last_stamp if self.last_stamp is not None else self.anchor_driver
        if stamp < last:
            return f"stamp went back by {(last - stamp) * 1e-9:.9f} s"
        d = stamp - last
        host_elapsed = host_ns - self.anchor_host
        if self.simulated:
            run = stamp - self.anchor_driver
            if self.lockstep and run > stepping_sent * self.dt:
                return (f"simulation time advanced {run * 1e-9:.6f} s on {stepping_sent} stepping datagram(s) "
                        f"of {self.dt * 1e-9:g} s")
            if not self.lockstep and stamp - self.anchor_driver > host_elapsed + self.tol:
                return (f"simulation time ran {(stamp - self.anchor_driver - host_elapsed) * 1e-9:.3f} s ahead "
                        f"of the host clock")
            if self.last_stamp is not None:
                if reset_ack or step < self.last_step:
                    if step != 0 and reset_ack:
                        return f"reset state with step {step} (expected 0)"
                    if not reset_ack and not reset_sent:
                        return f"step counter went back from {self.last_step} to {step} without a reset"
                elif d != (step - self.last_step) * self.dt:
                    return (f"stamp advanced {d * 1e-9:.9f} s over {step - self.last_step} step(s) of "
                            f"{self.dt * 1e-9:g} s")
            return None
        drift = self.tol + int(DRIFT * max(host_elapsed, 0))
        off = (stamp - self.anchor_driver) - host_elapsed
        if abs(off) > drift:
            return (f"driver clock {'ahead of' if off > 0 else 'behind'} the host clock by {abs(off) * 1e-9:.3f} s "
                    f"(tolerance {drift * 1e-9:.3f} s)")
        return None

    def commit(self, stamp: int, step: int) -> None:
        """Record an accepted state."""
        self.last_stamp = int(stamp)
        self.last_step = int(step)
