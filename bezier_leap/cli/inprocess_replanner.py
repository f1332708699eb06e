"""The planner answering the controller's re-plan requests in the same process (trials, benchmarks):
a :class:`controller_node.replanning.ReplanClient` over :class:`planner_node.replan.Replanner`.

It solves at ``submit`` (the simulation waits meanwhile) and dates the answer honestly: it is in force
from the request's plan time plus the measured wall time of the solve and of the law build, plus a
transport time — when it would have arrived on a robot running in real time.
"""
from __future__ import annotations

import time
from typing import Any, Callable

from bezier_leap.plan import Plan
from controller_node.gains import ControllerGains, load_gains
from controller_node.replanning import ReplanAnswer, ReplanRequest
from planner_node.replan import Replanner
from planner_node.solver import Planner


class InProcessReplanner:
    """Re-plans ``plan`` (the solution of ``task``) with ``planner``. ``transport_s`` [s]: the
    request/answer transport a separate planner process adds (a ROS service round trip)."""

    def __init__(self, planner: Planner, task: dict, plan: Plan, transport_s: float = 0.001,
                 prepare: bool = True):
        self.replanner = Replanner(planner, task, plan)
        if prepare:
            self.replanner.prepare()
        self.transport_s = float(transport_s)
        self.busy = False
        self.phase_latency_s: dict = {}
        self._answer: ReplanAnswer | None = None
        self._make_law: Callable[[Plan], Any] | None = None

    def bind(self, make_law: Callable[[Plan], Any]) -> None:
        self._make_law = make_law

    def set_plan(self, plan: Plan) -> None:
        """The executor starts a run of ``plan``: it must be the plan this client re-plans, and
        re-plans continue it again (see :meth:`reset`)."""
        if plan is not self.replanner.original:
            raise ValueError("InProcessReplanner: the executor armed another plan than the one it re-plans")
        self.reset()

    def submit(self, request: ReplanRequest) -> None:
        t0 = time.perf_counter()
        res = self.replanner.replan(request.t_s, request.q, request.dq, phase_index=request.phase_index,
                                    phase_elapsed_s=request.phase_elapsed_s, contacts=request.contacts)
        law = None
        message = res.message
        if res.success and res.plan is not None and self._make_law is not None:
            try:
                law = self._make_law(res.plan)
            except Exception as exc:  # noqa: BLE001 - a law that cannot be built is a failed re-plan
                message = f"re-plan from phase {res.phase_index}: cannot build the law: {type(exc).__name__}: {exc}"
        wall = time.perf_counter() - t0
        self._answer = ReplanAnswer(request, res.plan if law is not None else None, law, message,
                                    request.t_s + wall + self.transport_s, wall + self.transport_s, res.solve_s)
        self.busy = True

    def reset(self) -> None:
        """Ready for a new run of the same plan (no answer pending; re-plans start from the plan)."""
        self.busy = False
        self._answer = None
        self.replanner.reset()

    def poll(self, t_s: float) -> ReplanAnswer | None:
        ans = self._answer
        if ans is None or t_s < ans.ready_at_s:
            return None
        self._answer = None
        self.busy = False
        return ans


class ReplannerFactory:
    """Picklable factory of :class:`InProcessReplanner` for benchmark workers: ``factory(plan)``
    builds (once per worker process and task) the planner and the re-plan problems of the task the
    plan was made for."""

    def __init__(self, transport_s: float = 0.001, gains: ControllerGains | None = None):
        self.transport_s = transport_s
        self.gains = gains

    def __call__(self, plan: Plan) -> InProcessReplanner | None:
        """The re-planner of ``plan``; None if the law of its task does not re-plan
        (``task_law.<task>.feedback_replan`` false in ``gains``, default config/controller.yaml's):
        its re-plan problems would never be asked for, and a long task's take minutes to build."""
        from planner_node.tasks import load_task

        if self.gains is None:
            self.gains = load_gains()      # once per worker process, not per trial
        if not self.gains.for_task(plan.task).feedback_replan:
            return None
        cache = _WORKER_REPLANNERS
        if "planner" not in cache:
            cache["planner"] = Planner()
        key = (plan.task, id(plan))
        client = cache.get(key)
        if client is None:
            client = InProcessReplanner(cache["planner"], load_task(plan.task), plan, self.transport_s)
            cache[key] = client
        client.reset()
        return client


#: per worker process: the planner and the re-planners of the plans it executes
_WORKER_REPLANNERS: dict = {}
