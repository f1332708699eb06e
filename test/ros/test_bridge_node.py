"""The bridge node (hw_bridge) as a separate process over real DDS: lockstep clock, services,
e-stop, NaN/huge commands, command timeout, bad parameters, real-time mode, plus the udp driver end
to end with a driver_sim process that gets SIGKILLed."""
from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT

if str(ROOT) not in sys.path:   # hw_bridge importable before the editable install knows it
    sys.path.insert(0, str(ROOT))

from bezier_leap.model import default_model  # noqa: E402
from bezier_leap.command import ActuatorCommand  # noqa: E402
from bezier_leap.sim.mujoco_driver import static_torques  # noqa: E402
from hw_bridge.link_key import write_key  # noqa: E402

DT_NS = 250_000


@pytest.fixture(scope="module")
def model():
    return default_model()


def _hold_command(model, posture="crouch", kp=3.0, kd=0.02):
    q = model.posture_state(posture)
    return ActuatorCommand(effort=static_torques(model, q).tolist(), position=q[3:].tolist(), kp=[kp] * 4, kd=[kd] * 4)


rclpy = pytest.importorskip("rclpy")


@pytest.fixture(scope="module")
def ros():
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bridge_test", context=ctx)
    yield node
    rclpy.try_shutdown(context=ctx)


class BridgeClient:
    """The test's side: subscribes the bridge outputs, answers states (a tiny lockstep controller),
    calls services. Runs in the test process."""

    def __init__(self, node):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, QoSReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool
        from std_srvs.srv import SetBool, Trigger

        from bezier_leap import topics
        from bezier_leap_msgs.msg import BridgeStatus, GroundTruth, JointCommand
        from bezier_leap_msgs.srv import Reset, Step

        self.node = node
        self.JointCommand, self.Bool = JointCommand, Bool
        be = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.BEST_EFFORT)
        self.ex = SingleThreadedExecutor(context=node.context)
        self.ex.add_node(node)
        self.states = {}            # stamp -> (position, velocity, effort)
        self.order = []             # distinct stamps in arrival order
        self.clock = None
        self.status = None
        self.gt = None
        self.policy = None          # state (stamp, pos, vel, eff) -> JointCommand fields dict, or None
        self.answered = set()
        self.seq = 0
        self.subs = [
            node.create_subscription(JointState, topics.JOINT_STATES, self._on_state, be),
            node.create_subscription(Clock, topics.CLOCK, self._on_clock, be),
            node.create_subscription(BridgeStatus, topics.BRIDGE_STATUS, self._on_status,
                                     QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE)),
            node.create_subscription(GroundTruth, topics.GROUND_TRUTH, self._on_gt, be),
        ]
        self.pub = node.create_publisher(JointCommand, topics.JOINT_COMMAND, be)
        self.estop_pub = node.create_publisher(Bool, topics.ESTOP_TOPIC, 10)
        self.cli = {"reset": node.create_client(Reset, topics.RESET_SERVICE),
                    "pause": node.create_client(SetBool, topics.PAUSE_SERVICE),
                    "step": node.create_client(Step, topics.STEP_SERVICE),
                    "estop": node.create_client(SetBool, topics.ESTOP_SERVICE),
                    "arm": node.create_client(Trigger, topics.ARM_SERVICE)}
        self.types = {"reset": Reset, "pause": SetBool, "step": Step, "estop": SetBool, "arm": Trigger}

    def close(self):
        for s in self.subs:
            self.node.destroy_subscription(s)
        self.node.destroy_publisher(self.pub)
        self.node.destroy_publisher(self.estop_pub)
        for c in self.cli.values():
            self.node.destroy_client(c)

    # --- callbacks
    def _on_state(self, m):
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        if stamp not in self.states:
            self.order.append(stamp)
        self.states[stamp] = (np.array(m.position), np.array(m.velocity), np.array(m.effort))
        if self.policy is not None:      # answer re-published states too (their answer may be lost)
            fields = self.policy(stamp, *self.states[stamp])
            if fields is not None:
                self.answer(stamp, **fields)

    def answer(self, stamp, effort=(0.0,) * 4, mode=0, kp=(0.0,) * 4, kd=(0.0,) * 4, position=(0.0,) * 4):
        c = self.JointCommand()
        c.header.stamp.sec, c.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        self.seq += 1
        c.sequence = self.seq
        c.mode = mode
        c.effort = [float(x) for x in effort]
        c.kp = [float(x) for x in kp]
        c.kd = [float(x) for x in kd]
        c.position = [float(x) for x in position]
        self.answered.add(stamp)
        self.pub.publish(c)

    def _on_clock(self, m):
        self.clock = m.clock.sec * 1_000_000_000 + m.clock.nanosec

    def _on_status(self, m):
        self.status = m

    def _on_gt(self, m):
        self.gt = m

    # --- helpers
    @property
    def latest(self):
        return self.order[-1] if self.order else None

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.002)

    def spin_until(self, pred, timeout=10.0, what="condition"):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return
            self.ex.spin_once(timeout_sec=0.002)
        raise AssertionError(f"timed out waiting for {what}; status={self.status}")

    def call(self, name, timeout=10.0, **fields):
        cli = self.cli[name]
        self.spin_until(lambda: cli.service_is_ready(), timeout, f"service {name}")
        req = self.types[name].Request()
        for k, v in fields.items():
            setattr(req, k, v)
        fut = cli.call_async(req)
        self.spin_until(fut.done, timeout, f"{name} response")
        return fut.result()

    def run_steps(self, n, policy=None, timeout=30.0):
        """Answer n new states (distinct stamps) with ``policy`` (default zero torque)."""
        self.policy = policy or (lambda stamp, p, v, e: {})
        start = len(self.answered)
        if self.latest is not None and self.latest not in self.answered:
            self.answer(self.latest, **self.policy(self.latest, *self.states[self.latest]))
        self.spin_until(lambda: len(self.answered) - start >= n, timeout, f"{n} lockstep steps")
        self.policy = None
        # the bridge now waits at the state after the last answered one
        self.spin_until(lambda: self.latest not in self.answered, timeout, "the next (unanswered) state")


