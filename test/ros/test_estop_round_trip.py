"""The e-stop through the node processes: the bridge and the controller in their own processes over
real DDS, an e-stop round trip (the ROS-free e-stop tests: test/unit/test_estop.py)."""
from __future__ import annotations

import sys
import time

import pytest

from conftest import ROOT
from helpers import handmade_plans as handmade

rclpy = pytest.importorskip("rclpy")


@pytest.mark.ros
def test_estop_round_trip_with_real_nodes(ros_process):
    """Bridge and controller in their own processes; a best-effort /estop publisher stops the
    plan and takes both managed nodes out of *active*; the release leaves the bridge idle;
    arming the bridge, activating the controller, then a new plan, is needed."""
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, QoSReliabilityPolicy
    from std_msgs.msg import Bool
    from lifecycle_msgs.srv import ChangeState, GetState
    from std_srvs.srv import SetBool, Trigger

    from bezier_leap import topics
    from bezier_leap.plan import plan_to_msg
    from bezier_leap_msgs import msg as msgs
    from bezier_leap_msgs.msg import BridgeStatus, ControllerState
    from bezier_leap_msgs.srv import SetPlan, Step

    env = {"PYTHONPATH": str(ROOT)}
    bridge = ros_process([sys.executable, "-m", "hw_bridge.node"], name="hw_bridge", seconds=120, env=env)
    ctrl = ros_process([sys.executable, "-m", "controller_node.node", "--ros-args", "-p", "replan:=false"],
                       name="controller", seconds=120, env=env)
    bridge.wait_for_output("hw_bridge ready", 60)
    ctrl.wait_for_output("controller ready", 60)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("estop_test", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        seen = {"bridge": None, "ctrl": None}
        node.create_subscription(BridgeStatus, topics.BRIDGE_STATUS, lambda m: seen.__setitem__("bridge", m), 10)
        node.create_subscription(ControllerState, topics.CONTROLLER_STATE, lambda m: seen.__setitem__("ctrl", m), 10)
        estop_pub = node.create_publisher(Bool, topics.ESTOP_TOPIC,
                                          QoSProfile(depth=10, reliability=QoSReliabilityPolicy.BEST_EFFORT))
        clients = {"set_plan": (node.create_client(SetPlan, topics.CONTROLLER_SET_PLAN), SetPlan),
                   "start": (node.create_client(Trigger, topics.CONTROLLER_START), Trigger),
                   "estop": (node.create_client(SetBool, topics.ESTOP_SERVICE), SetBool),
                   "arm": (node.create_client(Trigger, topics.ARM_SERVICE), Trigger),
                   "pause": (node.create_client(SetBool, topics.PAUSE_SERVICE), SetBool),
                   "step": (node.create_client(Step, topics.STEP_SERVICE), Step),
                   "ctrl_change": (node.create_client(ChangeState, "/controller/change_state"), ChangeState),
                   "ctrl_get": (node.create_client(GetState, "/controller/get_state"), GetState),
                   "bridge_get": (node.create_client(GetState, "/hw_bridge/get_state"), GetState)}

        def spin_until(pred, timeout, what):
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                if pred():
                    return
                ex.spin_once(timeout_sec=0.01)
            raise AssertionError(f"timed out waiting for {what}: bridge={seen['bridge']} ctrl={seen['ctrl']}")

        def call(name, timeout=10.0, **fields):
            cli, typ = clients[name]
            spin_until(cli.service_is_ready, 30, f"service {name}")
            req = typ.Request()
            for k, v in fields.items():
                setattr(req, k, v)
            for _ in range(3):
                fut = cli.call_async(req)
                end = time.monotonic() + timeout
                while not fut.done() and time.monotonic() < end:
                    ex.spin_once(timeout_sec=0.01)
                if fut.done():
                    return fut.result()
                cli.remove_pending_request(fut)
            raise AssertionError(f"no reply from {name}")

        def lifecycle(name):
            return call(name).current_state.label

        def activate_controller():
            cli, typ = clients["ctrl_change"]
            spin_until(cli.service_is_ready, 30, "controller change_state")
            req = typ.Request()
            req.transition.label = "activate"
            fut = cli.call_async(req)
            spin_until(fut.done, 10, "activate answer")
            return fut.result().success

        def plan_request(start=True):
            return plan_to_msg(handmade.hold_plan(duration=5.0), msgs), start

        def mode():
            return seen["ctrl"].mode if seen["ctrl"] is not None else None

        traj, start = plan_request()
        r = call("set_plan", trajectory=traj, start=start)
        assert r.success, r.message
        spin_until(lambda: mode() == ControllerState.MODE_RUNNING and seen["ctrl"].plan_time > 0.01, 60, "running")
        spin_until(lambda: seen["bridge"] is not None and seen["bridge"].state == "ok", 30, "bridge ok")

        # a best-effort publisher is heard by both nodes
        end = time.monotonic() + 20
        while time.monotonic() < end and not (seen["bridge"].state == "estop"
                                              and mode() == ControllerState.MODE_DAMPING):
            estop_pub.publish(Bool(data=True))
            for _ in range(10):
                ex.spin_once(timeout_sec=0.01)
        assert seen["bridge"].state == "estop", seen["bridge"]
        assert mode() == ControllerState.MODE_DAMPING and "e-stop" in seen["ctrl"].fault, seen["ctrl"]
        assert lifecycle("ctrl_get") == "inactive" and lifecycle("bridge_get") == "inactive"
        t_stop = seen["ctrl"].plan_time
        t_end = time.monotonic() + 0.5
        spin_until(lambda: time.monotonic() > t_end, 5, "half a second")
        assert seen["ctrl"].plan_time == t_stop, "the controller's plan clock stands still"

        r = call("estop", data=False)
        assert r.success and "idle" in r.message, r.message
        spin_until(lambda: seen["bridge"].state == "idle", 10, "bridge idle")
        # the controller is inactive: starts and plans are refused, and activation too while the
        # bridge still reports the e-stop
        r = call("start")
        assert not r.success and "inactive" in r.message, r.message
        traj, _ = plan_request()
        r = call("set_plan", trajectory=traj, start=True)
        assert not r.success and "inactive" in r.message, r.message
        assert mode() == ControllerState.MODE_DAMPING, "a release never resumes the plan"

        r = call("arm")
        assert r.success, r.message
        assert lifecycle("bridge_get") == "active"
        spin_until(lambda: seen["bridge"].state in ("damping", "ok"), 10, "bridge armed")
        for _ in range(50):                 # the controller sees the armed status at its next message
            if activate_controller():
                break
            time.sleep(0.1)
        assert lifecycle("ctrl_get") == "active"
        r = call("start")
        assert not r.success and "new plan" in r.message, r.message
        traj, _ = plan_request()
        r = call("set_plan", trajectory=traj, start=True)
        assert r.success, r.message
        spin_until(lambda: mode() == ControllerState.MODE_RUNNING and seen["bridge"].state == "ok", 60,
                   "running again after arm, activate and a new plan")

        # a step request of the paused bridge: bounded, and ended by an e-stop that arrives meanwhile
        r = call("pause", data=True)
        assert r.success
        r = call("step", steps=4001)
        assert not r.success and "at most 1 s of simulated time" in r.message, r.message
        cli, typ = clients["step"]
        req = typ.Request()
        req.steps = 4000
        fut = cli.call_async(req)
        t_sent = time.monotonic()
        while not fut.done() and time.monotonic() < t_sent + 30:
            if time.monotonic() > t_sent + 0.05:     # once the request is being served
                estop_pub.publish(Bool(data=True))
            ex.spin_once(timeout_sec=0.001)
        assert fut.done()
        r = fut.result()
        assert not r.success and "e-stop engaged after" in r.message and "of 4000 steps" in r.message, r.message
        spin_until(lambda: seen["bridge"].state == "estop" and mode() == ControllerState.MODE_DAMPING, 10,
                   "e-stop after the step request")
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert ctrl.stop() == 0 and bridge.stop() == 0
    for proc in (bridge, ctrl):
        assert "Traceback" not in proc.log_path.read_text()
