"""`bezier_leap bench planner|controller|loop|all [--json] [--quick]`: benchmarks as tables."""
from __future__ import annotations

import argparse
import json
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("what", choices=["planner", "controller", "loop", "all"], help="which benchmark")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    parser.add_argument("--quick", action="store_true", help="fewer repeats / shorter runs (CI)")
    parser.add_argument("--tasks", nargs="*", help="planner: only these tasks")


def _planner(args) -> dict:
    from planner_node.bench import bench_planner
    return bench_planner(args.tasks, repeats=3 if args.quick else 5)


def _controller(args) -> dict:
    from controller_node.bench import bench_controller
    return bench_controller(seconds=2.0 if args.quick else 10.0)


def _loop(args) -> dict:
    from hw_bridge.bench import bench_loop
    return bench_loop(seconds=2.0 if args.quick else 10.0)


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
    from bezier_leap.machine import machine_info, machine_line

    parts = ["planner", "controller", "loop"] if args.what == "all" else [args.what]
    runners = {"planner": _planner, "controller": _controller, "loop": _loop}
    printers = {"planner": _print_planner, "controller": _print_controller, "loop": _print_loop}
    results = {}
    for part in parts:
        try:
            results[part] = runners[part](args)
        except ImportError as exc:
            results[part] = {"error": f"not available: {exc}"}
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
        if "error" in res:
            print(f"{part}: {res['error']}")
        else:
            printers[part](res)
    return 0
