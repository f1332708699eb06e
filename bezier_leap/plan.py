"""The plan: what the planner produces and the controller executes (ROS-free).

A plan is a sequence of contiguous contact phases. In each phase every stance foot's ground
reaction force (GRF) is a pair of Bézier curves (``fx``, ``fz``) on the phase's local time
``[0, duration]``, and every swinging joint follows a Bézier curve; the optimization nodes
(times, ``q``, ``dq``) are kept for reference and plotting. ``q = (x_com, z_com, q_tor, q_F1,
q_F2, q_H1, q_H2)`` in m and rad. The JSON form (format ``bezier_leap/plan@1``, the stack's
public contract) is documented in docs/plan_format.md; unknown keys are kept (``extra`` dicts),
so a file survives load → save and message round trips unchanged. The message conversions take
the generated message module (``bezier_leap_msgs.msg``) as an argument, so only node code
imports ROS.
"""
from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from bezier_leap import bezier, safe_files
from bezier_leap.plan_bounds import (PlanBounds, PlanError, bounds_problem, default_bounds, extras_problem,
                                     load_json, only_plan_errors, read_text, short_repr)

FORMAT = "bezier_leap/plan@1"
NQ = 7
Q_NAMES = ("x_com", "z_com", "q_tor", "q_F1", "q_F2", "q_H1", "q_H2")
JOINT_NAMES = ("q_F1", "q_F2", "q_H1", "q_H2")
FEET = ("hind", "front")
LEG_JOINTS = {"front": ("q_F1", "q_F2"), "hind": ("q_H1", "q_H2")}

#: phase type -> feet in contact
STANCE_FEET: dict[str, tuple[str, ...]] = {
    "double_stance": ("hind", "front"),
    "hind_stance": ("hind",),
    "front_stance": ("front",),
    "aerial": (),
}
#: phase type -> joints whose trajectory is a Bézier curve (the legs not in contact)
SWING_JOINTS: dict[str, tuple[str, ...]] = {
    t: tuple(j for foot in FEET if foot not in feet for j in LEG_JOINTS[foot])
    for t, feet in STANCE_FEET.items()
}
PHASE_TYPES = tuple(STANCE_FEET)

#: phases must start where the previous one ends, to this tolerance [s]
CONTIGUITY_TOL_S = 1e-9


# --------------------------------------------------------------------------------------------
# data types


@dataclass
class Grf:
    """GRF Bézier coefficients of one foot in one phase [N], on the phase's [0, duration]."""

    fx: np.ndarray  # (M+1,)
    fz: np.ndarray  # (M+1,)


@dataclass
class Phase:
    """One contact phase. Times in s, contact points in m, swing curves in rad."""

    type: str
    t_start: float
    duration: float
    contacts: dict[str, np.ndarray] = field(default_factory=dict)  # foot -> (2,) [m]
    grf: dict[str, Grf] = field(default_factory=dict)  # stance foot -> Grf
    swing: dict[str, np.ndarray] = field(default_factory=dict)  # joint name -> (n+1,) [rad]
    node_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) absolute [s]
    node_q: np.ndarray = field(default_factory=lambda: np.zeros((0, NQ)))  # (N, 7)
    node_dq: np.ndarray = field(default_factory=lambda: np.zeros((0, NQ)))  # (N, 7)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def t_end(self) -> float:
        return self.t_start + self.duration

    @property
    def stance_feet(self) -> tuple[str, ...]:
        return STANCE_FEET[self.type]

    def grf_sum(self) -> tuple[np.ndarray, np.ndarray]:
        """(ΣFx, ΣFz) over the stance feet as Bézier coefficients on [0, duration] [N] (the
        lower-degree curves elevated); ``(0,), (0,)`` without stance feet."""
        fx = fz = None
        for g in self.grf.values():
            fx = g.fx if fx is None else bezier.add(fx, g.fx)
            fz = g.fz if fz is None else bezier.add(fz, g.fz)
        if fx is None:
            return np.zeros(1), np.zeros(1)
        return np.asarray(fx, dtype=float), np.asarray(fz, dtype=float)


