"""`bezier_leap export PLAN.json --joint-trajectory OUT.{yaml,json} [--rate HZ]`: a plan file as
the joint-space samples the planner node publishes as ``trajectory_msgs/JointTrajectory``
(:mod:`bezier_leap.joint_trajectory`)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml

from bezier_leap.joint_trajectory import DEFAULT_RATE_HZ, joint_samples, samples_to_dict
from bezier_leap.plan import Plan, PlanError
from bezier_leap.safe_files import write_atomic


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("plan", help="plan file (bezier_leap/plan@1 JSON)")
    parser.add_argument("--joint-trajectory", required=True, metavar="OUT",
                        help="write the JointTrajectory samples to OUT (.yaml/.yml or .json)")
    parser.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ,
                        help=f"sample rate [Hz] (default {DEFAULT_RATE_HZ:g})")


def run(args: argparse.Namespace) -> int:
    out = Path(args.joint_trajectory)
    if out.suffix not in (".yaml", ".yml", ".json"):
        print(f"--joint-trajectory {out}: expected a .yaml, .yml or .json file name")
        return 2
    try:
        plan = Plan.load(args.plan)
    except PlanError as exc:
        print(f"invalid plan {args.plan}: {exc}")
        return 2
    try:
        data = samples_to_dict(joint_samples(plan, args.rate))
    except ValueError as exc:
        print(f"cannot sample {args.plan}: {exc}")
        return 2
    text = json.dumps(data, indent=1) + "\n" if out.suffix == ".json" else yaml.safe_dump(data, sort_keys=False)
    try:
        write_atomic(out, text.encode())
    except OSError as exc:
        print(f"cannot write {out}: {exc.strerror or exc}")
        return 2
    print(f"{out}: {len(data['points'])} samples at {args.rate:g} Hz of {', '.join(data['joint_names'])}")
    return 0
