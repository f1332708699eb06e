"""Tasks: what the planner is asked to do, as data (YAML files in ``config/tasks/``).

A task file names a phase sequence with duration bounds, the Bézier degrees and nodes, the
initial posture, the bounds of Table 3, named constraints and named costs with weights (schema:
``docs/tasks.md``). ``load_task(name, overrides)`` reads it, applies ``key=value`` overrides and
validates it; every error is a :class:`TaskError` whose message names the field.

Overrides address the task dict by dotted path. List items are addressed by index or, for the
``constraints`` and ``costs`` lists, by their ``name``::

    phases.2.duration.max=0.5      constraints.final_com.z=0.17      bounds.grf.friction=0.6
    costs.grf_l2.weight_fz=0.6     nodes=12                          initial.posture=crouch

Values are parsed as YAML scalars (``0.5``, ``true``, ``[1, 2]``).

Task files, spec texts and override values are parsed by :func:`bezier_leap.safe_yaml.load_yaml`:
YAML anchors, aliases and explicit tags are refused before anything is expanded, the
nesting depth and the text size are bounded. A request is bounded in size: at most
:data:`MAX_PHASES` phases and :data:`MAX_TOTAL_NODES` nodes over all phases.
"""
from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Iterable, Mapping

from bezier_leap.plan import PHASE_TYPES, STANCE_FEET
from bezier_leap.safe_yaml import YamlInputError, load_yaml
from bezier_leap.robot_params import config_dir, load_robot_params
from planner_node.backends import BACKENDS, DEFAULT_BACKEND, MU_STRATEGIES
from planner_node.errors import TaskError, num, pair
from planner_node.formulation.constraints import CONSTRAINTS
from planner_node.formulation.costs import COSTS

FORMULATIONS = ("proposed", "cm_collocation", "full_body")
INTEGRATORS = ("euler", "trapezoidal")
#: phases a task may have
MAX_PHASES = 32
#: optimization nodes a task may have over all its phases (each phase's ``nodes``, else the task's)
MAX_TOTAL_NODES = 2000
#: a task file or spec text longer than this is refused before parsing [characters]
MAX_TASK_TEXT = 64 * 1024
#: an override's value text longer than this is refused before parsing [characters]
MAX_OVERRIDE_TEXT = 4096


def parse_yaml(text: str, where: str, max_chars: int = MAX_TASK_TEXT) -> Any:
    """``text`` parsed with the bounds of :func:`bezier_leap.safe_yaml.load_yaml` (no aliases, no
    tags, bounded depth, at most ``max_chars`` characters); raises :class:`TaskError` naming
    ``where`` and the problem."""
    try:
        return load_yaml(text, max_chars)
    except YamlInputError as exc:
        raise TaskError(f"{where}: {exc}") from None


def tasks_dir() -> Path:
    """The folder of the shipped task files (``config/tasks``)."""
    return config_dir() / "tasks"


def available_tasks() -> list[str]:
    """The names of the shipped tasks, sorted."""
    return sorted(p.stem for p in tasks_dir().glob("*.yaml"))


def load_task(name: str | None = None, overrides: Iterable[str] = (), spec_text: str | None = None) -> dict:
    """Load a task by name (``config/tasks/<name>.yaml``) or from YAML text, apply overrides,
    fill defaults and validate. Returns the task as a plain dict."""
    if spec_text:
        raw = parse_yaml(spec_text, "task_spec")
        if not isinstance(raw, Mapping):
            raise TaskError("task_spec: expected a YAML mapping")
    else:
        if not name:
            raise TaskError("task: give a task name or a task spec")
        if not isinstance(name, str) or "/" in name or name.startswith("."):
            raise TaskError(f"task: invalid task name {name!r}")
        path = tasks_dir() / f"{name}.yaml"
        if not path.is_file():
            raise TaskError(f"task: unknown task {name!r} (known: {', '.join(available_tasks())})")
        raw = parse_yaml(path.read_text(), f"task {name!r}")
        if not isinstance(raw, Mapping):
            raise TaskError(f"task {name!r}: expected a YAML mapping")
    task = copy.deepcopy(dict(raw))
    task.setdefault("name", name or "custom")
    for item in overrides:
        apply_override(task, item)
    return validate_task(task)


# --------------------------------------------------------------------------------------------
# overrides


