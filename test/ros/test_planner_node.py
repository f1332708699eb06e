"""planner_node as its own process over real DDS: the service, the action (feedback, cancel),
the latched topic; and a fuzz of malformed requests that the node must answer and survive."""
from __future__ import annotations

import random
import string
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.action import ActionClient  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from bezier_leap import topics  # noqa: E402
from bezier_leap.plan import plan_from_msg  # noqa: E402
from bezier_leap_msgs.action import Plan as PlanAction  # noqa: E402
from bezier_leap_msgs.msg import Trajectory  # noqa: E402
from bezier_leap_msgs.srv import PlanTrajectory  # noqa: E402
from planner_node.selfcheck import closed_form_com  # noqa: E402

from helpers.planner_service import call, wait  # noqa: E402
from helpers.planner_service import client_node as make_client_node  # noqa: E402
from helpers.planner_service import plan_client as make_plan_client  # noqa: E402
from helpers.planner_service import planner_process  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def planner_proc(tmp_path_factory):
    yield from planner_process(["prebuild_tasks:=['standup']"], tmp_path_factory.mktemp("planner") / "planner.log", 600)


@pytest.fixture(scope="module")
def client_node(planner_proc):
    yield from make_client_node("planner_test_client")


@pytest.fixture(scope="module")
def plan_client(client_node):
    return make_plan_client(client_node)


def test_service_returns_a_plan_that_reaches_the_target(client_node, plan_client):
    resp = call(client_node, plan_client,
                PlanTrajectory.Request(task="standup", overrides=["constraints.final_com.z=0.17"]))
    assert resp.success, resp.message
    plan = plan_from_msg(resp.trajectory)
    assert plan.report.success and plan.task == "standup"
    assert closed_form_com(plan, np.array([plan.duration]))[0][1] == pytest.approx(0.17, abs=1e-4)
    # the latched topic holds the latest good plan, also for a subscriber that joins late
    got = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = client_node.create_subscription(Trajectory, topics.PLAN_TOPIC, got.append, qos)
    deadline = time.monotonic() + 10
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(client_node, timeout_sec=0.05)
    client_node.destroy_subscription(sub)
    assert got and plan_from_msg(got[-1]).to_dict()["phases"] == plan.to_dict()["phases"]


def test_failed_plans_are_not_published(client_node, plan_client):
    resp = call(client_node, plan_client,
                PlanTrajectory.Request(task="standup", overrides=["constraints.final_com.z=0.29"]))
    assert not resp.success and "final_com" in resp.message
    assert len(resp.trajectory.phases) == 0
    got = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = client_node.create_subscription(Trajectory, topics.PLAN_TOPIC, got.append, qos)
    deadline = time.monotonic() + 5
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(client_node, timeout_sec=0.05)
    client_node.destroy_subscription(sub)
    assert got, "the latched plan is still there"
    assert closed_form_com(plan_from_msg(got[-1]), np.array([plan_from_msg(got[-1]).duration]))[0][1] < 0.2


def test_action_gives_feedback_and_a_result(client_node):
    ac = ActionClient(client_node, PlanAction, topics.PLAN_ACTION)
    assert ac.wait_for_server(timeout_sec=30)
    feedback = []
    gf = ac.send_goal_async(PlanAction.Goal(task="leap"), feedback_callback=lambda m: feedback.append(m.feedback))
    assert wait(client_node, gf, 30) and gf.result().accepted
    rf = gf.result().get_result_async()
    assert wait(client_node, rf, 120)
    result = rf.result().result
    assert result.success, result.message
    plan = plan_from_msg(result.trajectory)
    assert [p.type for p in plan.phases] == ["double_stance", "hind_stance", "aerial"]
    assert len(feedback) >= 5
    iters = [f.iteration for f in feedback]
    assert iters == sorted(iters) and iters[-1] >= plan.report.iterations
    assert feedback[-1].inf_pr < 1e-6 < max(f.inf_pr for f in feedback)


