"""``bezier_leap bench planner|controller|loop|all|robustness [--json] [--quick]``: the benchmarks as tables.

Each package measures itself (``planner_node.bench``, ``controller_node.bench``,
``hw_bridge.bench``); this module drives them, hands the controller benchmark the planner's
``leap`` plan, and prints the results. ``robustness`` (seeded closed-loop trials in perturbed
worlds, minutes rather than seconds, so not part of ``all``) is :mod:`bezier_leap.cli.bench_robustness`.
"""
from __future__ import annotations

import argparse
import json
import time
from typing import Any

from bezier_leap.cli import bench_robustness
from bezier_leap.cli.progress import Progress, progress_wanted
from bezier_leap.host_info import machine_info, machine_line
from bezier_leap.plan import Plan
from controller_node.bench import bench_controller
from hw_bridge.bench import bench_loop
from planner_node.requests import handle_request
from planner_node.bench import CHANGED_TARGET, bench_planner
from planner_node.solver import Planner

PARTS = ("planner", "controller", "loop")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("what", choices=[*PARTS, "all", "robustness"], help="which benchmark")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    parser.add_argument("--quick", action="store_true", help="fewer repeats / shorter runs (CI)")
    parser.add_argument("--tasks", nargs="*", help="planner: only these tasks; robustness: these tasks (any task "
                        f"name; default the ones of {', '.join(bench_robustness.DEFAULT_TASKS)} that exist)")
    bench_robustness.add_arguments(parser)


def _planner_tasks(args: argparse.Namespace) -> list[str]:
    return list(args.tasks or CHANGED_TARGET)


def _planner(args: argparse.Namespace, progress: Progress) -> dict:
    # one task at a time (each on a fresh Planner, as bench_planner does anyway) to show progress
    out: dict[str, Any] = {}
    for name in _planner_tasks(args):
        progress.note(f"planner: {name}")
        out.update(bench_planner([name], repeats=3 if args.quick else 5))
        progress.step(f"planner: {name} done")
    return out


def leap_plan() -> Plan | None:
    """The planner's ``leap`` plan, the controller benchmark's load; None if it does not solve."""
    answer = handle_request(Planner(), task="leap")
    return answer.plan if answer.success else None


def _controller(args: argparse.Namespace, progress: Progress) -> dict:
    progress.note("controller: planning the leap")
    plan = leap_plan()
    progress.note("controller: closed loop and the 4 kHz run")
    # without a leap plan the controller benchmark falls back to its hand-made stand-up
    result = bench_controller(seconds=2.0 if args.quick else 10.0, plan=plan,
                              source="planner leap" if plan is not None else None)
    progress.step("controller done")
    return result


def _loop(args: argparse.Namespace, progress: Progress) -> dict:
    progress.note("loop: bare, in-process, cross-process, cross-process recording")
    result = bench_loop(seconds=2.0 if args.quick else 10.0)
    progress.step("loop done")
    return result


def _print_planner(res: dict) -> None:
    print("planner (IPOPT/MUMPS; solve = median of repeated solves after the one-time build)")
    print(f"{'task':16s} {'build [s]':>9s} {'solve [ms]':>10s} {'warm [ms]':>9s} {'iter':>5s} "
          f"{'max viol':>9s} {'target [ms]':>11s} {'paper [ms]':>10s}  ok")
    for name, r in res.items():
        tgt = f"{r['target_s'] * 1e3:.0f}" if r["target_s"] else "-"
        paper = f"{r['paper_s'] * 1e3:.0f}" if r["paper_s"] else "-"
        met = "yes" if r["success"] and r["target_s"] and r["solve_median_s"] <= r["target_s"] else "MISSED"
        warm_half = "" if r["warm_median_s"] <= 0.5 * r["solve_median_s"] else " (warm > half of cold)"
        print(f"{name:16s} {r['build_s']:9.2f} {r['solve_median_s'] * 1e3:10.1f} {r['warm_median_s'] * 1e3:9.1f} "
              f"{r['iterations']:5d} {r['max_violation']:9.1e} {tgt:>11s} {paper:>10s}  {met}{warm_half}")


def _print_controller(r: dict) -> None:
    print("controller (tick compute on a real plan; real-time deadline loop at the target rate)")
    for k, v in r.items():
        print(f"  {k:18s} {v:.3f}" if isinstance(v, float) else f"  {k:18s} {v}")


def _print_loop(r: dict) -> None:
    print("lockstep simulation at 4 kHz (x real time)")
    for k, v in r.items():
        print(f"  {k:18s} {v:.3f}" if isinstance(v, float) else f"  {k:18s} {v}")


def run(args: argparse.Namespace) -> int:
    if args.what == "robustness":
        return bench_robustness.run(args)
    parts = list(PARTS) if args.what == "all" else [args.what]
    runners = {"planner": _planner, "controller": _controller, "loop": _loop}
    printers = {"planner": _print_planner, "controller": _print_controller, "loop": _print_loop}
    steps = {"planner": len(_planner_tasks(args)), "controller": 1, "loop": 1}
    results = {}
    with Progress(sum(steps[p] for p in parts), "bench", progress_wanted(args.json)) as progress:
        for part in parts:
            results[part] = runners[part](args, progress)
    if args.json:
        doc = {"machine": machine_info(), "date": time.strftime("%Y-%m-%d")}
        if "planner" in results:
            doc["tasks"] = results["planner"]
        for part in ("controller", "loop"):
            if part in results:
                doc[part] = results[part]
        print(json.dumps(doc, indent=1))
        return 0
    print(f"bezier_leap benchmarks, {time.strftime('%Y-%m-%d')}, {machine_line()}")
    for part, res in results.items():
        printers[part](res)
    return 0