def _bridge_cmd(*params):
    args = [sys.executable, "-m", "hw_bridge.node", "--ros-args"]
    for p in params:
        args += ["-p", p]
    return args


def _hold_policy(model, effort_scale=1.0):
    cmd = _hold_command(model)

    def policy(stamp, pos, vel, eff):
        return {"effort": [effort_scale * e for e in cmd.effort], "kp": cmd.kp, "kd": cmd.kd, "position": cmd.position}
    return policy


@pytest.mark.ros
def test_node_lockstep_services_estop_faults(ros, ros_process, model):
    kd_safe = 0.5
    bridge = ros_process(_bridge_cmd("command_timeout_s:=0.4", f"kd_safe:={kd_safe}", "ground_truth_every:=4"),
                         name="hw_bridge", seconds=90)
    bridge.wait_for_output("hw_bridge ready", timeout=30)
    c = BridgeClient(ros)
    try:
        c.spin_until(lambda: c.latest is not None and c.status is not None, 15, "first state and status")
        assert c.status.driver == "mujoco" and c.status.lockstep
        t0 = c.latest
        c.spin(0.6)                      # > command_timeout_s: held until the first command (no free run)
        assert c.latest == t0, "the simulation waits for its first command"

        # --- /clock advances exactly one step per command
        n = 300
        c.run_steps(n, _hold_policy(model))
        c.spin(0.1)                      # < command_timeout_s: nothing moves without commands
        assert c.latest == t0 + n * DT_NS, (c.latest - t0) / DT_NS
        assert c.clock == c.latest
        stamps = [s for s in c.order if s >= t0]
        assert np.all(np.diff(stamps) == DT_NS), "every state of the run was seen once, one step apart"
        c.spin_until(lambda: c.status.state == "ok", 5, "status ok")
        c.spin_until(lambda: c.gt is not None, 5, "ground truth")
        assert abs(c.gt.grf_front[1] + c.gt.grf_hind[1] - model.mass * model.gravity) < 0.5

        # --- pause / step
        assert not c.call("step", steps=5).success, "step needs pause"
        assert c.call("pause", data=True).success
        tp = c.latest
        c.policy = _hold_policy(model)
        c.spin(0.1)
        c.policy = None
        assert c.latest == tp, "paused: answers do not advance"
        r = c.call("step", steps=10)
        assert r.success and abs(r.sim_time - (tp + 10 * DT_NS) * 1e-9) < 1e-12
        c.spin_until(lambda: c.clock == tp + 10 * DT_NS, 5, "clock after step")
        assert c.call("pause", data=False).success
        c.run_steps(20, _hold_policy(model))

        # --- reset
        r = c.call("reset", posture="no_such_posture")
        assert not r.success and "unknown posture" in r.message
        r = c.call("reset", q=[0.0, 0.1, 0.0])
        assert not r.success
        r = c.call("reset", q=[math.nan] * 7)
        assert not r.success
        before = c.latest
        r = c.call("reset", posture="crouch")
        assert r.success, r.message
        c.spin_until(lambda: c.latest == before + DT_NS, 5, "the reset state (one step later)")
        qt_expected, _ = model.com_to_torso_state(model.posture_state("crouch"), np.zeros(7))
        np.testing.assert_allclose(c.states[c.latest][0], qt_expected, atol=1e-12)
        c.run_steps(40, _hold_policy(model))

        # --- e-stop via the topic: once engaged, the next step is damped
        c.estop_pub.publish(c.Bool(data=True))
        c.spin_until(lambda: c.status.state == "estop", 5, "estop status (topic)")
        k = c.latest
        c.answer(k, **_hold_policy(model)(k, *c.states[k]))
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "the step after the e-stop")
        v_k = c.states[k][1]
        np.testing.assert_allclose(c.states[k + DT_NS][2][3:], -kd_safe * v_k[3:], atol=1e-12)
        c.run_steps(10, _hold_policy(model))
        assert c.status.state == "estop"
        r = c.call("estop", data=False)
        assert r.success and "idle" in r.message
        c.spin_until(lambda: c.status.state == "idle", 5, "idle after the release")
        k = c.latest
        c.answer(k, effort=[0.25, 0.5, 0.25, 0.5])
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "step while idle")
        np.testing.assert_allclose(c.states[k + DT_NS][2][3:], -kd_safe * c.states[k][1][3:], atol=1e-12)
        assert c.call("arm").success
        c.run_steps(5, _hold_policy(model))
        k = c.latest
        c.answer(k, effort=[0.25, 0.5, 0.25, 0.5])
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "step after release")
        np.testing.assert_allclose(c.states[k + DT_NS][2][3:], [0.25, 0.5, 0.25, 0.5], atol=1e-12)
        # e-stop via the service
        assert c.call("estop", data=True).success
        k = c.latest
        c.answer(k, effort=[1.0] * 4)
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "step after the e-stop service")
        np.testing.assert_allclose(c.states[k + DT_NS][2][3:], -kd_safe * c.states[k][1][3:], atol=1e-12)
        c.spin_until(lambda: c.status.state == "estop", 5, "estop status (service)")
        assert c.call("estop", data=False).success
        assert c.call("arm").success
        c.run_steps(5, _hold_policy(model))

        # --- NaN command: rejected, that step is damped
        rejected = c.status.commands_rejected
        k = c.latest
        c.answer(k, effort=[math.nan, 0.0, 0.0, 0.0])
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "step after NaN")
        np.testing.assert_allclose(c.states[k + DT_NS][2][3:], -kd_safe * c.states[k][1][3:], atol=1e-12)
        c.spin_until(lambda: c.status.commands_rejected == rejected + 1, 5, "rejection counted")
        assert c.status.state == "damping" and "non-finite" in c.status.fault
        # --- huge torque: clamped on that step
        clamps = c.status.torque_clamps
        k = c.latest
        c.answer(k, effort=[1e6, -1e6, 0.0, 0.0])
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "step after huge torque")
        assert c.states[k + DT_NS][2][3] == 10.0 and c.states[k + DT_NS][2][4] == -10.0
        c.spin_until(lambda: c.status.torque_clamps >= clamps + 2 and c.status.state == "ok", 5, "clamps counted")

        # --- controller stops: command timeout, damped free run at real time, then recovery
        c.run_steps(5, _hold_policy(model))
        stopped_at = c.latest
        c.spin_until(lambda: c.status.state == "damping" and "timeout" in c.status.fault, 5, "command timeout")
        c.spin_until(lambda: c.latest > stopped_at + 20 * DT_NS, 5, "free-running in damping")
        pairs = [(a, b) for a, b in zip(c.order[:-1], c.order[1:]) if a > stopped_at and b == a + DT_NS]
        assert pairs, "consecutive free-run states seen"
        for a, b in pairs[-5:]:
            np.testing.assert_allclose(c.states[b][2][3:], -kd_safe * c.states[a][1][3:], atol=1e-12)
        # answer every state (also re-published ones) until strict lockstep has resumed: answers to
        # free-run states end the free run, the answer to the state after it resumes lockstep
        c.policy = _hold_policy(model)
        c.spin_until(lambda: c.status.state == "ok", 5, "recovered")
        c.policy = None
        assert bridge.proc.poll() is None
    finally:
        c.close()
    assert bridge.stop() == 0
    out = bridge.log_path.read_text()
    assert "hw_bridge stopped" in out and "Traceback" not in out


