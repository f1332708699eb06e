"""`bezier_leap demo`: plan a motion (default the leap with its landing, ``leap_land``), execute it in
MuJoCo through the three nodes with feedback re-planning, print the summary.

The orchestration is :mod:`bezier_leap.cli.demo_stack`, the summary :mod:`bezier_leap.run_summary`.
``--json`` prints the summary as one JSON object. Re-plans take effect when their answer arrives
in wall time, so a run with re-planning is not bit-for-bit repeatable; ``--no-replan`` gives the
repeatable lockstep run (the same ``motion_digest`` every time). ``--node-prefix`` and
``--node-env`` run single nodes elsewhere (e.g. in another network namespace:
``scripts/multihost_demo.sh``).
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys

from bezier_leap.cli.demo_stack import NODES, run_demo
from bezier_leap.plan import Plan, PlanError
from bezier_leap.run_summary import format_summary, json_ready


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default="leap_land",
                        help="planner task (config/tasks): leap_land (default), leap, jump, standup, ...")
    parser.add_argument("--driver", choices=("mujoco", "udp"), default="mujoco",
                        help="bridge driver: mujoco (default) or udp (with the MuJoCo-backed driver simulator)")
    parser.add_argument("--realtime", action="store_true",
                        help="real-time mode: bridge at wall pace, controller 4 kHz deadline loop (default lockstep)")
    parser.add_argument("--plan", metavar="FILE", help="execute this plan file instead of asking the planner")
    parser.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                        help="planner task override (repeatable), e.g. targets.com_height=0.17")
    parser.add_argument("--settle", type=float, default=1.0, help="simulated seconds after the plan's end (landing)")
    parser.add_argument("--out", metavar="DIR", help="output directory (default out/demo_<task>_<time>)")
    parser.add_argument("--no-record", action="store_true", help="do not start the recorder")
    parser.add_argument("--no-plots", action="store_true", help="do not plot the bag")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--no-replan", action="store_true",
                        help="execute the plan without feedback re-planning (a bit-for-bit repeatable lockstep run)")
    parser.add_argument("--controller-arg", action="append", default=[], metavar="ARG",
                        help="extra ROS argument for controller_node, e.g. -p law.touchdown:=kinematic (repeatable)")
    parser.add_argument("--node-prefix", action="append", default=[], metavar="NODE=COMMAND",
                        help="run NODE (" + ", ".join(NODES) + ") as COMMAND followed by its own command, "
                        "e.g. 'bridge=ip netns exec ns_b' (repeatable)")
    parser.add_argument("--node-env", action="append", default=[], metavar="NODE=NAME=VALUE",
                        help="set NAME=VALUE in NODE's environment, "
                        "e.g. 'bridge=FASTRTPS_DEFAULT_PROFILES_FILE=b.xml' (repeatable)")


def node_options(prefix_specs: list[str], env_specs: list[str]) -> tuple[dict, dict]:
    """``--node-prefix`` / ``--node-env`` as run_demo's ``node_prefix`` / ``node_env``."""
    prefixes: dict[str, list[str]] = {}
    envs: dict[str, dict[str, str]] = {}
    for spec in prefix_specs:
        node, sep, command = spec.partition("=")
        if not sep or node not in NODES or not command.strip():
            raise ValueError(f"--node-prefix {spec!r}: expected NODE=COMMAND with NODE one of {', '.join(NODES)}")
        prefixes[node] = shlex.split(command)
    for spec in env_specs:
        node, sep, assignment = spec.partition("=")
        name, sep2, value = assignment.partition("=")
        if not sep or not sep2 or node not in NODES or not name:
            raise ValueError(f"--node-env {spec!r}: expected NODE=NAME=VALUE with NODE one of {', '.join(NODES)}")
        envs.setdefault(node, {})[name] = value
    return prefixes, envs


def run(args: argparse.Namespace) -> int:
    plan = None
    if args.plan:
        try:
            plan = Plan.load(args.plan)
        except PlanError as exc:
            print(f"invalid plan {args.plan}: {exc}", file=sys.stderr)
            return 2

    try:
        prefixes, envs = node_options(args.node_prefix, args.node_env)
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return 2

    def log(text: str) -> None:
        print(f"demo: {text}", file=sys.stderr, flush=True)

    try:
        s = run_demo(task=args.task, driver=args.driver, out_dir=args.out, record=not args.no_record,
                     plots=not args.no_plots, settle_s=args.settle, plan=plan, overrides=args.override,
                     controller_mode="realtime" if args.realtime else "lockstep",
                     controller_args=["-p", f"replan:={'false' if args.no_replan else 'true'}", *args.controller_arg],
                     log=log, node_prefix=prefixes, node_env=envs)
    except RuntimeError as exc:
        print(f"demo failed: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(json_ready(s), allow_nan=False))
    else:
        print(format_summary(s))
    return 0 if not s.get("fell") and not s.get("incomplete") and not s.get("stopped_early") else 3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bezier_leap demo", description=__doc__.split("\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
