"""``bezier_leap bench robustness [--tasks ...] [--trials N] [--seed S] [--levels ...] [--no-replan] [--json]``:
seeded robustness trials per task and perturbation level, in a pool of worker processes.

``--compare`` runs every case with and without feedback re-planning (same seeds);
``--sweep X ...`` runs the levels at each perturbation scale X; ``--plot FILE`` draws the success
rate against the scale (one line per task and level, solid with re-planning, dashed without).

Each task is planned once (in this process) and the plan is shared with the workers; trial i
of every task and level has the seed ``controller_node.trial.trial_seed(S, i)``, so the result
does not depend on the pool. The trial, the levels and the success definition:
``docs/robustness.md``.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

from bezier_leap.cli import bench_realtime
from bezier_leap.cli.robustness_table import BASE_COLUMNS, num, pct, table
from bezier_leap.cli.progress import Progress, progress_wanted
from bezier_leap.host_info import machine_info, machine_line
from bezier_leap.plan import Plan
from bezier_leap.run_summary import json_ready
from bezier_leap.sim.perturbation import LEVELS
from bezier_leap.cli.inprocess_replanner import ReplannerFactory
from controller_node.trial import TrialOptions, run_benchmark

#: the issue's target tasks; those that exist in config/tasks are the default
DEFAULT_TASKS = ("standup", "leap_land", "jump")
DEFAULT_TRIALS = 20
#: the machine has 2 cores
DEFAULT_WORKERS = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The robustness options (the ``bench`` parser also has ``--tasks`` and ``--json``)."""
    parser.add_argument("--trials", type=int, default=None,
                        help=f"robustness: trials per task and level (default {DEFAULT_TRIALS}; --realtime: "
                        f"{bench_realtime.DEFAULT_TRIALS})")
    parser.add_argument("--seed", type=int, default=0, help="robustness: base seed (default 0)")
    parser.add_argument("--levels", nargs="+", choices=LEVELS, default=list(LEVELS),
                        help="robustness: perturbation levels (default all)")
    parser.add_argument("--scale", type=float, default=1.0,
                        help="robustness: perturbation size, 0 = nominal … 1 = the level (default 1)")
    parser.add_argument("--no-replan", action="store_true", help="robustness: run without feedback re-planning")
    parser.add_argument("--compare", action="store_true",
                        help="robustness: run every case with and without re-planning (same seeds)")
    parser.add_argument("--sweep", type=float, nargs="+", metavar="X",
                        help="robustness: run the levels at each of these scales in [0, 1] (instead of --scale)")
    parser.add_argument("--plot", metavar="FILE", help="robustness: a PNG of the success rate against the scale")
    parser.add_argument("--realtime", action="store_true",
                        help="robustness: trials through the node processes in real time, one at a time, with "
                        "the achieved loop rate (bezier_leap/cli/bench_realtime.py)")
    parser.add_argument("--workers", type=int, default=DEFAULT_WORKERS,
                        help=f"robustness: worker processes (default {DEFAULT_WORKERS}; 1 = in this process)")


def default_tasks() -> list[str]:
    """The target tasks that exist in ``config/tasks``."""
    from planner_node.tasks import available_tasks

    have = set(available_tasks())
    return [t for t in DEFAULT_TASKS if t in have]


def plan_tasks(tasks: list[str], progress: Progress) -> tuple[dict[str, Plan], dict[str, str]]:
    """Plan every task once: ``(plans, errors)`` with errors = task -> the planner's message."""
    from planner_node.requests import handle_request
    from planner_node.solver import Planner

    plans, errors = {}, {}
    planner = Planner()
    for task in tasks:
        progress.note(f"planning {task}")
        answer = handle_request(planner, task=task)
        if answer.success:
            plans[task] = answer.plan
        else:
            errors[task] = f"planning failed: {answer.message}"
    return plans, errors


def replanner_factory(no_replan: bool) -> tuple[Any, str]:
    """The re-planner factory the trials get and how the report names it: the planner in each
    worker process, its answers dated by their measured wall time (honest lockstep)."""
    if no_replan:
        return None, "off (--no-replan)"
    return ReplannerFactory(), "on (in-process planner, honest timing)"


