"""`bezier_leap plot PLAN_OR_BAG [--out DIR]`: write PNG figures of a plan file or a recorded run."""
from __future__ import annotations

import argparse
import sys

from bezier_leap.bag import BagError
from bezier_leap.plan import PlanError
from bezier_leap.plots import PlotError, plot_path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", metavar="PLAN_OR_BAG",
                        help="plan file (bezier_leap/plan@1 JSON), bag directory or .mcap file")
    parser.add_argument("--out", "-o", metavar="DIR",
                        help="output directory for the PNGs (default: <input name>_plots next to the input)")


def run(args: argparse.Namespace) -> int:
    try:
        figures = plot_path(args.path, args.out)
    except (PlotError, BagError, PlanError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for name, data in figures.items():
        print(f"{data.path}  ({name}: {data.title})")
        for note in dict.fromkeys(data.notes):
            print(f"    note: {note}")
    return 0
