"""`bezier_leap record ...` and `bezier_leap bag {record,recover,info} ...`.

One module serves two COMMANDS entries: ``record`` (the recorder node, run in this process) and
``bag`` (bag tools that need no ROS graph). ``add_arguments`` tells them apart by the
sub-parser's name (``parser.prog`` ends with the command name).
"""
from __future__ import annotations

import argparse
import sys

from bezier_leap.bag import BagError, bag_info, recover_bag
from bezier_leap.bag.errors import os_error_text
from recorder.node import main as recorder_main


def _record_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", "-o", metavar="DIR",
                   help="bag directory to create; must not exist (default: bezier_leap_<date>-<time>)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="topics to record (default: all of the stack's topics, see bezier_leap/topics.py)")
    p.add_argument("--all", action="store_true", help="record every non-hidden topic discovered")
    p.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--compression", choices=("none", "zstd", "lz4"),
                   help="chunk compression (default none: fastest, and a cut-off chunk stays recoverable)")
    p.add_argument("--live-view", nargs="?", type=int, const=8765, metavar="PORT",
                   help="also stream the recorded topics to Foxglove over a WebSocket on 127.0.0.1 "
                        "(default port 8765; needs foxglove-sdk)")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, metavar="ARG",
                   help="everything after --ros-args goes to the node (e.g. -p chunk_interval_s:=0.1)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    command = parser.prog.rsplit(" ", 1)[-1]
    if command == "record":
        _record_arguments(parser)
        parser.set_defaults(bag_command="record")
        return
    sub = parser.add_subparsers(dest="bag_command", metavar="ACTION")
    r = sub.add_parser("record", help="record topics into a bag (same as `bezier_leap record`)")
    _record_arguments(r)
    rec = sub.add_parser("recover", help="make an unfinished/truncated bag readable; reports saved messages",
                         description="Read an unfinished or truncated bag front to back and rewrite it as a "
                                     "complete MCAP. The original file is kept as <name>.mcap.orig.")
    rec.add_argument("path", help="bag directory or .mcap file")
    info = sub.add_parser("info", help="topics, types, counts, duration (no ROS graph needed)")
    info.add_argument("path", help="bag directory or .mcap file")


def run(args: argparse.Namespace) -> int:
    command = getattr(args, "bag_command", None)
    if command == "record":
        return _run_record(args)
    if command in ("recover", "info"):
        try:
            if command == "recover":
                print(recover_bag(args.path).summary())
            else:
                print(bag_info(args.path).format())
        except BagError as exc:
            # one line: the messages may quote text from a crafted file
            print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        except OSError as exc:  # the library words its own I/O errors; this is the last resort
            print(f"error: {args.path}: {os_error_text(exc)}", file=sys.stderr)
            return 2
        return 0
    print("usage: bezier_leap bag {record,recover,info} ... (see --help)", file=sys.stderr)
    return 2


def _run_record(args: argparse.Namespace) -> int:
    argv: list[str] = []
    if args.out:
        argv += ["--out", args.out]
    if args.topics:
        argv += ["--topics", *args.topics]
    if args.all:
        argv.append("--all")
    if args.seconds is not None:
        argv += ["--seconds", str(args.seconds)]
    if args.compression:
        argv += ["--compression", args.compression]
    if getattr(args, "live_view", None) is not None:
        argv += ["--live-view", str(args.live_view)]
    if args.ros_args is not None:
        argv += ["--ros-args", *args.ros_args]
    return recorder_main(argv)