def apply_override(task: dict, item: str) -> None:
    """Apply one ``dotted.path=value`` override in place (see the module docstring)."""
    if not isinstance(item, str) or "=" not in item:
        raise TaskError(f"override {item!r}: expected key=value")
    key, _, text = item.partition("=")
    key = key.strip()
    if not key:
        raise TaskError(f"override {item!r}: empty key")
    value = parse_yaml(text, f"override {key}", MAX_OVERRIDE_TEXT) if text.strip() else None
    parts = key.split(".")
    node: Any = task
    for i, part in enumerate(parts[:-1]):
        node = _child(node, part, ".".join(parts[: i + 1]), create=True)
    last = parts[-1]
    if isinstance(node, list):
        idx = _list_index(node, last, key)
        node[idx] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise TaskError(f"override {key}: {'.'.join(parts[:-1])} is not a mapping or list")


def _list_index(lst: list, part: str, where: str) -> int:
    if part.lstrip("-").isdigit():
        idx = int(part)
        if not -len(lst) <= idx < len(lst):
            raise TaskError(f"override {where}: index {idx} out of range (list has {len(lst)} items)")
        return idx
    for i, entry in enumerate(lst):
        if isinstance(entry, Mapping) and entry.get("name") == part:
            return i
    raise TaskError(f"override {where}: no list item named {part!r}")


def _child(node: Any, part: str, where: str, create: bool) -> Any:
    if isinstance(node, list):
        return node[_list_index(node, part, where)]
    if isinstance(node, dict):
        if part not in node or node[part] is None:
            if not create:
                raise TaskError(f"override {where}: no such key")
            node[part] = {}
        elif isinstance(node[part], (int, float, str, bool)):
            # e.g. phases.0.duration=0.2 turned into phases.0.duration.max=...: expand a scalar
            # duration to its mapping form so a bound can be overridden alone
            if part == "duration":
                v = node[part]
                node[part] = {"min": v, "max": v, "guess": v}
            else:
                raise TaskError(f"override {where}: is a value, not a mapping")
        return node[part]
    raise TaskError(f"override {where}: parent is not a mapping or list")


# --------------------------------------------------------------------------------------------
# validation


_TOP_KEYS = {"name", "description", "formulation", "integrator", "constrained_states", "nodes", "grf_degree",
             "swing_degree",
             "initial", "phases", "bounds", "constraints", "costs", "solver", "execution"}


