"""Build once, solve many: the planner's ROS-free entry point.

``Planner.solve(task)`` looks up (or builds, once) the NLP for the task's structure, fills the
parameters and bounds from the task, solves with IPOPT (warm-started from the previous solution
of the same structure when asked), turns the solution into a :class:`bezier_leap.plan.Plan`,
runs the self-check and reports. Nothing here imports ROS.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import numpy as np

from bezier_leap.model import PlanarModel, default_model
from bezier_leap.plan import Grf, Phase, Plan, Report
from planner_node.errors import TaskError
from planner_node.formulation import cm_collocation, collocation, full_body, proposed
from planner_node.formulation.constraints import BASE, CONSTRAINTS
from planner_node.formulation.costs import COSTS
from planner_node.formulation.nlp import NlpBuilder, NlpLayout
from planner_node.formulation.transcription import Transcription
from planner_node.initial import initial_state
from planner_node.selfcheck import self_check

#: formulation name -> module with build(nlp, model) -> Transcription
FORMULATIONS: dict[str, Any] = {"proposed": proposed, "cm_collocation": cm_collocation, "full_body": full_body}

#: IPOPT statuses that count as converged
SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: a converged plan must satisfy its constraints (at the nodes and on the dense grid of the
#: self-check) to this, in the units of each constraint
FEASIBILITY_TOL = 1e-6


@dataclass
class IterationInfo:
    """Progress of a solve, reported after every IPOPT iteration."""

    iteration: int
    objective: float
    inf_pr: float  # max constraint violation of the iterate (computed from g and the bounds)
    elapsed_s: float


class _IterationCallback(ca.Callback):
    """IPOPT iteration hook: forwards progress to a listener and stops the solve on request."""

    def __init__(self, nx: int, ng: int):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.listener: Callable[[IterationInfo], None] | None = None
        self.should_stop: Callable[[], bool] | None = None
        self.bounds: dict[str, np.ndarray] | None = None
        self.iteration = 0
        self.t0 = 0.0
        self.construct("iteration_callback", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        self.iteration += 1
        if self.listener is not None and self.bounds is not None:
            x = np.asarray(arg[0]).ravel()
            g = np.asarray(arg[2]).ravel()
            b = self.bounds
            inf_pr = float(max(np.max(np.maximum(b["lbg"] - g, g - b["ubg"]), initial=0.0),
                               np.max(np.maximum(b["lbx"] - x, x - b["ubx"]), initial=0.0)))
            self.listener(IterationInfo(self.iteration, float(arg[1]), inf_pr, time.perf_counter() - self.t0))
        stop = self.should_stop is not None and self.should_stop()
        return [1 if stop else 0]


@dataclass
class BuiltProblem:
    """A built NLP with its solver and export functions, reused by every task of its structure."""

    layout: NlpLayout
    transcription: Transcription
    solver: ca.Function
    export: ca.Function
    export_names: list[str]
    callback: _IterationCallback
    build_time_s: float
    options: dict[str, Any] = field(default_factory=dict)
    warm_solver: ca.Function | None = None  # built on the first warm-started solve
    last_solution: dict[str, np.ndarray] | None = None

    def solver_for(self, warm: bool) -> ca.Function:
        """The cold-start solver, or (built once, on demand) one that takes the previous
        solution's multipliers (IPOPT warm_start_init_point; mu_init as for a cold start)."""
        if not warm:
            return self.solver
        if self.warm_solver is None:
            lay = self.layout
            opts = dict(self.options, **{"ipopt.warm_start_init_point": "yes",
                                         "ipopt.warm_start_bound_push": 1e-6,
                                         "ipopt.warm_start_mult_bound_push": 1e-6,
                                         "ipopt.warm_start_slack_bound_push": 1e-6})
            self.warm_solver = ca.nlpsol(self.solver.name() + "_warm", "ipopt",
                                         {"x": lay.x, "p": lay.p, "f": lay.f, "g": lay.g}, opts)
        return self.warm_solver


@dataclass
class SolveResult:
    """A solve: the plan (with its report), success, the message, the problem and the solution."""

    plan: Plan
    success: bool
    message: str
    built: BuiltProblem
    x: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    violations: list[tuple[str, float]] = field(default_factory=list)
    reused_build: bool = False


