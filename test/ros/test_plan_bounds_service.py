"""Plans as untrusted input over the SetPlan service: the plan-bounds issue's examples as messages
to the controller node in its own process (the ROS-free checks: test/unit/test_plan_bounds.py)."""
from __future__ import annotations

import sys
import time

import pytest

from conftest import ROOT
from helpers import handmade_plans as handmade

from bezier_leap.plan import plan_to_msg


@pytest.mark.ros
def test_set_plan_service_rejects_the_issues_examples(ros_process, tmp_path):
    """The same examples as messages through the controller node's SetPlan service: refused
    with the field in the answer; the node keeps serving and accepts a good plan after them."""
    import rclpy
    from rclpy.node import Node

    from bezier_leap import topics
    from bezier_leap_msgs import msg as msgs
    from bezier_leap_msgs.srv import SetPlan

    cases = []
    for name, plan, reason in handmade.issue_examples():
        # plan_to_msg validates: build the message from a valid plan, then put the bad values in
        m = plan_to_msg(handmade.hold_plan(), msgs)
        ph = plan.phases[0]
        m.phases[0].duration = float(ph.duration)
        for fm in m.phases[0].grf:
            fm.fx.duration = fm.fz.duration = float(ph.duration)
            fm.fx.coefficients = ph.grf[fm.foot].fx.tolist()
            fm.fz.coefficients = ph.grf[fm.foot].fz.tolist()
            fm.contact = ph.contacts[fm.foot].tolist()
        m.phases[0].node_t = ph.node_t.tolist()
        m.phases[0].node_q = ph.node_q.ravel().tolist()
        m.initial_dq = plan.initial_dq.tolist()
        cases.append((name, m, reason))
    ctrl = ros_process([sys.executable, "-m", "controller_node.node"], name="controller", seconds=90,
                       env={"PYTHONPATH": str(ROOT)})
    ctrl.wait_for_output("controller ready", 60)
    rclpy.init()
    try:
        node = Node("test_plan_bounds_client")
        cli = node.create_client(SetPlan, topics.CONTROLLER_SET_PLAN)
        assert cli.wait_for_service(timeout_sec=30)

        def call(req):
            for _ in range(3):
                fut = cli.call_async(req)
                t_end = time.monotonic() + 20.0
                while not fut.done() and time.monotonic() < t_end:
                    rclpy.spin_once(node, timeout_sec=0.02)
                if fut.done():
                    return fut.result()
                cli.remove_pending_request(fut)
            raise AssertionError("no reply")

        for name, m, reason in cases:
            req = SetPlan.Request()
            req.trajectory = m
            res = call(req)
            assert not res.success and reason in res.message, (name, res.message)
        req = SetPlan.Request()
        req.trajectory = plan_to_msg(handmade.hold_plan(), msgs)
        res = call(req)
        assert res.success, res.message
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    assert "plan rejected" in ctrl.output()
