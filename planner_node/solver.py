"""Build once, solve many: the planner's ROS-free entry point.

``Planner.solve(task)`` looks up (or builds, once) the NLP for the task's structure, fills the
parameters and bounds from the task, solves with the task's backend (:mod:`planner_node.backends`;
warm-started from the previous solution of the same structure when asked), turns the solution
into a :class:`bezier_leap.plan.Plan`, runs the self-check and reports. A backend with compiled
functions solves with CasADi's virtual machine until its library is in the cache
(:mod:`planner_node.compiled`). Nothing here imports ROS.
"""
from __future__ import annotations

import json
import math
import threading
import time
import weakref
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import numpy as np

from bezier_leap.model import PlanarModel, default_model
from bezier_leap.plan import Grf, Phase, Plan, Report
from planner_node.backends import STRUCTURAL_SOLVER_KEYS, Backend, backend_of, replan_primal_options
from planner_node.blas_threads import single_blas_thread
from planner_node.compiled import CompileJob, Compiler, structure_key
from planner_node.errors import BuildStopped, TaskError
from planner_node.formulation import cm_collocation, collocation, full_body, proposed
from planner_node.formulation.constraints import BASE, CONSTRAINTS
from planner_node.formulation.costs import COSTS
from planner_node.formulation.nlp import NlpBuilder, NlpLayout
from planner_node.formulation.transcription import Transcription
from planner_node.initial import initial_state
from planner_node.selfcheck import fast_check, self_check

#: formulation name -> module with build(nlp, model) -> Transcription
FORMULATIONS: dict[str, Any] = {"proposed": proposed, "cm_collocation": cm_collocation, "full_body": full_body}