def test_action_can_be_cancelled(client_node):
    ac = ActionClient(client_node, PlanAction, topics.PLAN_ACTION)
    assert ac.wait_for_server(timeout_sec=30)
    feedback = []
    # a slow solve (many nodes, limited-memory Hessian) so the cancel arrives during it
    goal = PlanAction.Goal(task="jump", overrides=["nodes=40", "solver.hessian=limited-memory"])
    gf = ac.send_goal_async(goal, feedback_callback=lambda m: feedback.append(m.feedback))
    assert wait(client_node, gf, 30) and gf.result().accepted
    handle = gf.result()
    deadline = time.monotonic() + 60
    while len(feedback) < 3 and time.monotonic() < deadline:
        rclpy.spin_once(client_node, timeout_sec=0.01)
    assert wait(client_node, handle.cancel_goal_async(), 30)
    rf = handle.get_result_async()
    assert wait(client_node, rf, 60)
    assert rf.result().status == 5  # GoalStatus.STATUS_CANCELED
    assert not rf.result().result.success and "cancelled" in rf.result().result.message


def _fuzz_request(rng: random.Random) -> PlanTrajectory.Request:
    junk = lambda n: "".join(rng.choice(string.printable) for _ in range(rng.randint(0, n)))  # noqa: E731
    bad_values = ["nan", ".nan", "-.inf", "1e999", "-1", "0", "[1, 2", "{a: }", "abc", "[]", "null", "~",
                  "999999", "-0.0", junk(10)]
    paths = ["nodes", "grf_degree", "phases.0.duration", "phases.0.duration.min", "phases.0.type", "phases.5.type",
             "bounds.grf.fz", "bounds.grf.friction", "bounds.joint_velocity", "constraints.final_com.z",
             "constraints.nothere.z", "costs.0.weight", "initial.q", "initial.posture", "solver.tol", "formulation",
             "", junk(8), "phases.-9.type", "bounds.torso_deg"]
    kind = rng.randrange(6)
    req = PlanTrajectory.Request()
    if kind == 0:
        req.task = junk(20) or "x"
    elif kind == 1:
        req.task = rng.choice(["standup", "leap", "jump"])
        req.overrides = [f"{rng.choice(paths)}={rng.choice(bad_values)}" for _ in range(rng.randint(1, 3))]
        # keep every request malformed: an unknown top-level key always fails validation
        req.overrides.append(f"zz_{rng.randint(0, 9)}=1")
    elif kind == 2:
        req.task_spec = junk(200)
    elif kind == 3:
        req.task_spec = rng.choice(["phases: 3", "phases: []", "name: 5", "[1,2,3]",
                                    "phases: [{type: aerial, duration: 0.1}]",
                                    "phases: [{type: double_stance, duration: -1}]"]) + "\n" + junk(5)
    elif kind == 4:
        req.task = "standup"
        req.overrides = [junk(30) for _ in range(rng.randint(1, 4))] + ["novalue"]
    else:
        req.task = "standup"
        req.overrides = ["x=1"] * 100  # too many overrides
    return req


def test_fuzz_malformed_requests_all_answered(client_node, plan_client, planner_proc):
    rng = random.Random(1234)
    n = 500
    answered = 0
    for i in range(n):
        req = _fuzz_request(rng)
        resp = call(client_node, plan_client, req, timeout=30)
        assert not resp.success, f"request {i} unexpectedly succeeded: {req}"
        assert resp.message and "internal error" not in resp.message, (req, resp.message)
        answered += 1
    assert answered == n
    assert planner_proc.proc.poll() is None
    # and it still serves good requests
    resp = call(client_node, plan_client, PlanTrajectory.Request(task="standup"))
    assert resp.success


@pytest.fixture(scope="module")
def replan_client(client_node):
    from bezier_leap_msgs.srv import Replan
    cl = client_node.create_client(Replan, topics.REPLAN_SERVICE)
    assert cl.wait_for_service(timeout_sec=30)
    return cl


def _replan_request(plan_id: str, plan_time: float, q, dq, **kw):
    from bezier_leap_msgs.srv import Replan
    return Replan.Request(plan_id=plan_id, plan_time=float(plan_time), phase_index=kw.get("phase_index", -1),
                          phase_elapsed=kw.get("phase_elapsed", -1.0), q=[float(v) for v in q],
                          dq=[float(v) for v in dq], adopt=kw.get("adopt", True))


