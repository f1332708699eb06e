"""`bezier_leap plan TASK [--set key=value ...] --out plan.json`: solve a task and write the plan."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from bezier_leap.plan import PlanError
from planner_node.requests import handle_request, summary_lines
from planner_node.solver import Planner
from planner_node.tasks import available_tasks


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", nargs="?", default="", help="task name (config/tasks/NAME.yaml); or use --spec")
    parser.add_argument("--spec", type=Path, help="a task file (YAML) instead of a task name")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a task value, e.g. constraints.final_com.z=0.17 (repeatable)")
    parser.add_argument("--out", type=Path, help="write the plan file here")
    parser.add_argument("--progress", action="store_true",
                        help="print every iteration (otherwise only after the solve has run for 1 s)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--list", action="store_true", help="list the available tasks and exit")


def run(args: argparse.Namespace) -> int:
    if args.list:
        print("\n".join(available_tasks()))
        return 0
    spec = ""
    if args.spec:
        try:
            spec = args.spec.read_text()
        except OSError as exc:
            print(f"cannot read task file {args.spec}: {exc.strerror}", file=sys.stderr)
            return 2
    if not args.task and not spec:
        print("give a task name or --spec FILE (bezier_leap plan --list shows the tasks)", file=sys.stderr)
        return 2
    t_start = time.perf_counter()

    def progress(info) -> None:
        if args.progress or info.elapsed_s > 1.0:
            print(f"  iter {info.iteration:4d}  objective {info.objective:+.6e}  inf_pr {info.inf_pr:.2e}  "
                  f"{info.elapsed_s:6.2f} s", file=sys.stderr, flush=True)

    answer = handle_request(Planner(), task=args.task, task_spec=spec, overrides=args.overrides,
                            on_iteration=progress)
    if not answer.success:
        print(f"planning failed: {answer.message}", file=sys.stderr)
        if args.json:
            print(json.dumps({"success": False, "message": answer.message}))
        return 1
    plan = answer.plan
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        try:
            plan.save(args.out)
        except PlanError as exc:  # e.g. a symlink planted at <out>.tmp: refused, one line
            print(f"error: {exc}", file=sys.stderr)
            return 2
    if args.json:
        print(json.dumps({"success": True, "message": answer.message, "report": plan.to_dict()["report"],
                          "out": str(args.out) if args.out else None}))
    else:
        print("\n".join(summary_lines(plan)))
        print(f"  wall time {time.perf_counter() - t_start:.2f} s" + (f"; wrote {args.out}" if args.out else ""))
    return 0