@pytest.mark.ros
def test_node_udp_driver_end_to_end_and_driver_loss(ros, ros_process, model, tmp_path, request):
    # not under `timeout` (SIGKILL must hit the simulator itself); it exits by itself after 90 s
    log = open(tmp_path / "driver_sim.log", "wb")
    key = str(write_key(tmp_path / "link.key"))
    sim = subprocess.Popen([sys.executable, "-m", "hw_bridge.driver_sim", "--key-file", key, "--port", "0",
                            "--seconds", "90"], stdout=log, stderr=subprocess.STDOUT, cwd=str(ROOT))
    request.addfinalizer(lambda: (sim.poll() is None and sim.kill(), sim.wait(10), log.close()))
    deadline = time.monotonic() + 30
    while "driver_sim ready" not in (tmp_path / "driver_sim.log").read_text():
        assert sim.poll() is None and time.monotonic() < deadline, (tmp_path / "driver_sim.log").read_text()
        time.sleep(0.05)
    port = int(re.search(r"port=(\d+)", (tmp_path / "driver_sim.log").read_text()).group(1))
    bridge = ros_process(_bridge_cmd("driver:=udp", f"udp_port:={port}", f"udp_key_file:={key}",
                                     "driver_timeout_s:=0.1", "command_timeout_s:=0.4"), name="hw_bridge_udp",
                         seconds=90)
    bridge.wait_for_output("hw_bridge ready", timeout=30)
    c = BridgeClient(ros)
    try:
        c.spin_until(lambda: c.latest is not None and c.status is not None, 15, "first state")
        assert c.status.driver == "udp" and c.status.lockstep
        t0 = c.latest
        c.run_steps(300, _hold_policy(model))
        c.spin(0.05)
        assert c.latest == t0 + 300 * DT_NS and c.clock == c.latest
        qt_expected, _ = model.com_to_torso_state(model.posture_state("crouch"), np.zeros(7))
        assert np.abs(c.states[c.latest][0] - qt_expected).max() < 2e-3, "the crouch holds over udp"
        c.spin_until(lambda: c.status.state == "ok", 5, "ok")
        # kill the driver mid-run
        c.policy = _hold_policy(model)
        sim.send_signal(signal.SIGKILL)
        sim.wait(10)
        c.spin_until(lambda: c.status.state == "fault", 10, "fault after driver loss")
        assert "driver lost" in c.status.fault
        c.policy = None
        c.spin(0.3)
        assert bridge.proc.poll() is None, "the bridge keeps running"
        c.spin_until(lambda: c.status.state == "fault", 5, "fault is latched and reported")
        r = c.call("reset", posture="crouch")
        assert not r.success, "no reset of a lost driver"
    finally:
        c.close()
    assert bridge.stop() == 0
    assert "Traceback" not in bridge.log_path.read_text()