#: IPOPT statuses that count as converged
SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: a converged plan must satisfy its constraints (at the nodes and on the dense grid of the
#: self-check) to this, in the units of each constraint
FEASIBILITY_TOL = 1e-6
#: solutions kept for warm-starting re-plans of their plans (:meth:`Planner.solution_of`)
MAX_REMEMBERED_SOLUTIONS = 32
#: solvers (one per variant and set of solver numbers) a built problem keeps, least recently used
#: dropped first
MAX_SOLVERS_PER_PROBLEM = 8
#: default bound of the built problems' estimated memory [bytes] (:meth:`BuiltProblem.size_bytes`)
DEFAULT_MAX_CACHE_BYTES = 4 * 1024 ** 3
#: estimated memory of one node of the NLP's expression graph [bytes] (CasADi SX node, its
#: derivative graphs and the work vectors of the functions evaluated from it; docs/planner.md)
BYTES_PER_GRAPH_NODE = 1400


class PlannerBusy(RuntimeError):
    """The planner stayed busy with another request for longer than a request may wait."""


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
    """A built NLP with its solvers and export function, reused by every task of its structure.

    The solvers are made on demand per variant (``cold``; ``warm``: with the previous solution's
    multipliers; ``replan``: from a shifted previous solution and its multipliers, see
    :mod:`planner_node.replan`; ``replan_primal``: from a shifted solution alone) from the
    compiled library when there is one, else from the graph (virtual machine)."""

    layout: NlpLayout
    transcription: Transcription
    backend: Backend
    export: ca.Function  # (x, p) -> every exported value, stacked (see export_values)
    export_names: list[tuple[str, int, int, int]]  # (name, rows, cols, offset) in the stacked output
    callback: _IterationCallback
    build_time_s: float
    solver_section: dict[str, Any] = field(default_factory=dict)  # the task's solver section at the build
    graph_nodes: int = 0  # nodes of the objective and constraint graph (the size estimate's unit)
    key: str = ""  # structure key of the compiled library ("" for a virtual-machine backend)
    library: Any = None  # path of the loaded compiled library, None while on the virtual machine
    job: CompileJob | None = None  # the background build of the library, if one was asked for
    solvers: "OrderedDict[tuple[str, str], ca.Function]" = field(default_factory=OrderedDict)
    last_solution: dict[str, np.ndarray] | None = None

    @property
    def compiled(self) -> bool:
        """True once the problem solves with its compiled library."""
        return self.library is not None

    def size_bytes(self) -> int:
        """Estimated memory of the problem and its solvers [bytes]: the graph's nodes times
        :data:`BYTES_PER_GRAPH_NODE`, once for the graph and once more per solver made on the
        virtual machine (each holds its own derivative graphs; a solver from the compiled library
        holds only the library's small work vectors)."""
        vm_solvers = 0 if self.library is not None else len(self.solvers)
        return int(self.graph_nodes * BYTES_PER_GRAPH_NODE * (1 + vm_solvers))

    def variant_options(self, variant: str, section: dict[str, Any] | None = None) -> dict[str, Any]:
        """The nlpsol options of ``variant`` for the solver section ``section`` of a task
        (default: the section the problem was built with)."""
        section = self.solver_section if section is None else section
        options = dict(self.backend.options(section), iteration_callback=self.callback, error_on_fail=False)
        if variant == "warm":
            return dict(options, **_multiplier_warm_start(self.backend))
        if variant == "replan":
            return dict(options, **self.backend.replan_options(section))
        if variant == "replan_primal":  # a re-plan from a shifted solution without its multipliers
            return dict(options, **replan_primal_options(section))
        return options

    def solver_for(self, variant: str = "cold", compiler: Compiler | None = None,
                   feedback: bool = True, section: dict[str, Any] | None = None) -> ca.Function:
        """The solver of ``variant`` for the solver numbers of ``section`` (a task's solver
        section, default: the one the problem was built with), made once per variant and set of
        numbers (:data:`MAX_SOLVERS_PER_PROBLEM` kept); switches to the compiled library first if
        it has been built since the last call. The numbers (tolerances, limits, barrier update)
        are options of the solver, not part of the problem: a task that changes only them reuses
        the built problem. ``feedback=False``: a solver without the iteration
        callback where that is cheap to make (from the compiled library; the callback costs a
        Python call per iteration); the baseline always has it, as it always had."""
        if compiler is not None and self.library is None and self.key:
            lib = compiler.library(self.key)
            if lib is not None:
                self.library = lib
                self.solvers.clear()
        feedback = feedback or self.library is None or self.backend.name == "ipopt_reference"
        name_key = variant if feedback else variant + "_quiet"
        section = self.solver_section if section is None else section
        key = (name_key, json.dumps(section, sort_keys=True, default=str))
        solver = self.solvers.get(key)
        if solver is not None:
            self.solvers.move_to_end(key)
            return solver
        lay = self.layout
        source: Any = str(self.library) if self.library is not None else \
            {"x": lay.x, "p": lay.p, "f": lay.f, "g": lay.g}
        opts = self.variant_options(variant, section)
        if not feedback:
            opts = {k: v for k, v in opts.items() if k != "iteration_callback"}
        name = f"planner_{lay.structure.get('phase_types', ['task'])[0]}_{name_key}"
        solver = self.solvers[key] = ca.nlpsol(name, self.backend.plugin, source, opts)
        while len(self.solvers) > MAX_SOLVERS_PER_PROBLEM:
            self.solvers.popitem(last=False)
        return solver


def _multiplier_warm_start(backend: Backend) -> dict[str, Any]:
    """Options of a solve that starts from a previous solution and its multipliers."""
    if backend.plugin != "ipopt":
        return {}
    return {"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.warm_start_slack_bound_push": 1e-6}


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
    time (the NLP solvers and the cached problems are not re-entrant).

    ``compiler``: builds and finds the compiled libraries of backends that use them (default: the
    per-user cache; ``Compiler(enabled=False)`` keeps everything on the virtual machine).
    ``max_cached`` and ``max_cache_bytes`` [bytes] bound the built problems kept for reuse, in
    number and in estimated memory (:meth:`BuiltProblem.size_bytes`); the least recently built
    go first, the newest is always kept. ``builds`` counts the problems built."""

    def __init__(self, model: PlanarModel | None = None, max_cached: int = 8, compiler: Compiler | None = None,
                 max_cache_bytes: int = DEFAULT_MAX_CACHE_BYTES):
        single_blas_thread()
        self.model = model or default_model()
        self.max_cached = max_cached
        self.max_cache_bytes = int(max_cache_bytes)
        self.compiler = compiler or Compiler()
        self.builds = 0
        self._cache: list[BuiltProblem] = []
        self._solutions: "OrderedDict[int, tuple[weakref.ref, BuiltProblem, dict[str, np.ndarray]]]" = OrderedDict()
        self._lock = threading.RLock()  # one solve at a time
        self._cache_lock = threading.Lock()  # the list of built problems

    # ---- building ------------------------------------------------------------------------------
    def problem_for(self, task: dict, variants: tuple[str, ...] = ("cold",),
                    should_stop: Callable[[], bool] | None = None) -> tuple[BuiltProblem, bool]:
        """The built problem for the task's structure: (problem, reused). A new problem is built
        with the solvers of ``variants`` made (outside the solve lock: a build in one thread does
        not hold up solves of other problems in another). ``should_stop``: polled during the
        build, which raises :class:`~planner_node.errors.BuildStopped` once it returns True."""
        with self._cache_lock:
            for bp in self._cache:
                if bp.layout.matches(task):
                    return bp, True
        bp = self._build(task, variants, should_stop)
        with self._cache_lock:
            self._cache.append(bp)
            self._evict()
        return bp, False

    def cache_bytes(self) -> int:
        """Estimated memory of the built problems kept [bytes]."""
        with self._cache_lock:
            return sum(bp.size_bytes() for bp in self._cache)

    def cached_problems(self) -> int:
        """Number of built problems kept."""
        with self._cache_lock:
            return len(self._cache)

    def _evict(self) -> None:
        """Drop the oldest problems beyond ``max_cached`` or ``max_cache_bytes`` (not the newest)."""
        total = sum(bp.size_bytes() for bp in self._cache)
        while len(self._cache) > 1 and (len(self._cache) > self.max_cached or total > self.max_cache_bytes):
            total -= self._cache.pop(0).size_bytes()

    def prepare(self, task: dict, wait_compiled: bool = False, timeout_s: float | None = None) -> BuiltProblem:
        """Build the task's problem now (not in a later request's path); with ``wait_compiled``,
        also wait (up to ``timeout_s``) for its compiled library and switch to it."""
        bp, _ = self.problem_for(task)
        if wait_compiled and bp.job is not None:
            bp.job.done.wait(timeout_s)
        with self._lock:
            bp.solver_for("cold", self.compiler)
        return bp

    def _build(self, task: dict, variants: tuple[str, ...] = ("cold",),
               should_stop: Callable[[], bool] | None = None) -> BuiltProblem:
        t0 = time.perf_counter()
        self.builds += 1
        layout, tr = build_layout(task, self.model, should_stop)
        if should_stop is not None and should_stop():
            raise BuildStopped("the NLP build stopped before its solvers were made")
        graph_nodes = _graph_nodes(layout)
        estimate = 2 * graph_nodes * BYTES_PER_GRAPH_NODE  # the graph and its first solver
        if estimate > self.max_cache_bytes:
            # refused before the solvers are made: making them is the costly part and cannot be stopped
            raise TaskError(f"nodes: the problem's estimated size of {estimate / 2 ** 20:.0f} MiB exceeds the "
                            f"build-cache bound of {self.max_cache_bytes / 2 ** 20:.0f} MiB (max_cache_mib); "
                            "use fewer nodes or phases")
        backend = backend_of(task)
        callback = _IterationCallback(layout.x.numel(), layout.g.numel())
        names, exprs = _export_expressions(tr)
        # one stacked output: one conversion to numpy per plan instead of one per value
        shapes, off = [], 0
        for name, e in zip(names, exprs):
            shapes.append((name, e.size1(), e.size2(), off))
            off += e.numel()
        export = ca.Function("export", [layout.x, layout.p], [ca.vertcat(*[ca.vec(e) for e in exprs])])
        bp = BuiltProblem(layout, tr, backend, export, shapes, callback, 0.0, dict(task["solver"]),
                          graph_nodes=graph_nodes)
        if backend.compiled and self.compiler.enabled:
            bp.key = structure_key(layout, backend.plugin, task["solver"]["hessian"])
            if self.compiler.library(bp.key) is None:
                bp.job = self.compiler.request(bp.key, task, backend.plugin, task["solver"]["hessian"])
        for variant in variants:  # from the library if cached, else the virtual machine
            bp.solver_for(variant, self.compiler)
        bp.build_time_s = time.perf_counter() - t0
        return bp

    # ---- solving -------------------------------------------------------------------------------
    def solve(self, task: dict, warm_start: bool = False,
              on_iteration: Callable[[IterationInfo], None] | None = None,
              should_stop: Callable[[], bool] | None = None, lock_timeout_s: float | None = None) -> SolveResult:
        """Solve ``task``. Raises TaskError for a bad task; solver failures come back as a
        result with ``success=False`` and a message naming the cause. ``should_stop`` is polled
        during a build (:class:`~planner_node.errors.BuildStopped`) and at every iteration of the
        solve (which then ends as ``User_Requested_Stop``). ``lock_timeout_s`` [s]: how long to
        wait for another request's solve to finish (:class:`PlannerBusy` after; default: no limit)."""
        if not self._lock.acquire(timeout=-1 if lock_timeout_s is None else max(lock_timeout_s, 0.0)):
            raise PlannerBusy(f"the planner was busy with another request for {lock_timeout_s:g} s")
        try:
            initial_state(task, self.model)  # raises TaskError for an inconsistent start
            bp, reused = self.problem_for(task, should_stop=should_stop)
            bounds = bp.layout.bounds(task)
            warm = warm_start and bp.last_solution is not None
            if warm:
                start = dict(x0=bp.last_solution["x"], lam_x0=bp.last_solution["lam_x"],
                             lam_g0=bp.last_solution["lam_g"])
            else:
                start = dict(x0=np.clip(bp.layout.guess(task), bounds["lbx"], bounds["ubx"]))
            return self.solve_built(task, bp, start, "warm" if warm else "cold", reused=reused,
                                    on_iteration=on_iteration, should_stop=should_stop)
        finally:
            self._lock.release()

    def solve_built(self, task: dict, bp: BuiltProblem, start: dict[str, np.ndarray], variant: str,
                    reused: bool = True, t_offset: float = 0.0, full_check: bool = True,
                    bounds: dict[str, np.ndarray] | None = None, remember: bool = True,
                    on_iteration: Callable[[IterationInfo], None] | None = None,
                    should_stop: Callable[[], bool] | None = None) -> SolveResult:
        """Solve the built problem ``bp`` for ``task`` from ``start`` (``x0`` and optionally
        ``lam_x0``, ``lam_g0``) with the solver ``variant``; the plan's time axis starts at
        ``t_offset`` [s]. ``full_check``: the whole self-check (with the quadrature of the
        closed form), else the checks that decide success (the NLP's rows and the dense grid).
        ``bounds``: ``bp.layout.bounds(task)`` if the caller has them already. ``remember``: keep
        the solution for warm-starting re-plans of the plan (:meth:`solution_of`)."""
        with self._lock:
            lay = bp.layout
            bounds = lay.bounds(task) if bounds is None else bounds
            p = lay.param_values(task)
            _check_bounds(bounds, lay)
            args = dict(bounds, p=p, **start)
            feedback = on_iteration is not None or should_stop is not None
            solver = bp.solver_for(variant, self.compiler, feedback, task["solver"])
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
            status = str(stats.get("return_status", "unknown"))
            converged = status in SUCCESS_STATUSES or (bp.backend.plugin != "ipopt" and bool(stats.get("success")))
            violations = lay.violations(g, x, task, bounds)
            max_violation = violations[0][1] if violations else 0.0
            if converged:
                bp.last_solution = {"x": x, "lam_x": np.asarray(sol["lam_x"]).ravel(),
                                    "lam_g": np.asarray(sol["lam_g"]).ravel()}
            plan = self._to_plan(task, bp, x, p, t_offset)
            if converged and remember:
                self._remember(plan, bp, bp.last_solution)
            check = self_check(plan, task, self.model) if full_check else fast_check(plan, task, self.model)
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
                extra={"formulation": task["formulation"], "backend": bp.backend.name,
                       "compiled": bp.compiled, "build_time_s": bp.build_time_s,
                       "reused_build": reused, "warm_start": variant != "cold",
                       "n_variables": lay.n_x, "n_constraints": lay.n_g,
                       "worst_constraints": [[n, v] for n, v in violations[:3]],
                       "self_check": check, "peak_torque_nm": check.get("peak_torque_nm")},
            )
            return SolveResult(plan=plan, success=success, message=message, built=bp, x=x,
                               violations=violations, reused_build=reused)

    def _remember(self, plan: Plan, bp: BuiltProblem, solution: dict[str, np.ndarray]) -> None:
        """Keep the solution a plan came from (for warm-starting re-plans of it), bounded."""
        self._solutions[id(plan)] = (weakref.ref(plan), bp, solution)
        while len(self._solutions) > MAX_REMEMBERED_SOLUTIONS:
            self._solutions.popitem(last=False)

    def solution_of(self, plan: Plan) -> tuple[BuiltProblem, dict[str, np.ndarray]] | None:
        """The built problem and solution (``x``, ``lam_x``, ``lam_g``) this planner made
        ``plan`` from, if it still remembers them."""
        rec = self._solutions.get(id(plan))
        if rec is None or rec[0]() is not plan:
            return None
        return rec[1], rec[2]

    def _to_plan(self, task: dict, bp: BuiltProblem, x: np.ndarray, p: np.ndarray, t_offset: float = 0.0) -> Plan:
        flat = np.asarray(bp.export(x, p), dtype=float).ravel()
        values = {name: flat[off:off + r * c].reshape((r, c), order="F") for name, r, c, off in bp.export_names}
        q0, dq0 = initial_state(task, self.model)
        phases = []
        t = float(t_offset)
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


