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
from planner_node.bench_replan import STARTS, bench_replan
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
    # one task at a time to show progress; then the re-plans from perturbed states
    tasks: dict[str, Any] = {}
    for name in _planner_tasks(args):
        progress.note(f"planner: {name}")
        tasks.update(bench_planner([name], repeats=3 if args.quick else 7))
        progress.step(f"planner: {name} done")
    progress.note("planner: re-plans")
    replan = bench_replan([n for n in _planner_tasks(args) if n in STARTS], cases=10 if args.quick else 200)
    progress.step("planner: re-plans done")
    return {"tasks": tasks, "replan": replan}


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


def _met(ok: bool) -> str:
    return "met" if ok else "MISSED"


def _print_planner(res: dict) -> None:
    print("planner: default backend vs the ipopt_reference baseline, same run (solve = median of interleaved "
          "cold solves after the one-time build; build = fresh process)")
    print(f"{'task':15s} {'backend':9s} {'solve ms':>8s} {'base ms':>8s} {'speedup':>7s} {'build s':>7s} "
          f"{'base bld':>8s} {'cached s':>8s} {'warm ms':>7s} {'iter':>4s} {'b.iter':>6s} {'max viol':>8s}  targets")
    for name, r in res["tasks"].items():
        cached = r["cached_build_s"]
        ok_speed = r["speedup_target"] is None or r["speedup"] >= r["speedup_target"]
        ok_cached = cached is not None and cached <= r["cached_build_target_s"]
        backend = r["backend"] + ("" if r["compiled"] else "(vm)")
        print(f"{name:15s} {backend:9s} {r['solve_median_s'] * 1e3:8.1f} {r['baseline_median_s'] * 1e3:8.1f} "
              f"{r['speedup']:7.2f} {r['build_s']:7.2f} {r['baseline_build_s']:8.2f} "
              f"{'-' if cached is None else f'{cached:.2f}':>8s} {r['warm_median_s'] * 1e3:7.1f} {r['iterations']:4d} "
              f"{r['baseline_iterations']:6d} {r['max_violation']:8.1e}  speedup >= {r['speedup_target']}: "
              f"{_met(ok_speed)}, cached build <= {r['cached_build_target_s']} s: {_met(ok_cached)}"
              f"{'' if r['success'] else ', FAILED'}")
    print("re-plans from perturbed states (CoM ±1 cm, ±0.1 m/s, torso ±3°, joints ±2°, ±0.5 rad/s; "
          "latency = the whole call)")
    print(f"{'task':8s} {'start':21s} {'cases':>5s} {'median ms':>9s} {'p95 ms':>7s} {'solve ms':>8s} {'iter':>5s} "
          f"{'success':>7s}  targets")
    for name, starts in res["replan"].items():
        if "error" in starts:
            print(f"{name:8s} {starts['error']}")
            continue
        for where, r in starts.items():
            goals = []
            if r["median_target_s"]:
                ok = r["median_s"] <= r["median_target_s"]
                goals.append(f"median <= {r['median_target_s'] * 1e3:.0f} ms: {_met(ok)}")
            if r["p95_target_s"]:
                goals.append(f"p95 <= {r['p95_target_s'] * 1e3:.0f} ms: {_met(r['p95_s'] <= r['p95_target_s'])}")
            goals.append(f"success >= {r['success_target']}: {_met(r['success_rate'] >= r['success_target'])}")
            label = where + ("" if r["compiled"] else "(vm)")
            print(f"{name:8s} {label:21s} {r['cases']:5d} {r['median_s'] * 1e3:9.1f} {r['p95_s'] * 1e3:7.1f} "
                  f"{r['solve_median_s'] * 1e3:8.1f} {r['iterations_median']:5.0f} {r['success_rate']:7.3f}  "
                  + ", ".join(goals))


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
    steps = {"planner": len(_planner_tasks(args)) + 1, "controller": 1, "loop": 1}
    results = {}
    with Progress(sum(steps[p] for p in parts), "bench", progress_wanted(args.json)) as progress:
        for part in parts:
            results[part] = runners[part](args, progress)
    if args.json:
        doc = {"machine": machine_info(), "date": time.strftime("%Y-%m-%d")}
        if "planner" in results:
            doc["tasks"] = results["planner"]["tasks"]
            doc["replan"] = results["planner"]["replan"]
        for part in ("controller", "loop"):
            if part in results:
                doc[part] = results[part]
        print(json.dumps(doc, indent=1))
        return 0
    print(f"bezier_leap benchmarks, {time.strftime('%Y-%m-%d')}, {machine_line()}")
    for part, res in results.items():
        printers[part](res)
    return 0
