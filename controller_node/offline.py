"""Closed loop in one process: the plan executor + tracking law against MuJoCo (ROS-free).

This reproduces what hw_bridge does in lockstep — state k → command k → one physics step — with
the bridge's command law ``tau = effort + kp (position − q) + kd (velocity − dq)`` (damping mode:
``tau = −kd dq``) and its torque clamp, on the MJCF generated from ``config/robot.yaml``. It is
used by the controller tests and for tuning; it is not a replacement for the bridge.

``python -m controller_node.offline PLAN.json`` prints the tracking summary.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from bezier_leap.plan import Plan
from bezier_leap.robot_params import RobotParams, load_robot_params

from .commands import MODE_DAMPING, Command
from .executor import PlanExecutor
from .gains import ControllerGains, load_gains
from .kinematics import com_estimate


@dataclass
class SimRecord:
    t: list = field(default_factory=list)          # sim time [s]
    plan_t: list = field(default_factory=list)     # plan time [s] (nan before start)
    q_t: list = field(default_factory=list)        # torso-base qpos
    dq_t: list = field(default_factory=list)       # torso-base qvel
    com: list = field(default_factory=list)        # CoM (x, z)
    tau: list = field(default_factory=list)        # applied torques (after clamp)
    contact_front: list = field(default_factory=list)
    contact_hind: list = field(default_factory=list)
    body_contact: list = field(default_factory=list)
    grf_front: list = field(default_factory=list)
    grf_hind: list = field(default_factory=list)
    mode: list = field(default_factory=list)
    phase: list = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in vars(self).items()}


class MujocoSim:
    """Minimal lockstep simulation of the robot (torso-base state, bridge command law)."""

    def __init__(self, params: RobotParams | None = None, contact: str = "all"):
        import mujoco

        from bezier_leap.robot_description import FOOT_GEOMS, mjcf_string

        self.mj = mujoco
        self.params = params or load_robot_params()
        self.model = mujoco.MjModel.from_xml_string(mjcf_string(self.params, contact=contact))
        self.data = mujoco.MjData(self.model)
        self.dt = self.model.opt.timestep
        self.tau_limit = self.params.torque_limit
        gid = lambda n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
        self.ground = gid("ground")
        self.feet = {f: gid(FOOT_GEOMS[f]) for f in ("front", "hind")}
        self.steps = 0
        self._f6 = np.zeros(6)

    def reset_com_state(self, q_com: Sequence[float], dq_com: Sequence[float] | None = None) -> None:
        from bezier_leap.model import default_model

        qt, dqt = default_model().com_to_torso_state(np.asarray(q_com, float),
                                                      np.zeros(7) if dq_com is None else np.asarray(dq_com, float))
        self.reset_torso_state(qt, dqt)

    def reset_torso_state(self, q_t, dq_t=None) -> None:
        self.mj.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q_t
        self.data.qvel[:] = 0.0 if dq_t is None else dq_t
        self.mj.mj_forward(self.model, self.data)
        self.steps = 0

    @property
    def time(self) -> float:
        return self.steps * self.dt

    def state(self) -> tuple[list, list]:
        return self.data.qpos.tolist(), self.data.qvel.tolist()

    def apply(self, cmd: Command) -> list:
        q = self.data.qpos
        dq = self.data.qvel
        tau = []
        for i in range(4):
            if cmd.mode == MODE_DAMPING:
                u = -cmd.kd[i] * dq[3 + i]
            else:
                u = cmd.effort[i] + cmd.kp[i] * (cmd.position[i] - q[3 + i]) + cmd.kd[i] * (cmd.velocity[i] - dq[3 + i])
            if not math.isfinite(u):
                u = 0.0
            tau.append(min(max(u, -self.tau_limit), self.tau_limit))
        self.data.ctrl[:] = tau
        return tau

    def step(self) -> None:
        self.mj.mj_step(self.model, self.data)
        self.steps += 1

    def contacts(self) -> tuple[bool, bool, bool, np.ndarray, np.ndarray]:
        """(front foot, hind foot, other body part) touching the ground; foot contact forces."""
        d, m = self.data, self.model
        cf = ch = body = False
        grf = {"front": np.zeros(2), "hind": np.zeros(2)}
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = c.geom1, c.geom2
            if self.ground not in (g1, g2):
                continue
            other = g2 if g1 == self.ground else g1
            self.mj.mj_contactForce(m, d, i, self._f6)
            # contact frame: rows of c.frame; force on geom2 from geom1 (normal along frame[0:3])
            fr = np.asarray(c.frame).reshape(3, 3)
            f_world = fr.T @ self._f6[:3]
            if other == g1:       # force on the robot = -force on geom2 if the robot is geom1
                f_world = -f_world
            if other == self.feet["front"]:
                cf = True
                grf["front"] += f_world[[0, 2]]
            elif other == self.feet["hind"]:
                ch = True
                grf["hind"] += f_world[[0, 2]]
            else:
                body = True
        return cf, ch, body, grf["front"], grf["hind"]


class BridgeLockstepSim:
    """The same interface as :class:`MujocoSim`, backed by hw_bridge's in-process
    :class:`bezier_leap.sim.lockstep.LockstepSim` (the bridge's own safety: validation, torque clamp,
    joint-limit guard). Ground truth (contacts, body contact, GRFs) from the MuJoCo driver."""

    def __init__(self, params: RobotParams | None = None):
        from bezier_leap.command import ActuatorCommand as BridgeCommand
        from bezier_leap.sim.lockstep import LockstepSim

        self._Cmd = BridgeCommand
        self.params = params or load_robot_params()
        self.ls = LockstepSim(posture="crouch", params=self.params)
        self.dt = self.ls.dt
        self.tau_limit = self.params.torque_limit
        self.rejected = []

    @property
    def model(self):
        return self.ls.driver.m

    @property
    def data(self):
        return self.ls.driver.d

    def reset_com_state(self, q_com, dq_com=None) -> None:
        self.ls.reset(q=[float(v) for v in q_com])

    @property
    def time(self) -> float:
        return self.ls.t

    def state(self):
        s = self.ls.state()
        return s.q_t.tolist(), s.dq_t.tolist()

    def apply(self, cmd: Command) -> list:
        why = self.ls.apply(self._Cmd(list(cmd.effort), list(cmd.position), list(cmd.velocity),
                                      list(cmd.kp), list(cmd.kd), int(cmd.mode)))
        if why is not None:
            self.rejected.append(why)
        return list(self.ls.last_tau)

    def step(self) -> None:
        self.ls.step()

    def contacts(self):
        g = self.ls.truth()
        return (bool(g.contact_front), bool(g.contact_hind), bool(g.body_contact),
                np.asarray(g.grf_front, float), np.asarray(g.grf_hind, float))


def run_closed_loop(plan: Plan, gains: ControllerGains | None = None, *, settle_s: float = 0.05,
                    after_s: float = 0.5, start: bool = True, sim: MujocoSim | None = None,
                    executor: PlanExecutor | None = None,
                    disturb: Callable[[MujocoSim, float], None] | None = None,
                    on_tick: Callable[[PlanExecutor, float, Command], None] | None = None) -> tuple[SimRecord, PlanExecutor]:
    """Reset to the plan's initial state, hold (armed) for ``settle_s``, start, run until the plan
    ends + ``after_s``. ``disturb(sim, t)`` may perturb the simulation before each step."""
    gains = gains or load_gains()
    sim = sim or MujocoSim()
    sup = executor or PlanExecutor(gains, sim.params, state_timeout_s=1e9)
    ok, msg = sup.set_plan(plan)
    if not ok:
        raise ValueError(msg)
    sim.reset_com_state(plan.initial_q, plan.initial_dq)
    rec = SimRecord()
    n_settle = int(round(settle_s / sim.dt))
    n_total = n_settle + int(round((plan.duration + after_s) / sim.dt))
    robot = sup.robot
    for k in range(n_total):
        if k == n_settle and start:
            sup.start()
        t = sim.time
        q, dq = sim.state()
        cmd = sup.update(t, q, dq)
        if on_tick is not None:
            on_tick(sup, t, cmd)
        tau = sim.apply(cmd)
        cf, ch, body, gf, gh = sim.contacts()
        rec.t.append(t)
        rec.plan_t.append(sup.plan_time if sup.mode in ("running", "hold") else math.nan)
        rec.q_t.append(q)
        rec.dq_t.append(dq)
        rec.com.append(com_estimate(q, robot))
        rec.tau.append(tau)
        rec.contact_front.append(cf)
        rec.contact_hind.append(ch)
        rec.body_contact.append(body)
        rec.grf_front.append(gf)
        rec.grf_hind.append(gh)
        rec.mode.append(sup.mode)
        rec.phase.append(sup.law.last_phase if sup.law is not None and sup.mode in ("running", "hold") else -1)
        if disturb is not None:
            disturb(sim, t)
        sim.step()
    return rec, sup


def tracking_summary(plan: Plan, rec: SimRecord, params: RobotParams | None = None) -> dict:
    """CoM tracking against the closed-form planned CoM (stance phases), falls, peak torques."""
    params = params or load_robot_params()
    a = rec.arrays()
    pt = a["plan_t"]
    running = np.isfinite(pt) & (pt <= plan.duration)
    stance = np.zeros_like(running)
    for i in np.flatnonzero(running):
        ph = plan.phases[plan.phase_index_at(float(pt[i]))]
        stance[i] = bool(ph.stance_feet)
    err = np.full((len(pt), 2), np.nan)
    idx = np.flatnonzero(running)
    if len(idx):
        err[idx] = a["com"][idx] - plan.com_at(pt[idx], params.total_mass, params.gravity, from_grfs=True)
    se = err[stance]
    rms = float(np.sqrt(np.mean(np.sum(se ** 2, axis=1)))) if len(se) else math.nan
    q_t = a["q_t"]
    return {
        "com_rms_stance_m": rms,
        "com_max_stance_m": float(np.max(np.linalg.norm(se, axis=1))) if len(se) else math.nan,
        "com_final_m": a["com"][-1].tolist(),
        "torso_max_abs_rad": float(np.max(np.abs(q_t[:, 2]))),
        "body_contact": bool(np.any(a["body_contact"])),
        "peak_torque_nm": float(np.max(np.abs(a["tau"]))),
    }


def main(argv: Sequence[str] | None = None) -> int:  # pragma: no cover - manual tool
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("plan", help="plan file (bezier_leap/plan@1)")
    ap.add_argument("--comp", choices=("none", "gravity", "specific_force"), help="leg compensation")
    ap.add_argument("--after", type=float, default=0.5)
    ap.add_argument("--touchdown", choices=("time", "kinematic"))
    ap.add_argument("--bridge", action="store_true", help="run through hw_bridge's LockstepSim")
    args = ap.parse_args(argv)
    plan = Plan.load(args.plan)
    gains = load_gains()
    if args.comp:
        gains.leg_compensation = args.comp
    if args.touchdown:
        gains.touchdown = args.touchdown
    rec, sup = run_closed_loop(plan, gains, after_s=args.after,
                               sim=BridgeLockstepSim() if args.bridge else None)
    s = tracking_summary(plan, rec)
    for k, v in s.items():
        print(f"{k:20s} {v}")
    for _, e in sup.events:
        print("event:", e)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
