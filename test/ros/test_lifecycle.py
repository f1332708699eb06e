"""The managed (lifecycle) nodes in their own processes over real DDS: the bridge and the
controller apply torque only while *active* (in process: the torque the simulation applies; over
DDS: the counters, plans refused and run); configure opens the driver, cleanup closes it;
``bezier_leap lifecycle`` drives the transitions; every node reports on ``/diagnostics``."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest

from conftest import ROOT, VENV_BIN

rclpy = pytest.importorskip("rclpy")
from bezier_leap_msgs.msg import BridgeStatus, ControllerState  # noqa: E402
from bezier_leap_msgs.srv import SetPlan  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from bezier_leap import topics  # noqa: E402
from bezier_leap.plan import plan_to_msg  # noqa: E402
from bezier_leap_msgs import msg as msgs  # noqa: E402
from helpers import handmade_plans as handmade  # noqa: E402
from node_kit.node import qos_profile  # noqa: E402

pytestmark = pytest.mark.ros
BRIDGE_DRIVER = "hw_bridge: driver"
CONTROLLER = "controller: plan execution"


def lifecycle_cli(*args: str) -> subprocess.CompletedProcess:
    """``bezier_leap lifecycle ARGS`` (the user's command), its output captured."""
    return subprocess.run([str(VENV_BIN / "bezier_leap"), "lifecycle", *args], capture_output=True, text=True,
                          timeout=60, cwd=ROOT)


class Peer:
    """The test's side of the graph: the latest bridge status, controller state and diagnostics,
    /joint_states stamps, and service calls with timeouts and retries."""

    def __init__(self, ctx: Context):
        self.node = rclpy.create_node("lifecycle_test", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.bridge: BridgeStatus | None = None
        self.ctrl: ControllerState | None = None
        self.diag: dict[str, dict] = {}
        self.state_stamps: list[int] = []
        n = self.node
        n.create_subscription(BridgeStatus, topics.BRIDGE_STATUS, lambda m: setattr(self, "bridge", m), 10)
        n.create_subscription(ControllerState, topics.CONTROLLER_STATE, lambda m: setattr(self, "ctrl", m), 10)
        n.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, 10)
        n.create_subscription(JointState, topics.JOINT_STATES, self._on_js, qos_profile(topics.SENSOR_DATA))
        self.set_plan = n.create_client(SetPlan, topics.CONTROLLER_SET_PLAN)
        self.start = n.create_client(Trigger, topics.CONTROLLER_START)

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            self.diag[st.name] = {"level": st.level[0], "message": st.message,
                                  **{kv.key: kv.value for kv in st.values}}

    def _on_js(self, msg) -> None:
        self.state_stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def spin_until(self, pred, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return
            self.ex.spin_once(timeout_sec=0.01)
        raise AssertionError(f"timed out waiting for {what}: bridge={self.bridge} ctrl={self.ctrl} diag={self.diag}")

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)

    def call(self, client, req, timeout: float = 20.0):
        self.spin_until(client.service_is_ready, 30, f"service {client.srv_name}")
        for _ in range(3):
            fut = client.call_async(req)
            end = time.monotonic() + timeout
            while not fut.done() and time.monotonic() < end:
                self.ex.spin_once(timeout_sec=0.01)
            if fut.done():
                return fut.result()
            client.remove_pending_request(fut)
        raise AssertionError(f"no reply from {client.srv_name}")

    def load_and_start(self, duration: float = 5.0):
        return self.call(self.set_plan, SetPlan.Request(trajectory=plan_to_msg(handmade.hold_plan(duration=duration),
                                                                               msgs), start=True))


@pytest.fixture
def peer():
    ctx = Context()
    rclpy.init(context=ctx)
    p = Peer(ctx)
    yield p
    p.node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_the_bridge_applies_the_commanded_torque_only_while_active():
    """In process, the bridge's own lifecycle transitions: the torque the simulation applies is
    the damping torque while inactive (after configure, after deactivate) and the commanded one
    only while active."""
    import numpy as np

    from bezier_leap.command import ActuatorCommand
    from hw_bridge.node import BridgeNode
    from hw_bridge.params import load_bridge_config
    from node_kit.node import autostart, lifecycle_state
    from rclpy.lifecycle import TransitionCallbackReturn

    effort = [0.25, -0.5, 0.25, -0.5]
    coordinator = pytest.importorskip("domain_coordinator")
    # a ROS domain of its own: this in-process hw_bridge must not meet the node processes of the
    # tests below (their clients would find its services too)
    with coordinator.domain_id() as did:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=did)
        bridge = None
        try:
            bridge = BridgeNode(load_bridge_config(), context=ctx)
            autostart(bridge.node, "inactive")

            def answer() -> tuple[np.ndarray, np.ndarray]:
                """Answer the current state with a pure torque command and step: (applied, damping)."""
                dq = bridge.state.dq_t[3:].copy()
                cmd = ActuatorCommand(effort=list(effort))
                cmd.stamp_ns = bridge.state.stamp_ns
                bridge._step_with(cmd)
                return bridge.state.tau.copy(), -bridge.guard.cfg.kd_safe * dq

            for _ in range(20):
                applied, damping = answer()
                np.testing.assert_allclose(applied, damping, atol=1e-12)
            assert bridge.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
            assert lifecycle_state(bridge.node) == "active"
            for _ in range(20):
                applied, _ = answer()
                np.testing.assert_allclose(applied, effort, atol=1e-12)
            bridge.node.trigger_deactivate()
            assert lifecycle_state(bridge.node) == "inactive"
            applied, damping = answer()
            np.testing.assert_allclose(applied, damping, atol=1e-12)
            assert abs(applied - np.asarray(effort)).max() > 0.2
        finally:
            if bridge is not None:
                bridge.shutdown()
                bridge.node.destroy_node()
            rclpy.try_shutdown(context=ctx)