def run(args: argparse.Namespace) -> int:
    if args.trials is not None and args.trials < 1:
        print("--trials: at least 1", flush=True)
        return 2
    if args.realtime:
        if not (math.isfinite(args.scale) and 0.0 <= args.scale <= 1.0):
            print(f"--scale: a number in [0, 1], got {args.scale:g}", flush=True)
            return 2
        return bench_realtime.run(args, list(args.tasks) if args.tasks else default_tasks(), plan_tasks)
    args.trials = args.trials or DEFAULT_TRIALS
    scales = list(args.sweep) if args.sweep else [args.scale]
    for x in scales:
        if not (math.isfinite(x) and 0.0 <= x <= 1.0):
            print(f"--{'sweep' if args.sweep else 'scale'}: a number in [0, 1], got {x:g}", flush=True)
            return 2
    tasks = list(args.tasks) if args.tasks else default_tasks()
    levels = tuple(dict.fromkeys(args.levels))
    modes = [False, True] if args.compare else [bool(args.no_replan)]
    t0 = time.perf_counter()
    per_run = sum(1 if lv == "nominal" or x == 0.0 else args.trials for x in scales for lv in levels)
    total = len(tasks) * (1 + len(modes) * per_run)
    runs = []
    with Progress(total, "robustness", progress_wanted(args.json), unit="trial") as progress:
        plans, errors = plan_tasks(tasks, progress)
        for task in tasks:
            progress.step(f"planned {task}")
            if task in errors:
                progress.write(f"{task}: {errors[task]}")

        def done(task: str, level: str, r: dict) -> None:
            progress.step(f"{task} {level} seed {r['seed']}: {'ok' if r['success'] else 'FAILED'}")

        for no_replan in modes:
            factory, replan = replanner_factory(no_replan)
            for x in scales:
                res = run_benchmark(plans, levels=levels, trials=args.trials, seed=args.seed, scale=x,
                                    workers=args.workers, options=TrialOptions(), replanner_factory=factory,
                                    on_result=done) if plans else {}
                runs.append({"replanning": replan, "scale": x,
                             "tasks": {t: ({"error": errors[t]} if t in errors else res[t]) for t in tasks}})
    doc = {"machine": machine_info(), "date": time.strftime("%Y-%m-%d"),
           "command": "bezier_leap bench robustness " + _argline(args, tasks),
           "trials": args.trials, "seed": args.seed, "scale": scales[0], "levels": list(levels),
           "replanning": runs[0]["replanning"], "workers": args.workers, "wall_s": time.perf_counter() - t0,
           "tasks": runs[0]["tasks"]}
    if len(runs) > 1:
        doc["runs"] = runs
    if args.plot:
        plot_sweep(runs, args.plot, doc)
    if args.json:
        print(json.dumps(json_ready({"robustness": doc}), indent=1))
    else:
        for r in runs:
            print(format_table(dict(doc, **r)))
    return 0


def plot_sweep(runs: list[dict[str, Any]], path: str, doc: dict[str, Any]) -> None:
    """Success rate [%] against the perturbation scale: one line per task and perturbed level,
    solid with re-planning, dashed without (PNG at ``path``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.0), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    colors = {}
    for replanning in dict.fromkeys(r["replanning"] for r in runs):
        mine = sorted((r for r in runs if r["replanning"] == replanning), key=lambda r: r["scale"])
        for task in mine[0]["tasks"]:
            for level in doc["levels"]:
                if level == "nominal":
                    continue
                pts = [(r["scale"], 100.0 * r["tasks"][task][level]["success_rate"]) for r in mine
                       if "error" not in r["tasks"][task] and level in r["tasks"][task]]
                if not pts:
                    continue
                key = (task, level)
                color = colors.setdefault(key, f"C{len(colors)}")
                ax.plot(*zip(*pts), marker="o", color=color, linestyle="--" if replanning.startswith("off") else "-",
                        label=f"{task} {level}, re-planning {replanning.split(' ')[0]}")
    ax.set_xlabel("perturbation scale (0 = the model, 1 = the level)")
    ax.set_ylabel("success [%]")
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"robustness, {doc['trials']} seeded trials per point, {doc['date']}", fontsize=9)
    fig.savefig(path)


def _argline(args: argparse.Namespace, tasks: list[str]) -> str:
    parts = ["--tasks", *tasks, "--trials", str(args.trials), "--seed", str(args.seed), "--levels", *args.levels]
    if args.sweep:
        parts += ["--sweep", *(f"{x:g}" for x in args.sweep)]
    elif args.scale != 1.0:
        parts += ["--scale", f"{args.scale:g}"]
    if args.compare:
        parts.append("--compare")
    elif args.no_replan:
        parts.append("--no-replan")
    return " ".join(parts)


def format_table(doc: dict[str, Any]) -> str:
    """The results as a text table (one row per task and level)."""
    header = [f"robustness, {doc['date']}, {machine_line()}",
              f"  {doc['command']}",
              f"  {doc['trials']} trials per task and perturbed level (nominal: 1, it is deterministic), "
              f"scale {doc['scale']:g}, re-planning {doc['replanning']}, {doc['wall_s']:.0f} s"]
    columns = BASE_COLUMNS + (("dist ok", 8, lambda r: pct(r.get("distance_rate"))),
                              ("dist err median", 16, lambda r: num(r["distance_error_median_pct"])),
                              ("p90 [%]", 8, lambda r: num(r["distance_error_p90_pct"])))
    return table(header, doc, columns, "bezier_leap trial TASK --level L --seed S")
