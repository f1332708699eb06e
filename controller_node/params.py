"""The controller node's parameters: one table (:data:`PARAMS`) plus the gain and law rows
generated from :class:`~controller_node.gains.ControllerGains` (:func:`gain_params`), so that
``--ros-args -p gains.aerial.front.kp:=600.0`` or ``-p law.touchdown:=kinematic`` work and the
docs list them. ``config/controller.yaml`` (a ROS 2 parameters file) gives the defaults.
"""
from __future__ import annotations

from typing import Any

from bezier_leap.kinematics import LEGS
from bezier_leap.plan import PHASE_TYPES
from node_kit.managed import LIFECYCLE_PARAMS
from node_kit.params import ParamSpec

from .gains import ControllerGains, law_options

__all__ = ["NODE_NAME", "PARAMS", "gain_params", "gains_from_parameters"]

NODE_NAME = "controller"

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("mode", "lockstep", "lockstep (answer every /joint_states) or realtime (4 kHz deadline loop)",
              choices=("lockstep", "realtime")),
    ParamSpec("rate_hz", 4000.0, "[Hz] realtime loop rate", 10.0, 20000.0),
    ParamSpec("spin_margin_us", 80.0, "[us] realtime: sleep until this long before a deadline, then spin",
              0.0, 2000.0),
    ParamSpec("rt_priority", 0, "realtime: SCHED_FIFO priority of the loop thread, 0 = normal scheduling", 0, 99),
    ParamSpec("max_catch_up", 1, "realtime: missed periods caught up after a stall before skipping (a burst of "
              "commands on the same state is useless for control)", 0, 1000),
    ParamSpec("switch_interval_us", 200.0, "[us] Python GIL switch interval (the state path gets the GIL back "
              "quickly from a plan build)", 50.0, 5000.0),
    ParamSpec("gains_file", "", "YAML with gains/law sections; empty: config/controller.yaml / these parameters"),
    ParamSpec("state_timeout_s", 0.05, "[s] realtime: state older than this while active -> damping (latched)",
              0.001, 10.0),
    ParamSpec("lockstep_watchdog_s", 1.0, "[s, wall] lockstep: no state for this long while active -> damping",
              0.01, 60.0),
    ParamSpec("lockstep_max_gap_s", 0.002, "[s] lockstep: a state stamp jump above this while running (the "
              "bridge stepped without our commands) -> damping", 1e-5, 10.0),
    ParamSpec("realtime_max_gap_s", 0.05, "[s] realtime: a forward step of the plan clock above this from one tick to "
              "the next while armed, running or holding (state stamps that jumped, a stalled loop) -> damping; "
              "must exceed two loop periods (2 / rate_hz)", 0.001, 10.0),
    ParamSpec("diagnostics_rate_hz", 50.0, "[Hz] /controller/state rate", 0.1, 1000.0),
    ParamSpec("auto_start", False, "start a plan as soon as it is accepted"),
    ParamSpec("plan_source", "service", "where plans come from: service (/controller/set_plan: an explicit act), "
              "topic (latched /planner/trajectory: any publisher on the graph arms a plan) or both",
              choices=("topic", "service", "both")),
    ParamSpec("require_plan_success", False, "reject plans whose solver report says success=false"),
    ParamSpec("max_plan_duration_s", 30.0, "[s] plan check: longest accepted plan", 0.01, 3600.0),
    ParamSpec("max_grf_n", 200.0, "[N] plan check: largest accepted |GRF| control point", 1.0, 1e4),
    ParamSpec("fast_cdr", True, "take /joint_states raw and publish /joint_command pre-serialized "
              "(bezier_leap/cdr.py; cheaper per step than rclpy messages)"),
    ParamSpec("replan", False, "feedback re-planning: ask the planner (/planner/replan) for the rest of the motion "
              "from the measured state at lift-off, at touchdown and periodically in stance (off by default: "
              "docs/robustness.md has what it does and does not yet buy; the demo turns it on)"),
    ParamSpec("replan_rate_hz", 20.0, "[Hz] periodic re-plans in stance phases (0: only at events)", 0.0, 200.0),
    ParamSpec("replan_timeout_s", 0.5, "[s] a re-plan not answered within this is dropped (the plan in force "
              "stays)", 0.01, 10.0),
    ParamSpec("start_at_s", 0.0, "[s] 0: a start begins the plan at the next state; > 0: at the first state "
              "with stamp >= start_at_s (sim time in simulation), armed until then", 0.0, 1e12, dynamic=True),
    *LIFECYCLE_PARAMS,
)


def gain_params(gains: ControllerGains) -> tuple[ParamSpec, ...]:
    """The rows ``gains.<phase type>.<leg>.kp|kd`` (Table 5), ``law.<option>`` and
    ``task_law.<task>.<option>`` (the tasks and options the configuration lists) with ``gains``'
    values as defaults (read-only after start-up)."""
    rows = []
    for ptype in PHASE_TYPES:
        for leg in LEGS:
            lg = gains.phase[ptype][leg]
            rows.append(ParamSpec(f"gains.{ptype}.{leg}.kp", float(lg.kp),
                                  f"[N/m] Table 5: {leg} leg Cartesian stiffness in {ptype}", 0.0, 1e4))
            rows.append(ParamSpec(f"gains.{ptype}.{leg}.kd", float(lg.kd),
                                  f"[N s/m] Table 5: {leg} leg Cartesian damping in {ptype}", 0.0, 1e3))
    options = law_options()
    for name, f in options.items():
        md = f.metadata
        rows.append(ParamSpec(f"law.{name}", getattr(gains, name), md.get("doc", ""),
                              md.get("lo"), md.get("hi"), md.get("choices")))
    for task, overrides in gains.task_law.items():
        for name, value in overrides.items():
            md = options[name].metadata
            rows.append(ParamSpec(f"task_law.{task}.{name}", value, f"plans of task {task}: {md.get('doc', '')}",
                                  md.get("lo"), md.get("hi"), md.get("choices")))
    return tuple(rows)


def gains_from_parameters(values: dict[str, Any]) -> dict[str, Any]:
    """The ``{"gains": ..., "law": ..., "task_law": ...}`` mapping of declared ``gains.*`` /
    ``law.*`` / ``task_law.*`` values, in the form :func:`~controller_node.gains.gains_from_dict`
    reads."""
    table: dict[str, Any] = {}
    law: dict[str, Any] = {}
    task_law: dict[str, Any] = {}
    for name, v in values.items():
        parts = name.split(".")
        if parts[0] == "gains" and len(parts) == 4:
            table.setdefault(parts[1], {}).setdefault(parts[2], {})[parts[3]] = v
        elif parts[0] == "law" and len(parts) == 2:
            law[parts[1]] = v
        elif parts[0] == "task_law" and len(parts) == 3:
            task_law.setdefault(parts[1], {})[parts[2]] = v
    return {"gains": table, "law": law, "task_law": task_law}