@pytest.mark.ros
@pytest.mark.parametrize("param, message", [("mode:=bogus", "not one of"), ("kd_safe:=5.0", "out of range"),
                                            ("driver:=udp", "no answer from the driver"),
                                            ("driver:=udp key:none", "no key file"),
                                            ("driver:=udp key:0644", "has mode 0644")])
def test_node_rejects_bad_parameters_with_a_clear_error(ros_process, tmp_path, param, message):
    extra = []
    if param.startswith("driver"):
        param, _, key_case = param.partition(" ")
        extra = ["udp_port:=9", "udp_connect_timeout_s:=0.3"]
        if key_case != "key:none":
            key = write_key(tmp_path / "link.key")
            if key_case == "key:0644":
                key.chmod(0o644)
            extra.append(f"udp_key_file:={key}")
    p = ros_process(_bridge_cmd(param, *extra), name="hw_bridge_bad", seconds=60)
    assert p.proc.wait(60) == 2
    assert message in p.output() and "Traceback" not in p.output()
    if "mode" in message:
        assert str(tmp_path / "link.key") in p.output(), "the message names the key file"


@pytest.mark.ros
# on a loaded machine the node's exit after SIGINT has been seen to be reported as killed by it (a
# ROS shutdown edge, not the bridge's logic): one rerun
@pytest.mark.flaky(reruns=1)
def test_node_realtime_mode(ros, ros_process, model):
    bridge = ros_process(_bridge_cmd("mode:=realtime", "command_timeout_s:=0.1"), name="hw_bridge_rt", seconds=60)
    bridge.wait_for_output("hw_bridge ready", timeout=30)
    c = BridgeClient(ros)
    try:
        c.spin_until(lambda: c.status is not None and c.latest is not None, 15, "first state")
        assert not c.status.lockstep and c.status.state == "damping"
        a = c.latest
        c.spin(0.3)
        assert c.latest > a, "real time: the simulation runs without commands (damped)"
        pol = _hold_policy(model)
        c.policy = lambda stamp, p, v, e: pol(stamp, p, v, e) if stamp % (10 * DT_NS) == 0 else None
        c.spin_until(lambda: c.status.state == "ok", 10, "ok with commands")
        c.policy = None
        c.spin_until(lambda: c.status.state == "damping" and "timeout" in c.status.fault, 10, "timeout")
    finally:
        c.close()
    assert bridge.stop() == 0
