"""``bezier_leap bench robustness --realtime [--tasks ...] [--trials N] [--levels ...] [--json]``: seeded
trials through the node processes in real time (:func:`bezier_leap.cli.trial.run_stack_trial`
with ``realtime``: the bridge paced by the wall clock, the controller's deadline loop), one at a
time — each needs the whole machine. Real time is not repeatable, so every level, nominal too,
runs ``--trials`` trials (default 3). Reported per task and level: the robustness summary
(:func:`controller_node.trial.summarize_trials`) plus the controller's achieved loop rate,
its overruns and the simulation's pace (simulated seconds per wall second; below 1 when the
bridge cannot keep up with the wall clock). Without re-planning: the stack trial has no planner.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

from bezier_leap.cli.progress import Progress, progress_wanted
from bezier_leap.cli.robustness_table import BASE_COLUMNS, num, table
from bezier_leap.host_info import machine_info, machine_line
from bezier_leap.run_summary import json_ready
from controller_node.trial import TrialOptions, summarize_trials, trial_perturbation, trial_seed

DEFAULT_TRIALS = 3


def _one(plan: Any, level: str, index: int, seed: int, scale: float, options: TrialOptions) -> dict[str, Any]:
    from bezier_leap.cli.trial import run_stack_trial

    t = time.perf_counter()
    try:
        spec = trial_perturbation(plan, level, seed, scale, options)
        r = run_stack_trial(plan, spec, options, realtime=True)
    except Exception as exc:  # a trial that cannot run is a failed trial, reported, not a crash
        r = {"success": False, "failure": f"error: {type(exc).__name__}: {exc}", "fell": False,
             "rest_reached": False, "distance_error_pct": math.nan, "error": True}
    err = r.get("distance_error_pct", math.nan)
    r["distance_ok"] = (None if not r.get("travels") else
                        bool(err is not None and math.isfinite(err) and abs(err) <= 100.0 * options.distance_tol))
    r.update(index=index, seed=seed, wall_s=time.perf_counter() - t)
    return r


def _summary(rs: list[dict[str, Any]]) -> dict[str, Any]:
    out = summarize_trials(rs)
    rates = [r["loop"]["rate_hz_mean"] for r in rs if (r.get("loop") or {}).get("rate_hz_mean") is not None]
    over = [r["loop"]["overruns"] for r in rs if (r.get("loop") or {}).get("overruns") is not None]
    pace = [r["sim_rate"] for r in rs if r.get("sim_rate") is not None]
    out.update(loop_rate_hz_median=float(np.median(rates)) if rates else None,
               loop_rate_hz_min=float(min(rates)) if rates else None,
               overruns_median=float(np.median(over)) if over else None,
               sim_rate_median=float(np.median(pace)) if pace else None)
    return out


def run(args: argparse.Namespace, tasks: list[str], plan_tasks: Any) -> int:
    """Run the real-time benchmark (``plan_tasks(tasks, progress)`` plans each task once)."""
    trials = args.trials or DEFAULT_TRIALS
    levels = tuple(dict.fromkeys(args.levels))
    options = TrialOptions()
    t0 = time.perf_counter()
    doc_tasks: dict[str, Any] = {}
    with Progress(len(tasks) * (1 + len(levels) * trials), "robustness --realtime", progress_wanted(args.json),
                  unit="trial") as progress:
        plans, errors = plan_tasks(tasks, progress)
        for task in tasks:
            progress.step(f"planned {task}")
            if task in errors:
                doc_tasks[task] = {"error": errors[task]}
                continue
            doc_tasks[task] = {}
            for level in levels:
                rs = []
                for i in range(trials):
                    r = _one(plans[task], level, i, trial_seed(args.seed, i), args.scale, options)
                    rs.append(r)
                    progress.step(f"{task} {level} seed {r['seed']}: {'ok' if r['success'] else 'FAILED'}")
                doc_tasks[task][level] = _summary(rs)
    doc = {"machine": machine_info(), "date": time.strftime("%Y-%m-%d"),
           "command": f"bezier_leap bench robustness --realtime --tasks {' '.join(tasks)} --trials {trials} "
                      f"--seed {args.seed} --levels {' '.join(levels)}",
           "trials": trials, "seed": args.seed, "scale": args.scale, "levels": list(levels),
           "path": "node processes, real time", "replanning": "off (no planner in the stack trial)",
           "wall_s": time.perf_counter() - t0, "tasks": doc_tasks}
    if args.json:
        print(json.dumps(json_ready({"robustness_realtime": doc}), indent=1))
    else:
        print(format_table(doc))
    return 0


def format_table(doc: dict[str, Any]) -> str:
    """The results as a text table (one row per task and level)."""
    header = [f"robustness in real time, {doc['date']}, {machine_line()}", f"  {doc['command']}",
              f"  {doc['trials']} trials per task and level, {doc['path']}, re-planning {doc['replanning']}, "
              f"{doc['wall_s']:.0f} s"]
    columns = BASE_COLUMNS + (("dist err med", 13, lambda r: num(r["distance_error_median_pct"])),
                              ("loop [Hz]", 10, lambda r: num(r["loop_rate_hz_median"], ".0f")),
                              ("min", 6, lambda r: num(r["loop_rate_hz_min"], ".0f")),
                              ("overruns", 9, lambda r: num(r["overruns_median"], ".0f")),
                              ("sim pace", 9, lambda r: num(r["sim_rate_median"], ".2f")))
    return table(header, doc, columns, "bezier_leap trial TASK --level L --seed S --stack --realtime")
