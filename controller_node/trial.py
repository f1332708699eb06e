"""One robustness trial, ROS-free, in one process: a plan executed by the controller's executor and
law against the (optionally perturbed) shared lockstep simulation, judged with the ground truth.

:func:`run_trial` resets a :class:`~bezier_leap.sim.lockstep.LockstepSim` (MuJoCo and the
bridge's command guard; a :class:`~bezier_leap.sim.perturbation.Perturbation` applied to the
driver) to the plan's initial state, holds the plan armed for ``arm_s``, starts it at a stated
step (as the demo does through the nodes, so the two paths give the same motion), runs until the
plan's end + the rest window + a confirmation time, and returns :func:`evaluate_trial` of the
recorded ground truth. :func:`evaluate_trial` also judges the rows the multi-process stack
recorded. :func:`run_benchmark` runs seeded trials per task and level in a process pool and
:func:`summarize_trials` condenses them. The success definition and the timeline:
``docs/robustness.md``.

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

__all__ = ["TrialOptions", "TrialRows", "run_trial", "evaluate_trial", "trial_seed", "trial_perturbation",
           "run_benchmark", "summarize_trials", "TORSO_LIMIT_RAD", "REST_SPEED_M_S", "REST_WITHIN_S",
           "DISTANCE_TOL", "TRAVEL_MIN_M"]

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
        cmd = sup.update(st.t, st.q_t.tolist(), st.dq_t.tolist(), 0.0, st.stamp_ns, st.tau.tolist())
        cmd.stamp_ns = st.stamp_ns   # the state it answers, as the node stamps its JointCommand
        sim.apply(cmd)         # a rejected command means damping; the guard counts it
        st = sim.step()
    rows = TrialRows(*(a[:k] for a in (rows.ns, rows.q_t, rows.tau, rows.contact, rows.body, rows.com_q,
                                       rows.com_dq)))
    t0_ns = sup.t0_ns if sup.t0_ns is not None else start_ns
    out = evaluate_trial(plan, rows, t0_ns, options, params)
    out["replans"], out["replan_latencies_s"] = _read_replans(sup, replanner)
    status = sim.status()
    faults = sim.driver.faults()
    sim.close()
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
    ground, no other link on it, and the CoM speed below ``options.rest_speed_m_s``. Success: no fall, rest reached,
    and for a plan that travels (``|planned distance| ≥ options.travel_min_m``) a landing
    distance within ``options.distance_tol`` of the plan. Returns a JSON-ready dict (NaN where
    unknown)."""
    p = params or load_robot_params()
    end_plan_ns = int(t0_ns) + int(round(plan.duration * 1e9))
    # the run's stated end (a recording may go on a little longer); later rows are not judged
    end_run_ns = int(t0_ns) + int(round((plan.duration + options.after_s) * 1e9))
    keep = rows.ns <= end_run_ns
    if not np.all(keep):
        rows = TrialRows(*(a[keep] for a in (rows.ns, rows.q_t, rows.tau, rows.contact, rows.body, rows.com_q,
                                             rows.com_dq)))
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
    resting = rows.contact[:, 0] & rows.contact[:, 1] & ~rows.body & (speed < options.rest_speed_m_s)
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
        "motion_digest": s.get("motion_digest", ""), "record_gaps": int(s.get("record_gaps", 0)),
    }


# -- the benchmark: seeded trials in a pool ----------------------------------------------------------

def trial_seed(base_seed: int, index: int) -> int:
    """The seed of trial ``index`` of a benchmark seeded ``base_seed``: a function of the two alone
    (not of the task, the level or the worker that runs it), so trial i meets the same draws at
    every level and scale and the result does not depend on the pool."""
    return int(np.random.SeedSequence([int(base_seed), int(index)]).generate_state(1, dtype=np.uint32)[0])


def trial_perturbation(plan: Plan, level: str, seed: int, scale: float = 1.0,
                       options: TrialOptions = TrialOptions(), params: Optional[RobotParams] = None) -> Perturbation:
    """The perturbation of one benchmark trial: :func:`~bezier_leap.sim.perturbation.sample_level`
    with the push window = the plan's motion on the trial's timeline ([arm_s, arm_s + duration]
    after the reset), the simulator's step and ground friction."""
    from bezier_leap.sim.perturbation import sample_level

    p = params or load_robot_params()
    return sample_level(level, seed, scale, motion_s=(options.arm_s, options.arm_s + plan.duration),
                        dt=float(p.mujoco.timestep), nominal_friction=float(p.mujoco.friction))


_WORKER: dict[str, Any] = {}


def _init_worker(plans: dict[str, Plan], options: TrialOptions, replanner_factory: Any) -> None:
    _WORKER.update(plans=plans, options=options, factory=replanner_factory, params=load_robot_params(),
                   gains=load_gains())