def test_managed_nodes_apply_torque_only_when_active(ros_process, peer):
    """The bridge starts inactive (``autostart:=inactive``): states flow, commands are not
    applied and the controller refuses plans; activated, a plan runs; deactivating the
    controller stops it (damping); cleanup closes the driver (no states) and configure opens it."""
    env = {"PYTHONPATH": str(ROOT)}
    bridge = ros_process([sys.executable, "-m", "hw_bridge.node", "--ros-args", "-p", "autostart:=inactive",
                          "-p", "diagnostics_period_s:=0.2"], name="hw_bridge", seconds=180, env=env)
    ctrl = ros_process([sys.executable, "-m", "controller_node.node", "--ros-args", "-p", "replan:=false",
                        "-p", "diagnostics_period_s:=0.2"], name="controller", seconds=180, env=env)
    bridge.wait_for_output("hw_bridge ready", 60)
    ctrl.wait_for_output("controller ready", 60)

    r = lifecycle_cli("hw_bridge")
    assert r.returncode == 0 and "/hw_bridge: inactive" in r.stdout, r.stdout + r.stderr
    peer.spin_until(lambda: peer.bridge is not None and peer.bridge.state == "idle" and
                    peer.diag.get(BRIDGE_DRIVER, {}).get("lifecycle") == "inactive", 30, "the bridge inactive")
    assert "activate" in peer.bridge.fault
    assert peer.diag[BRIDGE_DRIVER]["level"] != 0          # not OK while commands are not applied
    # the controller answers (states flow, lockstep steps with damping) but refuses plans
    peer.spin_until(lambda: peer.ctrl is not None and peer.ctrl.ticks > 50, 30, "the controller answering")
    r = peer.load_and_start()
    assert not r.success and "idle" in r.message, r.message
    ignored0 = int(peer.diag[BRIDGE_DRIVER]["commands_ignored"])
    peer.spin_until(lambda: int(peer.diag[BRIDGE_DRIVER]["commands_ignored"]) > ignored0 + 10, 10,
                    "commands ignored while inactive")
    assert int(peer.diag[BRIDGE_DRIVER]["commands_accepted"]) == 0

    # activate the bridge: plans run, the guard applies the commands
    r = lifecycle_cli("hw_bridge", "activate")
    assert r.returncode == 0 and "/hw_bridge: active" in r.stdout, r.stdout + r.stderr
    for _ in range(50):        # the controller hears the armed status at the bridge's next message
        r = peer.load_and_start()
        if r.success:
            break
        time.sleep(0.1)
    assert r.success, r.message
    peer.spin_until(lambda: peer.ctrl.mode == ControllerState.MODE_RUNNING and peer.ctrl.plan_time > 0.05
                    and peer.bridge.state == "ok", 60, "the plan running on an active bridge")
    peer.spin_until(lambda: int(peer.diag[BRIDGE_DRIVER]["commands_accepted"]) > 100
                    and peer.diag[BRIDGE_DRIVER]["lifecycle"] == "active", 20, "commands applied")
    peer.spin_until(lambda: peer.diag.get(CONTROLLER, {}).get("mode") == "running", 20, "controller diagnostics")
    assert peer.diag[CONTROLLER]["lifecycle"] == "active" and peer.diag[CONTROLLER]["level"] == 0
    # the user's view of the same reports
    r = lifecycle_cli("--diagnostics", "--seconds", "4")
    lines = r.stdout.splitlines()
    assert r.returncode == 0 and any(ln.startswith("[OK] hw_bridge: driver (mujoco): active") for ln in lines) \
        and any(ln.startswith("[OK] controller: plan execution") and "mode=running" in ln for ln in lines), r.stdout

    # deactivate the controller: the plan stops (damping), plans are refused until activated again
    r = lifecycle_cli("controller", "deactivate")
    assert r.returncode == 0 and "/controller: inactive" in r.stdout, r.stdout + r.stderr
    peer.spin_until(lambda: peer.ctrl.mode == ControllerState.MODE_DAMPING, 10, "controller damping")
    t_stop = peer.ctrl.plan_time
    peer.spin_for(0.3)
    assert peer.ctrl.plan_time == t_stop, "the plan clock stands still"
    r = peer.load_and_start()
    assert not r.success and "inactive" in r.message, r.message
    peer.spin_until(lambda: peer.diag[CONTROLLER]["lifecycle"] == "inactive", 10, "controller diagnostics")

    # bridge cleanup closes the driver: no more states; configure opens it again (inactive)
    r = lifecycle_cli("hw_bridge", "cleanup")
    assert r.returncode == 1 and "refused" in r.stderr, "cleanup is no transition of an active node"
    for transition, label in (("deactivate", "inactive"), ("cleanup", "unconfigured")):
        r = lifecycle_cli("hw_bridge", transition)
        assert r.returncode == 0 and f"/hw_bridge: {label}" in r.stdout, r.stdout + r.stderr
    peer.spin_until(lambda: peer.diag[BRIDGE_DRIVER]["lifecycle"] == "unconfigured", 10, "bridge unconfigured")
    assert peer.state_stamps, "states flowed while configured"
    peer.spin_for(0.5)
    n_states = len(peer.state_stamps)
    peer.spin_for(1.0)
    assert len(peer.state_stamps) == n_states, "no states from a closed driver"
    r = lifecycle_cli("hw_bridge", "configure")
    assert r.returncode == 0 and "/hw_bridge: inactive" in r.stdout, r.stdout + r.stderr
    peer.spin_until(lambda: len(peer.state_stamps) > n_states, 30, "states again after configure")
    assert peer.state_stamps[-1] < 10_000_000_000, "a fresh simulation (sim time from 0)"

    assert ctrl.stop() == 0 and bridge.stop() == 0
    for proc in (bridge, ctrl):
        assert "Traceback" not in proc.log_path.read_text()


