"""The demo's summary of one executed plan (ROS-free): planned vs achieved, tracking, falls.

Inputs (:class:`RunRecord`): the executed motion as the bridge reported it — ``/joint_states``
(torso-base state of every simulation step and the applied torques) and, with the MuJoCo driver,
``/hw_bridge/ground_truth`` (CoM-base state, foot contacts, body contact) — and the plan start on
the same (simulation) clock, from ``/controller/state`` (``stamp − plan_time``).

Definitions (issue 5):

* **planned distance** — closed-form CoM x at the end of the last aerial phase minus the initial
  CoM x (for a plan without flight: at the plan's end);
* **achieved distance** — CoM x at the first front-foot touchdown after a flight (both feet off
  the ground) minus the CoM x at the plan start; without a flight: the CoM x at the plan's end;
* **CoM tracking RMS during stance** — executed CoM vs the plan's closed-form CoM (per phase
  ``l = m ṙ₀ + ∫(ΣF − m g)``, ``r = r₀ + ∫ l/m`` from node 0, :meth:`bezier_leap.plan.Plan.com_at`),
  over the samples in stance phases;
* **fell** — a link other than the feet touched the ground (ground truth ``body_contact``, or
  without ground truth a knee or hip point below the ground from the kinematics) or the torso
  angle left ``±torso_bound_rad`` (default: 0.35 rad beyond the plan's own largest |angle|, at
  least 1 rad), from the plan start to the end of the record;
* **peak torque** — the largest applied joint torque |τ| (after the bridge's clamp).

Foot contacts come from ground truth when present, else from the kinematic foot height
(≤ ``contact_height_m``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bezier_leap.plan import Plan
from bezier_leap.robot_params import RobotParams, load_robot_params


@dataclass
class RunRecord:
    js_t: np.ndarray = field(default_factory=lambda: np.zeros(0))          # [s] state stamps
    js_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))     # torso-base q
    js_tau: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))   # applied torques
    gt_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gt_contact: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), bool))  # (front, hind)
    gt_body: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    plan_start: float = math.nan      # [s] sim time of the plan start
    controller: dict = field(default_factory=dict)   # last /controller/state (as a dict)
    bridge: dict = field(default_factory=dict)       # last /hw_bridge/status (as a dict)


def _points(q_t: np.ndarray, p: RobotParams) -> dict[str, np.ndarray]:
    """World points (N, 2) from torso-base states (N, 7): CoM, hips, knees, feet."""
    x, z, th = q_t[:, 0], q_t[:, 1], q_t[:, 2]
    l0h, l1, l2 = 0.5 * p.l0, p.thigh.length, p.shank.length
    mt, ms, mtor = p.thigh.mass, p.shank.mass, p.torso.mass
    M = mtor + 2 * mt + 2 * ms
    out = {}
    com = np.stack([mtor * x, mtor * z], axis=1)
    for leg, sgn, ih in (("front", 1.0, 3), ("hind", -1.0, 5)):
        hip = np.stack([x + sgn * l0h * np.cos(th), z + sgn * l0h * np.sin(th)], axis=1)
        a1 = th + q_t[:, ih]
        a2 = a1 + q_t[:, ih + 1]
        e1 = np.stack([np.cos(a1), np.sin(a1)], axis=1)
        e2 = np.stack([np.cos(a2), np.sin(a2)], axis=1)
        knee = hip + l1 * e1
        foot = knee + l2 * e2
        out[f"{leg}_hip"], out[f"{leg}_knee"], out[f"{leg}_foot"] = hip, knee, foot
        com = com + mt * (hip + 0.5 * l1 * e1) + ms * (knee + 0.5 * l2 * e2)
    out["com"] = com / M
    return out


def planned_distance(plan: Plan, params: RobotParams | None = None) -> float:
    p = params or load_robot_params()
    k_end = len(plan.phases) - 1
    for k, ph in enumerate(plan.phases):
        if ph.type == "aerial":
            k_end = k
    return float(plan.com_curves(k_end, p.total_mass, p.gravity, from_grfs=True)["rx"][-1] - plan.initial_q[0])


def summarize(plan: Plan, rec: RunRecord, params: RobotParams | None = None,
              torso_bound_rad: float | None = None, contact_height_m: float = 0.004) -> dict[str, Any]:
    """The summary dict (see the module docstring); JSON-serializable (NaN for unknowns)."""
    p = params or load_robot_params()
    out: dict[str, Any] = {"task": plan.task, "plan_duration_s": float(plan.duration),
                           "planned_distance_m": planned_distance(plan, p)}
    t0 = rec.plan_start
    n = len(rec.js_t)
    if n == 0 or not math.isfinite(t0):
        out.update(achieved_distance_m=math.nan, com_rms_stance_m=math.nan, com_max_stance_m=math.nan,
                   fell=True, fall_reason="no executed motion recorded (or the plan never started)",
                   peak_torque_nm=math.nan)
        return out
    pts = _points(rec.js_q, p)
    com = pts["com"]
    pt = rec.js_t - t0                              # plan time of each state
    run = pt >= -1e-9
    if not np.any(run):
        out.update(achieved_distance_m=math.nan, com_rms_stance_m=math.nan, com_max_stance_m=math.nan,
                   fell=True, fall_reason="the record ends before the plan start", peak_torque_nm=math.nan)
        return out
    i0 = int(np.flatnonzero(run)[0])
    x0 = float(com[i0, 0])
    # contacts: ground truth if any, else the kinematic foot heights
    if len(rec.gt_t):
        gi = np.clip(np.searchsorted(rec.gt_t, rec.js_t), 0, len(rec.gt_t) - 1)
        cf, ch = rec.gt_contact[gi, 0], rec.gt_contact[gi, 1]
        contact_source = "ground truth"
    else:
        cf = pts["front_foot"][:, 1] <= contact_height_m
        ch = pts["hind_foot"][:, 1] <= contact_height_m
        contact_source = "kinematics"
    # achieved distance
    idx = np.arange(n)
    flight = np.flatnonzero(run & ~cf & ~ch)
    achieved, touchdown_t = math.nan, math.nan
    if len(flight):
        land = np.flatnonzero(run & cf & (idx > flight[0]))
        if len(land):
            achieved = float(com[land[0], 0] - x0)
            touchdown_t = float(pt[land[0]])
    elif not any(ph.type == "aerial" for ph in plan.phases):
        j = int(np.argmin(np.abs(pt - plan.duration)))
        achieved = float(com[j, 0] - x0)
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
    planned_torso = max([abs(float(v)) for ph in plan.phases for v in ph.node_q[:, 2]] + [abs(float(plan.initial_q[2]))])
    bound = torso_bound_rad if torso_bound_rad is not None else max(1.0, planned_torso + 0.35)
    reasons = []
    torso = rec.js_q[run, 2]
    if len(torso) and float(np.max(np.abs(torso))) > bound:
        reasons.append(f"torso angle {float(np.max(np.abs(torso))):.2f} rad beyond ±{bound:.2f} rad")
    if len(rec.gt_t):
        body = rec.gt_body[rec.gt_t >= t0 - 1e-9]
        if np.any(body):
            reasons.append("a link other than the feet touched the ground (ground truth)")
    else:
        low = min(float(np.min(pts[k][run, 1])) for k in ("front_knee", "hind_knee", "front_hip", "hind_hip"))
        if low < 0.0:
            reasons.append(f"a knee or hip reached z = {low:.3f} m (kinematics)")
    tau = np.abs(rec.js_tau[run]) if len(rec.js_tau) else np.zeros((0, 4))
    peak = [float(v) for v in tau.max(axis=0)] if len(tau) else [math.nan] * 4
    out.update(
        achieved_distance_m=achieved,
        distance_error_pct=(100.0 * (achieved / out["planned_distance_m"] - 1.0)
                            if math.isfinite(achieved) and abs(out["planned_distance_m"]) > 1e-3 else math.nan),
        touchdown_plan_time_s=touchdown_t,
        com_rms_stance_m=rms, com_max_stance_m=emax,
        fell=bool(reasons), fall_reason="; ".join(reasons),
        torso_max_abs_rad=float(np.max(np.abs(torso))) if len(torso) else math.nan,
        peak_torque_nm=float(max(peak)) if len(tau) else math.nan,
        peak_torque_per_joint_nm=peak,
        final_com_m=[float(com[-1, 0]), float(com[-1, 1])],
        executed_s=float(pt[-1]), contacts_from=contact_source,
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
    pj = s.get("peak_torque_per_joint_nm") or []
    lines.append(f"  peak torque {f(s.get('peak_torque_nm'), ' N m', '.2f')}"
                 + (" (" + ", ".join(f"{n} {f(v, '', '.2f')}" for n, v in zip(("F1", "F2", "H1", "H2"), pj)) + ")" if pj else ""))
    lp = s.get("loop") or {}
    if lp:
        lines.append(f"  controller loop ({lp.get('mode', '?')}): {lp.get('ticks', 0)} ticks, rate "
                     f"{f(lp.get('rate_hz_mean'), ' Hz', '.1f')}, period p99 {f(lp.get('period_p99_us'), ' us', '.0f')}, "
                     f"max {f(lp.get('period_max_us'), ' us', '.0f')}, tick p99 {f(lp.get('tick_p99_us'), ' us', '.1f')}, "
                     f"overruns {lp.get('overruns', 0)}")
    if s.get("wall_s") is not None:
        lines.append(f"  wall time {f(s.get('wall_s'), ' s', '.1f')} for {f(s.get('executed_s'), ' s', '.2f')} "
                     f"of simulated motion")
    lines.append(f"  bag: {s['bag']}" if s.get("bag") else f"  recording: {s.get('recording', 'not available')}")
    if s.get("plots"):
        lines.append(f"  plots: {s['plots']}")
    if s.get("logs"):
        lines.append(f"  logs: {s['logs']}")
    return "\n".join(lines)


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

