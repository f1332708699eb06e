"""The ``bezier_leap`` command line: one entry point, one module per subcommand (COMMANDS).

This package is the top layer: the only part of ``bezier_leap`` that may import the node
packages and rclpy. Only the module of the subcommand that runs is imported, so
``bezier_leap --help`` stays fast and imports neither CasADi, MuJoCo nor rclpy.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Callable, Sequence

# name -> (module, one-line help). The module provides `add_arguments(parser)` and `run(args) -> int`.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("bezier_leap.cli.demo", "plan a motion (default leap_land), execute it through the nodes, re-planning"),
    "model": ("bezier_leap.cli.model", "print the robot model (Table 1), check a posture, write URDF/MJCF"),
    "plan": ("bezier_leap.cli.plan", "solve a task (config/tasks) and write the plan file"),
    "trial": ("bezier_leap.cli.trial", "one robustness trial of a motion (perturbed world, ground-truth verdict)"),
    "bench": ("bezier_leap.cli.bench", "benchmarks: planner, controller, loop, robustness (tables or --json)"),
    "record": ("bezier_leap.cli.bag", "record the stack's topics into a rosbag2 MCAP bag (node: recorder)"),
    "bag": ("bezier_leap.cli.bag", "bag tools: info, recover an unfinished bag, record"),
    "plot": ("bezier_leap.cli.plot", "plot a plan file or a recorded run (PNG figures)"),
    "reproduce": ("bezier_leap.cli.reproduce", "reproduce the paper's §3.2 comparison (table, Fig. 5-7, mesh sweep)"),
    "validate": ("bezier_leap.cli.validate", "validate a plan file (bezier_leap/plan@1 JSON)"),
    "export": ("bezier_leap.cli.export", "export a plan file as JointTrajectory samples (YAML or JSON)"),
    "lifecycle": ("bezier_leap.cli.lifecycle", "a managed node's lifecycle state or one transition; /diagnostics"),
    "params": ("bezier_leap.cli.params", "list every node's parameters (name, type, default, range, description)"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser. Every subcommand is listed; only ``command``'s module is imported
    to add its arguments (argparse needs them only for the subcommand that is parsed)."""
    parser = argparse.ArgumentParser(
        prog="bezier_leap",
        description="Plan and execute dynamic legged motions with closed-form Bezier GRFs.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if name == command:
            importlib.import_module(module).add_arguments(p)
    return parser


def _command_name(argv: Sequence[str]) -> str | None:
    """The subcommand of ``argv``: its first argument that is not an option (the top-level
    parser has no options that take a value), or None."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line on ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_name(argv))
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 0
    run: Callable[[argparse.Namespace], int] = importlib.import_module(args._module).run
    try:
        return int(run(args) or 0)
    except KeyboardInterrupt:
        return 130
