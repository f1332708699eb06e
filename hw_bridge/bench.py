"""The lockstep loop benchmark (print-free; ``bezier_leap bench loop`` prints the table).

``bench_loop(seconds=3.0)`` returns::

    {"cross_process_rtf": ..., "in_process_rtf": ...,             # x real time (1.0 = one step per timestep)
     "cross_process_rtf_recording": ..., "recorded_messages": ...,   # the same with the recorder on
     "cross_process_steps_per_s": ..., "in_process_steps_per_s": ...,
     "bare_mujoco_steps_per_s": ..., "timestep_s": 0.00025, "seconds": ...}

* cross-process: a real ``hw_bridge`` process (MuJoCo, lockstep, default config/bridge.yaml) and a
  zero-torque controller process (:mod:`hw_bridge.bench_peer.node`), over DDS on localhost in a
  private ROS domain; the rate is simulated time advanced per wall second seen by the
  controller after a warm-up.
* in-process: :class:`bezier_leap.sim.lockstep.LockstepSim` driven by a trivial controller (a
  fixed hold command: the crouch's static torques + a small PD, validated and applied every step).
* bare: ``MujocoDriver.step()`` alone (MuJoCo step + fall scan), the ceiling for both.
"""
from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bezier_leap.bag import bag_info
from bezier_leap.command import ActuatorCommand
from bezier_leap.sim.lockstep import LockstepSim
from bezier_leap.sim.mujoco_driver import MujocoDriver, static_torques

__all__ = ["bench_loop", "bench_in_process", "bench_cross_process", "bench_bare"]

_PKG_ROOT = str(Path(__file__).resolve().parents[1])


def bench_bare(seconds: float = 1.0) -> float:
    """MujocoDriver.step() per second."""
    d = MujocoDriver()
    d.open()
    n = 0
    t0 = time.perf_counter()
    end = t0 + seconds
    while time.perf_counter() < end:
        for _ in range(1000):
            d.step()
        n += 1000
        if n % 20000 == 0:
            d.reset(posture="crouch")
    return n / (time.perf_counter() - t0)


def bench_in_process(seconds: float = 2.0) -> float:
    """LockstepSim steps per second with a trivial controller."""
    sim = LockstepSim(posture="crouch")
    model = sim.driver.model
    q = model.posture_state("crouch")
    cmd = ActuatorCommand(effort=static_torques(model, q).tolist(), position=q[3:].tolist(), kp=[3.0] * 4,
                          kd=[0.02] * 4)
    for _ in range(200):                       # warm-up
        sim.apply(cmd)
        sim.step()
    n = 0
    t0 = time.perf_counter()
    end = t0 + seconds
    while time.perf_counter() < end:
        for _ in range(500):
            sim.apply(cmd)
            sim.step()
        n += 500
    el = time.perf_counter() - t0
    sim.close()
    return n / el


def _ros_env() -> tuple[dict, object]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bezier_leap_bench_roslog."))
    env["PYTHONPATH"] = os.pathsep.join([_PKG_ROOT, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    holder = None
    try:
        # optional dependency (the ROS test tooling): a free domain id, held while we run
        from domain_coordinator import domain_id
        # random rather than the lowest free id: stacks started by hand often sit on low ids
        holder = domain_id(selector=lambda: random.randint(40, 100))
        env["ROS_DOMAIN_ID"] = str(holder.__enter__())
    except Exception:
        env["ROS_DOMAIN_ID"] = str(random.randint(150, 230))
    return env, holder


def _wait_text(path: Path, text: str, proc: subprocess.Popen, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        out = path.read_text(errors="replace") if path.exists() else ""
        if text in out:
            return out
        if proc.poll() is not None:
            raise RuntimeError(f"process exited ({proc.returncode}) before {text!r}:\n{out[-2000:]}")
        time.sleep(0.05)
    raise RuntimeError(f"timed out waiting for {text!r}")


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    if proc.poll() is None:
        proc.send_signal(2)   # SIGINT once
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def bench_cross_process(seconds: float = 3.0, warmup: float = 1.0, record: bool = False) -> dict:
    """hw_bridge process + benchmark peer process; returns the echo's rate dict
    (``sim_s``, ``wall_s``, ``rtf``, ``states``). ``record``: a recorder process subscribes to
    the two 4 kHz topics during the run (what recording costs the loop: one more subscriber per
    message), and the dict gets ``recorded`` = messages in the bag."""
    env, holder = _ros_env()
    tmp = Path(tempfile.mkdtemp(prefix="bezier_leap_bench."))
    limit = f"{seconds + warmup + 60:.0f}"
    blog = open(tmp / "bridge.log", "wb")
    bridge = subprocess.Popen(["timeout", "-k", "5", limit, sys.executable, "-m", "hw_bridge.node"],
                              stdout=blog, stderr=subprocess.STDOUT, env=env, cwd=str(tmp))
    echo = rec = None
    try:
        _wait_text(tmp / "bridge.log", "hw_bridge ready", bridge, 60)
        if record:
            rlog = open(tmp / "recorder.log", "wb")
            rec = subprocess.Popen(["timeout", "-k", "5", limit, sys.executable, "-m", "recorder.node", "--out",
                                    str(tmp / "bag"), "--topics", "/joint_states", "/joint_command"],
                                   stdout=rlog, stderr=subprocess.STDOUT, env=env, cwd=str(tmp))
            _wait_text(tmp / "recorder.log", "subscribed /joint_states", rec, 60)
        echo = subprocess.Popen(["timeout", "-k", "5", limit, sys.executable, "-m", "hw_bridge.bench_peer.node",
                                 "--measure", str(seconds), "--warmup", str(warmup),
                                 "--seconds", str(seconds + warmup + 30)],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=str(tmp), text=True)
        out, _ = echo.communicate(timeout=seconds + warmup + 60)
        result = next((json.loads(line) for line in reversed(out.splitlines()) if line.startswith("{")), None)
        if result is None:
            raise RuntimeError(f"echo controller printed no result:\n{out[-2000:]}")
        if rec is not None:
            _stop(rec)
            result["recorded"] = bag_info(tmp / "bag").message_count
        return result
    finally:
        if echo is not None and echo.poll() is None:
            echo.kill()
        if rec is not None:
            _stop(rec)
        _stop(bridge)
        blog.close()
        if holder is not None:
            holder.__exit__(None, None, None)


def bench_loop(seconds: float = 3.0, warmup: float = 1.0) -> dict:
    """See the module docstring. ``seconds``: measuring time of each part. Also measures the
    cross-process loop while the recorder records both 4 kHz topics
    (``cross_process_rtf_recording``)."""
    dt = 0.00025
    bare = bench_bare(min(1.0, seconds))
    inproc = bench_in_process(seconds)
    cross = bench_cross_process(seconds, warmup)
    recording = bench_cross_process(seconds, warmup, record=True)
    return {"cross_process_rtf": cross["rtf"], "in_process_rtf": inproc * dt,
            "cross_process_rtf_recording": recording["rtf"], "recorded_messages": recording.get("recorded", 0),
            "cross_process_steps_per_s": cross["rtf"] / dt, "in_process_steps_per_s": inproc,
            "bare_mujoco_steps_per_s": bare, "timestep_s": dt, "seconds": seconds}


if __name__ == "__main__":  # pragma: no cover - manual run
    print(json.dumps(bench_loop(), indent=1))