@dataclass
class Report:
    """Solver report. ``max_violation`` is in the units of the worst constraint."""

    status: str = "unknown"
    success: bool = False
    solve_time_s: float = 0.0
    iterations: int = 0
    max_violation: float = float("nan")
    cost: float = float("nan")
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Plan:
    """A plan: the task name, the initial state (q, dq), the contiguous phases and the solver's
    report. ``Plan.load`` / ``save`` read and write the plan file."""

    task: str
    initial_q: np.ndarray  # (7,)
    initial_dq: np.ndarray  # (7,)
    phases: list[Phase]
    report: Report = field(default_factory=Report)
    extra: dict[str, Any] = field(default_factory=dict)

    # ---- queries -------------------------------------------------------------------------
    @property
    def duration(self) -> float:
        """Total duration [s]."""
        return self.phases[-1].t_end if self.phases else 0.0

    def phase_index_at(self, t: float) -> int:
        """Index of the phase active at absolute time t [s] (clamped to the plan)."""
        for k, ph in enumerate(self.phases):
            if t < ph.t_end:
                return k
        return len(self.phases) - 1

    def grf_at(self, t: float, foot: str) -> tuple[float, float]:
        """Planned GRF (fx, fz) [N] on ``foot`` at absolute time t; zero if not in stance."""
        ph = self.phases[self.phase_index_at(t)]
        g = ph.grf.get(foot)
        if g is None:
            return 0.0, 0.0
        tau = min(max(t - ph.t_start, 0.0), ph.duration)
        return (float(bezier.evaluate(g.fx, tau, ph.duration)),
                float(bezier.evaluate(g.fz, tau, ph.duration)))

    def com_curves(self, k: int, mass: float, gravity: float, *, from_grfs: bool = False) -> dict[str, np.ndarray]:
        """Bézier coefficients of phase k's closed-form CoM and linear momentum on the phase's
        [0, duration]: ``rx, rz`` [m] and ``lx, lz`` [kg m/s].

        The planner stores them (``extra['closed_form']``); for a plan without them they are
        computed the same way from the GRFs: ``l = ∫(ΣF − m g)`` from m·(CoM velocity) and
        ``r = ∫ l/m`` from the CoM of the phase's first node (which follows any impact; a first
        node after the phase start is passed through at its time), else of the previous phase's
        end, else of the initial state. ``mass`` is the total mass [kg].

        ``from_grfs``: always integrate the GRFs, ignoring stored curves. For the proposed
        formulation the two agree to rounding; a reference formulation (``cm_collocation``,
        ``full_body``) stores its own node-to-node curves, which its GRFs do not integrate to —
        the controller tracks, and the plots and demo summary show, the GRFs' trajectory.
        """
        ph = self.phases[k]
        cf = None if from_grfs else ph.extra.get("closed_form")
        if cf:
            return {key: np.asarray(cf[key], dtype=float) for key in ("rx", "rz", "lx", "lz")}
        tau0 = 0.0
        if len(ph.node_t):
            r0, v0 = ph.node_q[0, 0:2], ph.node_dq[0, 0:2]
            tau0 = min(max(float(ph.node_t[0]) - ph.t_start, 0.0), ph.duration)
        elif k > 0:
            prev = self.com_curves(k - 1, mass, gravity, from_grfs=from_grfs)
            r0 = np.array([prev["rx"][-1], prev["rz"][-1]])
            v0 = np.array([prev["lx"][-1], prev["lz"][-1]]) / mass
        else:
            r0, v0 = self.initial_q[0:2], self.initial_dq[0:2]
        fx, fz = ph.grf_sum()
        T = ph.duration

        def integrate(c: np.ndarray, value: float) -> np.ndarray:
            """The antiderivative of c that equals ``value`` at tau0."""
            if tau0 == 0.0:
                return bezier.integrate(c, T, value)
            a = bezier.integrate(c, T, 0.0)
            return bezier.shift(a, value - float(bezier.evaluate(a, tau0, T)))

        lx = integrate(fx, mass * v0[0])
        lz = integrate(fz - mass * gravity, mass * v0[1])
        return {"lx": lx, "lz": lz, "rx": integrate(lx / mass, r0[0]), "rz": integrate(lz / mass, r0[1])}

    def com_at(self, t: float | np.ndarray, mass: float, gravity: float, *, from_grfs: bool = False) -> np.ndarray:
        """Closed-form CoM (x, z) [m] at absolute time(s) t (clamped to the plan): shape (2,) or
        (len(t), 2). ``from_grfs``: see :meth:`com_curves`."""
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((len(ts), 2))
        cache: dict[int, dict[str, np.ndarray]] = {}
        for i, ti in enumerate(ts):
            k = self.phase_index_at(ti)
            ph = self.phases[k]
            c = cache.get(k)
            if c is None:
                c = cache[k] = self.com_curves(k, mass, gravity, from_grfs=from_grfs)
            tau = min(max(ti - ph.t_start, 0.0), ph.duration)
            out[i] = [bezier.evaluate(c["rx"], tau, ph.duration), bezier.evaluate(c["rz"], tau, ph.duration)]
        return out[0] if np.ndim(t) == 0 else out

    def validate(self) -> "Plan":
        """Raise PlanError naming the first bad field; return self if the plan is well formed."""
        validate_plan(self)
        return self

    # ---- conversions -----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return plan_to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Plan":
        return plan_from_dict(data)

    def to_json(self, indent: int | None = 1) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_json(cls, text: str | bytes) -> "Plan":
        """Parse and validate plan JSON. Raises only PlanError (input bounds:
        :func:`bezier_leap.plan_bounds.load_json`)."""
        return plan_from_dict(load_json(text, "plan file"))

    def save(self, path: str | Path) -> None:
        """Write the plan file (validated first; the file is replaced atomically through
        ``<path>.tmp`` in the same directory, created with O_EXCL|O_NOFOLLOW so that a symlink
        planted there is refused, not followed). Raises PlanError."""
        self.validate()
        path = Path(path)
        try:
            safe_files.write_atomic(path, (self.to_json() + "\n").encode("utf-8"))
        except OSError as exc:
            where = exc.filename if isinstance(exc, safe_files.UnsafePathError) else path
            raise PlanError(f"cannot write plan file {path}: {where}: {exc.strerror or exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> "Plan":
        """Read and validate a plan file. Raises only PlanError (input bounds:
        :func:`bezier_leap.plan_bounds.read_text`)."""
        return cls.from_json(read_text(Path(path)))


# --------------------------------------------------------------------------------------------
# dict form (the JSON file)


def _num(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PlanError(f"{where}: expected a number, got {type(value).__name__} {short_repr(value)}")
    try:
        v = float(value)
    except OverflowError:  # an integer beyond the float range
        raise PlanError(f"{where}: number too large (about 2^{value.bit_length()})") from None
    if not math.isfinite(v):
        raise PlanError(f"{where}: not finite ({v})")
    return v


def _vec(value: Any, where: str, length: int | None = None, min_length: int = 0) -> np.ndarray:
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise PlanError(f"{where}: expected a list of numbers, got {type(value).__name__}")
    out = np.array([_num(v, f"{where}[{i}]") for i, v in enumerate(value)], dtype=float)
    if length is not None and out.shape != (length,):
        raise PlanError(f"{where}: expected {length} numbers, got {len(out)}")
    if len(out) < min_length:
        raise PlanError(f"{where}: expected at least {min_length} numbers, got {len(out)}")
    return out


def _mat(value: Any, where: str, cols: int) -> np.ndarray:
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise PlanError(f"{where}: expected a list of rows, got {type(value).__name__}")
    rows = [_vec(r, f"{where}[{i}]", cols) for i, r in enumerate(value)]
    return np.array(rows, dtype=float).reshape(len(rows), cols)


def _obj(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise PlanError(f"{where}: expected an object, got {type(value).__name__}")
    return value


def _require(data: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in data:
        raise PlanError(f"{where}: missing key '{key}'")
    return data[key]


def _extra(data: Mapping[str, Any], known: Iterable[str]) -> dict[str, Any]:
    return {k: copy.deepcopy(v) for k, v in data.items() if k not in set(known)}


_U32_MAX = (1 << 32) - 1
_PLAN_KEYS = ("format", "task", "initial_state", "phases", "report")
_PHASE_KEYS = ("type", "t_start", "duration", "contacts", "grf", "swing", "nodes")
_REPORT_KEYS = ("status", "success", "solve_time_s", "iterations", "max_violation", "cost")


def _check_phase_count(n: int) -> None:
    # before anything is built per phase: bounds the work a huge phase list can cause
    limit = default_bounds().max_phases
    if n > limit:
        raise PlanError(f"phases: {n} phases exceed the bound {limit}")


@only_plan_errors
def plan_from_dict(data: Any) -> Plan:
    """Parse and validate the plan file's dict form. Raises only PlanError, naming the field."""
    data = _obj(data, "plan")
    fmt = _require(data, "format", "plan")
    if fmt != FORMAT:
        raise PlanError(f"format: expected '{FORMAT}', got {short_repr(fmt)}")
    task = _require(data, "task", "plan")
    if not isinstance(task, str) or not task:
        raise PlanError(f"task: expected a non-empty string, got {short_repr(task)}")
    init = _obj(_require(data, "initial_state", "plan"), "initial_state")
    q0 = _vec(_require(init, "q", "initial_state"), "initial_state.q", NQ)
    dq0 = _vec(_require(init, "dq", "initial_state"), "initial_state.dq", NQ)
    raw_phases = _require(data, "phases", "plan")
    if not isinstance(raw_phases, list):
        raise PlanError("phases: expected a list")
    _check_phase_count(len(raw_phases))
    phases = [_phase_from_dict(p, f"phases[{k}]") for k, p in enumerate(raw_phases)]
    report = _report_from_dict(data.get("report", {}))
    plan = Plan(task=task, initial_q=q0, initial_dq=dq0, phases=phases, report=report,
                extra=_extra(data, _PLAN_KEYS))
    validate_plan(plan)
    return plan


def _phase_from_dict(raw: Any, where: str) -> Phase:
    raw = _obj(raw, where)
    ptype = _require(raw, "type", where)
    if not isinstance(ptype, str) or ptype not in STANCE_FEET:
        raise PlanError(f"{where}.type: unknown phase type {short_repr(ptype)} (known: {', '.join(PHASE_TYPES)})")
    contacts = {
        foot: _vec(xz, f"{where}.contacts.{foot}", 2)
        for foot, xz in _obj(raw.get("contacts", {}), f"{where}.contacts").items()
    }
    grf = {}
    for foot, g in _obj(raw.get("grf", {}), f"{where}.grf").items():
        g = _obj(g, f"{where}.grf.{foot}")
        grf[foot] = Grf(fx=_vec(_require(g, "fx", f"{where}.grf.{foot}"), f"{where}.grf.{foot}.fx", min_length=1),
                        fz=_vec(_require(g, "fz", f"{where}.grf.{foot}"), f"{where}.grf.{foot}.fz", min_length=1))
    swing = {j: _vec(c, f"{where}.swing.{j}", min_length=1)
             for j, c in _obj(raw.get("swing", {}), f"{where}.swing").items()}
    nodes = _obj(raw.get("nodes", {"t": [], "q": [], "dq": []}), f"{where}.nodes")
    return Phase(
        type=ptype,
        t_start=_num(_require(raw, "t_start", where), f"{where}.t_start"),
        duration=_num(_require(raw, "duration", where), f"{where}.duration"),
        contacts=contacts,
        grf=grf,
        swing=swing,
        node_t=_vec(nodes.get("t", []), f"{where}.nodes.t"),
        node_q=_mat(nodes.get("q", []), f"{where}.nodes.q", NQ),
        node_dq=_mat(nodes.get("dq", []), f"{where}.nodes.dq", NQ),
        extra=_extra(raw, _PHASE_KEYS),
    )


def _report_from_dict(raw: Any) -> Report:
    raw = _obj(raw, "report")
    status = raw.get("status", "unknown")
    success = raw.get("success", False)
    iterations = raw.get("iterations", 0)
    if not isinstance(status, str):
        raise PlanError(f"report.status: expected a string, got {short_repr(status)}")
    if not isinstance(success, bool):
        raise PlanError(f"report.success: expected true/false, got {short_repr(success)}")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or not 0 <= iterations <= _U32_MAX:
        # the message field is a uint32
        raise PlanError(f"report.iterations: expected an integer in [0, {_U32_MAX}], got {short_repr(iterations)}")

    def opt(key: str, default: float) -> float:
        # max_violation/cost may be null (not computed): JSON has no NaN
        v = raw.get(key, None)
        return default if v is None else _num(v, f"report.{key}")

    return Report(status=status, success=success, solve_time_s=opt("solve_time_s", 0.0),
                  iterations=iterations, max_violation=opt("max_violation", float("nan")),
                  cost=opt("cost", float("nan")), extra=_extra(raw, _REPORT_KEYS))


def _f(x: float) -> float | None:
    # JSON cannot carry NaN; an unknown value is null
    return float(x) if math.isfinite(x) else None


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """The plan file's dict form (JSON-serializable, no NaN)."""
    phases = []
    for ph in plan.phases:
        d: dict[str, Any] = {
            "type": ph.type,
            "t_start": float(ph.t_start),
            "duration": float(ph.duration),
            "contacts": {f: [float(v) for v in xz] for f, xz in ph.contacts.items()},
            "grf": {f: {"fx": g.fx.tolist(), "fz": g.fz.tolist()} for f, g in ph.grf.items()},
            "swing": {j: c.tolist() for j, c in ph.swing.items()},
            "nodes": {"t": ph.node_t.tolist(), "q": ph.node_q.tolist(), "dq": ph.node_dq.tolist()},
        }
        d.update(copy.deepcopy(ph.extra))
        phases.append(d)
    r = plan.report
    report = {"status": r.status, "success": bool(r.success), "solve_time_s": float(r.solve_time_s),
              "iterations": int(r.iterations), "max_violation": _f(r.max_violation), "cost": _f(r.cost)}
    report.update(copy.deepcopy(r.extra))
    out = {"format": FORMAT, "task": plan.task,
           "initial_state": {"q": plan.initial_q.tolist(), "dq": plan.initial_dq.tolist()},
           "phases": phases, "report": report}
    out.update(copy.deepcopy(plan.extra))
    return out


# --------------------------------------------------------------------------------------------
# validation


def validate_plan(plan: Plan, bounds: PlanBounds | None = None) -> None:
    """Check a plan's consistency and bounds. Raises PlanError naming the field; returns None if valid.

    After the structural checks below, the plan must lie within ``bounds`` (default: the
    envelopes of :mod:`bezier_leap.plan_bounds` with config/robot.yaml's joint limits) and its
    unknown keys (``extra``) must be finite JSON.

    Checks: finite values; 7-vectors; at least one phase; known phase types; positive
    durations; contiguous, non-overlapping phases, the first starting at t >= 0 (0 for a plan
    from rest; a re-plan continues the time axis of the plan it replaces); GRF curves exactly for the
    stance feet, with fx and fz of the same degree; swing curves exactly for the swing joints;
    node arrays of consistent shape with times inside their phase.
    """
    for name, v in (("initial_state.q", plan.initial_q), ("initial_state.dq", plan.initial_dq)):
        arr = np.asarray(v, dtype=float)
        if arr.shape != (NQ,):
            raise PlanError(f"{name}: expected {NQ} numbers, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise PlanError(f"{name}: not finite")
    if not plan.task:
        raise PlanError("task: empty")
    if not plan.phases:
        raise PlanError("phases: a plan needs at least one phase")
    t_expected = plan.phases[0].t_start
    if not (isinstance(t_expected, (int, float)) and math.isfinite(t_expected) and t_expected >= 0.0):
        raise PlanError(f"phases[0].t_start: must be a finite time >= 0 s, got {t_expected}")
    for k, ph in enumerate(plan.phases):
        where = f"phases[{k}]"
        if ph.type not in STANCE_FEET:
            raise PlanError(f"{where}.type: unknown phase type {ph.type!r} (known: {', '.join(PHASE_TYPES)})")
        for name in ("t_start", "duration"):
            if not math.isfinite(getattr(ph, name)):
                raise PlanError(f"{where}.{name}: not finite")
        if ph.duration <= 0.0:
            raise PlanError(f"{where}.duration: must be > 0 s, got {ph.duration}")
        if abs(ph.t_start - t_expected) > CONTIGUITY_TOL_S:
            kind = "overlaps the previous phase" if ph.t_start < t_expected else "leaves a gap after the previous phase"
            raise PlanError(f"{where}.t_start: {ph.t_start} {kind} (expected {t_expected})")
        t_expected = ph.t_start + ph.duration
        feet = set(STANCE_FEET[ph.type])
        if set(ph.grf) != feet:
            raise PlanError(f"{where}.grf: a {ph.type} phase needs GRF curves for {sorted(feet) or 'no feet'}, "
                            f"got {sorted(ph.grf)}")
        if set(ph.contacts) != feet:
            raise PlanError(f"{where}.contacts: a {ph.type} phase needs contact points for "
                            f"{sorted(feet) or 'no feet'}, "
                            f"got {sorted(ph.contacts)}")
        for foot, xz in ph.contacts.items():
            _check_array(xz, f"{where}.contacts.{foot}", (2,))
        for foot, g in ph.grf.items():
            _check_array(g.fx, f"{where}.grf.{foot}.fx", None)
            _check_array(g.fz, f"{where}.grf.{foot}.fz", None)
            if len(g.fx) != len(g.fz):
                raise PlanError(f"{where}.grf.{foot}: fx and fz must have the same degree "
                                f"({len(g.fx)} vs {len(g.fz)} coefficients)")
        joints = set(SWING_JOINTS[ph.type])
        if set(ph.swing) != joints:
            raise PlanError(f"{where}.swing: a {ph.type} phase needs swing curves for {sorted(joints) or 'no joints'}, "
                            f"got {sorted(ph.swing)}")
        for j, c in ph.swing.items():
            _check_array(c, f"{where}.swing.{j}", None)
        n = len(ph.node_t)
        _check_array(ph.node_t, f"{where}.nodes.t", (n,), allow_empty=True)
        _check_array(ph.node_q, f"{where}.nodes.q", (n, NQ), allow_empty=True)
        _check_array(ph.node_dq, f"{where}.nodes.dq", (n, NQ), allow_empty=True)
        if n and (ph.node_t.min() < ph.t_start - 1e-9 or ph.node_t.max() > ph.t_end + 1e-9):
            raise PlanError(f"{where}.nodes.t: node times must lie in the phase [{ph.t_start}, {ph.t_end}]")
        if n > 1 and np.any(np.diff(ph.node_t) < 0):
            raise PlanError(f"{where}.nodes.t: node times must be non-decreasing")
    _check_bounds(plan, bounds)


def _check_bounds(plan: Plan, bounds: PlanBounds | None) -> None:
    """The physical bounds and the extras of a structurally valid plan (raises PlanError)."""
    problem = bounds_problem(plan, bounds) or extras_problem(plan)
    if problem is not None:
        raise PlanError(problem)


def _check_array(a: Any, where: str, shape: tuple[int, ...] | None, allow_empty: bool = False) -> None:
    arr = np.asarray(a, dtype=float)
    if shape is None:
        if arr.ndim != 1 or (arr.size == 0 and not allow_empty):
            raise PlanError(f"{where}: expected a non-empty list of numbers, got shape {arr.shape}")
    elif arr.shape != shape:
        raise PlanError(f"{where}: expected shape {shape}, got {arr.shape}")
    if arr.size and not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr.ravel()))[0])
        raise PlanError(f"{where}: not finite (element {bad} is {arr.ravel()[bad]})")


# --------------------------------------------------------------------------------------------
# messages (bezier_leap_msgs). `msgs` is the generated module `bezier_leap_msgs.msg`.


def plan_to_msg(plan: Plan, msgs: Any, stamp: Any = None, frame_id: str = "world") -> Any:
    """Convert to a ``bezier_leap_msgs/Trajectory``. Validates first (raises PlanError)."""
    validate_plan(plan)
    m = msgs.Trajectory()
    if stamp is not None:
        m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.format = FORMAT
    m.task = plan.task
    m.initial_q = [float(v) for v in plan.initial_q]
    m.initial_dq = [float(v) for v in plan.initial_dq]
    for ph in plan.phases:
        pm = msgs.ContactPhase()
        pm.type = ph.type
        pm.t_start = float(ph.t_start)
        pm.duration = float(ph.duration)
        for foot in FEET:  # fixed order: hind, front
            if foot in ph.grf:
                fm = msgs.FootForce()
                fm.foot = foot
                fm.contact = [float(v) for v in ph.contacts[foot]]
                fm.fx = _curve_msg(msgs, "fx", ph.duration, ph.grf[foot].fx)
                fm.fz = _curve_msg(msgs, "fz", ph.duration, ph.grf[foot].fz)
                pm.grf.append(fm)
        for j in JOINT_NAMES:
            if j in ph.swing:
                pm.swing.append(_curve_msg(msgs, j, ph.duration, ph.swing[j]))
        pm.node_t = ph.node_t.astype(float).tolist()
        pm.node_q = ph.node_q.astype(float).ravel().tolist()
        pm.node_dq = ph.node_dq.astype(float).ravel().tolist()
        pm.extra_json = json.dumps(ph.extra, allow_nan=False)
        m.phases.append(pm)
    r = plan.report
    m.report.status = r.status
    m.report.success = bool(r.success)
    m.report.solve_time_s = float(r.solve_time_s)
    m.report.iterations = int(r.iterations)
    m.report.max_violation = float(r.max_violation)
    m.report.cost = float(r.cost)
    m.report.extra_json = json.dumps(r.extra, allow_nan=False)
    m.extra_json = json.dumps(plan.extra, allow_nan=False)
    return m


def _curve_msg(msgs: Any, name: str, duration: float, coeffs: np.ndarray) -> Any:
    c = msgs.BezierCurve()
    c.name = name
    c.duration = float(duration)
    c.coefficients = [float(v) for v in coeffs]
    return c


def _json_obj(text: str, where: str) -> dict[str, Any]:
    obj = load_json(text, where) if text else {}
    if not isinstance(obj, dict):
        raise PlanError(f"{where}: expected a JSON object")
    return obj


@only_plan_errors
def plan_from_msg(m: Any) -> Plan:
    """Convert a ``bezier_leap_msgs/Trajectory`` to a Plan; validates (raises only PlanError)."""
    if m.format != FORMAT:
        raise PlanError(f"format: expected '{FORMAT}', got {short_repr(m.format)}")
    _check_phase_count(len(m.phases))
    phases = []
    for k, pm in enumerate(m.phases):
        where = f"phases[{k}]"
        n = len(pm.node_t)
        node_q = np.asarray(pm.node_q, dtype=float)
        node_dq = np.asarray(pm.node_dq, dtype=float)
        for name, arr in (("node_q", node_q), ("node_dq", node_dq)):
            if arr.size != n * NQ:
                raise PlanError(f"{where}.{name}: expected {n} x {NQ} = {n * NQ} values for {n} nodes, got {arr.size}")
        grf, contacts = {}, {}
        for i, fm in enumerate(pm.grf):
            if fm.foot in grf:
                raise PlanError(f"{where}.grf[{i}].foot: duplicate foot {fm.foot!r}")
            if fm.foot not in FEET:
                raise PlanError(f"{where}.grf[{i}].foot: unknown foot {fm.foot!r} (known: hind, front)")
            for axis in ("fx", "fz"):
                _check_curve_duration(getattr(fm, axis), pm.duration, f"{where}.grf[{i}].{axis}")
            grf[fm.foot] = Grf(fx=np.asarray(fm.fx.coefficients, dtype=float),
                               fz=np.asarray(fm.fz.coefficients, dtype=float))
            contacts[fm.foot] = np.asarray(fm.contact, dtype=float)
        swing = {}
        for i, cm in enumerate(pm.swing):
            if cm.name not in JOINT_NAMES:
                raise PlanError(f"{where}.swing[{i}].name: unknown joint {cm.name!r} (known: {', '.join(JOINT_NAMES)})")
            if cm.name in swing:
                raise PlanError(f"{where}.swing[{i}].name: duplicate joint {cm.name!r}")
            _check_curve_duration(cm, pm.duration, f"{where}.swing[{i}]")
            swing[cm.name] = np.asarray(cm.coefficients, dtype=float)
        phases.append(Phase(type=pm.type, t_start=float(pm.t_start), duration=float(pm.duration),
                            contacts=contacts, grf=grf, swing=swing,
                            node_t=np.asarray(pm.node_t, dtype=float),
                            node_q=node_q.reshape(n, NQ), node_dq=node_dq.reshape(n, NQ),
                            extra=_json_obj(pm.extra_json, f"{where}.extra_json")))
    r = m.report
    report = Report(status=r.status, success=bool(r.success), solve_time_s=float(r.solve_time_s),
                    iterations=int(r.iterations), max_violation=float(r.max_violation),
                    cost=float(r.cost), extra=_json_obj(r.extra_json, "report.extra_json"))
    plan = Plan(task=m.task, initial_q=np.asarray(m.initial_q, dtype=float),
                initial_dq=np.asarray(m.initial_dq, dtype=float), phases=phases, report=report,
                extra=_json_obj(m.extra_json, "extra_json"))
    validate_plan(plan)
    return plan


def _check_curve_duration(curve: Any, duration: float, where: str) -> None:
    # a curve's duration must be its phase's: the controller evaluates curves on the phase clock
    if not (math.isfinite(curve.duration) and abs(curve.duration - duration) <= 1e-12 * max(1.0, duration)):
        raise PlanError(f"{where}.duration: {curve.duration} differs from the phase duration {duration}")
