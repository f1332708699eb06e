"""The stack's node processes, for the demo and the tests (ROS-free).

Each node runs under ``timeout -k`` so a hung shutdown cannot outlive its run, with its output in
a log file, and is stopped with one SIGINT. :func:`ros_domain` gives a run its own ROS domain.
"""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator, Sequence

try:  # a ROS 2 package; without it a domain id is derived from the process id
    from domain_coordinator import domain_id
except ImportError:  # pragma: no cover - installed with the ROS wheels
    domain_id = None

ROOT = Path(__file__).resolve().parents[2]


def executable(name: str, module: str) -> list[str]:
    """The venv console script ``name`` next to this interpreter, else ``python -m module``."""
    exe = Path(sys.executable).parent / name
    if exe.exists():
        return [str(exe)]
    return [sys.executable, "-m", module]


class Proc:
    """One node process under ``timeout -k``; output to a log file."""

    def __init__(self, name: str, args: Sequence[str], log_dir: Path, seconds: float, env: dict):
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "wb")
        cmd = ["timeout", "-k", "5", f"{seconds:.0f}", *args]
        self.cmd = cmd
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, env=env, cwd=str(ROOT))

    def output(self) -> str:
        self._log.flush()
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def wait_for(self, text: str, timeout: float) -> None:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if text in self.output():
                return
            if self.proc.poll() is not None:
                raise RuntimeError(f"{self.name} exited ({self.proc.returncode}) before '{text}':\n"
                                   f"{self.output()[-3000:]}")
            time.sleep(0.05)
        raise RuntimeError(f"{self.name}: no '{text}' within {timeout:.0f} s:\n{self.output()[-3000:]}")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGINT once (never signal a process that is already exiting), wait, kill last."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.proc.wait(5)
        self._log.close()
        return self.proc.returncode

    def kill(self) -> None:
        """SIGKILL the node *and* the ``timeout`` wrapper: timeout leads its own process group
        (killing only the wrapper would leave the node running)."""
        if self.proc.poll() is None:
            try:
                if os.getpgid(self.proc.pid) == self.proc.pid:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                else:
                    self.proc.kill()
            except ProcessLookupError:
                pass
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(5)


def node_env(log_dir: Path) -> dict:
    """The environment of the node processes: localhost discovery, ROS logs under ``log_dir``,
    unbuffered output, and this source tree first on PYTHONPATH."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_LOG_DIR", str(log_dir / "ros"))
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.setdefault("MPLBACKEND", "Agg")
    # the source tree first, so the nodes run this checkout even with a stale editable install
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


@contextlib.contextmanager
def ros_domain() -> Iterator[None]:
    """Reserve a free ROS domain for the run unless ROS_DOMAIN_ID is set."""
    if os.environ.get("ROS_DOMAIN_ID"):
        yield
        return
    if domain_id is None:
        os.environ["ROS_DOMAIN_ID"] = str(101 + os.getpid() % 100)
        yield
        return
    with domain_id() as did:
        os.environ["ROS_DOMAIN_ID"] = str(did)
        try:
            yield
        finally:
            os.environ.pop("ROS_DOMAIN_ID", None)
