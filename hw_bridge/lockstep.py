"""In-process lockstep simulation: the MuJoCo driver + the bridge's safety, driven by direct calls.

This is the fast path for closed-loop tests and the in-process benchmark (no ROS, no sockets).
It applies exactly the same safety as the bridge node (:class:`hw_bridge.safety.Supervisor`:
validation, joint-limit guard, torque clamp, e-stop, optional command timeout on *sim* time).

API
---
::

    from hw_bridge.lockstep import LockstepSim
    from hw_bridge.safety import Command

    sim = LockstepSim(posture="crouch")      # MuJoCo, 0.25 ms step, reset to the posture
    s = sim.state()                          # RobotState of step k (torso base, see drivers.base)
    while s.t < 1.0:
        cmd = Command(effort=[...4...], kp=[...], kd=[...], position=[...], velocity=[...])
        sim.apply(cmd)                       # validated; returns None or the rejection reason
        s = sim.step()                       # one step with the held command -> state k+1

* ``LockstepSim(posture="crouch", driver=None, safety=None, params=None, ground_truth=False,
  command_timeout_s=None, kd_safe=None)`` — ``driver``: an opened or unopened
  :class:`~hw_bridge.drivers.base.Driver` (default a new MuJoCo driver); ``safety``: a
  :class:`~hw_bridge.safety.SafetyConfig` (default: robot.yaml limits + bridge.yaml gains);
  ``ground_truth``: fill ``state().truth`` on every step (costs ~12 µs/step; else call
  :meth:`truth`); ``command_timeout_s``: if set, a command older than this in **simulation** time
  is dropped (damping), as the bridge does on wall time.
* ``state()`` → the current :class:`RobotState`. The object is reused and overwritten by the next
  ``step``/``reset``: call ``.copy()`` to keep it.
* ``apply(cmd)`` → None or the rejection reason (a rejected command means damping until the next
  valid one); ``apply_torque(tau)`` is a pure-torque shortcut.
* ``step(n=1)`` → state after ``n`` steps; the held command is applied at every step (zero-order
  hold) with safety evaluated on each step's state.
* ``reset(posture=None, q=None)``, ``set_estop(on)``, ``truth()`` (ground truth now),
  ``status()`` (dict: state, reason, steps, sim_time, counters), ``t``, ``steps``, ``dt``,
  ``supervisor``, ``driver``, ``close()``.
"""
from __future__ import annotations

from typing import Optional, Sequence

from .drivers.base import MODE_DAMPING, MODE_TORQUE, Driver, GroundTruth, RobotState
from .safety import Command, SafetyConfig, Supervisor

__all__ = ["LockstepSim", "default_safety_config"]


def default_safety_config(params=None, **overrides) -> SafetyConfig:
    """SafetyConfig from robot.yaml (limits) and config/bridge.yaml (gains, margins, timeout)."""
    from .config import load_bridge_config, safety_overrides

    kw = safety_overrides(load_bridge_config())
    kw.update(overrides)
    return SafetyConfig.from_params(params, **kw)


class LockstepSim:
    """See the module docstring."""

    def __init__(self, posture: Optional[str] = "crouch", driver: Optional[Driver] = None,
                 safety: Optional[SafetyConfig] = None, params=None, ground_truth: bool = False,
                 command_timeout_s: Optional[float] = None, kd_safe: Optional[float] = None):
        own = driver is None
        if own:
            from .drivers.mujoco_driver import MujocoDriver
            driver = MujocoDriver(params=params, posture=posture)   # open() resets to the posture
        self.driver = driver
        driver.open()
        if not own and posture is not None:
            driver.reset(posture=posture)
        if safety is None:
            safety = default_safety_config(getattr(driver, "params", params))
        if command_timeout_s is not None:
            from dataclasses import replace
            safety = replace(safety, command_timeout_s=float(command_timeout_s))
        if kd_safe is not None:
            from dataclasses import replace
            safety = replace(safety, kd_safe=float(kd_safe))
        self.supervisor = Supervisor(safety)
        self._timeout = command_timeout_s is not None
        self._gt = bool(ground_truth)
        self.dt = driver.timestep
        self._state = RobotState()
        driver.read_state(ground_truth=self._gt, out=self._state)

    # ------------------------------------------------------------------ queries
    def state(self) -> RobotState:
        return self._state

    @property
    def t(self) -> float:
        return self._state.t

    @property
    def steps(self) -> int:
        return self._state.step

    def truth(self) -> GroundTruth:
        """Ground truth of the current state (MuJoCo driver)."""
        return self.driver.ground_truth()

    def status(self) -> dict:
        sup = self.supervisor
        sup.update_state()
        c = sup.counters
        return {"state": sup.state, "reason": sup.reason, "steps": self._state.step,
                "sim_time": self._state.t, "estop": sup.estop,
                "commands_accepted": c.commands_accepted, "commands_rejected": c.commands_rejected,
                "torque_clamps": c.torque_clamps, "joint_limit_hits": c.joint_limit_hits,
                "timeouts": c.timeouts, "tau": list(sup.last_tau)}

    # ------------------------------------------------------------------ inputs
    def apply(self, cmd: Command) -> Optional[str]:
        return self.supervisor.submit(cmd, self._state.t if self._timeout else None)

    def apply_torque(self, tau: Sequence[float]) -> Optional[str]:
        return self.apply(Command(effort=tau))

    def set_estop(self, on: bool) -> None:
        if on:
            self.supervisor.engage_estop()
        else:
            self.supervisor.release_estop()

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> RobotState:
        drv, sup, st = self.driver, self.supervisor, self._state
        timeout = self._timeout
        for _ in range(n):
            q, dq = st.q_t, st.dq_t
            tau = sup.torque(q[3:7].tolist(), dq[3:7].tolist(), st.t if timeout else None)
            drv.write_command(tau, MODE_DAMPING if sup.state != "ok" else MODE_TORQUE, sup.cfg.kd_safe)
            if not drv.step():
                faults = drv.faults()
                sup.set_fault("; ".join(faults) if faults else "driver did not step")
            drv.read_state(ground_truth=self._gt, out=st)
        return st

    def reset(self, posture: Optional[str] = None, q: Optional[Sequence[float]] = None) -> RobotState:
        self.driver.reset(q=q, posture=posture if q is None else None)
        self.supervisor.drop_command("reset: no command yet")
        self.supervisor.clear_fault()
        self.driver.read_state(ground_truth=self._gt, out=self._state)
        return self._state

    def close(self) -> None:
        self.driver.close()

    def __enter__(self) -> "LockstepSim":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
