"""The driver interface of hw_bridge (ROS-free).

A driver owns the robot (or its simulation). The bridge, or :class:`hw_bridge.lockstep.LockstepSim`,
drives it in this cycle::

    drv.open()
    drv.reset(posture="crouch")          # simulation drivers; a real driver may refuse
    while running:
        s = drv.read_state()             # state of step k (torso base, see RobotState)
        tau = safety(...)                # 4 joint torques [N m] after validation/clamps
        drv.write_command(tau)           # held until the next write (zero-order hold)
        ok = drv.step()                  # advance to step k+1 (see below)
        if drv.faults(): ...             # driver lost / driver-side fault -> damping + error
    drv.close()

``step()`` semantics:

* ``self_paced = False`` (MuJoCo): one physics step of ``timestep`` with the last written torques,
  immediately (lockstep) — the caller paces it if it wants real time.
* ``self_paced = True`` (a real driver, or the UDP driver simulator in real-time mode): sends the
  command and blocks until the driver delivers its next state (the driver runs its own clock).
* the UDP driver in lockstep: sends the command answering the current state and waits for the
  driver's next state (resending if a packet was lost).

``step()`` returns False if no new state arrived in time (only remote drivers); the caller then
checks :meth:`Driver.faults`. ``idle()`` must be called regularly while not stepping (paused,
waiting for a controller): remote drivers use it for keep-alives and to notice driver loss.

Units: SI (m, rad, s, N, N m). Joint order everywhere: (front_hip, front_knee, hind_hip, hind_knee)
= (q_F1, q_F2, q_H1, q_H2). Time stamps are integer nanoseconds: simulation time (exact
multiples of the step) for simulated drivers, wall time (``time.time_ns()``) for real ones.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

__all__ = [
    "DRIVER_NAMES",
    "DriverError",
    "GroundTruth",
    "RobotState",
    "Driver",
    "MODE_TORQUE",
    "MODE_DAMPING",
]

DRIVER_NAMES = ("mujoco", "udp")
# Command modes of Driver.write_command (same values as JointCommand.MODE_* and the wire protocol).
MODE_TORQUE = 0   # apply the given torques
MODE_DAMPING = 1  # the given torques are a damping command (-kd dq); drivers that can damp locally do


class DriverError(RuntimeError):
    """A driver could not be opened, reset or talked to."""


@dataclass
class GroundTruth:
    """Simulation ground truth (MuJoCo driver only)."""

    q: np.ndarray = field(default_factory=lambda: np.zeros(7))   # CoM base (x_com, z_com, q_tor, q_F1..q_H2)
    dq: np.ndarray = field(default_factory=lambda: np.zeros(7))  # [m/s, rad/s]
    torso_position: np.ndarray = field(default_factory=lambda: np.zeros(2))  # torso centre (x, z) [m]
    grf_front: np.ndarray = field(default_factory=lambda: np.zeros(2))  # [N] ground on the front foot (world x, z)
    grf_hind: np.ndarray = field(default_factory=lambda: np.zeros(2))   # [N] ground on the hind foot
    contact_front: bool = False
    contact_hind: bool = False
    # a link other than the feet touched the ground (a fall) at any step since the previous
    # ground-truth read (latched between reads so a brief touch between reads is not missed)
    body_contact: bool = False


@dataclass
class RobotState:
    """State of one driver step, torso base (the joint order of ``bezier_leap.topics.JOINT_STATE_NAMES``).

    ``q_t = (x_t, z_t, q_tor, q_F1, q_F2, q_H1, q_H2)``: torso centre [m], torso pitch and the four
    joints [rad]; ``dq_t`` their rates. ``tau``: the torques applied at the four joints during the
    step that led to this state [N m] (0 right after a reset). ``truth``: simulation ground truth if
    requested and available, else None.
    """

    stamp_ns: int = 0          # sim time (simulated drivers) or wall time [ns]
    step: int = 0              # driver steps since the last reset
    q_t: np.ndarray = field(default_factory=lambda: np.zeros(7))
    dq_t: np.ndarray = field(default_factory=lambda: np.zeros(7))
    tau: np.ndarray = field(default_factory=lambda: np.zeros(4))
    truth: Optional[GroundTruth] = None

    @property
    def t(self) -> float:
        """``stamp_ns`` in seconds."""
        return self.stamp_ns * 1e-9

    def copy(self) -> "RobotState":
        truth = None
        if self.truth is not None:
            g = self.truth
            truth = GroundTruth(g.q.copy(), g.dq.copy(), g.torso_position.copy(), g.grf_front.copy(),
                                g.grf_hind.copy(), g.contact_front, g.contact_hind, g.body_contact)
        return RobotState(self.stamp_ns, self.step, self.q_t.copy(), self.dq_t.copy(), self.tau.copy(), truth)


class Driver(abc.ABC):
    """Abstract driver. Subclasses set the class attributes and implement the methods."""

    name: str = "driver"
    simulated: bool = True     # True: stamps are simulation time
    self_paced: bool = False   # True: step() waits for the driver's own clock
    timestep: float = 0.00025  # [s] nominal step
    _model = None              # PlanarModel for CoM-base conversions (subclasses may pass one in)

    @property
    def model(self):
        """The PlanarModel used for CoM-base conversions (``default_model()``, built on first use)."""
        if self._model is None:
            from bezier_leap.model import default_model
            self._model = default_model()
        return self._model

    def _reset_q(self, q: Optional[Sequence[float]], posture: str) -> np.ndarray:
        """The CoM-base ``q`` a reset goes to: ``q`` (7 finite values) or, without it, the named
        posture's. Raises DriverError."""
        if q is None:
            try:
                return self.model.posture_state(posture)
            except KeyError as exc:
                raise DriverError(str(exc.args[0] if exc.args else exc)) from None
        qc = np.asarray(q, dtype=float).reshape(-1)
        if qc.shape != (7,) or not np.all(np.isfinite(qc)):
            raise DriverError(f"reset q: expected 7 finite values, got {np.asarray(q).tolist()}")
        return qc

    @abc.abstractmethod
    def open(self) -> None:
        """Connect / build the simulation. Raises DriverError on failure."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the driver (remote drivers first send a damping command). Idempotent."""

    @abc.abstractmethod
    def read_state(self, ground_truth: bool = False, out: Optional[RobotState] = None) -> RobotState:
        """The current state. With ``out`` it is written into that object (no allocation) and
        returned; ``ground_truth`` also fills ``truth`` where the driver has it."""

    @abc.abstractmethod
    def write_command(self, tau: Sequence[float], mode: int = MODE_TORQUE, kd: float = 0.0) -> None:
        """Set the joint torques [N m] (4, already safe) held from the next step on.
        ``mode``/``kd`` tell a driver that can damp locally that ``tau`` is ``-kd dq``."""

    @abc.abstractmethod
    def step(self, timeout: Optional[float] = None) -> bool:
        """Advance to the next state (see the module docstring). False if none arrived within
        ``timeout`` seconds (remote drivers; None = the driver's own timeout)."""

    def idle(self) -> None:
        """Call regularly while not stepping (keep-alives, loss detection). Default: nothing."""

    def faults(self) -> list[str]:
        """Current driver faults, human-readable; empty when healthy."""
        return []

    @abc.abstractmethod
    def reset(self, q: Optional[Sequence[float]] = None, posture: Optional[str] = None,
              dq: Optional[Sequence[float]] = None) -> RobotState:
        """Reset at rest to a CoM-base ``q`` (7) or to a named posture of ``config/robot.yaml``
        (feet on the ground, ``x_com = 0``). Returns the new state. The clock does not go back:
        the reset state's stamp is one step after the last one (every state has a unique stamp)."""

    # context manager sugar
    def __enter__(self) -> "Driver":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