class Planner:
    """Solves tasks (dicts from :func:`planner_node.tasks.load_task`). Thread-safe: one solve at a
    time (IPOPT and the cached problems are not re-entrant)."""

    def __init__(self, model: PlanarModel | None = None, max_cached: int = 8):
        self.model = model or default_model()
        self.max_cached = max_cached
        self._cache: list[BuiltProblem] = []
        self._lock = threading.Lock()

    # ---- building ------------------------------------------------------------------------------
    def problem_for(self, task: dict) -> tuple[BuiltProblem, bool]:
        """The built problem for the task's structure: (problem, reused)."""
        for bp in self._cache:
            if bp.layout.matches(task):
                return bp, True
        bp = self._build(task)
        self._cache.append(bp)
        if len(self._cache) > self.max_cached:
            self._cache.pop(0)
        return bp, False

    def _build(self, task: dict) -> BuiltProblem:
        t0 = time.perf_counter()
        nlp = NlpBuilder(task)
        formulation = nlp.structural("formulation")
        nlp.structural_fn("constraint_names", lambda t: [c["name"] for c in t["constraints"]])
        nlp.structural_fn("cost_names", lambda t: [c["name"] for c in t["costs"]])
        solver_opts = nlp.structural("solver")
        tr = FORMULATIONS[formulation].build(nlp, self.model)
        for piece in BASE:
            piece.build(nlp, tr)
        for item in task["constraints"]:
            CONSTRAINTS[item["name"]].build(nlp, tr, item)
        for item in task["costs"]:
            COSTS[item["name"]].build(nlp, tr, item)
        layout = nlp.finalize()
        callback = _IterationCallback(layout.x.numel(), layout.g.numel())
        opts = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": solver_opts["tol"], "ipopt.max_iter": solver_opts["max_iter"],
            "ipopt.max_wall_time": solver_opts["max_wall_s"],
            "ipopt.hessian_approximation": solver_opts["hessian"],
            "iteration_callback": callback,
            "error_on_fail": False,
        }
        solver = ca.nlpsol(f"planner_{task['name']}", "ipopt",
                           {"x": layout.x, "p": layout.p, "f": layout.f, "g": layout.g}, opts)
        names, exprs = _export_expressions(tr)
        export = ca.Function("export", [layout.x, layout.p], exprs)
        return BuiltProblem(layout, tr, solver, export, names, callback, time.perf_counter() - t0, opts)

    # ---- solving -------------------------------------------------------------------------------
    def solve(self, task: dict, warm_start: bool = False,
              on_iteration: Callable[[IterationInfo], None] | None = None,
              should_stop: Callable[[], bool] | None = None) -> SolveResult:
        """Solve ``task``. Raises TaskError for a bad task; solver failures come back as a
        result with ``success=False`` and a message naming the cause."""
        with self._lock:
            initial_state(task, self.model)  # raises TaskError for an inconsistent start
            bp, reused = self.problem_for(task)
            lay = bp.layout
            bounds = lay.bounds(task)
            p = lay.param_values(task)
            _check_bounds(bounds, lay)
            args = dict(bounds, p=p)
            warm = warm_start and bp.last_solution is not None
            if warm:
                args.update(x0=bp.last_solution["x"], lam_x0=bp.last_solution["lam_x"],
                            lam_g0=bp.last_solution["lam_g"])
            else:
                args["x0"] = np.clip(lay.guess(task), bounds["lbx"], bounds["ubx"])
            solver = bp.solver_for(warm)
            cb = bp.callback
            cb.listener, cb.should_stop, cb.bounds = on_iteration, should_stop, bounds
            cb.iteration, cb.t0 = 0, time.perf_counter()
            t0 = time.perf_counter()
            sol = solver(**args)
            solve_time = time.perf_counter() - t0
            cb.listener = cb.should_stop = None
            stats = solver.stats()
            x = np.asarray(sol["x"]).ravel()
            g = np.asarray(sol["g"]).ravel()
            status = stats.get("return_status", "unknown")
            converged = status in SUCCESS_STATUSES
            violations = lay.violations(g, x, task)
            max_violation = violations[0][1] if violations else 0.0
            if converged:
                bp.last_solution = {"x": x, "lam_x": np.asarray(sol["lam_x"]).ravel(),
                                    "lam_g": np.asarray(sol["lam_g"]).ravel()}
            plan = self._to_plan(task, bp, x, p)
            check = self_check(plan, task, self.model)
            # the report's max violation covers the NLP's rows (nodes) and the dense grid
            max_violation = max(max_violation, check["max_dense_violation"])
            success = converged and max_violation <= FEASIBILITY_TOL
            message = _message(status, converged, violations, stats)
            if converged and check["max_dense_violation"] > FEASIBILITY_TOL:
                message += f"; dense-grid violation {check['max_dense_violation']:.3g}"
            plan.report = Report(
                status=status, success=success, solve_time_s=solve_time,
                iterations=int(stats.get("iter_count", 0)), max_violation=max_violation,
                cost=float(sol["f"]),
                extra={"formulation": task["formulation"], "build_time_s": bp.build_time_s,
                       "reused_build": reused, "warm_start": warm,
                       "n_variables": int(lay.x.numel()), "n_constraints": int(lay.g.numel()),
                       "worst_constraints": [[n, v] for n, v in violations[:3]],
                       "self_check": check, "peak_torque_nm": check["peak_torque_nm"]},
            )
            return SolveResult(plan=plan, success=success, message=message, built=bp, x=x,
                               violations=violations, reused_build=reused)

    def _to_plan(self, task: dict, bp: BuiltProblem, x: np.ndarray, p: np.ndarray) -> Plan:
        values = dict(zip(bp.export_names, (np.asarray(v, dtype=float) for v in bp.export(x, p))))
        q0, dq0 = initial_state(task, self.model)
        phases = []
        t = 0.0
        for ph in bp.transcription.phases:
            k = ph.index
            T = float(values[f"{k}.T"].ravel()[0])
            if bp.transcription.formulation != "proposed":
                # a reference (§3.2): its piecewise node controls as N−1 exact sub-phases
                phases.extend(collocation.plan_phases(ph, bp.transcription.formulation, values, t))
                t += T
                continue
            n = len(ph.nodes)
            node_t = t + np.linspace(0.0, T, n)
            phase = Phase(
                type=ph.type, t_start=t, duration=T,
                contacts={f: values[f"{k}.contact.{f}"].ravel() for f in ph.stance},
                grf={f: Grf(fx=values[f"{k}.grf.{f}.fx"].ravel(), fz=values[f"{k}.grf.{f}.fz"].ravel())
                     for f in ph.stance},
                swing={j: values[f"{k}.swing.{j}"].ravel() for j in ph.swing_joints},
                node_t=node_t,
                node_q=values[f"{k}.q"].reshape(n, 7),
                node_dq=values[f"{k}.dq"].reshape(n, 7),
                extra={"closed_form": {key: values[f"{k}.cf.{key}"].ravel().tolist()
                                       for key in ("rx", "rz", "lx", "lz", "k")}},
            )
            if ph.impulse:
                phase.extra["impulse"] = {f: values[f"{k}.impulse.{f}"].ravel().tolist() for f in ph.impulse}
            phases.append(phase)
            t += T
        return Plan(task=task["name"], initial_q=q0, initial_dq=dq0, phases=phases,
                    extra={"task_spec": _jsonable(task)})


