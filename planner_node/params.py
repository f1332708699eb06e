"""Planner node parameters: names, defaults, ranges and descriptions (ROS-free).

:data:`PARAMS` is the single table the node declares its parameters from (with descriptors and
ranges); ``docs/parameters.md`` is generated from it.
"""
from __future__ import annotations

from bezier_leap import topics
from bezier_leap.joint_trajectory import DEFAULT_RATE_HZ, RATE_RANGE_HZ
from node_kit.managed import DIAGNOSTICS_PARAM
from node_kit.params import ParamSpec

__all__ = ["NODE_NAME", "PARAMS", "JOINT_TRAJECTORY_TOPIC"]

NODE_NAME = "planner"
#: the plan as trajectory_msgs/JointTrajectory (latched like the plan topic)
JOINT_TRAJECTORY_TOPIC = topics.JOINT_TRAJECTORY_TOPIC

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("prebuild_tasks", [""], "task names whose NLP is built at start-up (the one-time build), '' for none"),
    ParamSpec("max_cached_problems", 24, "built NLPs kept for reuse (a task has one, and one per phase it is "
              "re-planned from)", 1, 64),
    ParamSpec("max_cache_mib", 4096, "[MiB] estimated memory of the built NLPs kept for reuse (the oldest are "
              "dropped beyond it; the estimate: docs/planner.md)", 64, 65536),
    ParamSpec("max_request_wall_s", 300.0, "[s] wall time a plan request may take (waiting, building, solving); "
              "beyond it the request is refused with a message naming this parameter", 0.01, 3600.0),
    ParamSpec("publish_plans", True, "publish every good plan on the latched topic " + topics.PLAN_TOPIC,
              dynamic=True),
    ParamSpec("publish_joint_trajectory", True, "also publish every good plan as trajectory_msgs/JointTrajectory "
              "on the latched topic " + topics.JOINT_TRAJECTORY_TOPIC, dynamic=True),
    ParamSpec("joint_trajectory_rate_hz", DEFAULT_RATE_HZ, "[Hz] sample rate of the JointTrajectory",
              RATE_RANGE_HZ[0], RATE_RANGE_HZ[1]),
    ParamSpec("max_plans", 16, "plans remembered for re-planning by id", 1, 256),
    ParamSpec("prepare_replans", True, "build a new plan's re-plan problems in the background (else on the first "
              "re-plan)"),
    DIAGNOSTICS_PARAM,
)
