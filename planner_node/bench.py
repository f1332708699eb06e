"""Planner benchmark: per task the one-time build, the median cold solve after the build, the
median warm-started re-solve of a changed target, iterations and the max violation (nodes and
dense grid). Print-free: ``bezier_leap bench planner`` prints the table."""
from __future__ import annotations

import statistics
import time
from typing import Any

from planner_node.solver import Planner
from planner_node.tasks import load_task

#: task -> the changed target of the warm-start measurement
CHANGED_TARGET = {
    "standup": ["constraints.final_com.z=0.17"],
    "standup_smooth": ["constraints.final_com.z=0.17"],
    "leap": ["constraints.final_com.z=[0.1, 0.25]"],
    "jump": ["constraints.min_distance.distance=0.12"],
}
#: task -> solve-time target [s]
TARGETS_S = {"standup": 0.050, "standup_smooth": 0.150, "leap": 1.0, "jump": 2.0}
#: task -> the paper's solve time [s] (§3.2)
PAPER_S = {"standup": 0.5005, "standup_smooth": 5.7028}


def bench_planner(tasks: list[str] | None = None, repeats: int = 5) -> dict[str, Any]:
    """Benchmark ``tasks`` (default: all of :data:`CHANGED_TARGET`), ``repeats`` solves each;
    returns per task its times [s], iterations, max violation and success."""
    out: dict[str, Any] = {}
    for name in tasks or list(CHANGED_TARGET):
        planner = Planner()  # fresh: the first solve pays the build
        base = load_task(name)
        changed = load_task(name, CHANGED_TARGET.get(name, []))
        t0 = time.perf_counter()
        bp, _ = planner.problem_for(base)
        build_s = time.perf_counter() - t0
        cold, iters, viol, ok = [], [], [], True
        for _ in range(repeats):
            r = planner.solve(base)
            cold.append(r.plan.report.solve_time_s)
            iters.append(r.plan.report.iterations)
            viol.append(r.plan.report.max_violation)
            ok &= r.success
        bp.solver_for("warm", planner.compiler)  # the warm-start solver's one-time build is not a solve
        warm, warm_ok = [], True
        for _ in range(repeats):
            planner.solve(base)
            r = planner.solve(changed, warm_start=True)
            warm.append(r.plan.report.solve_time_s)
            warm_ok &= r.success
        out[name] = {"build_s": build_s, "solve_median_s": statistics.median(cold),
                     "warm_median_s": statistics.median(warm), "iterations": int(statistics.median(iters)),
                     "max_violation": max(viol), "success": bool(ok and warm_ok),
                     "target_s": TARGETS_S.get(name), "paper_s": PAPER_S.get(name),
                     "changed_target": CHANGED_TARGET.get(name, [])}
    return out
