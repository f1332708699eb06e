"""The planner's request handling, shared by the CLI and the node (ROS-free).

``handle_request(planner, task=..., task_spec=..., overrides=..., warm_start=...)`` validates the
request, solves and returns ``(success, message, plan or None)``. Every failure — bad task,
bad override, infeasible target, solver failure — is a ``success=False`` answer whose message
names the cause; nothing raises, so a node using it keeps serving.

``max_wall_s`` bounds a request's wall time [s]: the waiting for another request's solve, the
build of a new problem and the solve all stop once it has passed (the build at its next block,
the solve at its next iteration), and the answer says that the limit was exceeded. A caller's
``should_stop`` (a cancelled action goal) stops the same places.
"""
from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass
from typing import Callable, Sequence

from bezier_leap.plan import Plan, PlanError
from planner_node.solver import IterationInfo, Planner, PlannerBusy, SolveResult
from planner_node.errors import BuildStopped, TaskError
from planner_node.tasks import load_task

MAX_OVERRIDES = 64
MAX_SPEC_BYTES = 64 * 1024


@dataclass
class Answer:
    """The answer to a request: success, a message naming the cause of a failure, the plan."""

    success: bool
    message: str
    plan: Plan | None = None
    result: SolveResult | None = None


def handle_request(planner: Planner, task: str = "", task_spec: str = "", overrides: Sequence[str] = (),
                   warm_start: bool = False, on_iteration: Callable[[IterationInfo], None] | None = None,
                   should_stop: Callable[[], bool] | None = None, max_wall_s: float | None = None) -> Answer:
    """Validate and solve one request (a task name or a spec text, with overrides); never raises.
    ``max_wall_s`` [s]: the request's wall-time limit (None: no limit; see the module docstring)."""
    deadline = math.inf if max_wall_s is None else time.monotonic() + max_wall_s
    over = [False]

    def stop() -> bool:
        if time.monotonic() > deadline:
            over[0] = True
            return True
        return should_stop is not None and should_stop()

    def limit(during: str) -> str:
        return f"max_request_wall_s: the request exceeded its wall-time limit of {max_wall_s:g} s {during}"
    try:
        if not isinstance(task, str) or not isinstance(task_spec, str):
            return Answer(False, "task/task_spec: expected strings")
        if len(task_spec.encode("utf-8", "replace")) > MAX_SPEC_BYTES:
            return Answer(False, f"task_spec: longer than {MAX_SPEC_BYTES} bytes")
        overrides = list(overrides)
        if len(overrides) > MAX_OVERRIDES:
            return Answer(False, f"overrides: more than {MAX_OVERRIDES} entries")
        spec = load_task(task or None, overrides, spec_text=task_spec or None)
        limited = max_wall_s is not None or should_stop is not None
        result = planner.solve(spec, warm_start=warm_start, on_iteration=on_iteration,
                               should_stop=stop if limited else None,
                               lock_timeout_s=None if max_wall_s is None else max(deadline - time.monotonic(), 0.0))
    except (TaskError, PlanError) as exc:
        return Answer(False, str(exc))
    except BuildStopped:
        return Answer(False, limit("while building the NLP") if over[0] else "cancelled while building the NLP")
    except PlannerBusy:
        return Answer(False, limit("while waiting for another request's solve"))
    except Exception as exc:  # noqa: BLE001 - the node must keep serving; report, don't die
        return Answer(False, f"internal error: {type(exc).__name__}: {exc} "
                             f"[{traceback.format_exc(limit=2).splitlines()[-1]}]")
    r = result.plan.report
    if not all(math.isfinite(v) for v in (r.cost, r.max_violation, r.solve_time_s)):
        return Answer(False, f"solver returned non-finite values ({r.status})", None, result)
    if not result.success and over[0]:
        return Answer(False, limit("during the solve"), None, result)
    if not result.success:
        # a failed plan is never handed out as good: the caller gets the reason only
        return Answer(False, result.message, None, result)
    return Answer(True, result.message, result.plan, result)


def summary_lines(plan: Plan) -> list[str]:
    """A human-readable summary of a plan's report and self-check."""
    r = plan.report
    sc = r.extra.get("self_check", {})
    lines = [
        f"task {plan.task}: {r.status}, success={r.success}",
        f"  solve time {r.solve_time_s * 1e3:.1f} ms ({r.iterations} iterations; one-time build "
        f"{r.extra.get('build_time_s', float('nan')):.2f} s{', reused' if r.extra.get('reused_build') else ''})",
        f"  max violation {r.max_violation:.2e} (nodes and dense grid), cost {r.cost:.6g}",
        "  phases: " + ", ".join(f"{ph.type} {ph.duration:.3f} s" for ph in plan.phases),
    ]
    if sc:
        fx, fz = sc["final_com_m"]
        lines += [
            f"  final CoM ({fx:+.4f}, {fz:.4f}) m, distance {sc['distance_m']:+.4f} m",
            "  peak GRF " + ", ".join(f"{f} {v:.2f} N" for f, v in sc["peak_grf_n"].items())
            + "; peak torque "
            + ", ".join(f"{j} {v:.2f}" for j, v in zip(("F1", "F2", "H1", "H2"), sc["peak_torque_nm"]))
            + " N m",
            f"  self-check: CoM closed form vs quadrature {sc['com_quadrature_err_m']:.1e} m, CM equality "
            f"{sc['cm_equality_err']:.1e}, foot drift {sc['stance_foot_drift_m']:.1e} m, dense-grid violation "
            f"{sc['max_dense_violation']:.1e}, CoT {sc['cot']:.3f} ({sc['cot_definition']})",
        ]
    return lines
