"""The demo orchestration: the stack's nodes as separate processes, and the client node ``demo``.

:func:`run_demo` (``bezier_leap demo`` and the closed-loop tests) starts the nodes, gets the plan,
arms the controller, resets the simulation to the plan's start, starts the plan, records the
executed motion until the plan's end plus a settle time, stops the nodes and returns the summary
(:mod:`bezier_leap.run_summary`). The sequence, and why a lockstep run is repeatable:
docs/demo.md.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import rclpy
from bezier_leap_msgs import msg as msgs
from bezier_leap_msgs.msg import BridgeStatus, ControllerState, GroundTruth
from bezier_leap_msgs.srv import PlanTrajectory, Replan, Reset, SetPlan, Step
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.node import Node
from rclpy.qos import QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from bezier_leap import topics
from bezier_leap.bag import read_bag
from bezier_leap.cdr import JointStateCodec
from bezier_leap.cli.processes import ROOT, Proc, executable, ros_domain
from bezier_leap.cli.processes import node_env as base_node_env
from bezier_leap.plan import Plan, plan_from_msg, plan_to_msg
from bezier_leap.plots import plot_bag
from bezier_leap.run_summary import RunRecord, json_ready, stopped_early, summarize
from hw_bridge.link_key import write_key


# ----------------------------------------------------------------------------------------------
# the client node


class DemoClient:
    """The ``demo`` node: service clients with timeouts and retries, and the recordings."""

    def __init__(self, subscribe_states: bool = True) -> None:
        self.node = Node("demo")
        n = self.node
        self.srv = {
            "plan": (n.create_client(PlanTrajectory, topics.PLAN_SERVICE), PlanTrajectory),
            "replan": (n.create_client(Replan, topics.REPLAN_SERVICE), Replan),
            "set_plan": (n.create_client(SetPlan, topics.CONTROLLER_SET_PLAN), SetPlan),
            "start": (n.create_client(Trigger, topics.CONTROLLER_START), Trigger),
            "reset": (n.create_client(Reset, topics.RESET_SERVICE), Reset),
            "estop": (n.create_client(SetBool, topics.ESTOP_SERVICE), SetBool),
            "pause": (n.create_client(SetBool, topics.PAUSE_SERVICE), SetBool),
            "step": (n.create_client(Step, topics.STEP_SERVICE), Step),
            "controller_params": (n.create_client(SetParameters, "/controller/set_parameters"), SetParameters),
            "controller_get_params": (n.create_client(GetParameters, "/controller/get_parameters"), GetParameters),
        }
        self.js: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.gt: list[tuple] = []
        self.ctrl: list[dict] = []
        self.bridge: list[dict] = []
        self.recording = False
        self._decode = JointStateCodec(topics.JOINT_STATE_NAMES).decode
        self.subscribe_states = subscribe_states
        self.io = None
        self._io_subs = []
        if subscribe_states:
            # the high-rate streams on a hidden helper node that is drained directly (take_message)
            # from a deep buffer: the Python executor would fall behind at 4 kHz and delay the
            # low-rate topics (controller state, bridge status) that the demo reacts to
            deep = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=4000,
                              reliability=QoSReliabilityPolicy.BEST_EFFORT)
            self.io = Node("_demo_io")
            self._io_subs = [self.io.create_subscription(JointState, topics.JOINT_STATES, self._on_js, deep, raw=True),
                             self.io.create_subscription(GroundTruth, topics.GROUND_TRUTH, self._on_gt, deep)]
        n.create_subscription(ControllerState, topics.CONTROLLER_STATE, self._on_ctrl, 10)
        n.create_subscription(BridgeStatus, topics.BRIDGE_STATUS, self._on_bridge, 10)
        self.last_stamp_ns = -1

    # -- recordings -------------------------------------------------------------------------------
    def _on_js(self, data: bytes) -> None:
        d = self._decode(data)
        if d is not None:
            stamp, _names, pos, _vel, eff = d
        else:   # a layout the codec does not read: let rclpy deserialize it
            m = deserialize_message(data, JointState)
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            pos, eff = np.asarray(m.position, float), np.asarray(m.effort, float)
        if stamp == self.last_stamp_ns:
            return
        self.last_stamp_ns = stamp
        if self.recording and len(pos) >= 7:
            effort = np.array(eff[3:7], float) if len(eff) >= 7 else np.zeros(4)
            self.js.append((stamp, np.array(pos[:7], float), effort))

    def _on_gt(self, m) -> None:
        if self.recording:
            st = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            # (stamp, q, contact_front, contact_hind, body_contact, dq, torso_position)
            self.gt.append((st, np.array(m.q, float), bool(m.contact_front), bool(m.contact_hind),
                            bool(m.body_contact), np.array(m.dq, float), np.array(m.torso_position, float)))

    def _on_ctrl(self, m) -> None:
        self.ctrl.append({
            "stamp_ns": m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, "mode": m.mode,
            "fault": m.fault, "task": m.task, "phase": m.phase, "phase_index": int(m.phase_index),
            "plan_time": float(m.plan_time), "ticks": int(m.ticks), "overruns": int(m.overruns),
            "rate_hz_mean": float(m.rate_hz_mean), "period_p99_us": float(m.period_p99_us),
            "period_max_us": float(m.period_max_us), "tick_p99_us": float(m.tick_p99_us),
            "state_age_ms": float(m.state_age_ms), "tau": [float(x) for x in m.tau],
            "com_error": [float(x) for x in m.com_error],
            "replans_requested": int(m.replans_requested), "replans_adopted": int(m.replans_adopted),
            "replans_failed": int(m.replans_failed), "replan_latency_median_ms": float(m.replan_latency_median_ms)})
        if len(self.ctrl) > 20000:
            del self.ctrl[:10000]

    def _on_bridge(self, m) -> None:
        self.bridge.append({"stamp_ns": m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                            "state": m.state, "fault": m.fault, "driver": m.driver, "steps": int(m.steps),
                            "paused": bool(m.paused),
                            "sim_time": float(m.sim_time), "commands_rejected": int(m.commands_rejected),
                            "torque_clamps": int(m.torque_clamps), "joint_limit_hits": int(m.joint_limit_hits),
                            "command_age_ms": float(m.command_age_ms), "rx_s": time.monotonic()})
        if len(self.bridge) > 20000:
            del self.bridge[:10000]

    # -- spinning and calls --------------------------------------------------------------------------
    def drain(self) -> None:
        for sub in self._io_subs:
            h, typ, raw, cb = sub.handle, sub.msg_type, sub.raw, sub.callback
            while True:
                r = h.take_message(typ, raw)
                if r is None:
                    break
                cb(r[0])

    def _once(self, timeout: float) -> None:
        self.drain()
        rclpy.spin_once(self.node, timeout_sec=min(timeout, 0.01) if self._io_subs else timeout)

    def spin(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while True:
            rem = t_end - time.monotonic()
            if rem <= 0:
                break
            self._once(min(rem, 0.05))

    def spin_until(self, cond: Callable[[], bool], timeout: float) -> bool:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if cond():
                return True
            self._once(0.02)
        return cond()

    def call(self, name: str, fill: Callable[[Any], None] | None = None, timeout: float = 5.0,
             retries: int = 3, wait_service: float = 30.0):
        """Call a service; a lost reply times out and the call is retried."""
        client, typ = self.srv[name]
        if not client.wait_for_service(timeout_sec=wait_service):
            raise RuntimeError(f"service for '{name}' not available after {wait_service:.0f} s")
        last = None
        for attempt in range(retries):
            req = typ.Request()
            if fill is not None:
                fill(req)
            fut = client.call_async(req)
            t_end = time.monotonic() + timeout
            while not fut.done() and time.monotonic() < t_end:
                self._once(0.02)
            if fut.done():
                return fut.result()
            last = f"no reply within {timeout:.0f} s (attempt {attempt + 1}/{retries})"
            client.remove_pending_request(fut)
        raise RuntimeError(f"service '{name}': {last}")

    def sim_time(self) -> float:
        if self.subscribe_states:
            return self.last_stamp_ns * 1e-9 if self.last_stamp_ns >= 0 else math.nan
        return self.bridge[-1]["sim_time"] if self.bridge else math.nan

    def plan_start_ns(self) -> int | None:
        """Sim stamp [ns] of the plan start (``stamp − plan_time`` of /controller/state: the
        controller's plan time is an exact number of ns), None before it is known."""
        for c in self.ctrl:
            if c["mode"] in ("running",) and c["plan_time"] > 0.0:
                return c["stamp_ns"] - int(round(c["plan_time"] * 1e9))
        return None

    def plan_start(self) -> float:
        ns = self.plan_start_ns()
        return ns * 1e-9 if ns is not None else math.nan

    def destroy(self) -> None:
        with contextlib.suppress(Exception):
            self.node.destroy_node()
        if self.io is not None:
            with contextlib.suppress(Exception):
                self.io.destroy_node()


# ----------------------------------------------------------------------------------------------
# the run


def default_out_dir(task: str) -> Path:
    """``out/demo_<task>_<date>_<time>`` in the source tree."""
    return ROOT / "out" / f"demo_{task}_{time.strftime('%Y%m%d_%H%M%S')}"


def run_demo(task: str = "leap", driver: str = "mujoco", out_dir: str | Path | None = None,
             record: bool = True, plots: bool = True, settle_s: float = 1.0, arm_s: float = 0.1,
             controller_mode: str = "lockstep", controller_args: Sequence[str] = (),
             bridge_args: Sequence[str] = (), plan: Plan | None = None, overrides: Sequence[str] = (),
             wall_timeout_s: float = 240.0, log: Callable[[str], None] = lambda s: None,
             during: Callable[[DemoClient, dict], None] | None = None,
             node_prefix: Mapping[str, Sequence[str]] | None = None,
             node_env: Mapping[str, Mapping[str, str]] | None = None) -> dict[str, Any]:
    """Run the demo; returns the summary dict (plus ``bag``, ``plots``, ``logs``, ``loop``).

    ``plan``: execute this plan instead of asking the planner (the planner is then not started).
    ``node_prefix``: per node (:data:`NODES`), words put before its command inside ``timeout -k``
    (e.g. ``ip netns exec NS``: the node runs on another network); ``node_env``: per node,
    variables added to its environment (e.g. a Fast DDS profile file). Without them every node runs
    here with this process's environment.
    ``during(client, procs)``: called once after the start (fault-injection tests); if it
    returns True the run ends there (no summary of the motion).
    """
    out = Path(out_dir) if out_dir else default_out_dir(task)
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    t_wall0 = time.monotonic()
    plan_used = None
    bag_dir = None
    summary: dict[str, Any] = {}
    prefixes, envs = _node_options(node_prefix, node_env)
    with ros_domain():
        base_env = base_node_env(logs)
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        procs: dict[str, Proc] = {}

        def start(name: str, label: str, cmd: list[str]) -> Proc:
            return Proc(label, [*prefixes.get(name, ()), *cmd], logs, life, dict(base_env, **envs.get(name, {})))

        key_dir: str | None = None
        life = wall_timeout_s + 30
        try:
            if plan is None:
                procs["planner"] = start("planner", "planner_node", executable("planner_node", "planner_node.node"))
            bargs = _bridge_args(driver, controller_mode, bridge_args)
            if driver == "udp":
                # a fresh pre-shared key for this run only, in a private directory (mode 0700, the
                # key file 0600), given to both ends of the link and removed after the run
                key_dir = tempfile.mkdtemp(prefix="bezier_leap_link_")
                key_file = str(write_key(Path(key_dir) / "udp_link.key"))
                procs["driver_sim"] = start("driver_sim", "driver_sim",
                                            executable("bezier_leap_driver_sim", "hw_bridge.driver_sim")
                                            + ["--key-file", key_file, "--port", str(_free_udp_port()), "--mode",
                                               "lockstep" if controller_mode == "lockstep" else "realtime",
                                               "--ground-truth-every", str(GROUND_TRUTH_EVERY)])
                procs["driver_sim"].wait_for("driver_sim ready", 30)
                port = _port_of(procs["driver_sim"].output())
                bargs += ["-p", f"udp_port:={port}", "-p", f"udp_key_file:={key_file}"]
            procs["bridge"] = start("bridge", "hw_bridge", executable("hw_bridge", "hw_bridge.node") + bargs)
            procs["controller"] = start("controller", "controller_node",
                                        executable("controller_node", "controller_node.node")
                                        + ["--ros-args", "-p", f"mode:={controller_mode}", "-p", "plan_source:=service",
                                           # real time on a shared 2-core machine: stalls of tens of
                                           # ms happen while the planner solves; 0.2 s, not 0.05 s,
                                           # for the state's age and the plan clock's step alike
                                           *(["-p", "state_timeout_s:=0.2", "-p", "realtime_max_gap_s:=0.2"]
                                             if controller_mode != "lockstep" else []),
                                           *controller_args])
            if record and (ROOT / "recorder" / "node.py").exists():
                bag_dir = out / "bag"
                procs["recorder"] = start("recorder", "recorder",
                                          executable("recorder", "recorder.node") + ["--out", str(bag_dir)])
            for name, text in (("bridge", "hw_bridge ready"), ("controller", "controller ready"),
                               ("planner", "planner ready"), ("recorder", "[recorder] recording to")):
                if name in procs:
                    procs[name].wait_for(text, 60)
            log("nodes ready: " + ", ".join(procs))
            rclpy.init()
            # with a recorder the executed motion is read back from the bag afterwards: the demo
            # process then does not take the 4 kHz streams itself (it would compete for the CPU)
            client = DemoClient(subscribe_states=bag_dir is None)
            try:
                summary, plan_used = _execute(client, procs, task, plan, overrides, arm_s, settle_s,
                                              wall_timeout_s, log, during)
            finally:
                client.destroy()
                rclpy.try_shutdown()
        finally:
            codes = {}
            for name in ("recorder", "controller", "bridge", "driver_sim", "planner"):
                if name in procs:
                    codes[name] = procs[name].stop()
            if key_dir is not None:
                shutil.rmtree(key_dir, ignore_errors=True)
    if bag_dir is not None and bag_dir.exists() and plan_used is not None:
        try:
            rec = _record_from_bag(bag_dir, summary.pop("_record"))
            extra = {k: summary[k] for k in ("loop", "controller_final", "replanning", "bridge_final",
                                             "sim_time_s", "plan_report", "incomplete", "stopped_early")
                     if k in summary}
            summary = summarize(plan_used, rec)
            summary.update(extra)
            summary["executed_from"] = "bag"
        except Exception as exc:  # keep the live summary (if any) and say why
            summary["bag_read_error"] = f"{type(exc).__name__}: {exc}"
    summary.pop("_record", None)
    summary["logs"] = str(logs)
    summary["exit_codes"] = codes
    bag = None
    if "recorder" in procs and bag_dir is not None and bag_dir.exists():
        bag = str(bag_dir)
    summary["bag"] = bag
    if bag is None:
        summary["recording"] = ("disabled" if not record else
                                "not available (no recorder package)" if not (ROOT / "recorder" / "node.py").exists()
                                else "failed (see logs/recorder.log)")
    summary["plots"] = None
    if bag and plots:
        try:
            figs = plot_bag(bag, out / "plots")
            summary["plots"] = str(out / "plots") if figs else None
        except Exception as exc:  # plots are a convenience: report, don't fail the demo
            summary["plots_error"] = f"{type(exc).__name__}: {exc}"
    summary["wall_s"] = time.monotonic() - t_wall0
    (out / "summary.json").write_text(json.dumps(json_ready(summary), indent=1) + "\n")
    return summary


NODES = ("planner", "bridge", "controller", "recorder", "driver_sim")   # the names of node_prefix / node_env


def _node_options(prefix: Mapping[str, Sequence[str]] | None, env: Mapping[str, Mapping[str, str]] | None,
                  ) -> tuple[dict[str, list[str]], dict[str, dict[str, str]]]:
    """Checked copies of run_demo's per-node command prefixes and environments."""
    prefixes = {k: [str(w) for w in v] for k, v in (prefix or {}).items()}
    envs = {k: {str(a): str(b) for a, b in v.items()} for k, v in (env or {}).items()}
    unknown = sorted((set(prefixes) | set(envs)) - set(NODES))
    if unknown:
        raise ValueError(f"unknown node name(s) {unknown}: expected some of {list(NODES)}")
    return prefixes, envs


GROUND_TRUTH_EVERY = 2   # steps: the bridge's (MuJoCo) and the driver simulator's (udp) ground-truth rate


def _bridge_args(driver: str, mode: str, extra: Sequence[str]) -> list[str]:
    args = ["--ros-args", "-p", f"driver:={driver}", "-p", f"mode:={'lockstep' if mode == 'lockstep' else 'realtime'}",
            "-p", f"ground_truth_every:={GROUND_TRUTH_EVERY}"]
    return args + list(extra)


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _port_of(text: str) -> int:
    for line in text.splitlines():
        if "driver_sim ready" in line and "port=" in line:
            return int(line.split("port=")[1].split()[0])
    raise RuntimeError(f"driver_sim did not print its port:\n{text}")


def _execute(client: DemoClient, procs: dict, task: str, plan: Plan | None, overrides: Sequence[str],
             arm_s: float, settle_s: float, wall_timeout_s: float, log: Callable[[str], None],
             during: Callable | None) -> dict[str, Any]:
    t_end_wall = time.monotonic() + wall_timeout_s

    def pause(on: bool) -> None:
        def fill(req):
            req.data = on

        res = client.call("pause", fill, timeout=10.0)
        if not res.success:
            log(f"bridge pause({on}) refused: {res.message}")

    lockstep = "mode:=lockstep" in procs["controller"].cmd
    # 0. lockstep: pause the simulation while the plan is computed and armed (an idle controller
    #    damps: the robot would sink onto its belly before the reset, and the 4 kHz ping-pong would
    #    compete with the solver for the CPU). Real time runs on like a real robot: the robot
    #    damps until the reset to the plan's start, and the controller sees fresh states all along.
    if lockstep:
        pause(True)
    # 1. the plan
    if plan is None:
        def fill_plan(req):
            req.task = task
            req.overrides = list(overrides)

        res = client.call("plan", fill_plan, timeout=120.0, retries=2)
        if not res.success:
            raise RuntimeError(f"planner: {res.message}")
        plan = plan_from_msg(res.trajectory)
        traj = res.trajectory
        log(f"plan: {res.message}")
        if _controller_replans(client, plan.task):
            _warm_up_replanner(client, plan, t_end_wall, log)
        else:
            log(f"re-planner: not warmed up (the controller does not re-plan plans of task '{plan.task}')")
    else:
        traj = plan_to_msg(plan, msgs)

    # 2. arm the controller, reset the bridge to the plan's start, settle, start
    def fill_set(req):
        req.trajectory = traj
        req.start = False

    res = client.call("set_plan", fill_set, timeout=10.0)
    if not res.success:
        raise RuntimeError(f"controller rejected the plan: {res.message}")
    log(f"controller: {res.message}")
    n_ctrl = len(client.ctrl)
    armed = client.spin_until(lambda: any(c["mode"] == msgs.ControllerState.MODE_ARMED and c["task"] == plan.task
                                          for c in client.ctrl[n_ctrl:]), 30.0)
    if not armed:
        raise RuntimeError("the controller did not arm the plan (no 'armed' state with the plan's task)")

    def fill_reset(req):
        req.posture = ""
        req.q = [float(v) for v in plan.initial_q]

    res = client.call("reset", fill_reset, timeout=10.0)
    if not res.success:
        raise RuntimeError(f"bridge reset failed: {res.message}")
    if lockstep:
        # still paused: the plan starts exactly arm_s of sim time after the reset state, whenever
        # the start request arrives (controller parameter start_at_s) -> a repeatable run
        res = client.call("step", lambda req: setattr(req, "steps", 0), timeout=10.0)
        if not res.success:
            raise RuntimeError(f"bridge sim time query failed: {res.message}")
        t_reset_ns = int(round(res.sim_time * 1e9))
        start_ns = t_reset_ns + int(round(arm_s * 1e9))
        _set_controller_param(client, "start_at_s", start_ns * 1e-9)
        client.recording = True
        res = client.call("start", timeout=10.0)
        if not res.success:
            raise RuntimeError(f"controller start failed: {res.message}")
        log(f"controller: {res.message}")
        pause(False)
    else:
        t_reset = client.sim_time()
        client.spin_until(lambda: client.sim_time() > t_reset + 1e-9, 10.0)
        t_arm0 = client.sim_time()
        client.spin_until(lambda: client.sim_time() >= t_arm0 + arm_s, 30.0)
        client.recording = True
        res = client.call("start", timeout=10.0)
        if not res.success:
            raise RuntimeError(f"controller start failed: {res.message}")
        log(f"controller: {res.message}")
    if during is not None and during(client, procs):
        # the fault-injection hook ended the run
        ctrl, bridge = client.ctrl[-1] if client.ctrl else {}, client.bridge[-1] if client.bridge else {}
        s = {"task": plan.task, "_record": _record(client, None), "aborted_by_hook": True,
             "controller_final": ctrl, "bridge_final": bridge,
             "stopped_early": stopped_early(ctrl, bridge, plan.duration)}
        return s, None
    # 3. wait for the plan's end + settle (simulated time)
    ok = client.spin_until(lambda: client.plan_start_ns() is not None, 20.0)
    if not ok:
        raise RuntimeError("the controller never reported running")
    end_ns = client.plan_start_ns() + int(round((plan.duration + settle_s) * 1e9))
    t_stop = end_ns * 1e-9
    while client.sim_time() < t_stop and time.monotonic() < t_end_wall:
        client.spin(0.1)
        if not all(p.alive() for n, p in procs.items() if n != "recorder"):
            dead = [n for n, p in procs.items() if not p.alive()]
            log(f"process(es) exited early: {dead}")
            break
    client.recording = False
    client.spin(0.2)
    rec = _record(client, end_ns)
    s = summarize(plan, rec) if client.subscribe_states else {"task": plan.task}
    s["_record"] = rec
    last = client.ctrl[-1] if client.ctrl else {}
    s["loop"] = {k: last.get(k) for k in ("mode", "ticks", "overruns", "rate_hz_mean", "period_p99_us",
                                          "period_max_us", "tick_p99_us")}
    s["loop"]["mode"] = "lockstep" if "lockstep" in " ".join(procs["controller"].cmd) else "realtime"
    s["controller_final"] = {k: last.get(k) for k in ("mode", "fault", "phase", "plan_time")}
    s["replanning"] = {k: last.get(k) for k in ("replans_requested", "replans_adopted", "replans_failed",
                                                "replan_latency_median_ms")}
    s["bridge_final"] = client.bridge[-1] if client.bridge else {}
    s["sim_time_s"] = client.sim_time()
    s["plan_report"] = {"status": plan.report.status, "success": plan.report.success,
                        "solve_time_s": plan.report.solve_time_s}
    if client.sim_time() < t_stop:
        s["incomplete"] = f"stopped at sim time {client.sim_time():.3f} s before {t_stop:.3f} s"
    stopped = stopped_early(s["controller_final"], s["bridge_final"], plan.duration)
    if stopped:
        s["stopped_early"] = stopped
    return s, plan


def _run_record(js: Sequence[tuple], gt: Sequence[tuple], plan_start_ns: int | None, end_ns: int | None,
                controller: dict, bridge: dict) -> RunRecord:
    """A RunRecord from rows ``js`` (stamp_ns, q[7], tau[4]) and ``gt`` (stamp_ns, q[7],
    contact_front, contact_hind, body_contact)."""
    js_ns = np.array([r[0] for r in js], np.int64)
    gt_ns = np.array([g[0] for g in gt], np.int64)
    return RunRecord(
        js_t=js_ns * 1e-9, js_ns=js_ns,
        js_q=np.array([r[1] for r in js], float).reshape(-1, 7),
        js_tau=np.array([r[2] for r in js], float).reshape(-1, 4),
        gt_t=gt_ns * 1e-9, gt_ns=gt_ns,
        gt_q=np.array([g[1] for g in gt], float).reshape(-1, 7),
        gt_contact=np.array([(g[2], g[3]) for g in gt], bool).reshape(-1, 2),
        gt_body=np.array([g[4] for g in gt], bool),
        plan_start=plan_start_ns * 1e-9 if plan_start_ns is not None else math.nan,
        plan_start_ns=plan_start_ns, end_ns=end_ns, controller=controller, bridge=bridge)


def _record(client: DemoClient, end_ns: int | None) -> RunRecord:
    return _run_record(client.js, client.gt, client.plan_start_ns(), end_ns,
                       client.ctrl[-1] if client.ctrl else {}, client.bridge[-1] if client.bridge else {})


def _record_from_bag(bag_dir: Path, live: RunRecord) -> RunRecord:
    """The executed motion from the recorded bag (joint states, ground truth); the plan start,
    the run's end and the last controller/bridge states from the live record."""
    js, gt = [], []
    for m in read_bag(str(bag_dir), topics=[topics.JOINT_STATES, topics.GROUND_TRUTH]):
        h = m.msg.header.stamp
        st = h.sec * 1_000_000_000 + h.nanosec
        if m.topic == topics.JOINT_STATES:
            pos = list(m.msg.position)
            eff = list(m.msg.effort)
            if len(pos) >= 7:
                js.append((st, pos[:7], eff[3:7] if len(eff) >= 7 else [0.0] * 4))
        else:
            gt.append((st, list(m.msg.q), bool(m.msg.contact_front), bool(m.msg.contact_hind),
                       bool(m.msg.body_contact)))
    js.sort(key=lambda r: r[0])
    gt.sort(key=lambda r: r[0])
    # de-duplicate re-published states (same stamp)
    dd, last = [], None
    for r in js:
        if r[0] != last:
            dd.append(r)
            last = r[0]
    return _run_record(dd, gt, live.plan_start_ns, live.end_ns, live.controller, live.bridge)


def _warm_up_replanner(client: DemoClient, plan: Plan, t_end_wall: float, log: Callable[[str], None]) -> None:
    """Wait until the planner has built the re-plan problem of every phase of ``plan``.

    The planner builds them in the background once it has answered a plan (one NLP per starting
    phase; without compiled libraries each takes seconds), and a re-plan request for a phase whose
    problem is not built yet waits for that build — far beyond the controller's re-plan timeout,
    so the motion would run without re-plans. One re-plan per phase from the plan's own state at
    its second node (``adopt`` false: nothing changes) returns once that phase's problem is built;
    the simulation is paused meanwhile."""
    plan_id = str(plan.extra.get("plan_id", ""))
    if not plan_id:
        log("re-planner: the plan has no id; not warmed up")
        return
    t0 = time.monotonic()
    for k, ph in enumerate(plan.phases):
        if len(ph.node_t) < 2:
            continue
        left = t_end_wall - time.monotonic() - 60.0     # keep time for the motion itself
        if left <= 0.0:
            log(f"re-planner: no time left to warm up phase {k} ({ph.type})")
            return

        def fill(req, k=k, ph=ph):
            req.plan_id = plan_id
            req.plan_time = float(ph.node_t[1])
            req.phase_index = k
            req.phase_elapsed = float(ph.node_t[1] - ph.t_start)
            req.q = [float(v) for v in ph.node_q[1]]
            req.dq = [float(v) for v in ph.node_dq[1]]
            req.adopt = False

        res = client.call("replan", fill, timeout=left, retries=1)
        log(f"re-planner: phase {k} ({ph.type}) ready after {time.monotonic() - t0:.1f} s"
            + ("" if res.success else f" (its warm-up re-plan did not converge: {res.message[:100]})"))


def _controller_replans(client: DemoClient, task: str) -> bool:
    """Whether the controller asks re-plans of a plan of ``task``: its ``replan`` parameter and its
    law's ``feedback_replan`` for that task (``task_law.<task>.feedback_replan`` where the task has
    its own, else ``law.feedback_replan``), as the node has them (command line, file and defaults
    resolved)."""
    def flags(names: list[str]) -> list[bool | None]:
        # rclpy answers no values at all if one of the names is not declared
        res = client.call("controller_get_params", lambda req: req.names.extend(names), timeout=10.0)
        return [bool(v.bool_value) if v.type == ParameterType.PARAMETER_BOOL else None for v in res.values]

    replan, law = (flags(["replan", "law.feedback_replan"]) + [None, None])[:2]
    if replan is not True:
        return False
    own = flags([f"task_law.{task}.feedback_replan"])
    return own[0] is True if own and own[0] is not None else law is True


def _set_controller_param(client: DemoClient, name: str, value: float) -> None:
    def fill(req):
        req.parameters = [Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                                    double_value=float(value)))]

    res = client.call("controller_params", fill, timeout=10.0)
    if not res.results or not res.results[0].successful:
        why = res.results[0].reason if res.results else "no result"
        raise RuntimeError(f"controller parameter {name} = {value!r} refused: {why}")
