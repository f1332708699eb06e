"""Re-planning the rest of a motion from a measured state (ROS-free).

``Replanner(planner, task, plan)`` is made once per executed plan. It holds one built problem
per phase the motion can be re-planned from (:mod:`planner_node.replan_task`: the measured
state, the elapsed time and the contact points are parameters, not structure), built in advance
by :meth:`Replanner.prepare` (or :meth:`Replanner.prepare_in_background`) or, failing that, on
first use. :meth:`Replanner.replan` solves the rest of the motion — the current phase with its
remaining duration, then the following phases of the task — warm-started from the previous
solution shifted in time (:mod:`planner_node.warmstart`), and answers a plan whose time axis
continues the old one (its first phase starts at the re-plan time) and whose curves start at
the measured state. From an aerial phase the state is ballistic (CoM parabola, constant angular
momentum), so the landing is re-planned exactly from the state at lift-off.

A re-plan that fails, or whose answer does not pass the checks a cold plan passes (the NLP's
constraints and the dense-grid bounds), says why and leaves the old plan in force. Inputs are
checked first; a bad one is refused with a message naming the field.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from bezier_leap.plan import Plan, Q_NAMES, STANCE_FEET, SWING_JOINTS
from planner_node.formulation.transcription import joint_range
from planner_node.replan_task import remaining_task
from planner_node.solver import BuiltProblem, Planner
from planner_node.warmstart import nearest_nodes, shifted_guess, shifted_multipliers

#: a measured stance foot farther than this from its contact point is refused [m]
MAX_CONTACT_OFFSET_M = 0.05


class ReplanInputError(ValueError):
    """A re-plan request is malformed; the message names the field."""


@dataclass
class ReplanResult:
    """The answer to a re-plan: ``plan`` (None on failure) and why."""

    success: bool
    message: str
    plan: Plan | None
    solve_s: float  # NLP solve [s]
    iterations: int
    phase_index: int  # the task phase the re-plan started in (-1 if the request was refused)
    total_s: float = 0.0  # the whole call: checks, guess, solve, plan, checks [s]
    elapsed_s: float = 0.0  # time into that phase [s]
    status: str = ""  # the NLP solver's return status ("refused" for bad input)


def _vector(value: Any, name: str, n: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ReplanInputError(f"{name}: expected {n} numbers") from None
    if arr.shape != (n,):
        raise ReplanInputError(f"{name}: expected {n} numbers, got {arr.size}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ReplanInputError(f"{name}[{bad[0]}] ({Q_NAMES[bad[0]] if n == 7 else bad[0]}): not finite")
    return arr


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ReplanInputError(f"{name}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ReplanInputError(f"{name}: not finite")
    return v


def swing_start_velocity(model: Any, task: dict, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """``dq`` with the velocity of every swing joint of the task's first phase limited to what its
    swing curve can start with inside the joint range, at the same angular momentum.

    A swing curve of degree ``n`` and duration ``T`` starting at ``q`` with velocity ``v`` has its
    second control point at ``q + v T / n``, and the plan keeps every control point in the joint
    range (so that the whole curve is in it). A leg that still moves towards a joint limit when
    the re-plan starts — a knee extending at lift-off — would make the problem infeasible although
    the joint can stop in time. The curve starts instead with the largest velocity whose control
    point is in the range for every duration the phase may take (the control point moves farther
    with a longer phase: ``T`` at its upper bound), as if the joint had been braked by
    an internal torque: the torso's angular velocity takes up the difference, so the centroidal
    angular momentum (conserved in flight, the plan's start value of ``k``) is the measured one.
    The swing-leg control brakes the joint onto the curve. Joint velocities away from the limits,
    and the CoM velocity, are unchanged. ``q``, ``dq``: (7,), the plan's coordinates."""
    first = task["phases"][0]
    t_max = float(first["duration"]["max"])
    n = float(task["swing_degree"])
    out = np.array(dq, dtype=float)
    for name in SWING_JOINTS[first["type"]]:
        i = Q_NAMES.index(name)
        lo, hi = joint_range(model, i)
        out[i] = min(max(out[i], (lo - q[i]) * n / t_max), (hi - q[i]) * n / t_max)
    if np.array_equal(out, dq):
        return out
    a_k = model.centroidal_matrix_np(q)[0]
    out[2] -= float(a_k @ (out - dq)) / float(a_k[2])
    return out


class Replanner:
    """Re-plans the rest of ``task`` (a validated task of the proposed formulation) whose plan
    ``plan`` is being executed. Thread-safe through the planner's lock."""

    def __init__(self, planner: Planner, task: dict, plan: Plan):
        if task["formulation"] != "proposed":
            raise ReplanInputError("formulation: re-planning needs the proposed formulation, "
                                   f"got {task['formulation']!r}")
        types = [p["type"] for p in task["phases"]]
        if [ph.type for ph in plan.phases] != types:
            raise ReplanInputError(f"plan: its phases {[ph.type for ph in plan.phases]} are not the task's {types}")
        self.planner, self.task = planner, task
        self.model = planner.model
        self.original = plan
        self.x_origin = float(plan.initial_q[0])
        self._current, self._first = plan, 0  # the plan in force; its phase 0 is task phase _first
        # time already spent in task phase _first when the plan in force began [s]: a re-plan's
        # first phase continues a phase that started earlier
        self._spent = 0.0
        self._problems: dict[int, BuiltProblem] = {}
        self._guesses: dict[int, np.ndarray] = {}
        self._build_lock = threading.Lock()

    def reset(self) -> None:
        """Back to the original plan in force: the start of a new execution of it."""
        self._current, self._first, self._spent = self.original, 0, 0.0

    # ---- the built problems ------------------------------------------------------------------
    @property
    def plan(self) -> Plan:
        """The plan in force (the original, or the last adopted re-plan)."""
        return self._current

    def _template(self, k: int) -> dict:
        """The remaining task from the start of phase k with the plan's values (the structure
        does not depend on them)."""
        ph = self.original.phases[k]
        q, dq = (ph.node_q[0], ph.node_dq[0]) if len(ph.node_t) else (self.original.initial_q, self.original.initial_dq)
        return remaining_task(self.task, k, 0.0, q, dq, ph.contacts, self.x_origin)

    def problem(self, k: int) -> BuiltProblem:
        """The built problem of re-plans that start in task phase k (built now if needed)."""
        bp = self._problems.get(k)
        if bp is None:
            with self._build_lock:
                bp = self._problems.get(k)
                if bp is None:
                    bp, _ = self.planner.problem_for(self._template(k), variants=("replan", "replan_primal"))
                    self._problems[k] = bp
        return bp

    def _base_guess(self, k: int, bp: BuiltProblem) -> np.ndarray:
        """The layout's default guess of phase k's problem (the blocks a previous plan does not
        determine keep it), made once."""
        g = self._guesses.get(k)
        if g is None:
            g = self._guesses[k] = bp.layout.guess(self._template(k))
        return g

    def prepare(self, phases: Sequence[int] | None = None, wait_compiled: bool = False,
                timeout_s: float | None = None) -> None:
        """Build the problems of the starting phases ``phases`` (default: every phase) now; with
        ``wait_compiled``, also wait for their compiled libraries (see :mod:`planner_node.compiled`)."""
        ks = list(range(len(self.task["phases"]))) if phases is None else list(phases)
        for k in ks:
            self.problem(k)
        if wait_compiled:
            for k in ks:
                bp = self._problems[k]
                if bp.job is not None:
                    bp.job.done.wait(timeout_s)
                with self.planner._lock:
                    for variant in ("replan", "replan_primal"):
                        bp.solver_for(variant, self.planner.compiler)

    def prepare_in_background(self, phases: Sequence[int] | None = None) -> threading.Thread:
        """:meth:`prepare` in a daemon thread (started; join it to wait)."""
        th = threading.Thread(target=self.prepare, args=(phases,), name="replan-prepare", daemon=True)
        th.start()
        return th

    # ---- re-planning -----------------------------------------------------------------------
    def replan(self, plan_time_s: float, q: Sequence[float], dq: Sequence[float], phase_index: int | None = None,
               phase_elapsed_s: float | None = None, contacts: Mapping[str, Sequence[float]] | None = None,
               adopt: bool = True) -> ReplanResult:
        """Re-solve the rest of the motion from the measured state ``q``, ``dq`` (7 each, the
        plan's coordinates) at ``plan_time_s`` [s] on the plan's time axis.

        ``phase_index`` (of the task) and ``phase_elapsed_s`` [s]: where the motion is when events
        moved the schedule (an early touchdown starts the next phase before the planned
        boundary); default: the phase of the plan in force at ``plan_time_s`` and the time since
        its start. ``contacts``: foot -> (x, z) [m] of the current stance feet (default: the
        plan's). ``adopt``: a successful answer becomes the plan in force (later re-plans
        continue from it). Never raises for bad input: the result says what was wrong."""
        t_call = time.perf_counter()
        try:
            k, elapsed, q, dq, contacts = self._check(plan_time_s, q, dq, phase_index, phase_elapsed_s, contacts)
        except ReplanInputError as exc:
            return ReplanResult(False, str(exc), None, 0.0, 0, -1, time.perf_counter() - t_call, status="refused")
        orig = self.original.phases[k:]
        schedule = [orig[0].t_end - float(plan_time_s)] + [ph.duration for ph in orig[1:]]
        # the phase's bounds and the schedule count the whole time spent in it; the guess and the
        # multipliers shift along the plan in force (``elapsed`` is relative to its phase start)
        in_phase = elapsed + (self._spent if k == self._first else 0.0)
        task = remaining_task(self.task, k, in_phase, q, dq, contacts, self.x_origin, schedule)
        dq = swing_start_velocity(self.model, task, q, dq)
        task["start"]["dq"] = [float(v) for v in dq]
        bp = self.problem(k)
        source, first = self._source(k)
        x0 = shifted_guess(bp.layout, bp.transcription, self._base_guess(k, bp), source, first, elapsed)
        bounds = bp.layout.bounds(task)
        start: dict[str, np.ndarray] = {"x0": np.clip(x0, bounds["lbx"], bounds["ubx"])}
        # the previous multipliers carry the optimality information of a task with a cost; a
        # feasibility task's (no cost) carry none, and starting the barrier small from them
        # lengthens the tail of its re-plans (docs/performance.md)
        previous = self.planner.solution_of(source) if self.task["costs"] else None
        if previous is not None:
            src_bp, sol = previous
            n = len(bp.transcription.phases[0].nodes)
            near = nearest_nodes(n, source.phases[first].duration, elapsed)
            start["lam_x0"], start["lam_g0"] = shifted_multipliers(src_bp.layout, sol["lam_x"], sol["lam_g"],
                                                                 bp.layout, first, near)
        variant = "replan" if previous is not None else "replan_primal"
        res = self.planner.solve_built(task, bp, start, variant, t_offset=float(plan_time_s), full_check=False,
                                       bounds=bounds, remember=adopt)
        rep = res.plan.report
        ok = res.success and all(math.isfinite(v) for v in (rep.cost, rep.max_violation))
        plan = res.plan if ok else None
        if plan is not None:
            plan.task = self.task["name"]
            plan.extra["replan"] = {"plan_time_s": float(plan_time_s), "phase_index": k, "phase_elapsed_s": in_phase,
                                    "x_origin": self.x_origin}
            if adopt:
                self._current, self._first, self._spent = plan, k, in_phase
        message = res.message if ok else \
            f"re-plan from phase {k} ({self.task['phases'][k]['type']}) failed: {res.message}"
        return ReplanResult(ok, message, plan, rep.solve_time_s, rep.iterations, k,
                            time.perf_counter() - t_call, in_phase, rep.status)

    def _source(self, k: int) -> tuple[Plan, int]:
        """The plan whose solution warm-starts a re-plan from task phase k, and the index of task
        phase k in it: the plan in force if it covers phase k, else the original."""
        if self._first <= k:
            return self._current, k - self._first
        return self.original, k

    def _check(self, plan_time_s: Any, q: Any, dq: Any, phase_index: Any, phase_elapsed_s: Any,
               contacts: Any) -> tuple[int, float, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """The request's values, checked (raises ReplanInputError naming the field)."""
        t = _number(plan_time_s, "plan_time_s")
        cur = self._current
        t0, t1 = cur.phases[0].t_start, cur.duration
        if not t0 <= t < t1:
            raise ReplanInputError(f"plan_time_s: {t} s is outside the plan [{t0:.6g}, {t1:.6g}) s")
        q, dq = _vector(q, "q", 7), _vector(dq, "dq", 7)
        # joint angles within the model's ranges and joint velocities within the task's bound
        # (the plan's swing curves start at the measured velocity); the torso angle is not a
        # joint and may be outside the task's range (the plan brings it back)
        for i in range(3, 7):
            lo, hi = joint_range(self.model, i)
            if not lo <= q[i] <= hi:
                raise ReplanInputError(f"q[{i}] ({Q_NAMES[i]}): {q[i]:.4g} rad is outside the joint range "
                                       f"[{lo:.4g}, {hi:.4g}] rad")
        vmax = self.task["bounds"]["joint_velocity"]
        for i in range(3, 7):
            if abs(dq[i]) > vmax:
                raise ReplanInputError(f"dq[{i}] ({Q_NAMES[i]}): {dq[i]:.4g} rad/s exceeds bounds.joint_velocity "
                                       f"{vmax:g} rad/s")
        n = len(self.task["phases"])
        if phase_index is None:
            j = cur.phase_index_at(t)
            k = self._first + j
            elapsed = (t - cur.phases[j].t_start if phase_elapsed_s is None
                       else _number(phase_elapsed_s, "phase_elapsed_s"))
        else:
            integer = not isinstance(phase_index, bool) and isinstance(phase_index, (int, np.integer))
            if not integer or not 0 <= phase_index < n:
                raise ReplanInputError(f"phase_index: expected a phase of the task in [0, {n - 1}], "
                                       f"got {phase_index!r}")
            k = int(phase_index)
            if phase_elapsed_s is None:
                # the planned start of that phase on the time axis of the plan in force
                planned = self._planned_start(k)
                elapsed = max(t - planned, 0.0)
            else:
                elapsed = _number(phase_elapsed_s, "phase_elapsed_s")
        if elapsed < 0.0:
            raise ReplanInputError(f"phase_elapsed_s: {elapsed} s is negative")
        feet = STANCE_FEET[self.task["phases"][k]["type"]]
        if contacts is None:
            source, first = self._source(k)
            contacts = {f: np.asarray(source.phases[first].contacts[f], dtype=float) for f in feet}
        else:
            if not isinstance(contacts, Mapping) or set(contacts) != set(feet):
                raise ReplanInputError(f"contacts: expected the contact points of {sorted(feet) or 'no feet'} "
                                       f"(the stance feet of {self.task['phases'][k]['type']}), got "
                                       f"{sorted(contacts) if isinstance(contacts, Mapping) else contacts!r}")
            contacts = {f: _vector(contacts[f], f"contacts.{f}", 2) for f in feet}
        for f in feet:
            off = float(np.linalg.norm(self.model.foot_position_np(q, f) - contacts[f]))
            if off > MAX_CONTACT_OFFSET_M:
                raise ReplanInputError(f"q: the {f} foot is {off:.3f} m from its contact point "
                                       f"{np.round(contacts[f], 4).tolist()} (more than {MAX_CONTACT_OFFSET_M} m)")
        return k, elapsed, q, dq, contacts

    def _planned_start(self, k: int) -> float:
        source, first = self._source(k)
        if first < len(source.phases):
            return source.phases[first].t_start
        return source.duration
