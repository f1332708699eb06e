"""Planner benchmark, per task: the default backend against the ``ipopt_reference`` baseline in
the same run (cold solves interleaved), the one-time build in a fresh process without and with
the compiled-function cache, the warm-started re-solve of a changed target, iterations and the
max violation (nodes and dense grid). Print-free: ``bezier_leap bench planner`` prints the
table; the re-plan benchmark is :mod:`planner_node.bench_replan`.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from typing import Any

from planner_node.backends import DEFAULT_BACKEND
from planner_node.solver import Planner
from planner_node.tasks import load_task

#: task -> the changed target of the warm-start measurement
CHANGED_TARGET = {
    "standup": ["constraints.final_com.z=0.17"],
    "standup_smooth": ["constraints.final_com.z=0.17"],
    "leap": ["constraints.final_com.z=[0.1, 0.25]"],
    "jump": ["constraints.min_distance.distance=0.12"],
}
#: the backend every speed-up is measured against
BASELINE = "ipopt_reference"
#: task -> target speed-up over the baseline (same run)
SPEEDUP_TARGETS = {"standup": 3.0, "standup_smooth": 3.0, "leap": 2.0, "jump": 2.0}
#: a build in a fresh process with the library in the cache must take at most this [s]
CACHED_BUILD_TARGET_S = 0.5
#: task -> the paper's solve time [s] (§3.2)
PAPER_S = {"standup": 0.5005, "standup_smooth": 5.7028}
#: longest wait for a compiled library before the benchmark measures without it [s]
COMPILE_TIMEOUT_S = 1800.0

_BUILD_PROBE = """
import json, time
from planner_node.solver import Planner
from planner_node.tasks import load_task
task = load_task({name!r}, {overrides!r})
planner = Planner()
t0 = time.perf_counter()
bp, _ = planner.problem_for(task)
print(json.dumps({{"build_s": time.perf_counter() - t0, "compiled": bp.compiled}}))
"""


def fresh_build(name: str, overrides: list[str], cache_dir: str | None = None, compile_: bool = True) -> dict[str, Any]:
    """Build the task's problem in a new process (imports not counted): ``build_s`` [s] and
    whether it came from a compiled library. ``cache_dir``: the compiled-function cache to use
    (None: the default); ``compile_=False``: no background compile is started."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["BEZIER_LEAP_CACHE_DIR"] = cache_dir
    if not compile_:
        env["BEZIER_LEAP_NO_COMPILE"] = "1"
    out = subprocess.run([sys.executable, "-c", _BUILD_PROBE.format(name=name, overrides=overrides)], env=env,
                         capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        raise RuntimeError(f"build of {name} in a fresh process failed: {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_task(name: str, repeats: int = 5, backend: str | None = None,
               planner: Planner | None = None) -> dict[str, Any]:
    """One task: the backend (default: the default backend) against the baseline."""
    backend = backend or DEFAULT_BACKEND
    new_ov, base_ov = [f"solver.backend={backend}"], [f"solver.backend={BASELINE}"]
    planner = planner or Planner()
    new, base = load_task(name, new_ov), load_task(name, base_ov)
    changed = load_task(name, new_ov + CHANGED_TARGET.get(name, []))
    with tempfile.TemporaryDirectory(prefix="bezier_leap_bench_cache.") as empty:
        # first build in a fresh process and an empty cache (what a first start costs; the
        # background compile it would start is not part of it)
        build = fresh_build(name, new_ov, empty, compile_=False)
        base_build = fresh_build(name, base_ov, empty, compile_=False)
    # the library is compiled (in the background, once per machine) before it is measured
    bp = planner.prepare(new, wait_compiled=True, timeout_s=COMPILE_TIMEOUT_S)
    cached = fresh_build(name, new_ov) if bp.compiled else {"build_s": None, "compiled": False}
    planner.prepare(base)
    cold, cold_base, iters, base_iters, viol, ok = [], [], [], [], [], True
    for _ in range(repeats):  # interleaved: the machine's load drifts
        rb = planner.solve(base)
        r = planner.solve(new)
        cold_base.append(rb.plan.report.solve_time_s)
        cold.append(r.plan.report.solve_time_s)
        iters.append(r.plan.report.iterations)
        base_iters.append(rb.plan.report.iterations)
        viol.append(r.plan.report.max_violation)
        ok &= r.success and rb.success
    bp.solver_for("warm", planner.compiler)  # the warm-start solver's one-time build is not a solve
    warm, warm_ok = [], True
    for _ in range(repeats):
        planner.solve(new)
        rw = planner.solve(changed, warm_start=True)
        warm.append(rw.plan.report.solve_time_s)
        warm_ok &= rw.success
    solve, baseline = statistics.median(cold), statistics.median(cold_base)
    return {"backend": backend, "compiled": bp.compiled, "solve_median_s": solve, "baseline_median_s": baseline,
            "speedup": baseline / solve, "speedup_target": SPEEDUP_TARGETS.get(name),
            "build_s": build["build_s"], "baseline_build_s": base_build["build_s"],
            "cached_build_s": cached["build_s"], "cached_build_target_s": CACHED_BUILD_TARGET_S,
            "warm_median_s": statistics.median(warm), "iterations": int(statistics.median(iters)),
            "baseline_iterations": int(statistics.median(base_iters)), "max_violation": max(viol),
            "cost": r.plan.report.cost, "baseline_cost": rb.plan.report.cost,
            "success": bool(ok and warm_ok), "paper_s": PAPER_S.get(name), "repeats": repeats,
            "changed_target": CHANGED_TARGET.get(name, []),
            "compile_error": bp.job.error if bp.job is not None else None}


def bench_planner(tasks: list[str] | None = None, repeats: int = 5, backend: str | None = None) -> dict[str, Any]:
    """Benchmark ``tasks`` (default: all of :data:`CHANGED_TARGET`); per task see :func:`bench_task`."""
    planner = Planner()
    return {name: bench_task(name, repeats, backend, planner) for name in tasks or list(CHANGED_TARGET)}