def test_an_unconfigured_bridge_honours_an_estop_at_configure(ros_process, peer):
    """``autostart:=unconfigured``: no driver, no states; an e-stop engaged meanwhile is in force
    when configure opens the driver, and activation is refused until it is released."""
    from std_srvs.srv import SetBool

    env = {"PYTHONPATH": str(ROOT)}
    bridge = ros_process([sys.executable, "-m", "hw_bridge.node", "--ros-args", "-p", "autostart:=unconfigured"],
                         name="hw_bridge", seconds=120, env=env)
    bridge.wait_for_output("waiting for a configure transition", 60)
    estop = peer.node.create_client(SetBool, topics.ESTOP_SERVICE)
    r = peer.call(estop, SetBool.Request(data=True))
    assert r.success and "not configured" in r.message, r.message
    peer.spin_for(0.5)
    assert not peer.state_stamps, "an unconfigured bridge publishes no states"
    assert lifecycle_cli("hw_bridge", "configure").returncode == 0
    peer.spin_until(lambda: peer.bridge is not None and peer.bridge.state == "estop", 30, "e-stop in force")
    r = lifecycle_cli("hw_bridge", "activate")
    assert r.returncode == 1 and "refused" in r.stderr, r.stdout + r.stderr
    r = peer.call(estop, SetBool.Request(data=False))
    assert r.success, r.message
    r = lifecycle_cli("hw_bridge", "activate")
    assert r.returncode == 0 and "/hw_bridge: active" in r.stdout, r.stdout + r.stderr
    assert bridge.stop() == 0
    assert "Traceback" not in bridge.log_path.read_text()
