"""``bezier_leap reproduce [--quick|--full] [--json] [--out DIR]``: the paper's §3.2 comparison.

Runs :mod:`planner_node.reproduce` (the stand-up of Table 3 with the proposed method and the two
reference formulations, re-simulated with the full-body dynamics), prints the table and writes
the figures and ``reproduce.json``; on a terminal a progress bar shows each step. See
docs/reproduce.md.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bezier_leap.cli.progress import Progress, progress_wanted
from planner_node import reproduce


def add_arguments(parser: argparse.ArgumentParser) -> None:
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="CI mode (default): 3 solves each, no sweep")
    mode.add_argument("--full", action="store_true",
                      help="full mode: 7 solves each, the linear-interpolation check and the mesh sweep")
    parser.add_argument("--json", action="store_true", help="print the table as JSON ({\"rows\": [...], ...})")
    parser.add_argument("--out", type=Path, default=Path("out/reproduce"),
                        help="directory for the figures and reproduce.json (default: out/reproduce/)")
    parser.add_argument("--sweep", action="store_true", help="run the mesh-sensitivity sweep (also in quick mode)")
    parser.add_argument("--no-sweep", action="store_true", help="skip the sweep in full mode")
    parser.add_argument("--sweep-nodes", default="5,10,20,40,80",
                        help="node counts of the sweep (default 5,10,20,40,80)")
    parser.add_argument("--nodes", type=int, help="nodes per phase for the table (default: the task's, 20)")
    parser.add_argument("--repeats", type=int, help="solves per problem (median reported)")
    parser.add_argument("--no-figures", action="store_true", help="do not write PNG figures")
    parser.add_argument("--verbose", action="store_true", help="one line per step on stderr")


def run(args: argparse.Namespace) -> int:
    full = bool(args.full)
    repeats = args.repeats or (7 if full else 3)
    if repeats < 1:
        print("--repeats: must be >= 1", file=sys.stderr)
        return 2
    if args.nodes is not None and not 3 <= args.nodes <= 400:
        print("--nodes: must be in [3, 400]", file=sys.stderr)
        return 2
    try:
        sweep_nodes = tuple(int(v) for v in args.sweep_nodes.split(",") if v.strip())
    except ValueError:
        print(f"--sweep-nodes: expected comma-separated integers, got {args.sweep_nodes!r}", file=sys.stderr)
        return 2
    if any(not 3 <= n <= 400 for n in sweep_nodes):
        print("--sweep-nodes: every node count must be in [3, 400]", file=sys.stderr)
        return 2
    sweep = (full and not args.no_sweep) or args.sweep
    grfs = ("coarse", "smooth") if full else ("coarse",)
    problems = len(reproduce.FORMULATIONS) * len(reproduce.GRF_TASKS)
    # the steps are the lines reproduce logs: per problem its build and its row (solves and
    # re-simulation), per sweep entry one line; then the figures
    total = 2 * problems + (len(reproduce.FORMULATIONS) * len(sweep_nodes) * len(grfs) if sweep else 0)
    total += 0 if args.no_figures else 1

    with Progress(total, "reproduce", progress_wanted(args.json)) as progress:
        steps = [0]

        def log(msg: str) -> None:
            if args.verbose:
                progress.write(msg)
            progress.step(msg)
            steps[0] += 1
            if steps[0] == problems:   # all built: the interleaved solves come next
                progress.note(f"solving each problem {repeats} times")

        progress.note(f"building the {problems} problems")
        result = reproduce.measure(repeats=repeats, nodes=args.nodes, linear_check=full, log=log)
        if sweep:
            progress.note("mesh sweep")
            result.sweep = reproduce.run_sweep(sweep_nodes, grfs=grfs, repeats=3 if full else 1, log=log)
        result.meta["mode"] = "full" if full else "quick"
        figures = []
        args.out.mkdir(parents=True, exist_ok=True)
        if not args.no_figures:
            progress.note("figures")
            figures = reproduce.write_figures(result, args.out)
            progress.step("figures written")
    result.meta["figures"] = [str(p) for p in figures]
    data = result.to_json()
    (args.out / "reproduce.json").write_text(json.dumps(data, indent=1) + "\n")
    table = reproduce.format_table(result)
    (args.out / "reproduce.txt").write_text(table + "\n")
    if args.json:
        print(json.dumps(data))
    else:
        print(table)
        if figures:
            print("figures: " + ", ".join(str(p) for p in figures))
    return 0 if all(r.success for r in result.rows) else 1
