"""Shared fixtures of test/unit and test/ros. ROS isolation (domain id, localhost discovery, log
dir) is set by scripts/run_tests.sh; when pytest is run directly we set the same here.

This folder has no __init__.py, so pytest puts it on sys.path when it loads this file: the tests
of both folders import ``helpers`` (test/helpers) and ``conftest`` from here."""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Iterator

import pytest

from bezier_leap.cli.processes import Proc

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bezier_leap_roslog."))
if "ROS_DOMAIN_ID" not in os.environ:
    # run directly (not through scripts/run_tests.sh): pick a domain from the pid, away from 0
    os.environ["ROS_DOMAIN_ID"] = str(101 + os.getpid() % 100)
os.environ.setdefault("MPLBACKEND", "Agg")
# the planner's compiled-function cache: a private one per test session, and no background
# compiles unless a test asks for them (they take minutes of CPU per problem structure)
os.environ.setdefault("BEZIER_LEAP_CACHE_DIR", tempfile.mkdtemp(prefix="bezier_leap_cache."))
os.environ.setdefault("BEZIER_LEAP_NO_COMPILE", "1")
# re-plan correctness is checked with a generous wall limit: a loaded machine must not decide it
os.environ.setdefault("BEZIER_LEAP_REPLAN_MAX_WALL_S", "10")


class RosProcess(Proc):
    """A node (or any ROS program) in its own process, under `timeout -k` so a hung shutdown
    (destroy_node can spin after a late SIGTERM) cannot outlive the test — the demo's
    :class:`bezier_leap.cli.processes.Proc`, with this test session's environment."""

    def __init__(self, args: list[str], log_path: Path, seconds: float = 120.0, env: dict | None = None):
        super().__init__(log_path.stem, args, log_path.parent, seconds, dict(os.environ, **(env or {})))

    def wait_for_output(self, text: str, timeout: float = 30.0) -> None:
        self.wait_for(text, timeout)


@pytest.fixture
def ros_process(tmp_path: Path) -> Iterator:
    """Factory: ros_process([exe, args...], name=..., seconds=...) -> RosProcess, stopped at teardown."""
    started: list[RosProcess] = []

    def start(args: list[str], name: str = "proc", seconds: float = 120.0, env: dict | None = None) -> RosProcess:
        p = RosProcess(args, tmp_path / f"{name}.log", seconds=seconds, env=env)
        started.append(p)
        return p

    yield start
    for p in reversed(started):
        p.stop()
