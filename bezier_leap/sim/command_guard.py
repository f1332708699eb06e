"""The command guard: whatever the controller sends, the joints get safe torques (ROS-free).

One function per concern — :func:`validate_command`, :func:`command_torque`,
:func:`damping_torque`, :func:`joint_limit_guard`, :func:`clamp_torque`,
:func:`command_timed_out` — and :class:`CommandGuard`, which composes them with the e-stop latch
and driver faults into the torque of each step. The bridge node and
:class:`~bezier_leap.sim.lockstep.LockstepSim` both use it; :func:`load_guard_config` gives the
limits of ``config/robot.yaml`` and the gains of ``config/bridge.yaml``. The rules and their
priorities: ``docs/simulation.md``.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import yaml

from bezier_leap.command import MODE_DAMPING, MODE_TORQUE, ActuatorCommand, JointGains, joint_law
from bezier_leap.robot_params import RobotParams, config_dir, load_robot_params

__all__ = [
    "STATE_OK", "STATE_DAMPING", "STATE_ESTOP", "STATE_IDLE", "STATE_FAULT",
    "MODE_TORQUE", "MODE_DAMPING",
    "GuardConfig", "GuardCounters", "CommandGuard",
    "validate_command", "command_torque", "damping_torque", "joint_limit_guard",
    "clamp_torque", "command_timed_out",
    "BRIDGE_NODE", "BRIDGE_GUARD_PARAMS", "bridge_config_path", "read_bridge_parameters",
    "guard_overrides", "load_guard_config",
]

# guard states (BridgeStatus.state)
STATE_OK = "ok"
STATE_DAMPING = "damping"
STATE_ESTOP = "estop"
STATE_IDLE = "idle"      # e-stop released, not re-armed: damping, commands are not applied
STATE_FAULT = "fault"
MAX_POSITION = 100.0     # [rad] |position target| accepted
MAX_VELOCITY = 1.0e4     # [rad/s] |velocity target| accepted
NJ = 4
IDLE_REASON = "idle: e-stop released; arm to apply commands again"


@dataclass(frozen=True)
class GuardConfig:
    """Limits and gains of the guard. ``lower``/``upper``: joint ranges (q_F1, q_F2, q_H1, q_H2) [rad].

    The defaults of the gains are those of the bridge parameters (``config/bridge.yaml``).
    """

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
    def from_params(cls, params: Optional[RobotParams] = None, **overrides: Any) -> "GuardConfig":
        """Torque limit and joint ranges from RobotParams (default ``config/robot.yaml``), the
        rest from ``overrides`` (e.g. :func:`guard_overrides` of the bridge parameters)."""
        if params is None:
            params = load_robot_params()
        (hl, hu), (kl, ku) = params.hip_range, params.knee_range
        base = cls(torque_limit=float(params.torque_limit), lower=(hl, kl, hl, kl), upper=(hu, ku, hu, ku))
        return replace(base, **overrides) if overrides else base


# ----------------------------------------------------------------------------- the checks

def validate_command(cmd: ActuatorCommand, cfg: GuardConfig) -> Optional[str]:
    """None if the command may be applied, else the reason it is rejected.

    Accepted: a known mode, 4 finite values per array, ``0 <= kp <= kp_max``,
    ``0 <= kd <= kd_max``, ``|position| <= MAX_POSITION``, ``|velocity| <= MAX_VELOCITY``. Huge but
    finite efforts are not rejected: :func:`clamp_torque` clamps them.
    """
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


def command_torque(cmd: ActuatorCommand, q: Sequence[float], dq: Sequence[float],
                   stamp_ns: Optional[int] = None) -> list:
    """The JointCommand law ``effort + kp (position + velocity·a − q) + kd (velocity − dq)`` of
    ``cmd`` (:func:`~bezier_leap.command.joint_law`; before clamps) on joint positions ``q`` and rates
    ``dq`` (4 each) measured at ``stamp_ns`` [ns, the clock of the command's ``stamp_ns``]: the
    position target has advanced at the velocity target since the command's state (None: no
    advance)."""
    age_s = 0.0 if stamp_ns is None else (stamp_ns - cmd.stamp_ns) * 1e-9
    return joint_law(cmd.effort, cmd.position, cmd.velocity, cmd.kp, cmd.kd, q, dq, age_s)


def damping_torque(dq: Sequence[float], kd_safe: float) -> list:
    """``−kd_safe dq`` per joint."""
    return [-kd_safe * dq[0], -kd_safe * dq[1], -kd_safe * dq[2], -kd_safe * dq[3]]


def joint_limit_guard(tau: list, q: Sequence[float], dq: Sequence[float], cfg: GuardConfig) -> tuple:
    """Apply the joint-limit wall to ``tau`` (4, modified in place) at joint positions ``q`` and
    rates ``dq`` (4). Returns ``(tau, acted)``.

    Within ``limit_margin`` of a range limit (and past it) the commanded torque component pushing
    towards the limit is zeroed and the guard adds ``−limit_kp · depth − limit_kd · (outward
    velocity)`` (restoring; it damps only motion towards the limit): inside the zone the joint
    gets at most the guard's own restoring torque in the outward direction, never the command's.
    A commanded torque pulling away from the limit passes unchanged. It is inactive in the rest
    of the range, so plans that use the whole range are not altered until the last
    ``limit_margin``.
    """
    acted = False
    margin, kp, kd = cfg.limit_margin, cfg.limit_kp, cfg.limit_kd
    lo, hi = cfg.lower, cfg.upper
    for j in range(NJ):
        qj = q[j]
        depth = qj - (hi[j] - margin)
        if depth > 0.0:                     # near/past the upper limit: push down
            acted = True
            if tau[j] > 0.0:
                tau[j] = 0.0
            tau[j] -= kp * depth + (kd * dq[j] if dq[j] > 0.0 else 0.0)
            continue
        depth = (lo[j] + margin) - qj
        if depth > 0.0:                     # near/past the lower limit: push up
            acted = True
            if tau[j] < 0.0:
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
class GuardCounters:
    """What the guard did since it was built."""

    commands_accepted: int = 0
    commands_rejected: int = 0
    torque_clamps: int = 0
    joint_limit_hits: int = 0
    timeouts: int = 0
    commands_ignored: int = 0   # commands that arrived during an e-stop or while idle (not applied)


class CommandGuard:
    """Composes the checks into the torque of each step and the bridge's guard state.

    Typical use (per step)::

        guard.submit(cmd, now)                  # when a command arrives (validates it)
        tau = guard.torque(q4, dq4, now)        # the torque to apply this step (now=None: no timeout check)
        guard.command_driver(driver, q4, dq4)   # or: the same, written to a driver

    ``state`` / ``reason`` give the BridgeStatus state and fault text; ``counters`` the counts;
    ``changed()`` tells whether the state changed since the previous call.
    """

    def __init__(self, cfg: GuardConfig, delay_steps: int = 0):
        self.cfg = cfg
        self.counters = GuardCounters()
        self.command: Optional[ActuatorCommand] = None
        self.command_time: Optional[float] = None
        self.estop = False
        self.idle = False            # e-stop released, not re-armed: commands are not applied
        self.idle_reason = IDLE_REASON
        self.fault = ""              # driver fault text, "" if none
        self.state = STATE_DAMPING
        self.reason = "no command yet"
        self._damping_reason = "no command yet"
        self._last_state = (None, None)
        self.last_tau = [0.0] * NJ
        #: the command path's latency in steps (a simulated world's, 0 on a real one): a submitted
        #: command reaches the guard at the ``delay_steps``-th :meth:`torque` after it
        self.delay_steps = int(delay_steps)
        self._in_transit: deque = deque()     # [steps to go, command] in the order sent

    # --- inputs
    def submit(self, cmd: ActuatorCommand, now: Optional[float] = None) -> Optional[str]:
        """Validate and hold ``cmd``. Returns None if accepted, else the rejection reason (the held
        command is dropped: damping until a fresh valid one). During an e-stop or while idle the
        command is not held (counted in ``commands_ignored``) and the reason says so.

        With ``delay_steps`` > 0 the command is in transit first: it is judged when it arrives
        (the same rules, with the time of its arrival), and the return value is the judgement it
        would get now."""
        if self.delay_steps > 0:
            self._in_transit.append([self.delay_steps, cmd])
            return self._not_applied() or validate_command(cmd, self.cfg)
        return self._receive(cmd, now)

    def _not_applied(self) -> Optional[str]:
        """Why no command is applied now (e-stop, idle), else None."""
        if self.estop or self.idle:
            return "e-stop engaged: commands are not applied" if self.estop else self.idle_reason
        return None

    def _receive(self, cmd: ActuatorCommand, now: Optional[float]) -> Optional[str]:
        why = self._not_applied()
        if why is not None:
            self.counters.commands_ignored += 1
            return why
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

    def refuse(self) -> None:
        """Count a command refused before validation (e.g. stale or out of sequence); the held
        command stays."""
        self.counters.commands_rejected += 1

    def declare_timeout(self, reason: str = "command timeout") -> None:
        """Drop the held command (damping until a fresh valid one); counted once per timeout."""
        if self.command is not None or not self._damping_reason.startswith("command timeout"):
            self.counters.timeouts += 1
        self.command = None
        self._damping_reason = reason

    def engage_estop(self) -> None:
        """Latch the e-stop: the held command is dropped, damping until released and re-armed."""
        self.estop = True
        self._in_transit.clear()
        self.command = None
        self._damping_reason = "e-stop: waiting to be re-armed"

    def release_estop(self) -> None:
        """Release the e-stop: the guard goes idle (damping, commands not applied) until :meth:`arm`.
        Releasing a guard that is not e-stopped changes nothing."""
        if self.estop:
            self.estop = False
            if not self.idle:
                self.idle_reason = IDLE_REASON
            self.idle = True
            self.command = None

    def arm_refused(self) -> Optional[str]:
        """Why :meth:`arm` would be refused now (a driver fault, an engaged e-stop), else None."""
        if self.fault:
            return f"driver fault: {self.fault} (reset first)"
        if self.estop:
            return "e-stop engaged: release it first"
        return None

    def arm(self) -> Optional[str]:
        """Leave the idle state: commands are applied again (the first valid one after this; damping
        until it arrives). None, or why arming is refused (:meth:`arm_refused`)."""
        why = self.arm_refused()
        if why is not None:
            return why
        self.idle = False
        self.command = None
        self._damping_reason = "armed: waiting for a command"
        return None

    def disarm(self, reason: str = IDLE_REASON) -> None:
        """Go idle (damping, commands not applied) until :meth:`arm`; ``reason`` is the state's
        text meanwhile."""
        self.idle = True
        self.idle_reason = reason
        self._in_transit.clear()
        self.command = None
        self._damping_reason = reason

    def set_fault(self, reason: str) -> None:
        if not self.fault:
            self.fault = reason or "driver fault"

    def clear_fault(self) -> None:
        self.fault = ""

    def drop_command(self, reason: str) -> None:
        """Forget the held command (e.g. after a reset) without counting a timeout."""
        self._in_transit.clear()
        self.command = None
        self._damping_reason = reason

    # --- the torque of one step
    def damping(self, dq: Sequence[float]) -> list:
        """Clamped ``−kd_safe dq`` (4) for the joint rates ``dq`` (counted clamps)."""
        tau, n = clamp_torque(damping_torque(dq, self.cfg.kd_safe), self.cfg.torque_limit)
        self.counters.torque_clamps += n
        return tau

    def torque(self, q: Sequence[float], dq: Sequence[float], now: Optional[float] = None,
               stamp_ns: Optional[int] = None) -> list:
        """Torques (4) for this step from the held command and the guard state; updates
        ``state``/``reason``. ``q``/``dq``: the 4 joints. ``now``: enables the command timeout.
        ``stamp_ns``: when ``q``/``dq`` were measured, on the clock of the commands' stamps (the
        command's position target advances to it, :func:`command_torque`; None: no advance).

        Priorities: fault > e-stop > idle > no valid command or timed out > command mode DAMPING
        > command; all but the last give the clamped ``−kd_safe dq``.
        """
        cfg = self.cfg
        if self._in_transit:
            self._deliver(now)
        if self.fault:
            self.state, self.reason = STATE_FAULT, self.fault
            tau = self.damping(dq)
        elif self.estop:
            self.state, self.reason = STATE_ESTOP, "e-stop"
            tau = self.damping(dq)
        elif self.idle:
            self.state, self.reason = STATE_IDLE, self.idle_reason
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
                tau = command_torque(cmd, q, dq, stamp_ns)
                tau, hit = joint_limit_guard(tau, q, dq, cfg)
                if hit:
                    self.counters.joint_limit_hits += 1
                tau, n = clamp_torque(tau, cfg.torque_limit)
                self.counters.torque_clamps += n
        self.last_tau = tau
        return tau

    def _deliver(self, now: Optional[float]) -> None:
        """One step of the commands in transit: those that arrive now are received in order."""
        transit = self._in_transit
        while transit and transit[0][0] <= 0:
            self._receive(transit.popleft()[1], now)
        for item in transit:
            item[0] -= 1

    def command_driver(self, driver, q: Sequence[float], dq: Sequence[float],
                       now: Optional[float] = None, stamp_ns: Optional[int] = None) -> list:
        """:meth:`torque` for this step written to ``driver`` (a :class:`~bezier_leap.sim.driver.Driver`)
        as a torque command, or as a damping command with ``kd_safe`` unless the state is ok and
        the held command a torque command.
        A held torque command with joint gains passes them on about ``q``/``dq``
        (:class:`~bezier_leap.command.JointGains`): a driver that steps on states of its own
        applies the command's stiffness and damping on them (the joint-limit guard and the
        clamp act at this call's rate). Returns the torques (4)."""
        tau = self.torque(q, dq, now, stamp_ns)
        cmd = self.command
        if self.state != STATE_OK or cmd is None or cmd.mode == MODE_DAMPING:
            # the same −kd_safe dq a driver that damps locally applies at its own rate
            driver.write_command(tau, MODE_DAMPING, self.cfg.kd_safe)
            return tau
        gains = None
        if any(cmd.kp) or any(cmd.kd):
            # the held command's stiffness and damping, about the state this torque is for
            gains = JointGains(q, dq, cmd.kp, cmd.kd)
        driver.write_command(tau, MODE_TORQUE, self.cfg.kd_safe, gains)
        return tau

    def update_state(self) -> None:
        """Refresh ``state``/``reason`` without computing a torque (e.g. while paused)."""
        if self.fault:
            self.state, self.reason = STATE_FAULT, self.fault
        elif self.estop:
            self.state, self.reason = STATE_ESTOP, "e-stop"
        elif self.idle:
            self.state, self.reason = STATE_IDLE, self.idle_reason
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


