"""Plan checks before a plan is accepted, and state checks every tick (controller side).

Plan checks (:func:`check_plan`) — a rejected plan is never executed, and the reason names the
field, like ``bezier_leap.plan.PlanError``:

* everything ``bezier_leap.plan.validate_plan`` checks (finite numbers, known phase types,
  positive durations, contiguous phases from t = 0, GRF/swing curves exactly for the stance/swing
  legs of each phase type, consistent node arrays);
* the total duration is at most ``max_duration_s``;
* every GRF control point is at most ``max_grf_n`` in magnitude (the convex hull of the control
  points bounds the curve), and ``fz`` control points are not strongly negative (the ground
  cannot pull);
* swing-joint control points lie within the joint ranges of ``config/robot.yaml`` (plus a small
  margin) — again a bound on the whole curve;
* optionally the solver report must say ``success``.

State checks (:func:`check_state`): the state must be finite; its age must be below the
timeout (:func:`state_is_stale`). Either failure sends the executor to damping (latched until
a new plan or start).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from bezier_leap.plan import Plan, PlanError, validate_plan
from bezier_leap.robot_params import RobotParams, load_robot_params

_HIP = ("q_F1", "q_H1")
_KNEE = ("q_F2", "q_H2")


@dataclass
class PlanLimits:
    """Bounds a plan must respect to be accepted."""

    max_duration_s: float = 30.0
    max_grf_n: float = 200.0
    min_fz_n: float = -1.0          # fz control points below this are rejected [N]
    joint_margin_rad: float = 0.05  # slack on the robot.yaml joint ranges for swing curves
    require_success: bool = False


def check_plan(plan: Plan, limits: PlanLimits | None = None, params: RobotParams | None = None) -> str | None:
    """None if the plan may be executed, else the reason (starts with the offending field)."""
    limits = limits or PlanLimits()
    try:
        validate_plan(plan)
    except PlanError as exc:
        return str(exc)
    except Exception as exc:  # malformed object (wrong types): still a clear answer
        return f"plan: malformed ({type(exc).__name__}: {exc})"
    if not (plan.duration <= limits.max_duration_s):
        return f"phases: total duration {plan.duration:.3f} s exceeds max_plan_duration_s = {limits.max_duration_s} s"
    if limits.require_success and not plan.report.success:
        return f"report.success: false (status {plan.report.status!r}); require_plan_success is set"
    params = params or load_robot_params()
    lo_h, hi_h = params.hip_range
    lo_k, hi_k = params.knee_range
    mg = limits.joint_margin_rad
    for k, ph in enumerate(plan.phases):
        where = f"phases[{k}]"
        for foot, g in ph.grf.items():
            mag = np.hypot(np.asarray(g.fx, float), np.asarray(g.fz, float))
            if mag.size and float(mag.max()) > limits.max_grf_n:
                i = int(np.argmax(mag))
                return (f"{where}.grf.{foot}: control point {i} has |F| = {mag[i]:.1f} N "
                        f"> max_grf_n = {limits.max_grf_n} N")
            fz_min = float(np.min(g.fz))
            if fz_min < limits.min_fz_n:
                return (f"{where}.grf.{foot}.fz: control point {fz_min:.2f} N < {limits.min_fz_n} N "
                        "(the ground cannot pull)")
        for j, c in ph.swing.items():
            lo, hi = (lo_h, hi_h) if j in _HIP else (lo_k, hi_k)
            cmin, cmax = float(np.min(c)), float(np.max(c))
            if cmin < lo - mg or cmax > hi + mg:
                return (f"{where}.swing.{j}: control points span [{cmin:.3f}, {cmax:.3f}] rad, outside "
                        f"the joint range [{lo:.3f}, {hi:.3f}] rad")
    return None


def check_state(q: Sequence[float], dq: Sequence[float]) -> str | None:
    """None if the state is usable, else the reason."""
    if len(q) != 7 or len(dq) != 7:
        return f"state: expected 7 positions and 7 velocities, got {len(q)} and {len(dq)}"
    for i in range(7):
        if not (math.isfinite(q[i]) and math.isfinite(dq[i])):
            return f"state: non-finite value (joint {i}: position {q[i]}, velocity {dq[i]})"
    return None


def state_is_stale(age_s: float, timeout_s: float) -> bool:
    return not (age_s <= timeout_s)
