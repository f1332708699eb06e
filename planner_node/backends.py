"""Solver backends: how a built NLP is solved (``solver.backend`` in a task).

A backend names the NLP solver plugin, its options, which graph the formulation builds and
whether the NLP's functions are compiled:

* ``ipopt_reference`` — the planner's original configuration, kept unchanged as the baseline
  every speed claim is measured against: IPOPT/MUMPS on the full graph, evaluated by CasADi's
  virtual machine;
* ``ipopt`` — IPOPT on the *lean* graph (the angular momentum about the CoM written in the body
  coordinates only, :mod:`planner_node.formulation.centroidal`, so the node constraints do not
  depend on the closed-form CoM: the same constraints, a much sparser and smaller Hessian), the
  NLP's functions compiled to a shared library (:mod:`planner_node.compiled`; the virtual
  machine until the library is built), adaptive barrier update;
* ``ipopt_vm`` — as ``ipopt`` without compiled functions (to measure what compiling buys).

The measurements that chose the default: ``docs/performance.md``.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Callable

#: the backend a task gets when it names none
DEFAULT_BACKEND = "ipopt"
#: the keys of a task's solver section that change the built problem (the graph a backend builds,
#: the derivatives the Hessian mode asks for); every other key (tolerances, iteration and time
#: limits, the barrier update) is a solver option and reuses the built problem
STRUCTURAL_SOLVER_KEYS = ("backend", "hessian")
#: barrier-parameter updates a task may ask the fast backends for (``solver.mu_strategy``; the
#: baseline always uses IPOPT's default, monotone)
MU_STRATEGIES = ("adaptive", "monotone")
#: a re-plan that needs more iterations or time than this is of no use to a running motion (its
#: phases last a few tenths of a second): it stops and reports failure, the old plan stays.
#: ``$BEZIER_LEAP_REPLAN_MAX_WALL_S`` sets another wall limit [s] (the test suite's correctness
#: checks use a generous one, so that a loaded machine does not decide them)
REPLAN_MAX_ITER = 100
REPLAN_MAX_WALL_S = 0.25


def replan_max_wall_s() -> float:
    """The wall-time limit of one re-plan [s]."""
    try:
        v = float(os.environ.get("BEZIER_LEAP_REPLAN_MAX_WALL_S", REPLAN_MAX_WALL_S))
    except ValueError:
        return REPLAN_MAX_WALL_S
    return v if math.isfinite(v) and v > 0.0 else REPLAN_MAX_WALL_S


@dataclass(frozen=True)
class Backend:
    """One way to solve a built NLP."""

    name: str
    plugin: str  # CasADi nlpsol plugin
    lean_graph: bool  # build the lean graph (see the module docstring)
    compiled: bool  # solve with compiled functions once the shared library is built
    options: Callable[[dict], dict[str, Any]]  # task's solver section -> nlpsol options (no callback)
    replan_options: Callable[[dict], dict[str, Any]]  # extra options of a re-plan (primal-dual warm start)


def _ipopt_reference(s: dict) -> dict[str, Any]:
    # the original configuration; keys and values must not change (it is the baseline)
    return {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": s["tol"], "ipopt.max_iter": s["max_iter"],
            "ipopt.max_wall_time": s["max_wall_s"],
            "ipopt.hessian_approximation": s["hessian"]}


def _ipopt_fast(s: dict) -> dict[str, Any]:
    # the adaptive barrier update without the monotone fall-back takes as many or fewer
    # iterations than the monotone update on every shipped task (docs/performance.md); a task
    # may keep the monotone update (solver.mu_strategy), e.g. for the local optimum it reaches
    if s.get("mu_strategy", "adaptive") == "monotone":
        return _ipopt_reference(s)
    return dict(_ipopt_reference(s), **{"ipopt.mu_strategy": "adaptive",
                                        "ipopt.adaptive_mu_globalization": "never-monotone-mode"})


def replan_limits(s: dict) -> dict[str, Any]:
    """The iteration and time limits of a re-plan (IPOPT options)."""
    return {"ipopt.max_iter": min(s["max_iter"], REPLAN_MAX_ITER),
            "ipopt.max_wall_time": min(s["max_wall_s"], replan_max_wall_s())}


#: a re-plan stops at an acceptable point: every constraint within 1e-7 (the success rule asks
#: for FEASIBILITY_TOL), optimality loose — fewer iterations for practically the same cost
#: (docs/performance.md)
REPLAN_ACCEPTABLE = {"ipopt.acceptable_iter": 1, "ipopt.acceptable_tol": 1e-4, "ipopt.acceptable_constr_viol_tol": 1e-7,
                     "ipopt.acceptable_dual_inf_tol": 1e-2, "ipopt.acceptable_compl_inf_tol": 1e-4}


def replan_primal_options(s: dict) -> dict[str, Any]:
    """IPOPT options of a re-plan from a shifted previous solution without its multipliers."""
    return {**replan_limits(s), **REPLAN_ACCEPTABLE, "ipopt.mu_strategy": "adaptive"}


def _ipopt_replan(s: dict) -> dict[str, Any]:
    # from the previous solution shifted in time with its multipliers: start with a small
    # barrier parameter and keep the point (and the multipliers) where they are
    return {**replan_primal_options(s), "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-4,
            "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
            "ipopt.warm_start_slack_bound_push": 1e-6}


BACKENDS: dict[str, Backend] = {
    "ipopt_reference": Backend("ipopt_reference", "ipopt", False, False, _ipopt_reference, _ipopt_replan),
    "ipopt": Backend("ipopt", "ipopt", True, True, _ipopt_fast, _ipopt_replan),
    "ipopt_vm": Backend("ipopt_vm", "ipopt", True, False, _ipopt_fast, _ipopt_replan),
}


def backend_of(task: dict) -> Backend:
    """The backend a (validated) task names."""
    return BACKENDS[task["solver"].get("backend", DEFAULT_BACKEND)]
