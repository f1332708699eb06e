"""The driver interface: one robot (real or simulated) stepped by the bridge or by LockstepSim.

Defines :class:`Driver`, the state it reports (:class:`RobotState`, torso base), the simulation
ground truth (:class:`SimTruth`), :class:`DriverError` and the driver names. The cycle a caller
runs, the step semantics and the conventions are in ``docs/simulation.md``.
"""
from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from bezier_leap.command import MODE_DAMPING, MODE_TORQUE, JointGains
from bezier_leap.model import PlanarModel, default_model

__all__ = [
    "DRIVER_NAMES",
    "DriverError",
    "SimTruth",
    "RobotState",
    "nonfinite_state",
    "Driver",
    "MODE_TORQUE",
    "MODE_DAMPING",
]

DRIVER_NAMES = ("mujoco", "udp")


class DriverError(RuntimeError):
    """A driver could not be opened, reset or talked to."""


@dataclass
class SimTruth:
    """Simulation ground truth of one state (simulated drivers only)."""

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

    def copy(self) -> "SimTruth":
        return SimTruth(self.q.copy(), self.dq.copy(), self.torso_position.copy(), self.grf_front.copy(),
                        self.grf_hind.copy(), self.contact_front, self.contact_hind, self.body_contact)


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
    truth: Optional[SimTruth] = None

    @property
    def t(self) -> float:
        """``stamp_ns`` in seconds."""
        return self.stamp_ns * 1e-9

    def copy(self) -> "RobotState":
        truth = None if self.truth is None else self.truth.copy()
        return RobotState(self.stamp_ns, self.step, self.q_t.copy(), self.dq_t.copy(), self.tau.copy(), truth)


def nonfinite_state(st: RobotState) -> Optional[str]:
    """None if every position, rate and torque of ``st`` is finite, else which value is not
    (e.g. ``"non-finite state: q_t[3] = nan"``)."""
    if math.isfinite(float(st.q_t.sum()) + float(st.dq_t.sum()) + float(st.tau.sum())):
        return None
    for name, a in (("q_t", st.q_t), ("dq_t", st.dq_t), ("tau", st.tau)):
        for j, x in enumerate(a):
            if not math.isfinite(x):
                return f"non-finite state: {name}[{j}] = {x}"
    return "non-finite state"    # a sum overflowed: every value is finite but huge


class Driver(abc.ABC):
    """Abstract driver. Subclasses set the class attributes and implement the methods.

    Units: SI (m, rad, s, N, N m). Joint order: (front_hip, front_knee, hind_hip, hind_knee) =
    (q_F1, q_F2, q_H1, q_H2). Stamps are integer nanoseconds: simulation time (exact multiples of
    the step) for simulated drivers, wall time (``time.time_ns()``) for real ones.
    """

    name: str = "driver"
    simulated: bool = True     # True: stamps are simulation time
    self_paced: bool = False   # True: step() waits for the driver's own clock
    timestep: float = 0.00025  # [s] nominal step
    #: a simulated world's command latency in steps: the bridge's guard holds each command that
    #: long before applying it (0: the command path adds none beyond its own)
    command_delay_steps: int = 0
    _model: Optional[PlanarModel] = None   # for CoM-base conversions (subclasses may pass one in)

    @property
    def model(self) -> PlanarModel:
        """The PlanarModel used for CoM-base conversions (``default_model()``, built on first use)."""
        if self._model is None:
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

    def ground_truth(self, out: Optional[SimTruth] = None) -> Optional[SimTruth]:
        """Ground truth of the current state (written into ``out`` if given), or None where the
        driver has none (a real robot). Default: None."""
        return None

    @abc.abstractmethod
    def write_command(self, tau: Sequence[float], mode: int = MODE_TORQUE, kd: float = 0.0,
                      gains: Optional[JointGains] = None) -> None:
        """Set the joint torques [N m] (4, already safe) held from the next step on.
        ``mode``/``kd`` tell a driver that can damp locally that ``tau`` is ``-kd dq``;
        ``gains`` (torque mode): the torques' stiffness and damping about the state they were
        computed on, for a driver that steps on states the caller has not seen (a remote one
        applies them on each of its own steps; a driver stepped once per command on that very
        state adds nothing with them and may ignore them)."""

    @abc.abstractmethod
    def step(self, timeout: Optional[float] = None) -> bool:
        """Advance to the next state. Not self-paced (MuJoCo): one physics step with the last
        written torques, at once. Self-paced (a real driver): send the command and block until
        the driver delivers its next state. A lockstep remote driver: send the command answering
        the current state and wait for the next one. False if no new state arrived within
        ``timeout`` seconds (remote drivers; None = the driver's own timeout) or the simulation
        failed: the caller then checks :meth:`faults`."""

    def idle(self) -> None:  # noqa: B027 (optional hook: most drivers have nothing to do)
        """Call regularly while not stepping (keep-alives, loss detection). Default: nothing."""

    def faults(self) -> list[str]:
        """Current driver faults, human-readable; empty when healthy."""
        return []

    @abc.abstractmethod
    def reset(self, q: Optional[Sequence[float]] = None, posture: Optional[str] = None,
              dq: Optional[Sequence[float]] = None) -> RobotState:
        """Reset to a CoM-base ``q`` (7) with rates ``dq`` (default at rest), or to a named posture
        of ``config/robot.yaml`` (feet on the ground, ``x_com = 0``). Returns the new state. The
        clock does not go back: the reset state's stamp is one step after the last one (every
        state has a unique stamp)."""

    # context manager sugar
    def __enter__(self) -> "Driver":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
