"""Bridge safety (ROS-free): whatever the controller sends, the joints get safe torques.

One function per concern; :class:`Supervisor` composes them and is what the bridge node and
:class:`hw_bridge.lockstep.LockstepSim` use. Everything is evaluated on every step, so each check
acts within one control period (the torque of the very next step).

* :func:`validate_command` — finite values, known mode, ``0 <= kp <= kp_max``,
  ``0 <= kd <= kd_max``, ``|position| <= 100 rad``, ``|velocity| <= 1e4 rad/s``, 4 values per
  array. Huge but finite efforts are *not* rejected: they are clamped. A rejected command replaces
  the held one: damping until a fresh valid command (no zero-order hold of an older command).
* :func:`command_torque` — ``tau_j = effort_j + kp_j (position_j − q_j) + kd_j (velocity_j − dq_j)``.
* :func:`damping_torque` — ``tau_j = −kd_safe dq_j`` (damping mode, timeouts, e-stop, faults).
* :func:`joint_limit_guard` — **choice**: a virtual spring-damper wall inside the joint range.
  Within ``limit_margin`` of a range limit the guard adds
  ``−limit_kp · depth − limit_kd · (outward velocity)`` (restoring, and it damps only motion
  towards the limit); past the limit itself the commanded torque component pushing further out
  is also zeroed. It is inactive in the rest of the range, so plans that use the whole range are
  not altered until the last ``limit_margin``. Ticks where it acted are counted.
* :func:`clamp_torque` — ``±torque_limit`` per joint (non-finite results become 0); clamped joint
  torques are counted.
* :func:`command_timed_out` — command age against ``command_timeout_s``.
* E-stop latch and driver faults: :meth:`Supervisor.engage_estop` (damping until
  :meth:`Supervisor.release_estop`), :meth:`Supervisor.set_fault` (damping + error state until
  :meth:`Supervisor.clear_fault`, i.e. a reset).

Priorities when several apply: fault > e-stop > no valid command / timeout > command mode DAMPING
> command. States (``BridgeStatus.state``): ``ok``, ``damping``, ``estop``, ``fault``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Optional, Sequence

__all__ = [
    "STATE_OK", "STATE_DAMPING", "STATE_ESTOP", "STATE_FAULT",
    "MODE_TORQUE", "MODE_DAMPING",
    "SafetyConfig", "Command",
    "validate_command", "command_torque", "damping_torque", "joint_limit_guard",
    "clamp_torque", "command_timed_out", "Supervisor",
]

STATE_OK = "ok"
STATE_DAMPING = "damping"
STATE_ESTOP = "estop"
STATE_FAULT = "fault"
MODE_TORQUE = 0    # = JointCommand.MODE_TORQUE
MODE_DAMPING = 1   # = JointCommand.MODE_DAMPING
MAX_POSITION = 100.0     # [rad] |position target| accepted
MAX_VELOCITY = 1.0e4     # [rad/s] |velocity target| accepted
NJ = 4


@dataclass(frozen=True)
class SafetyConfig:
    """Limits and gains of the safety layer. ``lower``/``upper``: joint ranges (q_F1, q_F2, q_H1, q_H2)."""

    torque_limit: float = 10.0          # [N m]
    kd_safe: float = 0.5                # [N m s/rad] damping gain
    lower: tuple = (-3.14159, -2.96706, -3.14159, -2.96706)
    upper: tuple = (0.52360, -0.08727, 0.52360, -0.08727)
    limit_margin: float = 0.03          # [rad] guard zone inside each range limit
    limit_kp: float = 30.0              # [N m/rad] guard spring
    limit_kd: float = 0.3               # [N m s/rad] guard damper (outward motion only)
    kp_max: float = 1000.0              # [N m/rad]
    kd_max: float = 10.0                # [N m s/rad]
    command_timeout_s: float = 0.25     # [s]

    @classmethod
    def from_params(cls, params=None, **overrides) -> "SafetyConfig":
        """Torque limit and joint ranges from RobotParams (default ``config/robot.yaml``), the
        rest from ``overrides`` (e.g. the bridge parameters)."""
        if params is None:
            from bezier_leap.robot_params import load_robot_params
            params = load_robot_params()
        (hl, hu), (kl, ku) = params.hip_range, params.knee_range
        base = cls(torque_limit=float(params.torque_limit), lower=(hl, kl, hl, kl), upper=(hu, ku, hu, ku))
        return replace(base, **overrides) if overrides else base


class Command:
    """A joint command (ROS-free mirror of ``JointCommand``): per joint (q_F1, q_F2, q_H1, q_H2)
    ``effort`` [N m], ``position`` [rad], ``velocity`` [rad/s], ``kp``, ``kd``; ``mode``;
    ``stamp_ns`` = stamp of the state it answers; ``sequence``."""

    __slots__ = ("mode", "effort", "position", "velocity", "kp", "kd", "stamp_ns", "sequence")

    def __init__(self, effort: Sequence[float] = (0.0,) * NJ, position: Sequence[float] = (0.0,) * NJ,
                 velocity: Sequence[float] = (0.0,) * NJ, kp: Sequence[float] = (0.0,) * NJ,
                 kd: Sequence[float] = (0.0,) * NJ, mode: int = MODE_TORQUE, stamp_ns: int = 0,
                 sequence: int = 0):
        self.mode = mode
        self.effort = effort
        self.position = position
        self.velocity = velocity
        self.kp = kp
        self.kd = kd
        self.stamp_ns = stamp_ns
        self.sequence = sequence

    def __repr__(self) -> str:
        return (f"Command(mode={self.mode}, effort={list(self.effort)}, kp={list(self.kp)}, kd={list(self.kd)}, "
                f"stamp_ns={self.stamp_ns}, sequence={self.sequence})")


# ----------------------------------------------------------------------------- the checks

def validate_command(cmd: Command, cfg: SafetyConfig) -> Optional[str]:
    """None if the command may be applied, else the reason it is rejected."""
    if cmd.mode != MODE_TORQUE and cmd.mode != MODE_DAMPING:
        return f"unknown mode {cmd.mode!r}"
    names = ("effort", "position", "velocity", "kp", "kd")
    arrays = (cmd.effort, cmd.position, cmd.velocity, cmd.kp, cmd.kd)
    try:
        lengths = [len(a) for a in arrays]
        if lengths != [NJ] * 5:
            return f"array lengths: expected 4 values per field, got {dict(zip(names, lengths))}"
        vals = (*cmd.effort, *cmd.position, *cmd.velocity, *cmd.kp, *cmd.kd)
        finite = math.isfinite(math.fsum(vals))   # fast path: fsum of finite values stays finite
    except (ValueError, OverflowError):           # inf - inf, or an intermediate overflow, in fsum
        finite = False
    except TypeError as exc:
        return f"malformed command: {exc}"
    if not finite:
        for name, a in zip(names, arrays):
            for j, x in enumerate(a):
                if not math.isfinite(x):
                    return f"non-finite {name}[{j}] = {x}"
    kp, kd = cmd.kp, cmd.kd
    if min(kp) < 0.0 or max(kp) > cfg.kp_max or min(kd) < 0.0 or max(kd) > cfg.kd_max:
        for name, a, hi in (("kp", kp, cfg.kp_max), ("kd", kd, cfg.kd_max)):
            for j, x in enumerate(a):
                if not (0.0 <= x <= hi):
                    return f"{name}[{j}] = {x} outside [0, {hi}]"
    if max(map(abs, cmd.position)) > MAX_POSITION:
        return f"|position| = {max(map(abs, cmd.position))} > {MAX_POSITION} rad"
    if max(map(abs, cmd.velocity)) > MAX_VELOCITY:
        return f"|velocity| = {max(map(abs, cmd.velocity))} > {MAX_VELOCITY} rad/s"
    return None


def command_torque(cmd: Command, q: Sequence[float], dq: Sequence[float]) -> list:
    """The JointCommand law ``effort + kp (position − q) + kd (velocity − dq)`` (before clamps)."""
    e, p, v, kp, kd = cmd.effort, cmd.position, cmd.velocity, cmd.kp, cmd.kd
    return [e[j] + kp[j] * (p[j] - q[j]) + kd[j] * (v[j] - dq[j]) for j in range(NJ)]


def damping_torque(dq: Sequence[float], kd_safe: float) -> list:
    """``−kd_safe dq`` per joint."""
    return [-kd_safe * dq[0], -kd_safe * dq[1], -kd_safe * dq[2], -kd_safe * dq[3]]


def joint_limit_guard(tau: list, q: Sequence[float], dq: Sequence[float], cfg: SafetyConfig) -> tuple:
    """Apply the joint-limit wall (see the module docstring). Returns ``(tau, acted)``; ``tau`` is
    modified in place."""
    acted = False
    margin, kp, kd = cfg.limit_margin, cfg.limit_kp, cfg.limit_kd
    lo, hi = cfg.lower, cfg.upper
    for j in range(NJ):
        qj = q[j]
        depth = qj - (hi[j] - margin)
        if depth > 0.0:                     # near/past the upper limit: push down
            acted = True
            if qj >= hi[j] and tau[j] > 0.0:
                tau[j] = 0.0
            tau[j] -= kp * depth + (kd * dq[j] if dq[j] > 0.0 else 0.0)
            continue
        depth = (lo[j] + margin) - qj
        if depth > 0.0:                     # near/past the lower limit: push up
            acted = True
            if qj <= lo[j] and tau[j] < 0.0:
                tau[j] = 0.0
            tau[j] += kp * depth - (kd * dq[j] if dq[j] < 0.0 else 0.0)
    return tau, acted


def clamp_torque(tau: list, limit: float) -> tuple:
    """Clamp each torque to ``[−limit, limit]`` in place; non-finite values become 0. Returns
    ``(tau, number of joints clamped)``."""
    n = 0
    for j in range(NJ):
        t = tau[j]
        if t > limit:
            tau[j] = limit
            n += 1
        elif t < -limit:
            tau[j] = -limit
            n += 1
        elif t != t:  # NaN
            tau[j] = 0.0
            n += 1
    return tau, n


def command_timed_out(command_time: Optional[float], now: float, timeout: float) -> bool:
    """True if no valid command was received, or the last one is older than ``timeout`` [s]."""
    return command_time is None or (now - command_time) > timeout


# ----------------------------------------------------------------------------- composition

@dataclass
class Counters:
    commands_accepted: int = 0
    commands_rejected: int = 0
    torque_clamps: int = 0
    joint_limit_hits: int = 0
    timeouts: int = 0


class Supervisor:
    """Composes the checks into the torque of each step and the bridge's safety state.

    Typical use (per step)::

        sup.submit(cmd, now)            # when a command arrives (validates it)
        tau = sup.torque(q4, dq4, now)  # the torque to apply this step (now=None: no timeout check)

    ``state`` / ``reason`` give the BridgeStatus state and fault text; ``counters`` the counts;
    ``changed()`` tells whether the state changed since the previous call.
    """

    def __init__(self, cfg: SafetyConfig):
        self.cfg = cfg
        self.counters = Counters()
        self.command: Optional[Command] = None
        self.command_time: Optional[float] = None
        self.estop = False
        self.fault = ""              # driver fault text, "" if none
        self.state = STATE_DAMPING
        self.reason = "no command yet"
        self._damping_reason = "no command yet"
        self._last_state = (None, None)
        self.last_tau = [0.0] * NJ

    # --- inputs
    def submit(self, cmd: Command, now: Optional[float] = None) -> Optional[str]:
        """Validate and hold ``cmd``. Returns None if accepted, else the rejection reason (the held
        command is dropped: damping until a fresh valid one)."""
        why = validate_command(cmd, self.cfg)
        if why is None:
            self.command = cmd
            self.command_time = now
            self.counters.commands_accepted += 1
            return None
        self.counters.commands_rejected += 1
        self.command = None
        self._damping_reason = "command rejected: " + why
        return why

    def declare_timeout(self, reason: str = "command timeout") -> None:
        """Drop the held command (damping until a fresh valid one); counted once per timeout."""
        if self.command is not None or not self._damping_reason.startswith("command timeout"):
            self.counters.timeouts += 1
        self.command = None
        self._damping_reason = reason

    def engage_estop(self) -> None:
        self.estop = True

    def release_estop(self) -> None:
        self.estop = False

    def set_fault(self, reason: str) -> None:
        if not self.fault:
            self.fault = reason or "driver fault"

    def clear_fault(self) -> None:
        self.fault = ""

    def drop_command(self, reason: str) -> None:
        """Forget the held command (e.g. after a reset) without counting a timeout."""
        self.command = None
        self._damping_reason = reason

    # --- the torque of one step
    def damping(self, dq: Sequence[float]) -> list:
        tau, n = clamp_torque(damping_torque(dq, self.cfg.kd_safe), self.cfg.torque_limit)
        self.counters.torque_clamps += n
        return tau

    def torque(self, q: Sequence[float], dq: Sequence[float], now: Optional[float] = None) -> list:
        """Torques (4) for this step from the held command and the safety state; updates
        ``state``/``reason``. ``q``/``dq``: the 4 joints. ``now``: enables the command timeout."""
        cfg = self.cfg
        if self.fault:
            self.state, self.reason = STATE_FAULT, self.fault
            tau = self.damping(dq)
        elif self.estop:
            self.state, self.reason = STATE_ESTOP, "e-stop"
            tau = self.damping(dq)
        else:
            cmd = self.command
            if cmd is not None and now is not None and (now - self.command_time) > cfg.command_timeout_s:
                self.declare_timeout()
                cmd = None
            if cmd is None:
                self.state, self.reason = STATE_DAMPING, self._damping_reason
                tau = self.damping(dq)
            elif cmd.mode == MODE_DAMPING:
                self.state, self.reason = STATE_OK, ""
                tau = self.damping(dq)
            else:
                self.state, self.reason = STATE_OK, ""
                tau = command_torque(cmd, q, dq)
                tau, hit = joint_limit_guard(tau, q, dq, cfg)
                if hit:
                    self.counters.joint_limit_hits += 1
                tau, n = clamp_torque(tau, cfg.torque_limit)
                self.counters.torque_clamps += n
        self.last_tau = tau
        return tau

    def update_state(self) -> None:
        """Refresh ``state``/``reason`` without computing a torque (e.g. while paused)."""
        if self.fault:
            self.state, self.reason = STATE_FAULT, self.fault
        elif self.estop:
            self.state, self.reason = STATE_ESTOP, "e-stop"
        elif self.command is None:
            self.state, self.reason = STATE_DAMPING, self._damping_reason
        else:
            self.state, self.reason = STATE_OK, ""

    def changed(self) -> bool:
        """True if ``(state, reason)`` differs from the previous call's."""
        cur = (self.state, self.reason)
        if cur != self._last_state:
            self._last_state = cur
            return True
        return False

    def command_age(self, now: float) -> float:
        """[s] age of the held valid command (inf if none)."""
        return math.inf if self.command_time is None or self.command is None else now - self.command_time