def _export_expressions(tr: Transcription) -> tuple[list[str], list[ca.SX]]:
    names, exprs = [], []

    def add(name: str, e: Any) -> None:
        names.append(name)
        exprs.append(ca.SX(e))
    for ph in tr.phases:
        k = ph.index
        add(f"{k}.T", ph.T)
        for f, c in ph.contacts.items():
            add(f"{k}.contact.{f}", c)
        for f, (fx, fz) in ph.grf_coeffs.items():
            add(f"{k}.grf.{f}.fx", fx)
            add(f"{k}.grf.{f}.fz", fz)
        for j, b in ph.swing.items():
            add(f"{k}.swing.{j}", b)
        add(f"{k}.q", ca.horzcat(*[n.q for n in ph.nodes]).T)
        add(f"{k}.dq", ca.horzcat(*[n.dq for n in ph.nodes]).T)
        for key in ("rx", "rz", "lx", "lz", "k"):
            add(f"{k}.cf.{key}", ph.export[key])
        for f, lam in ph.impulse.items():
            add(f"{k}.impulse.{f}", lam)
        if tr.formulation != "proposed":  # node GRFs (and torques) of a reference formulation
            for key, e in collocation.export_expressions(ph).items():
                add(f"{k}.{key}", e)
    return names, exprs


def _check_bounds(bounds: dict[str, np.ndarray], lay: NlpLayout) -> None:
    for lo, hi, blocks, kind in (("lbx", "ubx", lay.variables, "variable"), ("lbg", "ubg", lay.constraints, "constraint")):
        bad = np.flatnonzero(bounds[lo] > bounds[hi] + 1e-12)
        if bad.size:
            i = int(bad[0])
            name = next(b.name for b in blocks if b.offset <= i < b.offset + (b.sym.numel() if kind == "variable" else b.expr.numel()))
            raise TaskError(f"{kind} {name}: lower bound {bounds[lo][i]} > upper bound {bounds[hi][i]}")
        if np.any(np.isnan(bounds[lo])) or np.any(np.isnan(bounds[hi])):
            raise TaskError(f"{kind} bounds: not finite")


def _message(status: str, converged: bool, violations: list[tuple[str, float]], stats: dict) -> str:
    worst = ", ".join(f"{n} by {v:.3g}" for n, v in violations[:3] if v > FEASIBILITY_TOL)
    if converged and not worst:
        return f"solved: {status} in {stats.get('iter_count', 0)} iterations"
    if converged:
        return f"solver converged ({status}) but constraints are violated: {worst}"
    reasons = {
        "Infeasible_Problem_Detected": "the task is infeasible",
        "Maximum_Iterations_Exceeded": "iteration limit (solver.max_iter) reached",
        "Maximum_WallTime_Exceeded": "time limit (solver.max_wall_s) reached",
        "User_Requested_Stop": "cancelled",
        "Restoration_Failed": "the solver could not reduce the constraint violation",
    }
    why = reasons.get(status, f"solver failed ({status})")
    return f"{why}; most violated: {worst}" if worst else why


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    return obj
