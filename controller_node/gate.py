"""When the controller may arm and run a plan (ROS-free): its lifecycle state and the bridge's
reported state, combined into the one block reason :meth:`PlanExecutor.set_blocked` takes, and
its ``/diagnostics`` report.

* lifecycle *unconfigured* or *inactive*: plans and starts refused, a loaded plan stopped
  (damping); only *active* runs plans;
* the bridge in ``estop``, ``idle`` or ``fault``: the same while it lasts; an e-stop or a driver
  fault also takes the controller out of *active* (an explicit activate, then a new plan, re-arm
  it) and activation is refused while either lasts.
"""
from __future__ import annotations

from typing import Any, Mapping

from node_kit.managed import ERROR, OK, WARN, DiagnosticReport

__all__ = ["BLOCKING_BRIDGE_STATES", "LEAVE_ACTIVE_BRIDGE_STATES", "ControllerGate", "controller_report"]

#: BridgeStatus states in which no plan may run: e-stop, released but not re-armed, driver fault
BLOCKING_BRIDGE_STATES = ("estop", "idle", "fault")
#: BridgeStatus states that take the controller out of its active state
LEAVE_ACTIVE_BRIDGE_STATES = ("estop", "fault")


class ControllerGate:
    """The lifecycle state and the bridge's state; :meth:`reason` is what blocks plans now."""

    def __init__(self) -> None:
        # the state a transition leads to, kept here: while its callback runs rclpy reports the
        # transition state ("activating"), and the callback must already block or allow plans
        self.lifecycle = "unconfigured"
        self.bridge_state = ""          # "" until the bridge reports
        self.bridge_why = ""            # the block reason the bridge's state gives, "" if none

    def reason(self) -> str:
        """Why plans are refused now ("" if they are not)."""
        if self.lifecycle != "active":
            return (f"the controller is {self.lifecycle}: activate it (lifecycle transition activate, "
                    "`bezier_leap lifecycle controller activate`), then load a plan")
        return self.bridge_why

    def bridge_status(self, state: str, fault: str) -> bool:
        """A BridgeStatus arrived; True if it must take the controller out of *active*."""
        self.bridge_state = state
        if state in BLOCKING_BRIDGE_STATES:
            self.bridge_why = (f"the bridge is in {state}" + (f" ({fault})" if fault else "")
                               + ": release the e-stop / reset, then /hw_bridge/arm first")
        else:
            self.bridge_why = ""
        return self.lifecycle == "active" and state in LEAVE_ACTIVE_BRIDGE_STATES

    def activation_refused(self) -> str:
        """Why an activate transition is refused now ("" if it is not)."""
        if self.bridge_state in LEAVE_ACTIVE_BRIDGE_STATES:
            return f"the bridge reports {self.bridge_state}: release / reset and arm it first"
        return ""


def controller_report(lifecycle: str, mode: str, fault: str, task: str, phase: str, plan_time_s: float,
                      loop: Mapping[str, Any], replans: Mapping[str, Any], lockstep: bool) -> DiagnosticReport:
    """The controller's ``/diagnostics`` status: ``loop`` a :class:`~controller_node.loop.LoopStats`
    snapshot (rates [Hz], times [us]), ``replans`` the re-plan counts and median latency [ms]."""
    if lifecycle != "active":
        level = WARN            # an operator's or a safety stop: no torque by design
    elif mode == "damping" and fault:
        level = ERROR
    elif mode == "damping":
        level = WARN
    else:
        level = OK
    msg = f"{lifecycle}, {mode}" + (f": {fault}" if fault else "") + (f", {task} {phase}" if task else "")
    values = {"lifecycle": lifecycle, "mode": mode, "fault": fault, "task": task, "phase": phase,
              "plan_time_s": plan_time_s, "timing": "lockstep" if lockstep else "realtime",
              "rate_hz": loop.get("rate_hz_window", float("nan")), "overruns": loop.get("overruns", 0),
              "tick_p99_us": loop.get("tick_p99_us", float("nan")),
              "period_p99_us": loop.get("period_p99_us", float("nan")), **dict(replans)}
    return DiagnosticReport("controller: plan execution", level, msg, "controller", values)
