"""The plans a planner has answered, by id, for re-planning them later (ROS-free).

:class:`PlanRegistry` gives every good plan an id (``plan.extra['plan_id']``, carried by the plan
file and the messages) and remembers a bounded number of them, each with its
:class:`planner_node.replan.Replanner`. :meth:`PlanRegistry.replan` is the whole re-plan request
of the node's ``/planner/replan`` service: the plan id and the measured state in, success, a
message naming the field or the failure, and the new plan (with its own id) out; it never raises.
"""
from __future__ import annotations

import itertools
import os
import threading
import traceback
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Sequence

from bezier_leap.plan import Plan
from planner_node.replan import ReplanInputError, Replanner, ReplanResult
from planner_node.solver import Planner

#: plans remembered for re-planning (the oldest is forgotten first)
DEFAULT_MAX_PLANS = 16


@dataclass
class ReplanServiceAnswer:
    """The planner's answer to a re-plan request (``/planner/replan``): the result and the new plan's
    id ("" on failure). What the controller schedules is :class:`controller_node.replanning.ReplanAnswer`."""

    result: ReplanResult
    plan_id: str = ""

    @property
    def success(self) -> bool:
        return self.result.success

    @property
    def message(self) -> str:
        return self.result.message


def _refused(message: str) -> ReplanServiceAnswer:
    return ReplanServiceAnswer(ReplanResult(False, message, None, 0.0, 0, -1, status="refused"))


class PlanRegistry:
    """Plans by id, at most ``max_plans`` of them, for re-planning with ``planner``."""

    def __init__(self, planner: Planner, max_plans: int = DEFAULT_MAX_PLANS, prepare: bool = True):
        self.planner = planner
        self.max_plans = max_plans
        self.prepare = prepare  # build a new plan's re-plan problems in the background
        self._plans: OrderedDict[str, tuple[Replanner | None, str]] = OrderedDict()
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._tag = f"{os.getpid():x}"  # ids of different planner processes differ

    def register(self, task: dict, plan: Plan, replanner: Replanner | None = None) -> str:
        """Give ``plan`` (solved from ``task``) an id, remember it and return the id. A plan that
        cannot be re-planned (a reference formulation) is remembered with the reason."""
        plan_id = f"{self._tag}-{next(self._ids)}"
        plan.extra["plan_id"] = plan_id
        reason = ""
        if replanner is None:
            try:
                replanner = Replanner(self.planner, task, plan)
            except ReplanInputError as exc:
                replanner, reason = None, str(exc)
            else:
                if self.prepare:
                    replanner.prepare_in_background()
        with self._lock:
            self._plans[plan_id] = (replanner, reason)
            while len(self._plans) > self.max_plans:
                self._plans.popitem(last=False)
        return plan_id

    def ids(self) -> list[str]:
        with self._lock:
            return list(self._plans)

    def replan(self, plan_id: str, plan_time_s: float, q: Sequence[float], dq: Sequence[float],
               phase_index: int | None = None, phase_elapsed_s: float | None = None,
               contacts: dict[str, Sequence[float]] | None = None, adopt: bool = True) -> ReplanServiceAnswer:
        """Re-plan the plan ``plan_id`` (see :meth:`planner_node.replan.Replanner.replan`); with
        ``adopt``, the new plan is registered under a new id (re-plan it by that id later).
        Never raises."""
        try:
            with self._lock:
                entry = self._plans.get(plan_id) if isinstance(plan_id, str) else None
            if entry is None:
                return _refused(f"plan_id: unknown plan {plan_id!r} (this planner remembers its last "
                                f"{self.max_plans} plans)")
            replanner, reason = entry
            if replanner is None:
                return _refused(f"plan_id: plan {plan_id!r} cannot be re-planned: {reason}")
            result = replanner.replan(plan_time_s, q, dq, phase_index=phase_index, phase_elapsed_s=phase_elapsed_s,
                                      contacts=contacts, adopt=adopt)
        except Exception as exc:  # noqa: BLE001 - the node must keep serving
            return _refused(f"internal error: {type(exc).__name__}: {exc} "
                            f"[{traceback.format_exc(limit=2).splitlines()[-1]}]")
        if not result.success or not adopt:
            return ReplanServiceAnswer(result)  # a plan not in force is not re-planned by id
        return ReplanServiceAnswer(result, self.register(replanner.task, result.plan, replanner))

    def replanner(self, plan_id: str) -> Any:
        """The re-planner of ``plan_id`` (None if unknown or not re-plannable)."""
        with self._lock:
            entry = self._plans.get(plan_id)
        return entry[0] if entry else None
