"""The summary of one executed plan (ROS-free): planned vs achieved distance, CoM tracking,
falls, peak torques, and the motion digest that proves two runs bit-identical.

:func:`summarize` takes the recorded motion (:class:`RunRecord`) of the demo or the tests,
:func:`summarize_offline` a closed-loop run in one process. The definitions: docs/demo.md.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from bezier_leap.kinematics import body_points
from bezier_leap.plan import Plan
from bezier_leap.robot_description import link_ground_contact_z, shank_capsule_length
from bezier_leap.robot_params import RobotParams, load_robot_params

#: [s] the shortest flight: both feet off the ground for less than this is contact chatter (a foot
#: settling on a raised or sloped floor), not the flight whose landing the distance is measured at
MIN_FLIGHT_S = 0.01
#: [ns] ground truth comes every few simulation steps (``ground_truth_every``): the states up to this
#: long after its last sample are its; later ones, where it stopped, are judged by the kinematics
GROUND_TRUTH_COVER_NS = 50_000_000


@dataclass
class RunRecord:
    """An executed run as recorded: joint states [torso base], optional ground truth, the plan
    start and the stated end of the run, on one clock."""

    js_t: np.ndarray = field(default_factory=lambda: np.zeros(0))          # [s] state stamps
    js_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))     # torso-base q
    js_tau: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))   # applied torques
    gt_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gt_contact: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), bool))  # (front, hind)
    gt_body: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    plan_start: float = math.nan      # [s] sim time of the plan start
    controller: dict = field(default_factory=dict)   # last /controller/state (as a dict)
    bridge: dict = field(default_factory=dict)       # last /hw_bridge/status (as a dict)
    # exact stamps [ns] (optional: derived from the float times when empty / None)
    js_ns: np.ndarray | None = None
    gt_ns: np.ndarray | None = None
    gt_q: np.ndarray | None = None    # ground-truth CoM-base q (N, 7), optional
    plan_start_ns: int | None = None
    end_ns: int | None = None         # the stated end of the run; later samples are ignored


def _stamps_ns(ns: np.ndarray | None, t: np.ndarray) -> np.ndarray:
    if ns is not None and len(ns) == len(t):
        return np.asarray(ns, dtype=np.int64)
    return np.round(np.asarray(t, float) * 1e9).astype(np.int64)


def _points(q_t: np.ndarray, p: RobotParams) -> dict[str, np.ndarray]:
    """World points (N, 2) from torso-base states (N, 7): CoM, hips, knees, feet, shank-capsule ends."""
    return body_points(q_t, p, shank_capsule_length(p))


def _last_aerial(plan: Plan) -> int | None:
    """Index of the plan's last aerial phase (None without one): the flight whose landing the
    distance is planned and measured at."""
    return max((k for k, ph in enumerate(plan.phases) if ph.type == "aerial"), default=None)


def planned_distance(plan: Plan, params: RobotParams | None = None) -> float:
    """Closed-form CoM x [m] at the end of the last aerial phase (else the plan's end) minus the
    initial CoM x."""
    p = params or load_robot_params()
    k_end = _last_aerial(plan)
    k_end = len(plan.phases) - 1 if k_end is None else k_end
    return float(plan.com_curves(k_end, p.total_mass, p.gravity, from_grfs=True)["rx"][-1] - plan.initial_q[0])


def _lowest_link(pts: dict[str, np.ndarray], names: list[str], mask: np.ndarray) -> tuple[str, float]:
    """The link point of ``names`` that comes lowest over the states ``mask`` ((N,) bool) of the
    points ``pts`` (name -> (N, 2) [m]), and its lowest height z [m]."""
    name = min(names, key=lambda k: float(np.min(pts[k][mask, 1])))
    return name, float(np.min(pts[name][mask, 1]))


def flight_starts(off: np.ndarray, t: np.ndarray) -> list[int]:
    """Indices of the first states of the flights: runs of states with both feet off the ground
    (``off``, (N,) bool) lasting at least :data:`MIN_FLIGHT_S` of ``t`` [s] (or reaching the end
    of the record). Shorter gaps are contact chatter, not a flight."""
    if not np.any(off):
        return []
    edges = np.diff(off.astype(np.int8), prepend=0, append=0)
    return [int(s) for s, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))
            if e == len(off) or t[e - 1] - t[s] >= MIN_FLIGHT_S - 1e-9]


def _landing_flight(off: np.ndarray, t: np.ndarray, plan: Plan) -> int | None:
    """First state of the executed flight that answers the start of ``plan``'s last aerial phase
    (``t`` (N,) plan times [s]): of the flights of ``off`` (:func:`flight_starts`) the one that
    begins nearest it, so that a motion of several leaps is measured at its last landing and a
    bounce after a landing is not taken for the flight; None without a flight."""
    starts = flight_starts(off, t)
    k = _last_aerial(plan)
    if not starts or k is None:
        return starts[0] if starts else None
    t_lift = plan.phases[k].t_start
    return min(starts, key=lambda s: abs(float(t[s]) - t_lift))


def summarize(plan: Plan, rec: RunRecord, params: RobotParams | None = None,
              torso_bound_rad: float | None = None, contact_height_m: float = 0.004) -> dict[str, Any]:
    """The summary dict (definitions: docs/demo.md); JSON-serializable (NaN for unknowns)."""
    p = params or load_robot_params()
    out: dict[str, Any] = {"task": plan.task, "plan_duration_s": float(plan.duration),
                           "planned_distance_m": planned_distance(plan, p)}
    if rec.plan_start_ns is not None:
        t0_ns = int(rec.plan_start_ns)
    elif math.isfinite(rec.plan_start):
        t0_ns = int(round(rec.plan_start * 1e9))
    else:
        t0_ns = None
    js_ns = _stamps_ns(rec.js_ns, rec.js_t)
    keep = np.ones(len(js_ns), bool) if rec.end_ns is None else js_ns <= int(rec.end_ns)
    js_ns, js_q = js_ns[keep], np.asarray(rec.js_q, float).reshape(-1, 7)[keep]
    js_tau = np.asarray(rec.js_tau, float).reshape(-1, 4)
    js_tau = js_tau[keep] if len(js_tau) == len(keep) else js_tau
    gt_ns = _stamps_ns(rec.gt_ns, rec.gt_t)
    gkeep = np.ones(len(gt_ns), bool) if rec.end_ns is None else gt_ns <= int(rec.end_ns)
    gt_ns = gt_ns[gkeep]
    gt_contact = np.asarray(rec.gt_contact, bool).reshape(-1, 2)[gkeep]
    gt_body = np.asarray(rec.gt_body, bool)[gkeep]
    gt_q = None
    if rec.gt_q is not None and len(rec.gt_q) == len(gkeep):
        gt_q = np.asarray(rec.gt_q, float).reshape(-1, 7)[gkeep]
    n = len(js_ns)
    if n == 0 or t0_ns is None:
        out.update(achieved_distance_m=math.nan, com_rms_stance_m=math.nan, com_max_stance_m=math.nan,
                   fell=True, fall_reason="no executed motion recorded (or the plan never started)",
                   peak_torque_nm=math.nan)
        return out
    pts = _points(js_q, p)
    com = pts["com"]
    rel_ns = js_ns - t0_ns                          # plan-relative stamps [ns]
    pt = rel_ns * 1e-9                              # plan time of each state
    run = rel_ns >= 0
    if not np.any(run):
        out.update(achieved_distance_m=math.nan, com_rms_stance_m=math.nan, com_max_stance_m=math.nan,
                   fell=True, fall_reason="the record ends before the plan start", peak_torque_nm=math.nan)
        return out
    i0 = int(np.flatnonzero(run)[0])
    x0 = float(com[i0, 0])
    # contacts: ground truth where it covers the states, else the kinematic foot heights. Ground
    # truth comes every few steps; where it stops before the record (a faulted bridge drops the
    # driver's ground truth while the states still come) the kinematics judge the rest
    has_gt = len(gt_ns) > 0
    gi = np.clip(np.searchsorted(gt_ns, js_ns), 0, len(gt_ns) - 1) if has_gt else None
    covered = js_ns <= gt_ns[-1] + GROUND_TRUTH_COVER_NS if has_gt else np.zeros(n, bool)
    cf = pts["front_foot"][:, 1] <= contact_height_m
    ch = pts["hind_foot"][:, 1] <= contact_height_m
    if has_gt:
        cf = np.where(covered, gt_contact[gi, 0], cf)
        ch = np.where(covered, gt_contact[gi, 1], ch)
    contact_source = ("kinematics" if not has_gt else "ground truth" if covered[-1] else
                      f"ground truth to plan time {(gt_ns[-1] - t0_ns) * 1e-9:.3f} s, then kinematics")
    # achieved distance
    idx = np.arange(n)
    lift = _landing_flight(run & ~cf & ~ch, pt, plan)
    achieved, touchdown_t = math.nan, math.nan
    td_com, td_truth = [math.nan, math.nan], [math.nan, math.nan]
    j_td = None
    if lift is not None:
        land = np.flatnonzero(run & cf & (idx > lift))
        if len(land):
            j_td = int(land[0])
            achieved = float(com[j_td, 0] - x0)
            touchdown_t = float(pt[j_td])
    elif not any(ph.type == "aerial" for ph in plan.phases):
        j_td = int(np.argmin(np.abs(pt - plan.duration)))
        achieved = float(com[j_td, 0] - x0)
    if j_td is not None:
        td_com = [float(com[j_td, 0]), float(com[j_td, 1])]
        if covered[j_td] and gt_q is not None:
            g = int(gi[j_td])
            td_truth = [float(gt_q[g, 0]), float(gt_q[g, 1])]
    # CoM tracking in stance
    inplan = run & (pt <= plan.duration)
    stance = np.zeros(n, bool)
    for i in np.flatnonzero(inplan):
        stance[i] = bool(plan.phases[plan.phase_index_at(float(pt[i]))].stance_feet)
    sel = np.flatnonzero(stance)
    if len(sel):
        err = com[sel] - plan.com_at(pt[sel], p.total_mass, p.gravity, from_grfs=True)
        en = np.linalg.norm(err, axis=1)
        rms, emax = float(np.sqrt(np.mean(en ** 2))), float(np.max(en))
    else:
        rms = emax = math.nan
    # falls
    planned_torso = max([abs(float(v)) for ph in plan.phases for v in ph.node_q[:, 2]]
                        + [abs(float(plan.initial_q[2]))])
    bound = torso_bound_rad if torso_bound_rad is not None else max(1.0, planned_torso + 0.35)
    reasons = []
    torso = js_q[run, 2]
    if len(torso) and float(np.max(np.abs(torso))) > bound:
        reasons.append(f"torso angle {float(np.max(np.abs(torso))):.2f} rad beyond ±{bound:.2f} rad")
    link_points = [f"{leg}_{k}" for leg in ("front", "hind") for k in ("hip", "knee", "shank_end")]
    low_name, low = _lowest_link(pts, link_points, run)
    z_touch = link_ground_contact_z(p)
    if has_gt and np.any(gt_body[gt_ns >= t0_ns]):
        reasons.append("a link other than the feet touched the ground (ground truth)")
    kinematic = run & ~covered
    if np.any(kinematic):
        k_name, k_low = _lowest_link(pts, link_points, kinematic)
        if k_low < z_touch:
            after = (f" after the ground truth ended (plan time {(gt_ns[-1] - t0_ns) * 1e-9:.3f} s)"
                     if has_gt else "")
            reasons.append(f"a link touched the ground{after}: {k_name.replace('_', ' ')} at z = {k_low * 1e3:.2f} mm "
                           f"< {z_touch * 1e3:.2f} mm (link_radius - foot_radius; kinematics)")
    tau = np.abs(js_tau[run]) if len(js_tau) == n else np.zeros((0, 4))
    peak = [float(v) for v in tau.max(axis=0)] if len(tau) else [math.nan] * 4
    # repeatability: steps, gaps, digest of the recorded motion (plan-relative)
    dt_ns = int(round(float(p.mujoco.timestep) * 1e9))
    d = np.diff(js_ns[run])
    gaps = int(np.sum(np.maximum(np.round(d / dt_ns).astype(np.int64) - 1, 0))) if len(d) and dt_ns > 0 else 0
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(rel_ns[run]).tobytes())
    h.update(np.ascontiguousarray(js_q[run]).tobytes())
    if len(js_tau) == n:
        h.update(np.ascontiguousarray(js_tau[run]).tobytes())
    if has_gt:
        gsel = gt_ns >= t0_ns
        h.update(np.ascontiguousarray(gt_ns[gsel] - t0_ns).tobytes())
        h.update(np.ascontiguousarray(gt_contact[gsel]).tobytes())
        h.update(np.ascontiguousarray(gt_body[gsel]).tobytes())
        if gt_q is not None:
            h.update(np.ascontiguousarray(gt_q[gsel]).tobytes())
    out.update(
        achieved_distance_m=achieved,
        distance_error_pct=(100.0 * (achieved / out["planned_distance_m"] - 1.0)
                            if math.isfinite(achieved) and abs(out["planned_distance_m"]) > 1e-3 else math.nan),
        touchdown_plan_time_s=touchdown_t,
        touchdown_com_m=td_com, touchdown_truth_com_m=td_truth,
        com_rms_stance_m=rms, com_max_stance_m=emax,
        fell=bool(reasons), fall_reason="; ".join(reasons),
        link_min_z_m=low,
        torso_max_abs_rad=float(np.max(np.abs(torso))) if len(torso) else math.nan,
        peak_torque_nm=float(max(peak)) if len(tau) else math.nan,
        peak_torque_per_joint_nm=peak,
        final_com_m=[float(com[-1, 0]), float(com[-1, 1])],
        executed_s=float(pt[-1]), executed_steps=int(np.count_nonzero(run)), record_gaps=gaps,
        contacts_from=contact_source, motion_digest=h.hexdigest()[:16],
    )
    return out


def format_summary(s: dict[str, Any]) -> str:
    """Human-readable lines of a summary dict (as printed by ``bezier_leap demo``)."""
    def f(v: Any, unit: str = "", fmt: str = ".4f") -> str:
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "n/a"
        return f"{v:{fmt}}{unit}"

    lines = [f"task {s.get('task')}: plan {f(s.get('plan_duration_s'), ' s', '.3f')}"]
    lines.append(f"  jump distance: planned {f(s.get('planned_distance_m'), ' m')}, achieved "
                 f"{f(s.get('achieved_distance_m'), ' m')} ({f(s.get('distance_error_pct'), ' %', '+.1f')})")
    lines.append(f"  CoM tracking during stance: RMS {f(s.get('com_rms_stance_m', math.nan) * 1e3, ' mm', '.2f')}, "
                 f"max {f(s.get('com_max_stance_m', math.nan) * 1e3, ' mm', '.2f')}")
    fell = s.get("fell")
    lines.append(f"  fell: {'YES — ' + s.get('fall_reason', '') if fell else 'no'} "
                 f"(torso max {f(s.get('torso_max_abs_rad'), ' rad', '.2f')})")
    if s.get("stopped_early"):
        lines.append(f"  STOPPED EARLY: {s['stopped_early']}")
    pj = s.get("peak_torque_per_joint_nm") or []
    lines.append(f"  peak torque {f(s.get('peak_torque_nm'), ' N m', '.2f')}"
                 + (" (" + ", ".join(f"{n} {f(v, '', '.2f')}" for n, v in zip(("F1", "F2", "H1", "H2"), pj)) + ")"
                    if pj else ""))
    lp = s.get("loop") or {}
    if lp:
        lines.append(f"  controller loop ({lp.get('mode', '?')}): {lp.get('ticks', 0)} ticks, rate "
                     f"{f(lp.get('rate_hz_mean'), ' Hz', '.1f')}, "
                     f"period p99 {f(lp.get('period_p99_us'), ' us', '.0f')}, "
                     f"max {f(lp.get('period_max_us'), ' us', '.0f')}, "
                     f"tick p99 {f(lp.get('tick_p99_us'), ' us', '.1f')}, "
                     f"overruns {lp.get('overruns', 0)}")
    rp = s.get("replanning") or {}
    if rp.get("replans_requested") is not None:
        lines.append(f"  re-plans: {rp['replans_requested']} requested, {rp.get('replans_adopted', 0)} in force, "
                     f"{rp.get('replans_failed', 0)} failed or late, latency median "
                     f"{f(rp.get('replan_latency_median_ms'), ' ms', '.1f')}")
    if s.get("wall_s") is not None:
        lines.append(f"  wall time {f(s.get('wall_s'), ' s', '.1f')} for {f(s.get('executed_s'), ' s', '.2f')} "
                     f"of simulated motion")
    lines.append(f"  bag: {s['bag']}" if s.get("bag") else f"  recording: {s.get('recording', 'not available')}")
    if s.get("plots"):
        lines.append(f"  plots: {s['plots']}")
    if s.get("logs"):
        lines.append(f"  logs: {s['logs']}")
    return "\n".join(lines)


def stopped_early(controller: Mapping[str, Any], bridge: Mapping[str, Any], plan_duration_s: float) -> str:
    """Why the plan did not run to its end, or "" if it did, from the last reported status of the
    controller (``mode``, ``fault``, ``plan_time`` [s]) and of the bridge (``state``, ``fault``):
    after the plan's end the controller holds (``hold``); any other final mode — a fault or a stop
    that dropped it to damping, an e-stop — means the motion was cut off, whatever the states
    recorded afterwards show."""
    mode = controller.get("mode")
    if mode == "hold":
        return ""
    pt = controller.get("plan_time")
    at = f" at plan time {pt:.3f} s of {plan_duration_s:.3f} s" if isinstance(pt, (int, float)) else ""
    why = f"the controller ended in {mode or 'no reported mode'}{at}"
    if controller.get("fault"):
        why += f" ({controller['fault']})"
    if bridge.get("state") not in (None, "ok"):
        why += f"; the bridge is in {bridge['state']}" + (f": {bridge['fault']}" if bridge.get("fault") else "")
    return why


def json_ready(obj: Any) -> Any:
    """Replace NaN/inf by None (JSON has no NaN) recursively."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        return json_ready(obj.item())
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    return obj


def summarize_offline(plan: Plan, rec_sim: Any, plan_start: float = math.nan) -> dict[str, Any]:
    """The same summary for a :class:`controller_node.offline.SimRecord` (tests, tuning)."""
    a = rec_sim.arrays()
    pt = a["plan_t"]
    if not math.isfinite(plan_start):
        i = np.flatnonzero(np.isfinite(pt))
        plan_start = float(a["t"][i[0]] - pt[i[0]]) if len(i) else math.nan
    rr = RunRecord(js_t=a["t"], js_q=a["q_t"], js_tau=a["tau"], gt_t=a["t"],
                   gt_contact=np.stack([a["contact_front"], a["contact_hind"]], axis=1),
                   gt_body=a["body_contact"], plan_start=plan_start)
    return summarize(plan, rr)

