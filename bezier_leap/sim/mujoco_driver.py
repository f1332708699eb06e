"""The MuJoCo driver: the planar robot simulated at a fixed step, with ground truth (ROS-free).

:class:`MujocoDriver` runs the MJCF that ``bezier_leap.robot_description`` generates from
``config/robot.yaml``; besides the :class:`~bezier_leap.sim.driver.Driver` interface it offers
resets from torso-base states, the ground truth the offline closed loop records (foot contacts,
body contact, per-foot ground forces, CoM) and :func:`static_torques` for standing. The model,
the contact tuning and how the ground truth is computed: ``docs/simulation.md``. An optional
:class:`~bezier_leap.sim.perturbation.Perturbation` runs it in a world that is not the model
(``docs/robustness.md``).
"""
from __future__ import annotations

from typing import Optional, Sequence

import mujoco
import numpy as np

from bezier_leap.command import JointGains
from bezier_leap.model import PlanarModel
from bezier_leap.robot_description import FOOT_GEOMS, FOOT_SITES, JOINT_NAMES, mjcf_string
from bezier_leap.robot_params import RobotParams, load_robot_params

from .driver import MODE_TORQUE, Driver, DriverError, RobotState, SimTruth, nonfinite_state
from .perturbation import Perturbation, PerturbedWorld

__all__ = ["MujocoDriver", "static_torques"]


def static_torques(model: PlanarModel, q: Sequence[float]) -> np.ndarray:
    """Joint torques (4) holding CoM-base ``q`` at rest with both feet on the ground: the
    minimum-norm solution of ``Sᵀτ + J_fᵀF_f + J_hᵀF_h = g(q)`` (7 equations, 8 unknowns)."""
    q = np.asarray(q, dtype=float)
    G = model.gravity_forces_np(q)
    A = np.hstack([model.S.T, model.foot_jacobian_np(q, "front").T, model.foot_jacobian_np(q, "hind").T])
    x = np.linalg.lstsq(A, G, rcond=None)[0]
    return x[:4]