def build_layout(task: dict, model: PlanarModel,
                 should_stop: Callable[[], bool] | None = None) -> tuple[NlpLayout, Transcription]:
    """The task's NLP: its formulation's transcription, the BASE pieces, then the task's
    constraints and costs in the order the task lists them (``docs/planner.md``). Of the solver
    section only the keys that change the problem (:data:`~planner_node.backends.STRUCTURAL_SOLVER_KEYS`)
    are structural. ``should_stop``: see :class:`~planner_node.formulation.nlp.NlpBuilder`."""
    nlp = NlpBuilder(task, should_stop=should_stop)
    formulation = nlp.structural("formulation")
    nlp.structural_fn("constraint_names", lambda t: [c["name"] for c in t["constraints"]])
    nlp.structural_fn("cost_names", lambda t: [c["name"] for c in t["costs"]])
    nlp.structural_fn("solver", lambda t: {k: t["solver"].get(k) for k in STRUCTURAL_SOLVER_KEYS})
    tr = FORMULATIONS[formulation].build(nlp, model)
    for piece in BASE:
        piece.build(nlp, tr)
    for item in task["constraints"]:
        CONSTRAINTS[item["name"]].build(nlp, tr, item)
    for item in task["costs"]:
        COSTS[item["name"]].build(nlp, tr, item)
    return nlp.finalize(), tr


def _graph_nodes(layout: NlpLayout) -> int:
    """Nodes of the NLP's objective and constraint expression graph (shared subexpressions once)."""
    return int(ca.Function("nlp_size", [layout.x, layout.p], [layout.f, layout.g]).n_nodes())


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
    for lo, hi, blocks, kind in (("lbx", "ubx", lay.variables, "variable"),
                                 ("lbg", "ubg", lay.constraints, "constraint")):
        bad = np.flatnonzero(bounds[lo] > bounds[hi] + 1e-12)
        if bad.size:
            i = int(bad[0])
            name = next(b.name for b in blocks if b.offset <= i < b.offset + b.size)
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
    """``obj`` as plain JSON data (non-finite numbers as None)."""
    try:  # the common case, a task of plain finite numbers: the C encoder is much faster
        return json.loads(json.dumps(obj, allow_nan=False))
    except (TypeError, ValueError):
        return _jsonable_slow(obj)


def _jsonable_slow(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable_slow(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable_slow(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    return obj