def _job(job: tuple[str, str, int, int, float]) -> tuple[tuple[str, str, int], dict[str, Any]]:
    """One benchmark trial in a worker: ``(task, level, index, seed, scale)`` -> its compact result."""
    task, level, index, seed, scale = job
    plan, options, params = _WORKER["plans"][task], _WORKER["options"], _WORKER["params"]
    factory = _WORKER["factory"]
    t = time.perf_counter()
    try:
        spec = trial_perturbation(plan, level, seed, scale, options, params)
        replanner = factory(plan) if factory is not None else None
        r = run_trial(plan, spec, options=options, gains=_WORKER["gains"], params=params, replanner=replanner)
    except Exception as exc:  # a trial that cannot run is a failed trial, reported, not a crash
        r = {"success": False, "failure": f"error: {type(exc).__name__}: {exc}", "fell": False,
             "rest_reached": False, "distance_error_pct": math.nan, "replans": 0, "replan_latencies_s": [],
             "error": True}
    keys = ("success", "failure", "fell", "fall_reason", "rest_reached", "rest_time_s", "achieved_distance_m",
            "distance_error_pct", "peak_torque_nm", "replans", "replan_latencies_s", "motion_digest", "error")
    out = {k: r[k] for k in keys if k in r}
    err = r.get("distance_error_pct", math.nan)
    out["distance_ok"] = (None if not r.get("travels") else
                          bool(math.isfinite(err) and abs(err) <= 100.0 * options.distance_tol))
    out.update(index=index, seed=seed, wall_s=time.perf_counter() - t)
    return (task, level, index), out


def run_benchmark(plans: dict[str, Plan], levels: tuple[str, ...] = ("nominal", "moderate", "hard"),
                  trials: int = 20, seed: int = 0, scale: float = 1.0, workers: int = 2,
                  options: TrialOptions = TrialOptions(), replanner_factory: Any = None,
                  on_result: Any = None) -> dict[str, Any]:
    """``trials`` seeded trials of every plan at every level, in a pool of ``workers`` processes
    (1: in this process). ``plans``: task name -> plan (planned once, shared with the workers);
    trial i has the seed :func:`trial_seed` (``seed``, i); the nominal world has no randomness
    (lockstep runs are bit-for-bit repeatable), so its level runs one trial; ``replanner_factory(plan)`` (a picklable
    top-level callable, or None) makes each trial's re-planner; ``on_result(task, level, result)``
    is called as trials finish (progress). Returns ``{task: {level: summary}}`` (see
    :func:`summarize_trials`), independent of the pool's order and size."""
    def count(level: str) -> int:
        return 1 if level == "nominal" or scale == 0.0 else int(trials)

    jobs = [(task, level, i, trial_seed(seed, i), float(scale))
            for task in plans for level in levels for i in range(count(level))]
    results: dict[tuple[str, str, int], dict[str, Any]] = {}

    def take(item: tuple[tuple[str, str, int], dict[str, Any]]) -> None:
        key, r = item
        results[key] = r
        if on_result is not None:
            on_result(key[0], key[1], r)

    if workers <= 1 or len(jobs) <= 1:
        _init_worker(plans, options, replanner_factory)
        for job in jobs:
            take(_job(job))
    else:
        import multiprocessing as mp

        # spawn, not fork: the parent may hold solver threads (IPOPT) that a fork would copy mid-flight
        ctx = mp.get_context("spawn")
        with ctx.Pool(int(workers), initializer=_init_worker, initargs=(plans, options, replanner_factory)) as pool:
            for item in pool.imap_unordered(_job, jobs):
                take(item)
    out: dict[str, Any] = {}
    for task in plans:
        out[task] = {level: summarize_trials([results[(task, level, i)] for i in range(count(level))])
                     for level in levels}
    return out


def summarize_trials(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per task and level: ``success_rate``, ``trials``, ``falls``, ``rest_rate``,
    ``distance_error_median_pct`` / ``distance_error_p90_pct`` (of the absolute landing distance
    error over the trials that travel and landed; None when there are none), ``distance_rate``
    (the fraction of travelling trials that landed within the tolerance; None for a motion that
    does not travel), ``errors`` (trials
    that could not run), ``replans``, ``replan_latency_median_s``, and ``failed`` (seed and reason
    of every failed trial, to re-run it with ``bezier_leap trial TASK --level L --seed S``)."""
    n = len(rs)
    errs = np.array([abs(r["distance_error_pct"]) for r in rs
                     if r.get("distance_error_pct") is not None and math.isfinite(r["distance_error_pct"])])
    lat = [x for r in rs for x in r.get("replan_latencies_s", [])]
    dist = [r["distance_ok"] for r in rs if r.get("distance_ok") is not None]
    return {
        "success_rate": sum(bool(r["success"]) for r in rs) / n if n else math.nan,
        "trials": n,
        "falls": sum(bool(r.get("fell")) for r in rs),
        "rest_rate": sum(bool(r.get("rest_reached")) for r in rs) / n if n else math.nan,
        "distance_error_median_pct": float(np.median(errs)) if len(errs) else None,
        "distance_error_p90_pct": float(np.percentile(errs, 90)) if len(errs) else None,
        "distance_rate": sum(dist) / len(dist) if dist else None,
        "errors": sum(bool(r.get("error")) for r in rs),
        "replans": sum(int(r.get("replans", 0)) for r in rs),
        "replan_latency_median_s": float(np.median(lat)) if lat else None,
        "failed": [{"seed": r["seed"], "failure": r.get("failure", "")} for r in rs if not r["success"]],
    }
