"""`bezier_leap` command line: one entry point, subcommands registered in COMMANDS.

Each subcommand lives in its own module and is imported only when it runs, so `--help` stays
fast and does not import CasADi, MuJoCo or rclpy.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Callable, Sequence

# name -> (module, one-line help). The module provides `add_arguments(parser)` and `run(args) -> int`.
COMMANDS: dict[str, tuple[str, str]] = {

    "demo": ("bezier_leap.cli_demo", "plan the leap, execute it in MuJoCo through the three nodes, print the summary"),
    "model": ("bezier_leap.cli_model", "print the robot model (Table 1), check a posture, write URDF/MJCF"),
    "plan": ("bezier_leap.cli_plan", "solve a task (config/tasks) and write the plan file"),
    "bench": ("bezier_leap.cli_bench", "benchmarks: planner, controller, loop (tables or --json)"),
    "record": ("bezier_leap.cli_bag", "record the stack's topics into a rosbag2 MCAP bag (node: recorder)"),
    "bag": ("bezier_leap.cli_bag", "bag tools: info, recover an unfinished bag, record"),
    "plot": ("bezier_leap.cli_plot", "plot a plan file or a recorded run (PNG figures)"),
    "reproduce": ("bezier_leap.cli_reproduce", "reproduce the paper's §3.2 comparison (table, Fig. 5-7, mesh sweep)"),
    "validate": ("bezier_leap.cli_validate", "validate a plan file (bezier_leap/plan@1 JSON)"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bezier_leap",
        description="Plan and execute dynamic legged motions with closed-form Bezier GRFs.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        _lazy_arguments(p, module)
    return parser


def _lazy_arguments(parser: argparse.ArgumentParser, module: str) -> None:
    """Let the subcommand module add its arguments when its sub-parser is used.

    argparse has no lazy hook, so subcommand modules keep their imports light at module level
    (heavy imports go inside `run`) and we import them here.
    """
    mod = importlib.import_module(module)
    mod.add_arguments(parser)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 0
    run: Callable[[argparse.Namespace], int] = importlib.import_module(args._module).run
    try:
        return int(run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
