"""The planner's ROS node: serves trajectory requests.

* service ``/planner/plan`` (bezier_leap_msgs/srv/PlanTrajectory): task name or full task spec
  plus overrides -> success, message, trajectory;
* action ``/planner/solve`` (bezier_leap_msgs/action/Plan): the same with per-iteration
  feedback (iteration, objective, primal infeasibility, elapsed time) and cancel;
* topic ``/planner/trajectory`` (Trajectory; reliable, transient local, depth 1): the latest
  *good* plan — a failed solve is never published;
* topic ``/planner/joint_trajectory`` (trajectory_msgs/JointTrajectory; the same QoS): the same
  plan sampled at ``joint_trajectory_rate_hz`` for the four actuated joints — positions,
  velocities and feedforward efforts (:mod:`bezier_leap.joint_trajectory`), for ros2_control;
* topic ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, every ``diagnostics_period_s``): requests
  answered and refused, the last solve's wall time and iterations, re-plans and their solve
  times, the built problems kept;
* service ``/planner/replan`` (bezier_leap_msgs/srv/Replan): the rest of a plan this node answered
  (by its id, ``plan_id`` in the plan's ``extra_json``) re-solved from a measured state at a plan
  time (:mod:`planner_node.plan_registry`, :mod:`planner_node.replan`) -> success, message, the new
  plan and its id. The node remembers its last ``max_plans`` plans and builds their re-plan
  problems in the background.

Bad requests get ``success = false`` and a message naming the field or bound; the node keeps
serving. A plan request that takes longer than ``max_request_wall_s`` (waiting, building,
solving) is stopped and refused; a cancelled action goal stops its build or solve too. Solves
run one at a time (the service and the action share one Planner); callbacks are reentrant so a
cancel or a second request is accepted while a solve runs.
"""
from __future__ import annotations

import signal
import statistics
import sys
import threading
import time

import rclpy
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from bezier_leap import topics
from bezier_leap.joint_trajectory import joint_samples
from bezier_leap.plan import Plan, plan_to_msg
from bezier_leap_msgs import msg as msgs
from bezier_leap_msgs.action import Plan as PlanAction
from bezier_leap_msgs.srv import PlanTrajectory, Replan
from node_kit.managed import OK, WARN, DiagnosticReport
from node_kit.node import DiagnosticsPublisher, declare_parameters
from node_kit.params import ParamError
from planner_node.params import PARAMS
from planner_node.plan_registry import PlanRegistry
from planner_node.requests import handle_request
from planner_node.solver import Planner
from planner_node.tasks import available_tasks, load_task

LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class PlannerNode(Node):
    def __init__(self) -> None:
        super().__init__("planner")
        self.params = declare_parameters(self, PARAMS)
        self.planner = Planner(max_cached=self.params["max_cached_problems"],
                               max_cache_bytes=self.params["max_cache_mib"] * 1024 ** 2)
        self.plans = PlanRegistry(self.planner, self.params["max_plans"], prepare=self.params["prepare_replans"])
        group = ReentrantCallbackGroup()
        self.pub = self.create_publisher(msgs.Trajectory, topics.PLAN_TOPIC, LATCHED)
        self.joint_pub = self.create_publisher(JointTrajectory, topics.JOINT_TRAJECTORY_TOPIC, LATCHED)
        self.create_service(PlanTrajectory, topics.PLAN_SERVICE, self._on_service, callback_group=group)
        self.create_service(Replan, topics.REPLAN_SERVICE, self._on_replan, callback_group=group)
        self.action = ActionServer(self, PlanAction, topics.PLAN_ACTION, execute_callback=self._on_goal,
                                   goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                   cancel_callback=lambda _goal: CancelResponse.ACCEPT, callback_group=group)
        # /diagnostics: counts and times of what this node answered
        self._stats_lock = threading.Lock()
        self.stats = {"plans_ok": 0, "plans_refused": 0, "replans_ok": 0, "replans_refused": 0}
        self._last = {"task": "", "message": "no request yet", "wall_s": -1.0}
        self._replan_s: list[float] = []
        self.diagnostics = DiagnosticsPublisher(self, self.params["diagnostics_period_s"])
        self.create_timer(self.params["diagnostics_period_s"], self._on_diagnostics)
        for name in self.params["prebuild_tasks"]:
            if name:
                self._prebuild(name)
        self.get_logger().info(f"serving {topics.PLAN_SERVICE}, {topics.PLAN_ACTION} and {topics.REPLAN_SERVICE}; "
                               "tasks: "
                               f"{', '.join(available_tasks())}")

    def _prebuild(self, name: str) -> None:
        try:
            bp, _ = self.planner.problem_for(load_task(name))
            self.get_logger().info(f"built the '{name}' NLP in {bp.build_time_s:.2f} s")
        except Exception as exc:  # noqa: BLE001 - a bad parameter must not stop the node
            self.get_logger().error(f"prebuild_tasks: cannot build '{name}': {exc}")

    def _joint_trajectory(self, plan: Plan, stamp) -> JointTrajectory:
        """The plan as a JointTrajectory (samples of :func:`bezier_leap.joint_trajectory.joint_samples`)."""
        s = joint_samples(plan, self.params["joint_trajectory_rate_hz"])
        msg = JointTrajectory()
        msg.header.stamp = stamp
        msg.joint_names = list(s.joint_names)
        for t, p, v, e in zip(s.t, s.positions, s.velocities, s.efforts):
            sec = int(t)
            msg.points.append(JointTrajectoryPoint(
                positions=p.tolist(), velocities=v.tolist(), effort=e.tolist(),
                time_from_start=Duration(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))))
        return msg

    def _publish(self, plan: Plan, traj) -> None:
        if self.get_parameter("publish_plans").value:
            self.pub.publish(traj)
        if self.get_parameter("publish_joint_trajectory").value:
            try:
                self.joint_pub.publish(self._joint_trajectory(plan, traj.header.stamp))
            except ValueError as exc:  # too many samples at this rate: the plan topic still has it
                self.get_logger().warning(f"{topics.JOINT_TRAJECTORY_TOPIC} not published: {exc}")

    def _on_diagnostics(self) -> None:
        with self._stats_lock:
            values = dict(self.stats)
            last = dict(self._last)
            rs = list(self._replan_s)
        values.update({"last_task": last["task"], "last_wall_s": last["wall_s"],
                       "replan_solve_median_ms": statistics.median(rs) * 1e3 if rs else -1.0,
                       "replan_solve_max_ms": max(rs) * 1e3 if rs else -1.0,
                       "built_problems": self.planner.cached_problems(),
                       "built_problems_mib": self.planner.cache_bytes() / 1024 ** 2})
        level = WARN if values["plans_refused"] + values["replans_refused"] else OK
        self.diagnostics.publish([DiagnosticReport("planner: requests", level, last["message"], "planner", values)])

    def _answer(self, req, on_iteration=None, should_stop=None):
        t0 = time.monotonic()
        answer = handle_request(self.planner, task=req.task, task_spec=req.task_spec,
                                overrides=list(req.overrides), warm_start=req.warm_start,
                                on_iteration=on_iteration, should_stop=should_stop,
                                max_wall_s=self.params["max_request_wall_s"])
        with self._stats_lock:
            self.stats["plans_ok" if answer.success else "plans_refused"] += 1
            self._last = {"task": req.task or "task_spec", "message": answer.message[:200],
                          "wall_s": time.monotonic() - t0}
        traj = msgs.Trajectory()
        if answer.success:
            self.plans.register(answer.result.plan.extra["task_spec"], answer.plan)
            traj = plan_to_msg(answer.plan, msgs, stamp=self.get_clock().now().to_msg())
            self._publish(answer.plan, traj)
            self.get_logger().info(f"{req.task or 'task_spec'}: {answer.message}")
        else:
            self.get_logger().warning(f"{req.task or 'task_spec'}: rejected: {answer.message}")
        return answer, traj

    def _on_service(self, req: PlanTrajectory.Request, resp: PlanTrajectory.Response) -> PlanTrajectory.Response:
        answer, traj = self._answer(req)
        resp.success, resp.message, resp.trajectory = answer.success, answer.message, traj
        return resp

    def _on_replan(self, req: Replan.Request, resp: Replan.Response) -> Replan.Response:
        feet = list(req.contact_feet)
        contacts = None
        if feet or len(req.contacts):
            values = list(req.contacts)
            if len(values) != 2 * len(feet):
                resp.success, resp.phase_index = False, -1
                resp.message = (f"contacts: expected 2 numbers per foot of contact_feet ({2 * len(feet)}), "
                                f"got {len(values)}")
                self.get_logger().warning(f"replan {req.plan_id!r}: rejected: {resp.message}")
                with self._stats_lock:
                    self.stats["replans_refused"] += 1
                return resp
            contacts = {f: values[2 * i:2 * i + 2] for i, f in enumerate(feet)}
        answer = self.plans.replan(req.plan_id, req.plan_time, list(req.q), list(req.dq),
                                   phase_index=None if req.phase_index < 0 else int(req.phase_index),
                                   phase_elapsed_s=None if req.phase_elapsed < 0 else float(req.phase_elapsed),
                                   contacts=contacts, adopt=req.adopt)
        r = answer.result
        with self._stats_lock:
            self.stats["replans_ok" if r.success else "replans_refused"] += 1
            if r.success:
                self._replan_s = (self._replan_s + [float(r.solve_s)])[-200:]
        resp.success, resp.message, resp.plan_id = r.success, r.message, answer.plan_id
        resp.phase_index, resp.solve_time, resp.iterations = int(r.phase_index), float(r.solve_s), int(r.iterations)
        if r.success:
            resp.trajectory = plan_to_msg(r.plan, msgs, stamp=self.get_clock().now().to_msg())
            if req.adopt:
                self._publish(r.plan, resp.trajectory)
            self.get_logger().info(f"replan {req.plan_id!r} at t = {req.plan_time:.4f} s: {r.message} "
                                   f"({r.solve_s * 1e3:.1f} ms) -> {answer.plan_id or 'not adopted'}")
        else:
            self.get_logger().warning(f"replan {req.plan_id!r}: rejected: {r.message}")
        return resp

    def _on_goal(self, goal_handle):
        req = goal_handle.request

        def feedback(info) -> None:
            fb = PlanAction.Feedback(iteration=info.iteration, objective=info.objective, inf_pr=info.inf_pr,
                                     inf_du=float("nan"), elapsed_s=info.elapsed_s)
            goal_handle.publish_feedback(fb)

        answer, traj = self._answer(req, on_iteration=feedback, should_stop=lambda: goal_handle.is_cancel_requested)
        result = PlanAction.Result(success=answer.success, message=answer.message, trajectory=traj)
        if goal_handle.is_cancel_requested:
            goal_handle.canceled()
        elif answer.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return result


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    try:
        node = PlannerNode()
    except ParamError as exc:  # a parameter out of range or of the wrong type: one line, exit 2
        print(f"planner_node: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    executor = MultiThreadedExecutor(num_threads=4)
    executor.add_node(node)
    stop = threading.Event()
    # SIGTERM: leave the spin loop and shut down cleanly once (signalling a node that is already
    # exiting can hang destroy_node)
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print("planner ready", flush=True)
    try:
        while rclpy.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