def validate_task(task: dict) -> dict:
    """Validate a task dict and fill its defaults (in place; also returned)."""
    if not isinstance(task.get("name"), str) or not task["name"]:
        raise TaskError("name: expected a non-empty string")
    unknown = set(task) - _TOP_KEYS
    if unknown:
        raise TaskError(f"{sorted(unknown)[0]}: unknown task key (known: {', '.join(sorted(_TOP_KEYS))})")
    task.setdefault("formulation", "proposed")
    if task["formulation"] not in FORMULATIONS:
        raise TaskError(f"formulation: unknown formulation {task['formulation']!r} (known: {', '.join(FORMULATIONS)})")
    task.setdefault("integrator", "euler")
    if task["integrator"] not in INTEGRATORS:
        raise TaskError(f"integrator: unknown integrator {task['integrator']!r} (known: {', '.join(INTEGRATORS)})")
    task.setdefault("constrained_states", "geometric")
    if task["constrained_states"] not in ("geometric", "euler"):
        raise TaskError(f"constrained_states: expected 'geometric' or 'euler', got {task['constrained_states']!r}")
    task["nodes"] = num(task.get("nodes", 20), "nodes", 3, 400, integer=True)
    task["grf_degree"] = num(task.get("grf_degree", 5), "grf_degree", 1, 20, integer=True)
    task["swing_degree"] = num(task.get("swing_degree", 5), "swing_degree", 3, 20, integer=True)

    init = task.setdefault("initial", {})
    if not isinstance(init, dict):
        raise TaskError("initial: expected a mapping")
    if "q" in init:
        q = init["q"]
        if not isinstance(q, list) or len(q) != 7:
            raise TaskError(f"initial.q: expected 7 numbers (x_com, z_com, q_tor, q_F1, q_F2, q_H1, q_H2), got {q!r}")
        init["q"] = [num(v, f"initial.q[{i}]") for i, v in enumerate(q)]
    else:
        if "q_b_deg" in init:
            qb = init["q_b_deg"]
            if not isinstance(qb, list) or len(qb) != 5:
                raise TaskError(f"initial.q_b_deg: expected 5 body angles [deg], got {qb!r}")
            init["q_b_deg"] = [num(v, f"initial.q_b_deg[{i}]", -360, 360) for i, v in enumerate(qb)]
        else:
            init.setdefault("posture", "crouch")
            if not isinstance(init["posture"], str):
                raise TaskError(f"initial.posture: expected a posture name, got {init['posture']!r}")
        init["x_com"] = num(init.get("x_com", 0.0), "initial.x_com", -100, 100)
    dq = init.setdefault("dq", [0.0] * 7)
    if not isinstance(dq, list) or len(dq) != 7:
        raise TaskError(f"initial.dq: expected 7 numbers, got {dq!r}")
    init["dq"] = [num(v, f"initial.dq[{i}]", -100, 100) for i, v in enumerate(dq)]

    phases = task.get("phases")
    if not isinstance(phases, list) or not phases:
        raise TaskError("phases: expected a non-empty list of phases")
    if len(phases) > MAX_PHASES:
        raise TaskError(f"phases: {len(phases)} phases exceed the bound of {MAX_PHASES} per task")
    for k, ph in enumerate(phases):
        where = f"phases[{k}]"
        if not isinstance(ph, dict):
            raise TaskError(f"{where}: expected a mapping with 'type' and 'duration'")
        if ph.get("type") not in STANCE_FEET:
            raise TaskError(f"{where}.type: unknown phase type {ph.get('type')!r} (known: {', '.join(PHASE_TYPES)})")
        d = ph.get("duration")
        if d is None:
            raise TaskError(f"{where}.duration: missing")
        if not isinstance(d, dict):
            v = num(d, f"{where}.duration", 0.0, 10.0, strict_lo=True)
            d = {"min": v, "max": v, "guess": v}
        lo = num(d.get("min"), f"{where}.duration.min", 0.0, 10.0, strict_lo=True)
        hi = num(d.get("max", lo), f"{where}.duration.max", 0.0, 10.0, strict_lo=True)
        if lo > hi:
            raise TaskError(f"{where}.duration: min {lo} > max {hi}")
        guess = num(d.get("guess", 0.5 * (lo + hi)), f"{where}.duration.guess", lo, hi)
        ph["duration"] = {"min": lo, "max": hi, "guess": guess}
        if "nodes" in ph:
            ph["nodes"] = num(ph["nodes"], f"{where}.nodes", 3, 400, integer=True)
        for key in ("grf_degree", "swing_degree"):
            if key in ph:
                ph[key] = num(ph[key], f"{where}.{key}", 1 if key == "grf_degree" else 3, 20, integer=True)
        if ph.get("lands") is not None:
            if ph["type"] != "aerial" or k != len(phases) - 1:
                raise TaskError(f"{where}.lands: only the last phase, if aerial, names a landing foot "
                                "(otherwise the next phase's contacts say which foot lands)")
            if ph["lands"] not in STANCE_FEET["double_stance"]:
                raise TaskError(f"{where}.lands: expected 'front' or 'hind', got {ph['lands']!r}")
        unknown_keys = set(ph) - {"type", "duration", "nodes", "grf_degree", "swing_degree", "lands"}
        if unknown_keys:
            raise TaskError(f"{where}.{sorted(unknown_keys)[0]}: unknown phase key")
        _check_transition(phases, k)
    total_nodes = sum(ph.get("nodes", task["nodes"]) for ph in phases)
    if total_nodes > MAX_TOTAL_NODES:
        raise TaskError(f"nodes: {total_nodes} nodes over all phases exceed the bound of {MAX_TOTAL_NODES} "
                        "per task (each phase's nodes, else the task's nodes)")
    first = phases[0]["type"]
    if first == "aerial":
        raise TaskError("phases[0].type: a task must start on the ground (the initial posture has feet on it)")

    b = task.setdefault("bounds", {})
    if not isinstance(b, dict):
        raise TaskError("bounds: expected a mapping")
    grf = b.setdefault("grf", {})
    grf["fx"] = pair(grf.get("fx", [-30.0, 30.0]), "bounds.grf.fx", -1e4, 1e4)
    grf["fz"] = pair(grf.get("fz", [0.0, 30.0]), "bounds.grf.fz", 0.0, 1e4)
    grf["friction"] = num(grf.get("friction", 0.7), "bounds.grf.friction", 0.0, 5.0, strict_lo=True)
    grf.setdefault("on", "control_points")
    if grf["on"] not in ("control_points", "nodes"):
        raise TaskError(f"bounds.grf.on: expected 'control_points' or 'nodes', got {grf['on']!r}")
    b["joint_velocity"] = num(b.get("joint_velocity", 30.0), "bounds.joint_velocity", 0.0, 1e3, strict_lo=True)
    b["torso_deg"] = pair(b.get("torso_deg", [-60.0, 60.0]), "bounds.torso_deg", -180, 180)
    b["clearance"] = num(b.get("clearance", 0.0), "bounds.clearance", -0.1, 0.5)
    b["knee_clearance"] = num(b.get("knee_clearance", 0.0), "bounds.knee_clearance", 0.0, 0.5)
    # joint torques: an explicit bound [N m] (0: not bounded, reported only), else a fraction of the
    # actuator limit, so that the feedback of the execution keeps authority
    b["torque_fraction"] = num(b.get("torque_fraction", 0.8), "bounds.torque_fraction", 0.0, 1.0)
    if "torque" in b:
        b["torque"] = num(b["torque"], "bounds.torque", 0.0, 1e3)
    else:
        b["torque"] = b["torque_fraction"] * float(load_robot_params().torque_limit)

    for kind, registry in (("constraints", CONSTRAINTS), ("costs", COSTS)):
        items = task.setdefault(kind, [])
        if not isinstance(items, list):
            raise TaskError(f"{kind}: expected a list")
        names = [it.get("name") if isinstance(it, dict) else it for it in items]
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup is not None:
            raise TaskError(f"{kind}: {dup!r} appears twice (entries are addressed by name)")
        for i, item in enumerate(items):
            if isinstance(item, str):
                item = items[i] = {"name": item}
            if not isinstance(item, dict) or "name" not in item:
                raise TaskError(f"{kind}[{i}]: expected a mapping with a 'name'")
            piece = registry.get(item["name"])
            if piece is None:
                raise TaskError(f"{kind}[{i}].name: unknown {kind[:-1]} {item['name']!r} "
                                f"(known: {', '.join(sorted(registry))})")
            piece.validate(item, f"{kind}.{item['name']}", task)

    solver = task.setdefault("solver", {})
    if not isinstance(solver, dict):
        raise TaskError("solver: expected a mapping")
    solver["max_iter"] = num(solver.get("max_iter", 1000), "solver.max_iter", 1, 100000, integer=True)
    solver["tol"] = num(solver.get("tol", 1e-8), "solver.tol", 1e-14, 1.0, strict_lo=True)
    solver["max_wall_s"] = num(solver.get("max_wall_s", 60.0), "solver.max_wall_s", 0.0, 3600.0, strict_lo=True)
    solver.setdefault("hessian", "exact")
    if solver["hessian"] not in ("exact", "limited-memory"):
        raise TaskError(f"solver.hessian: expected 'exact' or 'limited-memory', got {solver['hessian']!r}")
    solver.setdefault("backend", DEFAULT_BACKEND)
    if solver["backend"] not in BACKENDS:
        raise TaskError(f"solver.backend: unknown backend {solver['backend']!r} (known: {', '.join(BACKENDS)})")
    solver.setdefault("mu_strategy", "adaptive")
    if solver["mu_strategy"] not in MU_STRATEGIES:
        raise TaskError(f"solver.mu_strategy: expected one of {', '.join(MU_STRATEGIES)}, "
                        f"got {solver['mu_strategy']!r}")
    known = {"max_iter", "tol", "max_wall_s", "hessian", "backend", "mu_strategy"}
    unknown_solver = set(solver) - known
    if unknown_solver:
        raise TaskError(f"solver.{sorted(unknown_solver)[0]}: unknown solver key (known: {', '.join(sorted(known))})")
    return task


def _check_transition(phases: list, k: int) -> None:
    """Phase k must be reachable from phase k−1 along the edges of the paper's Fig. 3."""
    if k == 0:
        return
    a, b = set(STANCE_FEET[phases[k - 1]["type"]]), set(STANCE_FEET[phases[k]["type"]])
    if a == b:
        raise TaskError(f"phases[{k}].type: {phases[k]['type']} repeats the previous phase's contacts")
    if not (a <= b or b <= a):
        raise TaskError(f"phases[{k}].type: cannot go from {phases[k - 1]['type']} to {phases[k]['type']} "
                        "(one foot lifts off or touches down at a time)")
