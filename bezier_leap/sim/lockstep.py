"""In-process lockstep simulation: a driver and the command guard, driven by direct calls (ROS-free).

:class:`LockstepSim` steps the robot exactly as the bridge node does in lockstep — state k,
command k through :class:`~bezier_leap.sim.command_guard.CommandGuard`, one step to state k+1 —
without ROS or sockets. Closed-loop tests, the controller's offline loop and the in-process
benchmark use it. Usage and API: ``docs/simulation.md``.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Optional, Sequence

from bezier_leap.command import ActuatorCommand
from bezier_leap.robot_params import RobotParams

from .command_guard import CommandGuard, GuardConfig, load_guard_config
from .driver import Driver, RobotState, SimTruth, nonfinite_state
from .mujoco_driver import MujocoDriver
from .perturbation import Perturbation

__all__ = ["LockstepSim"]


class LockstepSim:
    """A driver (default: a new :class:`MujocoDriver`) and a :class:`CommandGuard` in one process.

    ``posture``: the posture to start from (None: no reset at construction; the first
    :meth:`reset` then starts the clock at 0); ``driver``: an opened or unopened driver;
    ``guard``: the guard's configuration (default :func:`load_guard_config`: robot.yaml limits,
    bridge.yaml gains); ``params``: RobotParams of the default driver and guard;
    ``ground_truth``: fill ``state().truth`` on every step (else call :meth:`truth`);
    ``command_timeout_s``: if set, a command older than this in *simulation* time is dropped
    (damping), as the bridge does on wall time; ``kd_safe``: override of the damping gain;
    ``perturbation``: the default driver's perturbed world (``docs/robustness.md``; not with
    ``driver``, which carries its own).
    """

    def __init__(self, posture: Optional[str] = "crouch", driver: Optional[Driver] = None,
                 guard: Optional[GuardConfig] = None, params: Optional[RobotParams] = None,
                 ground_truth: bool = False, command_timeout_s: Optional[float] = None,
                 kd_safe: Optional[float] = None, perturbation: Optional[Perturbation] = None):
        own = driver is None
        if own:
            # open() resets to the posture
            driver = MujocoDriver(params=params, posture=posture, perturbation=perturbation)
        elif perturbation is not None:
            raise ValueError("perturbation: give it to the driver (MujocoDriver(perturbation=...)), not "
                             "together with a driver")
        self.driver = driver
        driver.open()
        if not own and posture is not None:
            driver.reset(posture=posture)
        if guard is None:
            guard = load_guard_config(getattr(driver, "params", params))
        if command_timeout_s is not None:
            guard = replace(guard, command_timeout_s=float(command_timeout_s))
        if kd_safe is not None:
            guard = replace(guard, kd_safe=float(kd_safe))
        self.guard = CommandGuard(guard, driver.command_delay_steps)
        self._timeout = command_timeout_s is not None
        self._gt = bool(ground_truth)
        self.dt = driver.timestep
        self._state = RobotState()
        driver.read_state(ground_truth=self._gt, out=self._state)

    # ------------------------------------------------------------------ queries
    def state(self) -> RobotState:
        """The current state (torso base). The object is reused and overwritten by the next
        :meth:`step` / :meth:`reset`: call ``.copy()`` to keep it."""
        return self._state

    @property
    def t(self) -> float:
        """Stamp of the current state [s] (the driver clock: it does not go back on reset)."""
        return self._state.t

    @property
    def steps(self) -> int:
        """Steps since the last reset."""
        return self._state.step

    @property
    def last_tau(self) -> list:
        """The torques (4) [N m] the guard gave for the last step (after the guard's clamps)."""
        return self.guard.last_tau

    def truth(self) -> Optional[SimTruth]:
        """Ground truth of the current state (None for a driver without one); clears the driver's
        body-contact latch."""
        return self.driver.ground_truth()

    def status(self) -> dict:
        """The guard's state and counters: ``state``, ``reason``, ``steps``, ``sim_time``, ``estop``,
        ``commands_accepted``, ``commands_rejected``, ``torque_clamps``, ``joint_limit_hits``,
        ``timeouts``, ``tau``."""
        guard = self.guard
        guard.update_state()
        c = guard.counters
        return {"state": guard.state, "reason": guard.reason, "steps": self._state.step,
                "sim_time": self._state.t, "estop": guard.estop,
                "commands_accepted": c.commands_accepted, "commands_rejected": c.commands_rejected,
                "torque_clamps": c.torque_clamps, "joint_limit_hits": c.joint_limit_hits,
                "timeouts": c.timeouts, "tau": list(guard.last_tau)}

    # ------------------------------------------------------------------ inputs
    def apply(self, cmd: ActuatorCommand) -> Optional[str]:
        """Validate and hold ``cmd`` for the following steps. None, or the rejection reason (a
        rejected command means damping until the next valid one)."""
        return self.guard.submit(cmd, self._state.t if self._timeout else None)

    def apply_torque(self, tau: Sequence[float]) -> Optional[str]:
        """:meth:`apply` of a pure torque command (4 [N m])."""
        return self.apply(ActuatorCommand(effort=tau))

    def set_estop(self, on: bool) -> None:
        """Engage (damping, the held command dropped) or release the e-stop; a release leaves the
        guard idle until :meth:`arm`."""
        if on:
            self.guard.engage_estop()
        else:
            self.guard.release_estop()

    def arm(self) -> Optional[str]:
        """Re-arm after an e-stop release: None, or why it is refused."""
        return self.guard.arm()

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> RobotState:
        """``n`` steps with the held command (zero-order hold), the guard evaluated on each step's
        state. Returns the state after them (see :meth:`state`)."""
        drv, guard, st = self.driver, self.guard, self._state
        timeout = self._timeout
        for _ in range(n):
            q, dq = st.q_t, st.dq_t
            guard.command_driver(drv, q[3:7].tolist(), dq[3:7].tolist(), st.t if timeout else None, st.stamp_ns)
            if not drv.step():
                faults = drv.faults()
                guard.set_fault("; ".join(faults) if faults else "driver did not step")
            drv.read_state(ground_truth=self._gt, out=st)
            if not guard.fault:
                bad = nonfinite_state(st)
                if bad is not None:
                    guard.set_fault(bad)
        return st

    def reset(self, posture: Optional[str] = None, q: Optional[Sequence[float]] = None,
              dq: Optional[Sequence[float]] = None) -> RobotState:
        """Reset the driver to a CoM-base state ``q`` (7) with rates ``dq`` (7, default at rest),
        or to a named posture; the held command is dropped and a fault cleared."""
        self.driver.reset(q=q, posture=posture if q is None else None, dq=dq)
        return self._after_reset()

    def reset_torso(self, q_t: Sequence[float], dq_t: Optional[Sequence[float]] = None) -> RobotState:
        """Reset to a torso-base state ``q_t`` (7) with rates ``dq_t`` (7, default at rest); needs a
        driver with ``reset_torso`` (:class:`MujocoDriver`)."""
        self.driver.reset_torso(q_t, dq_t)
        return self._after_reset()

    def _after_reset(self) -> RobotState:
        self.guard.drop_command("reset: no command yet")
        self.guard.clear_fault()
        self.driver.read_state(ground_truth=self._gt, out=self._state)
        return self._state

    def close(self) -> None:
        self.driver.close()

    def __enter__(self) -> "LockstepSim":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
