"""Closed loop through the real nodes: planner_node, controller_node and hw_bridge as separate
processes (the demo's orchestration, bezier_leap.cli.demo_stack.run_demo), executing the planner's
``standup`` and ``leap`` over the MuJoCo driver and over the udp driver with its MuJoCo-backed
driver simulator; and the fault cases that need a running controller (the bridge's own tests
cover invalid/huge commands without one): stop the controller mid-motion, e-stop mid-motion,
kill the driver simulator mid-motion, bad plans over the service.

Targets: no fall (only the feet touch, torso angle bounded), CoM tracking RMS ≤ 1 cm
during stance, leap landing distance within 5 % of planned. No timing asserts. Lockstep on
simulated time is deterministic: the same plan gives a bit-identical motion run after run, and
the udp driver + its simulator the same motion as the in-process MuJoCo driver.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytestmark = [pytest.mark.ros, pytest.mark.slow]

from conftest import ROOT  # noqa: E402
from bezier_leap.cli.trial import LOCKSTEP_COMMAND_TIMEOUT_S  # noqa: E402

planner_missing = not (ROOT / "planner_node" / "node.py").exists()
needs_planner = pytest.mark.skipif(planner_missing, reason="planner_node/node.py does not exist yet")


def _run(tmp_path, **kw):
    from bezier_leap.cli.demo_stack import run_demo

    kw.setdefault("record", False)
    kw.setdefault("plots", False)
    return run_demo(out_dir=tmp_path / "demo", **kw)


# A lockstep bridge damp-steps when no command comes within command_timeout_s of wall time; a
# host stall that long (seen on the 2-core CI machines) would end the motion before a test's own
# event. The tests of an e-stop and of a lost driver wait longer; the stopped-controller test
# keeps the default, the timeout is its subject.
_STALL_TOLERANT = ["-p", f"command_timeout_s:={LOCKSTEP_COMMAND_TIMEOUT_S}"]


def _check_motion(s, task):
    assert not s.get("incomplete"), s.get("incomplete")
    assert not s.get("stopped_early"), s["stopped_early"]
    assert not s["fell"], s["fall_reason"]
    assert s["com_rms_stance_m"] <= 0.01, s
    if task == "leap":
        assert abs(s["achieved_distance_m"] / s["planned_distance_m"] - 1.0) <= 0.05, s
    assert s["exit_codes"]["controller"] == 0 and s["exit_codes"]["bridge"] == 0, s["exit_codes"]


@needs_planner
@pytest.mark.parametrize("driver", ["mujoco", "udp"])
@pytest.mark.parametrize("task", ["standup", "leap"])
def test_plan_executes_through_the_three_nodes(tmp_path, task, driver):
    s = _run(tmp_path, task=task, driver=driver)
    _check_motion(s, task)
    assert s["controller_final"]["mode"] == "hold"
    assert s["bridge_final"]["state"] == "ok"


_REPEATABLE = ("achieved_distance_m", "touchdown_plan_time_s", "touchdown_com_m", "touchdown_truth_com_m",
               "com_rms_stance_m", "com_max_stance_m", "final_com_m", "peak_torque_per_joint_nm",
               "torso_max_abs_rad", "link_min_z_m", "executed_steps", "executed_s", "motion_digest")


@needs_planner
def test_lockstep_runs_are_bit_identical_and_udp_equals_mujoco(tmp_path):
    """Lockstep is deterministic. One leap plan, executed twice over the MuJoCo driver
    and once over udp + driver simulator (each a fresh set of processes, so the absolute sim time
    of the reset and all wall timings differ): the same number of steps, the same ground-truth
    CoM at touchdown, the same summary numbers and the same digest of every recorded state —
    bit for bit. (The udp driver has no extra latency: the command answering state k drives the
    step k → k+1 on both paths; the simulator sends MuJoCo's ground truth like the bridge does.)"""
    from planner_node.requests import handle_request
    from planner_node.solver import Planner

    ans = handle_request(Planner(), task="leap")
    assert ans.success, ans.message
    runs = {}
    for name, driver in (("mujoco_1", "mujoco"), ("mujoco_2", "mujoco"), ("udp", "udp")):
        s = _run(tmp_path / name, task="leap", driver=driver, plan=ans.plan)
        _check_motion(s, "leap")
        assert s["contacts_from"] == "ground truth", s["contacts_from"]
        assert s["record_gaps"] == 0, s["record_gaps"]
        assert s["controller_final"]["mode"] == "hold" and s["bridge_final"]["state"] == "ok"
        runs[name] = s
    a = runs["mujoco_1"]
    # the record is cut at the stated end (plan + 1 s settle), not when the demo noticed it
    assert a["executed_steps"] == int(round((ans.plan.duration + 1.0) * 1e9)) // 250_000 + 1
    for name in ("mujoco_2", "udp"):
        b = runs[name]
        np.testing.assert_allclose(b["touchdown_truth_com_m"], a["touchdown_truth_com_m"], rtol=0, atol=1e-12)
        assert b["executed_steps"] == a["executed_steps"]
        for key in _REPEATABLE:
            assert b[key] == a[key], f"{name}: {key} {b[key]!r} != {a[key]!r}"


@needs_planner
def test_demo_cli_json_with_recording(tmp_path):
    """`bezier_leap demo --json` (the CLI module, its default motion: the leap with its landing,
    re-planned from the measured state): one JSON object with the documented keys; the robot
    lands within 10 % of the planned distance, does not fall, ends holding; the controller asked
    the planner for re-plans; the bag is recorded when the recorder exists."""
    out = tmp_path / "cli"
    p = subprocess.run([sys.executable, "-m", "bezier_leap.cli.demo", "--json",
                        "--out", str(out), "--no-plots"], capture_output=True, text=True, timeout=500, cwd=str(ROOT))
    assert p.returncode == 0, p.stderr[-3000:] + p.stdout[-2000:]
    s = json.loads(p.stdout.strip().splitlines()[-1])
    for key in ("planned_distance_m", "achieved_distance_m", "com_rms_stance_m", "fell", "peak_torque_nm", "bag",
                "replanning"):
        assert key in s
    assert s["task"] == "leap_land"
    assert s["fell"] is False, s["fall_reason"]
    assert abs(s["achieved_distance_m"] / s["planned_distance_m"] - 1.0) <= 0.10, s
    assert s["controller_final"]["mode"] == "hold", s["controller_final"]
    rp = s["replanning"]
    assert rp["replans_requested"] >= 1, rp
    assert rp["replans_adopted"] + rp["replans_failed"] <= rp["replans_requested"], rp
    if (ROOT / "recorder" / "node.py").exists():
        assert s["bag"] and (out / "bag").exists()
    assert (out / "summary.json").exists()


def _wait_plan_time(client, t, timeout=30.0):
    return client.spin_until(lambda: any(c["mode"] == "running" and c["plan_time"] >= t for c in client.ctrl), timeout)


def _wait_bridge_state(client, states, timeout=10.0, since=0):
    return client.spin_until(lambda: any(b["state"] in states for b in client.bridge[since:]), timeout)


@needs_planner
def test_stopping_the_controller_mid_motion_puts_the_bridge_in_damping(tmp_path):
    seen = {}

    def during(client, procs):
        assert _wait_plan_time(client, 0.25)
        n = len(client.bridge)
        procs["controller"].stop()
        seen["damping"] = _wait_bridge_state(client, ("damping",), 10.0, n)
        seen["last"] = client.bridge[-1]
        client.spin(0.5)
        seen["bridge_alive"] = procs["bridge"].alive()
        return True

    s = _run(tmp_path, task="standup", during=during)
    assert seen["damping"], seen
    assert "timeout" in seen["last"]["fault"] or seen["last"]["state"] == "damping"
    assert seen["bridge_alive"]
    assert s["exit_codes"]["bridge"] == 0


@needs_planner
def test_estop_mid_motion_damps_and_the_controller_keeps_serving(tmp_path):
    seen = {}

    def during(client, procs):
        assert _wait_plan_time(client, 0.2)
        n = len(client.bridge)

        def engage(req):
            req.data = True

        res = client.call("estop", engage, timeout=10.0)
        seen["estop_ok"] = res.success
        seen["estop"] = _wait_bridge_state(client, ("estop",), 10.0, n)
        client.spin(0.5)
        seen["alive"] = procs["controller"].alive() and procs["bridge"].alive()
        seen["ctrl"] = client.ctrl[-1]
        return True

    s = _run(tmp_path, task="leap", during=during, bridge_args=_STALL_TOLERANT)
    assert seen["estop_ok"] and seen["estop"] and seen["alive"], seen
    assert s["exit_codes"]["controller"] == 0 and s["exit_codes"]["bridge"] == 0
    # the run is reported as cut off: the controller left the plan for damping, the bridge in estop
    assert "ended in damping" in s["stopped_early"] and "bridge is in estop" in s["stopped_early"], s["stopped_early"]


@needs_planner
def test_killing_the_driver_simulator_mid_motion_is_a_bridge_fault(tmp_path):
    seen = {}

    def during(client, procs):
        assert _wait_plan_time(client, 0.2)
        n = len(client.bridge)
        procs["driver_sim"].kill()
        seen["fault"] = _wait_bridge_state(client, ("fault",), 10.0, n)
        seen["last"] = client.bridge[-1]
        # the controller notices the missing states (lockstep watchdog) and damps too
        seen["ctrl_damping"] = client.spin_until(lambda: client.ctrl and client.ctrl[-1]["mode"] == "damping", 10.0)
        seen["alive"] = procs["controller"].alive() and procs["bridge"].alive()
        return True

    s = _run(tmp_path, task="leap", driver="udp", during=during, bridge_args=_STALL_TOLERANT)
    assert seen["fault"], seen
    assert seen["last"]["fault"], seen["last"]
    assert seen["ctrl_damping"] and seen["alive"], seen
    assert s["exit_codes"]["controller"] == 0 and s["exit_codes"]["bridge"] == 0
    assert "ended in damping" in s["stopped_early"] and "bridge is in fault" in s["stopped_early"], s["stopped_early"]


def test_bad_plans_are_rejected_over_the_service_and_the_node_keeps_serving(ros_process, tmp_path):
    import rclpy
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    from bezier_leap import topics
    from bezier_leap.plan import plan_to_msg
    from bezier_leap_msgs import msg as msgs
    from bezier_leap_msgs.srv import SetPlan
    from helpers import handmade_plans as handmade

    env = {"PYTHONPATH": str(ROOT)}
    ctrl = ros_process([sys.executable, "-m", "controller_node.node"], name="controller", seconds=90, env=env)
    ctrl.wait_for_output("controller ready", 60)
    rclpy.init()
    try:
        node = Node("test_client")
        cli = node.create_client(SetPlan, topics.CONTROLLER_SET_PLAN)
        start = node.create_client(Trigger, topics.CONTROLLER_START)
        assert cli.wait_for_service(timeout_sec=30)

        def call(client, req, timeout=10.0):
            for _ in range(3):
                fut = client.call_async(req)
                t_end = time.monotonic() + timeout
                while not fut.done() and time.monotonic() < t_end:
                    rclpy.spin_once(node, timeout_sec=0.02)
                if fut.done():
                    return fut.result()
                client.remove_pending_request(fut)
            raise AssertionError("no reply")

        good = plan_to_msg(handmade.hold_plan(), msgs)
        cases = []
        m = plan_to_msg(handmade.hold_plan(), msgs)
        m.phases[0].grf[0].fz.coefficients[1] = float("nan")
        cases.append((m, "not finite"))
        m = plan_to_msg(handmade.hold_plan(), msgs)
        m.phases[0].type = "levitating"
        cases.append((m, "unknown phase type"))
        m = plan_to_msg(handmade.hold_plan(), msgs)
        m.phases[0].t_start = -0.5
        cases.append((m, "t_start"))
        m = plan_to_msg(handmade.hold_plan(), msgs)
        m.phases[0].duration = -1.0
        cases.append((m, "duration"))
        m = plan_to_msg(handmade.hold_plan(), msgs)
        m.format = "somebody/else@9"
        cases.append((m, "format"))
        for bad, why in cases:
            req = SetPlan.Request()
            req.trajectory = bad
            res = call(cli, req)
            assert not res.success and why in res.message, res.message
        # still serving: start without a plan is refused with a reason, a good plan is accepted
        res = call(start, Trigger.Request())
        assert not res.success and "no plan" in res.message
        req = SetPlan.Request()
        req.trajectory = good
        res = call(cli, req)
        assert res.success, res.message
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    assert "plan rejected" in ctrl.output()
