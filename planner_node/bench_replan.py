"""Re-plan benchmark: per task and starting point, re-plans of the rest of the motion from
seeded perturbed measured states (:func:`planner_node.perturb.perturbed_state`), with the
problems built and compiled beforehand. Reports the latency of the whole call (checks, guess,
solve, plan, checks), the NLP solve alone, the process CPU time of the call (on a loaded shared
machine the latency is mostly waiting for a core; the load average is reported with it),
iterations and the share of successful re-plans with the failures by solver status; a failure
is counted, never a wrong plan. Print-free: ``bezier_leap bench planner`` prints it.
"""
from __future__ import annotations

import os
import statistics
import time
from typing import Any

import numpy as np

from bezier_leap.plan import Plan
from planner_node.bench import COMPILE_TIMEOUT_S
from planner_node.perturb import perturbed_state
from planner_node.replan import Replanner
from planner_node.solver import Planner
from planner_node.tasks import load_task

#: task -> the starting points of its re-plans
STARTS: dict[str, tuple[str, ...]] = {
    "standup": ("half_time",),
    "leap": ("hind_stance_middle", "aerial_after_liftoff"),
    "jump": ("hind_stance_middle", "aerial_after_liftoff"),
}
#: right after lift-off: this long into the aerial phase [s]
AFTER_LIFTOFF_S = 0.002
#: starting point -> (median, p95) latency targets [s]
TARGETS_S = {"half_time": (0.015, 0.030), "aerial_after_liftoff": (0.015, 0.030), "hind_stance_middle": (0.025, None)}
SUCCESS_TARGET = 0.99


def start_time(plan: Plan, where: str) -> float:
    """The plan time [s] of a starting point (see :data:`STARTS`)."""
    types = [p.type for p in plan.phases]
    if where == "half_time":
        return plan.phases[0].t_start + 0.5 * (plan.duration - plan.phases[0].t_start)
    if where == "hind_stance_middle":
        ph = plan.phases[types.index("hind_stance")]
        return ph.t_start + 0.5 * ph.duration
    if where == "aerial_after_liftoff":
        return plan.phases[types.index("aerial")].t_start + AFTER_LIFTOFF_S
    raise ValueError(f"unknown starting point {where!r}")


def bench_start(rp: Replanner, where: str, cases: int, seed: int = 0) -> dict[str, Any]:
    """``cases`` re-plans of ``rp``'s plan from perturbed states at the starting point ``where``."""
    plan = rp.original
    t = start_time(plan, where)
    k = plan.phase_index_at(t)
    rp.prepare([k], wait_compiled=True, timeout_s=COMPILE_TIMEOUT_S)
    rng = np.random.default_rng(seed)
    model = rp.model
    q, dq, c = perturbed_state(model, plan, t, rng)
    rp.replan(t, q, dq, contacts=c, adopt=False)  # the first call pays one-time costs (not a case)
    total, solve, cpu, iters, failures = [], [], [], [], []
    by_status: dict[str, int] = {}
    ok = 0
    for _ in range(cases):
        q, dq, c = perturbed_state(model, plan, t, rng)
        c0 = time.process_time()
        res = rp.replan(t, q, dq, contacts=c, adopt=False)
        cpu.append(time.process_time() - c0)
        total.append(res.total_s)
        solve.append(res.solve_s)
        iters.append(res.iterations)
        if res.success:
            ok += 1
            continue
        by_status[res.status] = by_status.get(res.status, 0) + 1
        if len(failures) < 5:
            failures.append(res.message[:200])
    med, p95 = TARGETS_S.get(where, (None, None))
    return {"plan_time_s": t, "phase_index": k, "phase": plan.phases[k].type, "compiled": rp.problem(k).compiled,
            "median_s": statistics.median(total), "p95_s": float(np.percentile(total, 95)),
            "solve_median_s": statistics.median(solve), "cpu_median_s": statistics.median(cpu),
            "cpu_p95_s": float(np.percentile(cpu, 95)),
            "load_average": os.getloadavg()[0], "iterations_median": statistics.median(iters),
            "iterations_max": max(iters), "success_rate": ok / cases, "cases": cases,
            "median_target_s": med, "p95_target_s": p95, "success_target": SUCCESS_TARGET,
            "failures_by_status": by_status, "failures": failures}


def bench_replan(tasks: list[str] | None = None, cases: int = 200, seed: int = 0) -> dict[str, Any]:
    """Per task (default: all of :data:`STARTS`) and starting point, see :func:`bench_start`."""
    planner = Planner()
    out: dict[str, Any] = {}
    for name in tasks or list(STARTS):
        if name not in STARTS:
            continue
        task = load_task(name)
        r = planner.solve(task)
        if not r.success:
            out[name] = {"error": f"the cold plan failed: {r.message}"}
            continue
        rp = Replanner(planner, task, r.plan)
        out[name] = {where: bench_start(rp, where, cases, seed) for where in STARTS[name]}
    return out
