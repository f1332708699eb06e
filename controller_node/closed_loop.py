"""Closed loop in one process: the plan executor and its law against the shared lockstep simulation
(:class:`bezier_leap.sim.lockstep.LockstepSim`: MuJoCo and the bridge's command guard), without
ROS. Used by the controller tests, the controller benchmark and for tuning.

``python -m controller_node.closed_loop PLAN.json`` prints the tracking summary.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from bezier_leap.command import ActuatorCommand
from bezier_leap.kinematics import com_estimate
from bezier_leap.plan import Plan
from bezier_leap.robot_params import RobotParams, load_robot_params
from bezier_leap.sim.lockstep import LockstepSim

from .executor import PlanExecutor
from .gains import ControllerGains, load_gains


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
    rejected: list = field(default_factory=list)   # reasons the guard rejected commands

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in vars(self).items()}


def run_closed_loop(plan: Plan, gains: ControllerGains | None = None, *, settle_s: float = 0.05,
                    after_s: float = 0.5, start: bool = True, sim: LockstepSim | None = None,
                    executor: PlanExecutor | None = None,
                    disturb: Callable[[LockstepSim, float], None] | None = None,
                    on_tick: Callable[[PlanExecutor, float, ActuatorCommand], None] | None = None,
                    ) -> tuple[SimRecord, PlanExecutor]:
    """Reset ``sim`` (default: a new :class:`LockstepSim` with ground truth) to the plan's initial
    state, hold (armed) for ``settle_s`` [s], start, run until the plan ends + ``after_s`` [s].
    ``disturb(sim, t)`` may perturb the simulation before each step; ``on_tick(executor, t, cmd)``
    sees every command. Returns the record (one row per step: the state, the command's outcome,
    the ground truth of that state) and the executor."""
    gains = gains or load_gains()
    sim = sim or LockstepSim(posture=None, ground_truth=True)
    params = getattr(sim.driver, "params", None) or load_robot_params()
    sup = executor or PlanExecutor(gains, params, state_timeout_s=1e9)
    ok, msg = sup.set_plan(plan)
    if not ok:
        raise ValueError(msg)
    sim.reset(q=[float(v) for v in plan.initial_q], dq=[float(v) for v in plan.initial_dq])
    rec = SimRecord()
    n_settle = int(round(settle_s / sim.dt))
    n_total = n_settle + int(round((plan.duration + after_s) / sim.dt))
    robot = sup.robot
    for k in range(n_total):
        if k == n_settle and start:
            sup.start()
        st = sim.state()
        t = st.t
        q, dq = st.q_t.tolist(), st.dq_t.tolist()
        cmd = sup.update(t, q, dq, 0.0, st.stamp_ns, st.tau.tolist())
        cmd.stamp_ns = st.stamp_ns   # the state it answers, as the node stamps its JointCommand
        if on_tick is not None:
            on_tick(sup, t, cmd)
        why = sim.apply(cmd)
        if why is not None:
            rec.rejected.append(why)
        g = st.truth if st.truth is not None else sim.truth()
        rec.t.append(t)
        rec.plan_t.append(sup.plan_time if sup.mode in ("running", "hold") else math.nan)
        rec.q_t.append(q)
        rec.dq_t.append(dq)
        rec.com.append(com_estimate(q, robot))
        rec.contact_front.append(bool(g.contact_front))
        rec.contact_hind.append(bool(g.contact_hind))
        rec.body_contact.append(bool(g.body_contact))
        rec.grf_front.append(np.asarray(g.grf_front, float).copy())
        rec.grf_hind.append(np.asarray(g.grf_hind, float).copy())
        rec.mode.append(sup.mode)
        rec.phase.append(sup.law.last_phase if sup.law is not None and sup.mode in ("running", "hold") else -1)
        if disturb is not None:
            disturb(sim, t)
        sim.step()
        rec.tau.append(list(sim.last_tau))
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
    args = ap.parse_args(argv)
    plan = Plan.load(args.plan)
    gains = load_gains()
    if args.comp:
        gains.leg_compensation = args.comp
    if args.touchdown:
        gains.touchdown = args.touchdown
    rec, sup = run_closed_loop(plan, gains, after_s=args.after)
    s = tracking_summary(plan, rec)
    for k, v in s.items():
        print(f"{k:20s} {v}")
    for _, e in sup.events:
        print("event:", e)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
