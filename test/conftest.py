"""Shared fixtures. ROS isolation (domain id, localhost discovery, log dir) is set by
scripts/run_tests.sh; when pytest is run directly we set the same here."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterator

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bezier_leap_roslog."))
if "ROS_DOMAIN_ID" not in os.environ:
    # run directly (not through scripts/run_tests.sh): pick a domain from the pid, away from 0
    os.environ["ROS_DOMAIN_ID"] = str(101 + os.getpid() % 100)
os.environ.setdefault("MPLBACKEND", "Agg")


class RosProcess:
    """A node (or any ROS program) in its own process, under `timeout -k` so a hung shutdown
    (DESIGN.md §5: destroy_node can spin after a late SIGTERM) cannot outlive the test."""

    def __init__(self, args: list[str], log_path: Path, seconds: float = 120.0, env: dict | None = None):
        self.log_path = log_path
        self._log = open(log_path, "wb")
        cmd = ["timeout", "-k", "5", f"{seconds:.0f}", *args]
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=dict(os.environ, **(env or {})), cwd=str(ROOT))

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def wait_for_output(self, text: str, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return
            if self.proc.poll() is not None:
                raise AssertionError(f"process exited ({self.proc.returncode}) before printing {text!r}:\n{self.output()}")
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {text!r}:\n{self.output()}")

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT once (never signal a process that is already exiting), then wait; kill as a last resort."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode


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