# ----------------------------------------------------------------------------- defaults from config/bridge.yaml

BRIDGE_NODE = "hw_bridge"
# The guard's knobs among the bridge parameters: parameter name -> GuardConfig field
# (``torque_limit`` too, but only when > 0: 0 means the limit of config/robot.yaml).
BRIDGE_GUARD_PARAMS = {
    "kd_safe": "kd_safe",
    "joint_limit_margin": "limit_margin",
    "joint_limit_kp": "limit_kp",
    "joint_limit_kd": "limit_kd",
    "kp_max": "kp_max",
    "kd_max": "kd_max",
    "command_timeout_s": "command_timeout_s",
}


def bridge_config_path() -> Path:
    """``config/bridge.yaml`` of the configuration directory (``robot_params.config_dir``)."""
    return config_dir() / "bridge.yaml"


def read_bridge_parameters(path: Optional[Path] = None) -> dict:
    """The ``hw_bridge.ros__parameters`` mapping of ``config/bridge.yaml`` (or ``path``) as written
    (not validated: ``hw_bridge.params`` checks names and ranges). A missing default file gives
    ``{}``. Raises ValueError if the section is not a mapping."""
    if path is None:
        try:
            path = bridge_config_path()
        except FileNotFoundError:
            return {}
        if not path.is_file():
            return {}
    data = yaml.safe_load(Path(path).read_text()) or {}
    section = data.get(BRIDGE_NODE, data.get("/" + BRIDGE_NODE, {})) or {}
    params = section.get("ros__parameters", {}) or {}
    if not isinstance(params, dict):
        raise ValueError(f"{path}: {BRIDGE_NODE}.ros__parameters must be a mapping")
    return params


def guard_overrides(values: Mapping[str, Any]) -> dict:
    """GuardConfig keyword arguments from bridge parameters (names of :data:`BRIDGE_GUARD_PARAMS`;
    the ones missing from ``values`` are left out)."""
    kw = {field: values[name] for name, field in BRIDGE_GUARD_PARAMS.items() if name in values}
    if values.get("torque_limit", 0.0) > 0.0:
        kw["torque_limit"] = values["torque_limit"]
    return kw


def load_guard_config(params: Optional[RobotParams] = None, path: Optional[Path] = None,
                      **overrides: Any) -> GuardConfig:
    """The guard the bridge runs with: torque limit and joint ranges of RobotParams (default
    ``config/robot.yaml``), gains, margins and timeout of ``config/bridge.yaml`` (or ``path``),
    then ``overrides`` (GuardConfig fields). Raises ValueError for a non-numeric value."""
    kw = {}
    for key, val in guard_overrides(read_bridge_parameters(path)).items():
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise ValueError(f"bridge parameter for the guard's {key}: expected a number, got {val!r}")
        kw[key] = float(val)
    kw.update(overrides)
    return GuardConfig.from_params(params, **kw)
