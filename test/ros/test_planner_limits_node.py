"""planner_node as its own process: a request beyond ``max_request_wall_s`` is refused with a
message naming the parameter and the node keeps serving; bounded task specs are refused over the
service; every good plan is also on the latched ``/planner/joint_trajectory``."""
from __future__ import annotations

import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from bezier_leap import topics  # noqa: E402
from bezier_leap.joint_trajectory import joint_samples  # noqa: E402
from bezier_leap.plan import plan_from_msg  # noqa: E402
from bezier_leap_msgs.srv import PlanTrajectory  # noqa: E402

from helpers.planner_service import EXE, call  # noqa: E402
from helpers.planner_service import client_node as make_client_node  # noqa: E402
from helpers.planner_service import plan_client as make_plan_client  # noqa: E402
from helpers.planner_service import planner_process  # noqa: E402

pytestmark = pytest.mark.ros
WALL_S = 1.0


@pytest.fixture(scope="module")
def planner_proc(tmp_path_factory):
    yield from planner_process(["prebuild_tasks:=['standup']", f"max_request_wall_s:={WALL_S}",
                                "joint_trajectory_rate_hz:=100.0"],
                               tmp_path_factory.mktemp("planner_limits") / "planner.log", 300)


@pytest.fixture(scope="module")
def client_node(planner_proc):
    yield from make_client_node("planner_limits_client")


@pytest.fixture(scope="module")
def plan_client(client_node):
    return make_plan_client(client_node)


def test_request_beyond_the_wall_limit_is_refused_and_the_node_keeps_serving(client_node, plan_client,
                                                                             planner_proc):
    t0 = time.monotonic()
    # a new problem whose build alone takes longer than the limit
    resp = call(client_node, plan_client, PlanTrajectory.Request(task="jump", overrides=["nodes=30"]))
    took = time.monotonic() - t0
    assert not resp.success
    assert resp.message.startswith(f"max_request_wall_s: the request exceeded its wall-time limit of {WALL_S:g} s")
    assert took < WALL_S + 60.0  # the creation of a solver for a built problem is not interruptible
    ok = call(client_node, plan_client, PlanTrajectory.Request(task="standup"))
    assert ok.success, ok.message
    assert planner_proc.proc.poll() is None


@pytest.mark.parametrize("spec, needle", [
    ('a: &a ["x","x","x","x","x","x","x","x","x"]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\n'
     'name: bomb\nphases: *b\n', "anchor"),
    ("name: long\nphases: [" + ", ".join(["{type: double_stance, duration: 0.1}, {type: hind_stance, "
                                           "duration: 0.1}"] * 17) + "]\n", "phases: 34 phases exceed the bound"),
])
def test_unbounded_specs_are_refused_over_the_service(client_node, plan_client, spec, needle):
    resp = call(client_node, plan_client, PlanTrajectory.Request(task_spec=spec))
    assert not resp.success and needle in resp.message, resp.message


def test_joint_trajectory_is_latched_with_the_plan_samples(client_node, plan_client):
    resp = call(client_node, plan_client,
                PlanTrajectory.Request(task="standup", overrides=["constraints.final_com.z=0.17"]))
    assert resp.success, resp.message
    plan = plan_from_msg(resp.trajectory)
    got: list[JointTrajectory] = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = client_node.create_subscription(JointTrajectory, topics.JOINT_TRAJECTORY_TOPIC, got.append, qos)
    deadline = time.monotonic() + 10
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(client_node, timeout_sec=0.05)
    client_node.destroy_subscription(sub)
    assert got, "no latched JointTrajectory"
    msg = got[-1]
    assert list(msg.joint_names) == list(topics.ACTUATED_JOINTS)
    expected = joint_samples(plan, 100.0)
    assert len(msg.points) == len(expected.t)
    t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points])
    assert np.allclose(t, expected.t, atol=1e-8)
    assert np.allclose([p.positions for p in msg.points], expected.positions, atol=1e-9)
    assert np.allclose([p.velocities for p in msg.points], expected.velocities, atol=1e-9)
    assert np.allclose([p.effort for p in msg.points], expected.efforts, atol=1e-9)


def test_a_bad_limit_parameter_is_refused_naming_it():
    import subprocess
    proc = subprocess.run(["timeout", "-k", "5", "60", str(EXE), "--ros-args", "-p", "max_request_wall_s:=0.0"],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "max_request_wall_s" in proc.stderr and "Traceback" not in proc.stderr
