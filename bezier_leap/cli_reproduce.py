"""`bezier_leap reproduce [--quick|--full] [--json] [--out DIR]`: the paper's §3.2 comparison.

Solves the stand-up (Table 3) with the proposed closed-form-GRF method and the two reference
formulations (CM collocation, full-body collocation), cost 0 and the GRF regularization of eq. 36,
in one run (solves interleaved, so the time ratios hold on a noisy machine); re-simulates every
plan with the full-body dynamics (scipy DOP853, rtol 1e-10); prints one table with the paper's
numbers alongside and writes Fig. 5/6/7-like PNGs (and, in full mode or with --sweep, the
mesh-sensitivity sweep). See docs/reproduce.md.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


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
    parser.add_argument("--verbose", action="store_true", help="progress on stderr")


def run(args: argparse.Namespace) -> int:
    from planner_node import reproduce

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

    def log(msg: str) -> None:
        if args.verbose:
            print(msg, file=sys.stderr, flush=True)

    result = reproduce.measure(repeats=repeats, nodes=args.nodes, linear_check=full, log=log)
    if (full and not args.no_sweep) or args.sweep:
        result.sweep = reproduce.run_sweep(sweep_nodes, grfs=("coarse", "smooth") if full else ("coarse",),
                                           repeats=3 if full else 1, log=log)
    result.meta["mode"] = "full" if full else "quick"
    figures = []
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.no_figures:
        figures = reproduce.write_figures(result, args.out)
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
