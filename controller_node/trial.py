"""One robustness trial, ROS-free, in one process: a plan executed by the controller's executor and
law against the (optionally perturbed) shared lockstep simulation, judged with the ground truth.

:func:`run_trial` resets a :class:`~bezier_leap.sim.lockstep.LockstepSim` (MuJoCo and the
bridge's command guard; a :class:`~bezier_leap.sim.perturbation.Perturbation` applied to the
driver) to the plan's initial state, holds the plan armed for ``arm_s``, starts it at a stated
step (as the demo does through the nodes, so the two paths give the same motion), runs until the
plan's end + the rest window + a confirmation time, and returns :func:`evaluate_trial` of the
recorded ground truth. :func:`evaluate_trial` also judges the rows the multi-process stack
recorded. The success definition and the timeline: ``docs/robustness.md``.

The trial measures the controller: it imports no planner. A re-planner (``replanner``) is handed
to the executor unchanged; the executor or law defines its interface and reports ``replans`` and
``replan_latencies_s`` (read back here by name).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any, Optional

import numpy as np

from bezier_leap.plan import Plan
from bezier_leap.robot_params import RobotParams, load_robot_params
from bezier_leap.run_summary import RunRecord, planned_distance, summarize
from bezier_leap.sim.lockstep import LockstepSim
from bezier_leap.sim.perturbation import Perturbation

from .executor import PlanExecutor
from .gains import ControllerGains, load_gains

__all__ = ["TrialOptions", "TrialRows", "run_trial", "evaluate_trial", "TORSO_LIMIT_RAD",
           "REST_SPEED_M_S", "REST_WITHIN_S", "DISTANCE_TOL", "TRAVEL_MIN_M"]

#: [rad] the torso must stay within ±60°
TORSO_LIMIT_RAD = math.pi / 3.0
#: [m/s] CoM speed below which the robot is at rest
REST_SPEED_M_S = 0.02
#: [s] the robot must be at rest within this long after the plan's end
REST_WITHIN_S = 1.0
#: landing distance tolerance, a fraction of the planned distance
DISTANCE_TOL = 0.10
#: [m] a plan whose planned distance is shorter than this does not travel (no distance criterion)
TRAVEL_MIN_M = 0.02


@dataclass(frozen=True)
class TrialOptions:
    """The trial's timeline and criteria. ``arm_s`` [s]: armed hold between the reset and the plan
    start (the demo's default); ``confirm_s`` [s]: how long past the rest window the run goes
    on, so that rest must *last* (a CoM speed passing through zero is not rest); the other fields
    are the success criteria (module constants by default)."""

    arm_s: float = 0.1
    rest_within_s: float = REST_WITHIN_S
    confirm_s: float = 0.2
    rest_speed_m_s: float = REST_SPEED_M_S
    torso_limit_rad: float = TORSO_LIMIT_RAD
    distance_tol: float = DISTANCE_TOL
    travel_min_m: float = TRAVEL_MIN_M

    @property
    def after_s(self) -> float:
        """[s] simulated time after the plan's end."""
        return self.rest_within_s + self.confirm_s


@dataclass
class TrialRows:
    """Ground-truth rows of an executed trial, one per simulation state, on one clock (from the
    reset or the first recorded state to the end of the run). ``ns`` (N,) stamps [ns]; ``q_t``
    (N, 7) the true torso-base state; ``tau`` (N, 4) the motor torques of the step that led to
    each state [N m]; ``contact`` (N, 2) feet (front, hind) on the ground; ``body`` (N,) a link
    other than the feet touched the ground since the previous row; ``com_q``/``com_dq`` (N, 7)
    the true CoM-base state and rates."""

    ns: np.ndarray
    q_t: np.ndarray
    tau: np.ndarray
    contact: np.ndarray
    body: np.ndarray
    com_q: np.ndarray
    com_dq: np.ndarray


def _executor(gains: ControllerGains, params: RobotParams, replanner: Any) -> PlanExecutor:
    if replanner is None:
        return PlanExecutor(gains, params, state_timeout_s=1e9)
    try:
        return PlanExecutor(gains, params, state_timeout_s=1e9, replanner=replanner)
    except TypeError as exc:
        raise ValueError(f"replanner: this PlanExecutor does not take a re-planner yet ({exc})") from None


def _read_replans(sup: PlanExecutor, replanner: Any) -> tuple[int, list[float]]:
    """``replans`` and ``replan_latencies_s`` as the executor (or else the re-planner) reports them."""
    for src in (sup, replanner):
        if src is not None and hasattr(src, "replans"):
            lat = getattr(src, "replan_latencies_s", []) or []
            return int(src.replans), [float(x) for x in lat]
    return 0, []


def run_trial(plan: Plan, perturbation: Optional[Perturbation] = None, *, options: TrialOptions = TrialOptions(),
              gains: Optional[ControllerGains] = None, params: Optional[RobotParams] = None,
              replanner: Any = None, keep_rows: bool = False) -> dict[str, Any]:
    """Execute ``plan`` once in the world ``perturbation`` (None: nominal) and judge it.

    Timeline (simulation time): reset to the plan's initial state (on a raised or sloped ground
    the driver places it so its feet touch: ``docs/robustness.md``), hold armed for
    ``options.arm_s``, the plan from the first state at or after that (the executor's scheduled
    start), then ``options.after_s`` past the plan's end. ``gains``: the controller's (default
    ``config/controller.yaml``); ``replanner``: handed to the executor (None: none);
    ``keep_rows``: add the :class:`TrialRows` under ``"_rows"``. Returns the dict of
    :func:`evaluate_trial` plus the run's facts (``steps``, ``wall_s``, the guard's counters, the
    controller's final mode and events). Raises ValueError if the controller rejects the plan."""
    t_wall = time.perf_counter()
    params = params or load_robot_params()
    gains = gains or load_gains()
    sim = LockstepSim(posture=None, params=params, ground_truth=True, perturbation=perturbation)
    sup = _executor(gains, params, replanner)
    ok, msg = sup.set_plan(plan)
    if not ok:
        raise ValueError(msg)
    st = sim.reset(q=[float(v) for v in plan.initial_q], dq=[float(v) for v in plan.initial_dq])
    dt_ns = sim.driver.timestep_ns
    arm_ns = int(round(options.arm_s * 1e9 / dt_ns)) * dt_ns
    start_ns = st.stamp_ns + arm_ns
    end_ns = start_ns + int(round((plan.duration + options.after_s) * 1e9))
    ok, msg = sup.start(at_ns=start_ns)
    if not ok:
        raise ValueError(msg)
    n = (end_ns - st.stamp_ns) // dt_ns + 1
    rows = TrialRows(ns=np.zeros(n, np.int64), q_t=np.zeros((n, 7)), tau=np.zeros((n, 4)),
                     contact=np.zeros((n, 2), bool), body=np.zeros(n, bool), com_q=np.zeros((n, 7)),
                     com_dq=np.zeros((n, 7)))
    k = 0
    while True:
        g = st.truth
        rows.ns[k] = st.stamp_ns
        rows.q_t[k, 0:2] = g.torso_position
        rows.q_t[k, 2:] = g.q[2:]
        rows.tau[k] = st.tau
        rows.contact[k] = (g.contact_front, g.contact_hind)
        rows.body[k] = g.body_contact
        rows.com_q[k] = g.q
        rows.com_dq[k] = g.dq
        k += 1
        if st.stamp_ns >= end_ns or k >= n:
            break
        # the controller sees the measured state (noise, quantization), never the truth
        cmd = sup.update(st.t, st.q_t.tolist(), st.dq_t.tolist(), 0.0, st.stamp_ns)
        sim.apply(cmd)         # a rejected command means damping; the guard counts it
        st = sim.step()
    rows = TrialRows(*(a[:k] for a in (rows.ns, rows.q_t, rows.tau, rows.contact, rows.body, rows.com_q,
                                       rows.com_dq)))
    t0_ns = sup.t0_ns if sup.t0_ns is not None else start_ns
    out = evaluate_trial(plan, rows, t0_ns, options, params)
    out["replans"], out["replan_latencies_s"] = _read_replans(sup, replanner)
    status = sim.status()
    sim.close()
    faults = sim.driver.faults() if sim.driver.d is not None else []
    out.update(
        path="in-process", steps=int(k), sim_s=float((rows.ns[-1] - rows.ns[0]) * 1e-9) if k else 0.0,
        commands_rejected=int(status["commands_rejected"]), torque_clamps=int(status["torque_clamps"]),
        joint_limit_hits=int(status["joint_limit_hits"]), bridge_state=status["state"],
        bridge_fault=status["reason"] if status["state"] == "fault" else "",
        controller_mode=sup.mode, controller_fault=sup.fault,
        controller_events=[e for _, e in sup.events][-20:], driver_faults=faults,
        perturbation=(perturbation or Perturbation()).to_dict(), options=asdict(options),
        wall_s=time.perf_counter() - t_wall)
    if status["state"] == "fault" and out["success"]:
        out["success"] = False
        out["failure"] = f"simulation fault: {status['reason']}"
    if keep_rows:
        out["_rows"] = rows
    return out


def evaluate_trial(plan: Plan, rows: TrialRows, t0_ns: int, options: TrialOptions = TrialOptions(),
                   params: Optional[RobotParams] = None) -> dict[str, Any]:
    """Judge an executed trial from its ground-truth ``rows`` with the plan started at ``t0_ns``.

    The fall check, the planned and achieved (landing) distance and the motion digest are
    :func:`bezier_leap.run_summary.summarize`'s (torso bound ``options.torso_limit_rad``; a body
    contact before the start counts as a fall too). Rest: from some state within
    ``options.rest_within_s`` after the plan's end up to the end of the rows, both feet on the
    ground and the CoM speed below ``options.rest_speed_m_s``. Success: no fall, rest reached,
    and for a plan that travels (``|planned distance| ≥ options.travel_min_m``) a landing
    distance within ``options.distance_tol`` of the plan. Returns a JSON-ready dict (NaN where
    unknown)."""
    p = params or load_robot_params()
    end_plan_ns = int(t0_ns) + int(round(plan.duration * 1e9))
    end_ns = int(rows.ns[-1]) if len(rows.ns) else end_plan_ns
    rr = RunRecord(js_t=rows.ns * 1e-9, js_ns=rows.ns, js_q=rows.q_t, js_tau=rows.tau, gt_t=rows.ns * 1e-9,
                   gt_ns=rows.ns, gt_contact=rows.contact, gt_body=rows.body, gt_q=rows.com_q,
                   plan_start=t0_ns * 1e-9, plan_start_ns=int(t0_ns), end_ns=end_ns)
    s = summarize(plan, rr, p, torso_bound_rad=options.torso_limit_rad)
    reasons = [s["fall_reason"]] if s.get("fell") and s.get("fall_reason") else []
    before = rows.ns < t0_ns
    if np.any(rows.body[before]):
        reasons.insert(0, "a link other than the feet touched the ground before the plan started (ground truth)")
    fell = bool(reasons) or bool(s.get("fell"))
    # rest: the last row that is not at rest; rest starts at the next one
    speed = np.hypot(rows.com_dq[:, 0], rows.com_dq[:, 1])
    resting = rows.contact[:, 0] & rows.contact[:, 1] & (speed < options.rest_speed_m_s)
    after_end = rows.ns >= end_plan_ns
    moving = np.flatnonzero(~resting & after_end)
    first = int(moving[-1]) + 1 if len(moving) else int(np.argmax(after_end)) if np.any(after_end) else len(rows.ns)
    rest_time = math.nan
    rest_reached = False
    confirm_ns = end_plan_ns + int(round(options.rest_within_s * 1e9))
    if first < len(rows.ns) and end_ns >= confirm_ns:
        rest_time = max(0.0, (int(rows.ns[first]) - end_plan_ns) * 1e-9)
        rest_reached = rest_time <= options.rest_within_s + 1e-12
    planned = float(s.get("planned_distance_m", planned_distance(plan, p)))
    achieved = float(s.get("achieved_distance_m", math.nan))
    travels = abs(planned) >= options.travel_min_m
    err_pct = 100.0 * (achieved / planned - 1.0) if travels and math.isfinite(achieved) else math.nan
    failure = []
    if fell:
        failure.append("fell: " + "; ".join(reasons))
    if not rest_reached:
        if end_ns < confirm_ns:
            failure.append("the run ended before the rest window did")
        else:
            last_v = float(speed[-1]) if len(speed) else math.nan
            feet = rows.contact[-1] if len(rows.contact) else (False, False)
            failure.append(f"not at rest in double stance within {options.rest_within_s:g} s of the plan's end "
                           f"(at the end: CoM speed {last_v * 100:.1f} cm/s, feet on the ground: "
                           f"front {bool(feet[0])}, hind {bool(feet[1])})")
    if travels:
        if not math.isfinite(achieved):
            failure.append("no landing detected (the distance is unknown)")
        elif abs(err_pct) > 100.0 * options.distance_tol:
            failure.append(f"landing distance {achieved:.4f} m is {err_pct:+.1f} % off the planned {planned:.4f} m "
                           f"(tolerance ±{100.0 * options.distance_tol:g} %)")
    final_speed = float(speed[-1]) if len(speed) else math.nan
    return {
        "task": plan.task, "success": not failure, "failure": "; ".join(failure),
        "fell": fell, "fall_reason": "; ".join(reasons),
        "rest_reached": rest_reached, "rest_time_s": rest_time,
        "planned_distance_m": planned, "achieved_distance_m": achieved, "travels": travels,
        "distance_error_pct": err_pct,
        "peak_torque_nm": float(s.get("peak_torque_nm", math.nan)),
        "peak_torque_per_joint_nm": s.get("peak_torque_per_joint_nm", []),
        "torso_max_abs_rad": float(s.get("torso_max_abs_rad", math.nan)),
        "touchdown_plan_time_s": float(s.get("touchdown_plan_time_s", math.nan)),
        "com_rms_stance_m": float(s.get("com_rms_stance_m", math.nan)),
        "final_com_m": [float(v) for v in rows.com_q[-1, 0:2]] if len(rows.ns) else [math.nan, math.nan],
        "final_com_speed_m_s": final_speed,
        "plan_duration_s": float(plan.duration),
        "replans": 0, "replan_latencies_s": [],
        "motion_digest": s.get("motion_digest", ""),
    }