def test_replan_service_answers_the_rest_of_a_plan(client_node, plan_client, replan_client):
    import json
    from bezier_leap.model import default_model
    from planner_node.perturb import perturbed_state
    resp = call(client_node, plan_client, PlanTrajectory.Request(task="standup"))
    assert resp.success, resp.message
    plan = plan_from_msg(resp.trajectory)
    plan_id = json.loads(resp.trajectory.extra_json)["plan_id"]
    t = 0.5 * plan.duration
    q, dq, _ = perturbed_state(default_model(), plan, t, np.random.default_rng(5))
    r = call(client_node, replan_client, _replan_request(plan_id, t, q, dq), timeout=120)
    assert r.success, r.message
    new = plan_from_msg(r.trajectory)
    assert new.phases[0].t_start == pytest.approx(t) and new.report.success
    np.testing.assert_allclose(new.initial_q, q, atol=1e-12)
    assert r.plan_id and r.plan_id != plan_id and r.phase_index == 0 and r.iterations > 0
    # the new plan is re-planned by its id, later on its time axis
    t2 = t + 0.25 * (new.duration - t)
    q2, dq2, _ = perturbed_state(default_model(), new, t2, np.random.default_rng(6))
    r2 = call(client_node, replan_client, _replan_request(r.plan_id, t2, q2, dq2), timeout=120)
    assert r2.success, r2.message


def test_bad_replan_requests_are_refused_naming_the_field(client_node, plan_client, replan_client, planner_proc):
    import json
    from bezier_leap.model import default_model
    from planner_node.perturb import plan_state
    resp = call(client_node, plan_client, PlanTrajectory.Request(task="standup"))
    plan = plan_from_msg(resp.trajectory)
    plan_id = json.loads(resp.trajectory.extra_json)["plan_id"]
    t = 0.5 * plan.duration
    q, dq = plan_state(default_model(), plan, t)
    bad = [
        (_replan_request("nope-1", t, q, dq), "plan_id"),
        (_replan_request(plan_id, t, np.r_[q[:2], np.nan, q[3:]], dq), "q[2]"),
        (_replan_request(plan_id, t, q[:6], dq), "q:"),
        (_replan_request(plan_id, t, q, np.r_[dq, 0.0]), "dq:"),
        (_replan_request(plan_id, t, np.r_[q[:3], 2.9, q[4:]], dq), "q[3] (q_F1)"),
        (_replan_request(plan_id, plan.duration + 1.0, q, dq), "plan_time"),
        (_replan_request(plan_id, float("inf"), q, dq), "plan_time"),
        (_replan_request(plan_id, t, q, dq, phase_index=3), "phase_index"),
    ]
    from bezier_leap_msgs.srv import Replan
    req = _replan_request(plan_id, t, q, dq)
    req.contact_feet, req.contacts = ["hind"], [0.1]
    bad.append((req, "contacts"))
    for req, field in bad:
        r = call(client_node, replan_client, req, timeout=60)
        assert not r.success and field in r.message, (field, r.message)
        assert len(r.trajectory.phases) == 0 and r.plan_id == ""
    assert planner_proc.proc.poll() is None
    assert call(client_node, replan_client, _replan_request(plan_id, t, q, dq, adopt=False), timeout=120).success
    assert isinstance(Replan.Response().iterations, int)


def test_diagnostics_count_what_the_node_answered(client_node, plan_client):
    """/diagnostics: the planner's report counts refused and answered requests as they happen."""
    from diagnostic_msgs.msg import DiagnosticArray

    reports = []

    def on_array(msg) -> None:
        reports.extend({kv.key: kv.value for kv in st.values} | {"_message": st.message}
                       for st in msg.status if st.name == "planner: requests")

    sub = client_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_array, 10)

    def latest(timeout: float = 15.0) -> dict:
        n = len(reports)
        deadline = time.monotonic() + timeout
        while len(reports) <= n and time.monotonic() < deadline:
            rclpy.spin_once(client_node, timeout_sec=0.05)
        assert len(reports) > n, "no /diagnostics report from the planner"
        return reports[-1]

    before = latest()
    for _ in range(3):
        resp = call(client_node, plan_client, PlanTrajectory.Request(task="no_such_task"))
        assert not resp.success
    resp = call(client_node, plan_client, PlanTrajectory.Request(task="standup"))
    assert resp.success
    after = latest()
    deadline = time.monotonic() + 15
    while int(after["plans_ok"]) <= int(before["plans_ok"]) and time.monotonic() < deadline:
        after = latest()       # a report published while the last request was being answered
    client_node.destroy_subscription(sub)
    assert int(after["plans_refused"]) == int(before["plans_refused"]) + 3
    assert int(after["plans_ok"]) == int(before["plans_ok"]) + 1
    assert after["last_task"] == "standup" and float(after["last_wall_s"]) > 0
    assert int(after["built_problems"]) >= 1