class MujocoDriver(Driver):
    """MuJoCo simulation of the planar robot.

    ``params``: RobotParams (default ``config/robot.yaml``); ``model``: a ``PlanarModel`` for the
    CoM-base conversions of resets (default ``default_model()``, built on first use); ``posture``:
    the posture :meth:`open` resets to (None: no reset; the first reset then starts the clock at
    0); ``contact``: which geoms collide with the ground (``robot_description.mjcf_string``:
    ``"all"`` or ``"none"``); ``perturbation``: the world's deviations from the model (None or a
    nominal spec: the model itself, bit for bit). With a perturbation, :meth:`read_state`
    reports the *measured* state (noise, encoder quantization) while the ground truth stays
    exact, ``command_delay_steps`` is the spec's latency (the bridge's guard delays the
    commands by it), and resets place the requested state on the perturbed ground
    (``docs/robustness.md``).
    """

    name = "mujoco"
    simulated = True
    self_paced = False

    def __init__(self, params: Optional[RobotParams] = None, model: Optional[PlanarModel] = None,
                 posture: Optional[str] = "crouch", contact: str = "all",
                 perturbation: Optional[Perturbation] = None):
        if params is None:
            params = load_robot_params()
        self.params = params
        self._model = model
        self._posture = posture
        self._contact = contact
        self.timestep = float(params.mujoco.timestep)
        self.timestep_ns = int(round(self.timestep * 1e9))
        if abs(self.timestep_ns * 1e-9 - self.timestep) > 1e-15:
            raise DriverError(f"timestep {self.timestep} s is not a whole number of nanoseconds")
        self.m: Optional[mujoco.MjModel] = None
        self.d: Optional[mujoco.MjData] = None
        self._t_ns = 0
        self._steps = 0
        self.fell = False
        self._body_latch = False
        self._nonfinite = ""             # a non-finite state read since the last reset (faults())
        self._fresh = True
        # a nominal spec is no spec: nothing below touches the model or the stepping
        self.perturbation = perturbation if perturbation is not None and not perturbation.is_nominal() else None
        self._pert: Optional[PerturbedWorld] = None
        self.command_delay_steps = self.perturbation.latency_steps(self.timestep) if self.perturbation else 0

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        if self.m is not None:
            return
        xml = mjcf_string(self.params, contact=self._contact)
        try:
            if self.perturbation is None:
                self.m = mujoco.MjModel.from_xml_string(xml)
            else:
                self._pert = PerturbedWorld(self.perturbation, self.timestep, float(self.params.mujoco.foot_radius))
                spec = mujoco.MjSpec.from_string(xml)
                self._pert.edit_spec(spec)
                self.m = spec.compile()
        except Exception as exc:  # pragma: no cover - generated MJCF is tested elsewhere
            raise DriverError(f"MuJoCo model failed to compile: {exc}") from exc
        m = self.m
        self.d = mujoco.MjData(m)
        names = tuple(m.joint(i).name for i in range(m.njnt))
        if names != JOINT_NAMES:
            raise DriverError(f"MJCF joints {names} != {JOINT_NAMES}")
        self._ground = m.geom("ground").id
        self._foot_geom = {m.geom(FOOT_GEOMS["front"]).id: 0, m.geom(FOOT_GEOMS["hind"]).id: 1}
        self._foot_site = [m.site(FOOT_SITES["front"]).id, m.site(FOOT_SITES["hind"]).id]
        self._torso = m.body("torso").id
        W = mujoco.mjtWarning
        lo, hi = int(W.mjWARN_BADQPOS), int(W.mjWARN_BADCTRL)
        assert hi - lo == 3, "BADQPOS..BADCTRL are contiguous"
        self._bad = self.d.warning.number[lo:hi + 1]   # live view of MuJoCo's warning counters
        self._nonfoot = np.array([i != self._ground and i not in self._foot_geom for i in range(m.ngeom)])
        self._f6 = np.zeros(6)
        if self._pert is not None:
            self._pert.bind(m)
            self._pert.on_reset()
        if self._posture:
            self.reset(posture=self._posture)
        else:
            mujoco.mj_forward(m, self.d)

    def close(self) -> None:
        self.m = None
        self.d = None
        self._pert = None

    # ------------------------------------------------------------------ state
    def read_state(self, ground_truth: bool = False, out: Optional[RobotState] = None) -> RobotState:
        d = self.d
        if out is None:
            out = RobotState()
        out.stamp_ns = self._t_ns
        out.step = self._steps
        if self._pert is None:
            out.q_t[:] = d.qpos
            out.dq_t[:] = d.qvel
        else:
            self._pert.measure(d.qpos, d.qvel, self._steps, out.q_t, out.dq_t)
        # the motors' torque (after the MJCF clamp); with a torque scale the joints get
        # gear × this (d.qfrc_actuator), as a driver reporting current × nominal constant would
        out.tau[:] = d.actuator_force
        if not self._nonfinite:
            bad = nonfinite_state(out)
            if bad is not None:          # latched until a reset (faults())
                self._nonfinite = f"MuJoCo: {bad} at t = {self._t_ns * 1e-9:.4f} s"
        if ground_truth:
            if out.truth is None:
                out.truth = SimTruth()
            self.ground_truth(out.truth)
        else:
            out.truth = None
        return out

    def ground_truth(self, out: Optional[SimTruth] = None) -> SimTruth:
        """Ground truth of the current state, written into ``out`` (or a new SimTruth); clears the
        body-contact latch. The CoM is that of the current state; the contacts and forces are
        MuJoCo's ``d.contact``, computed at the start of the last step (right after a reset: of
        the reset state)."""
        m, d = self.m, self.d
        g = out if out is not None else SimTruth()
        # CoM-base state of the *current* qpos/qvel (after mj_step, MuJoCo's derived quantities
        # still describe the start of the step): whole-robot CoM and its velocity from MuJoCo,
        # equal to PlanarModel.torso_to_com_state to rounding (test_bridge) and much cheaper than
        # the CasADi call. This does not change the simulation (mj_step recomputes all).
        self._update_com()
        c, v = d.subtree_com[self._torso], d.subtree_linvel[self._torso]
        g.q[0], g.q[1] = c[0], c[2]
        g.q[2:] = d.qpos[2:]
        g.dq[0], g.dq[1] = v[0], v[2]
        g.dq[2:] = d.qvel[2:]
        g.torso_position[:] = d.qpos[0:2]
        forces = (g.grf_front, g.grf_hind)
        forces[0][:] = 0.0
        forces[1][:] = 0.0
        touch = [False, False]
        body = self._body_latch
        f6 = self._f6
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 == self._ground:
                other, sign = g2, 1.0     # contact force acts on geom2 (the robot), normal ground -> robot
            elif g2 == self._ground:
                other, sign = g1, -1.0
            else:
                continue
            foot = self._foot_geom.get(other)
            if foot is None:
                body = True
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            fw = c.frame.reshape(3, 3).T @ f6[:3]   # contact frame rows: normal, tangent1, tangent2
            forces[foot][0] += sign * fw[0]
            forces[foot][1] += sign * fw[2]
            touch[foot] = True
        g.contact_front, g.contact_hind = touch
        g.body_contact = body
        self._body_latch = False
        return g

    def _update_com(self) -> None:
        m, d = self.m, self.d
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_subtreeVel(m, d)

    def com_state_model(self) -> tuple[np.ndarray, np.ndarray]:
        """CoM-base ``(q, dq)`` (7, 7) of the current state through ``PlanarModel.torso_to_com_state``
        (the reference the fast ground truth is tested against)."""
        return self.model.torso_to_com_state(self.d.qpos, self.d.qvel)

    def foot_positions(self) -> np.ndarray:
        """World (x, z) of the foot points (front, hind) [2×2] at the current state."""
        mujoco.mj_kinematics(self.m, self.d)
        x = self.d.site_xpos[self._foot_site]
        return x[:, [0, 2]].copy()

    def faults(self) -> list[str]:
        """``simulation unstable`` if MuJoCo flagged bad positions/velocities/accelerations/controls
        (it then resets its state by itself, which must not pass silently), or a non-finite state
        read since the last reset (e.g. a perturbation's measurement). Cleared by reset."""
        d = self.d
        if d is None:
            return ["driver closed"]
        W = mujoco.mjtWarning
        bad = [name for name, w in (("qpos", W.mjWARN_BADQPOS), ("qvel", W.mjWARN_BADQVEL),
                                    ("qacc", W.mjWARN_BADQACC), ("ctrl", W.mjWARN_BADCTRL))
               if d.warning[w].number > 0]
        if bad:
            return [f"MuJoCo: simulation unstable (bad {', '.join(bad)}; MuJoCo reset its state) "
                    f"at t = {self._t_ns * 1e-9:.4f} s"]
        if self._nonfinite:
            return [self._nonfinite]
        return []

    # ------------------------------------------------------------------ stepping
    def write_command(self, tau: Sequence[float], mode: int = MODE_TORQUE, kd: float = 0.0,
                      gains: Optional[JointGains] = None) -> None:
        # the caller computed tau on this driver's current state, the one the step starts from:
        # gains about that state add nothing
        self.d.ctrl[:] = tau

    def step(self, timeout: Optional[float] = None) -> bool:
        m, d = self.m, self.d
        if self._pert is not None:
            self._pert.before_step(d, self._steps)
        mujoco.mj_step(m, d)
        self._steps += 1
        self._t_ns += self.timestep_ns
        # only robot/ground pairs collide (robot_description): a non-foot robot geom in any
        # contact is a link on the ground
        if d.ncon and self._nonfoot[d.contact.geom].any():
            self._body_latch = True
            self.fell = True
        return not self._bad.any()   # False: MuJoCo found the simulation unstable (see faults())

    # ------------------------------------------------------------------ reset
    def reset(self, q: Optional[Sequence[float]] = None, posture: Optional[str] = None,
              dq: Optional[Sequence[float]] = None) -> RobotState:
        if self.m is None:
            raise DriverError("reset before open()")
        model = self.model
        qc = self._reset_q(q, posture or self._posture or "crouch")
        dqc = np.zeros(7) if dq is None else np.asarray(dq, dtype=float).reshape(-1)
        if dqc.shape != (7,) or not np.all(np.isfinite(dqc)):
            raise DriverError("reset dq: expected 7 finite values")
        qt, dqt = model.com_to_torso_state(qc, dqc)
        return self._reset_torso(qt, dqt)

    def reset_torso(self, q_t: Sequence[float], dq_t: Optional[Sequence[float]] = None) -> RobotState:
        """Reset to a torso-base state ``q_t`` (7: x_t, z_t, q_tor, q_F1..q_H2) with rates ``dq_t``
        (7, default at rest). The same clock rule as :meth:`reset`. Raises DriverError."""
        if self.m is None:
            raise DriverError("reset before open()")
        qt = np.asarray(q_t, dtype=float).reshape(-1)
        dqt = np.zeros(7) if dq_t is None else np.asarray(dq_t, dtype=float).reshape(-1)
        if qt.shape != (7,) or dqt.shape != (7,) or not (np.all(np.isfinite(qt)) and np.all(np.isfinite(dqt))):
            raise DriverError("reset_torso: expected 7 finite values for q_t and dq_t")
        return self._reset_torso(qt, dqt)

    def _reset_torso(self, qt: np.ndarray, dqt: np.ndarray) -> RobotState:
        m, d = self.m, self.d
        mujoco.mj_resetData(m, d)
        if self._pert is not None:
            qt, dqt = self._place(qt, dqt)
            self._pert.on_reset()
        d.qpos[:] = qt
        d.qvel[:] = dqt
        if self._fresh:
            self._fresh = False          # the first reset after open() is t = 0
        else:
            self._t_ns += self.timestep_ns
        d.time = self._t_ns * 1e-9
        self._steps = 0
        self.fell = False
        self._body_latch = False
        self._nonfinite = ""
        mujoco.mj_forward(m, d)
        return self.read_state()

    def _place(self, qt: np.ndarray, dqt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The reset state moved onto the perturbed ground (unchanged on the nominal ground)."""
        pert = self._pert
        if pert.spec.ground_height_m == 0.0 and pert.spec.ground_slope_rad == 0.0:
            return qt, dqt
        d = self.d
        d.qpos[:] = qt
        mujoco.mj_kinematics(self.m, d)
        fx = d.site_xpos[self._foot_site][:, 0]
        return pert.place(qt, dqt, (float(fx[0]), float(fx[1])))

    @property
    def stamp_ns(self) -> int:
        """Stamp of the current state [ns] (simulation time)."""
        return self._t_ns

    @property
    def steps(self) -> int:
        """Steps since the last reset."""
        return self._steps
