"""Physical bounds on a plan, and bounded plan input (ROS-free).

A plan comes from a file, a topic or a service: well-formed is not enough, its numbers must also
be ones a 2 kg planar robot can execute, and its size must be one the controller can build
without unbounded work.

* :func:`bounds_problem` checks a parsed plan against :class:`PlanBounds` and
  :func:`extras_problem` that the unknown keys a plan carries along (``extra``) are finite JSON;
  ``bezier_leap.plan.validate_plan`` calls both after its structural checks. They return the
  problem as one line that starts with the field (``phases[2].grf.front.fz[3]: ...``), or None.
* :func:`read_text` and :func:`load_json` read plan text with size and nesting-depth limits;
  :func:`only_plan_errors` makes a parser raise nothing but :class:`PlanError` (defined here so
  that this module needs nothing from ``bezier_leap.plan``, which re-exports it).

The joint ranges and the velocity limit come from ``config/robot.yaml``; the other envelopes are
generous physical limits for this robot (a few body lengths, many times its weight), far outside
anything the planner produces, and tight enough that no number reaching the control law can
overflow or make it allocate without bound. docs/plan_format.md lists them.
"""
from __future__ import annotations

import functools
import json
import math
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bezier_leap import safe_files

#: Q_NAMES of bezier_leap.plan, repeated here: bezier_leap.plan imports this module, not the
#: other way round (the functions take a bezier_leap.plan.Plan, duck-typed)
_Q_NAMES = ("x_com", "z_com", "q_tor", "q_F1", "q_F2", "q_H1", "q_H2")

#: plan JSON text longer than this is refused before parsing [characters]
MAX_PLAN_TEXT = 8 * 1024 * 1024
#: JSON nesting deeper than this is refused (a plan file nests 5 levels; extras a few more)
MAX_JSON_DEPTH = 32
#: integers in extras must fit a signed 64-bit integer (what other JSON readers accept)
_INT_LIMIT = 1 << 63


class PlanError(ValueError):
    """A plan (file, dict or message) is malformed. The message names the offending field."""


@dataclass(frozen=True)
class PlanBounds:
    """What a plan may contain. Lengths in m, angles in rad, times in s, forces in N."""

    max_phases: int = 32
    max_degree: int = 32                 # Bézier degree of every GRF and swing curve
    max_nodes: int = 4096                # optimization nodes over all phases
    min_duration_s: float = 1e-3         # each phase
    max_duration_s: float = 10.0         # each phase
    max_t_start_s: float = 3600.0        # a re-planned plan may start later than t = 0
    max_position_m: float = 10.0         # |contact x, z| and |CoM x, z|
    max_torso_angle_rad: float = 4.0 * math.pi   # |q_tor|: a flip or two, not more
    hip_range: tuple[float, float] = (-math.pi, 0.5236)      # from robot.yaml by default
    knee_range: tuple[float, float] = (-2.96706, -0.08727)   # from robot.yaml by default
    joint_margin_rad: float = 0.1        # slack on the joint ranges for node states
    max_angular_velocity_rad_s: float = 60.0     # |dq_tor|, |dq_joint|: 2 x robot.yaml's limit
    max_com_velocity_m_s: float = 10.0   # |CoM velocity| per axis
    max_grf_n: float = 1000.0            # |fx|, |fz| of every GRF control point
    max_swing_rad: float = 2.0 * math.pi  # |swing control point| (control points may leave the
    #                                       joint range where the curve does not; the controller's
    #                                       plan checks bound the curve by the joint range)

    def state_limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_lo, q_hi, |dq|_max) per coordinate of q = (x_com, z_com, q_tor, q_F1, q_F2, q_H1, q_H2)."""
        m = self.joint_margin_rad
        (hl, hh), (kl, kh) = self.hip_range, self.knee_range
        p, a = self.max_position_m, self.max_torso_angle_rad
        lo = np.array([-p, -p, -a, hl - m, kl - m, hl - m, kl - m])
        hi = np.array([p, p, a, hh + m, kh + m, hh + m, kh + m])
        v, w = self.max_com_velocity_m_s, self.max_angular_velocity_rad_s
        return lo, hi, np.array([v, v, w, w, w, w, w])


@lru_cache(maxsize=1)
def default_bounds() -> PlanBounds:
    """PlanBounds with the joint ranges and velocity limit of ``config/robot.yaml`` (read once)."""
    from bezier_leap.robot_params import load_robot_params

    p = load_robot_params()
    return PlanBounds(hip_range=tuple(p.hip_range), knee_range=tuple(p.knee_range),
                      max_angular_velocity_rad_s=2.0 * p.velocity_limit)


def _first_outside(values: Any, lo: Any, hi: Any) -> int | None:
    """Flat index of the first value outside [lo, hi] (NaN counts as outside), or None."""
    a = np.asarray(values, dtype=float)
    bad = ~((a >= lo) & (a <= hi))
    return int(np.flatnonzero(bad.ravel())[0]) if bad.any() else None


def _curve_problem(c: Any, where: str, limit: float, unit: str, b: PlanBounds) -> str | None:
    n = len(c)
    if n - 1 > b.max_degree:
        return f"{where}: Bézier degree {n - 1} exceeds the bound {b.max_degree}"
    i = _first_outside(c, -limit, limit)
    if i is not None:
        return f"{where}[{i}]: {float(np.asarray(c, float)[i]):.6g} {unit} is outside ±{limit:g} {unit}"
    return None


def _states_problem(q: Any, dq: Any, where_q: str, where_dq: str, b: PlanBounds, rows: bool) -> str | None:
    lo, hi, vmax = b.state_limits()
    for arr, name, low, high, unit in ((q, where_q, lo, hi, None), (dq, where_dq, -vmax, vmax, "/s")):
        a = np.atleast_2d(np.asarray(arr, dtype=float))
        i = _first_outside(a, low, high)
        if i is None:
            continue
        r, j = divmod(i, a.shape[1])
        u = ("m" if j < 2 else "rad") + (unit or "")
        field = f"{name}[{r}][{j}]" if rows else f"{name}[{j}]"
        return (f"{field} ({_Q_NAMES[j]}): {a[r, j]:.6g} {u} is outside [{low[j]:.6g}, {high[j]:.6g}] {u}"
                + (" (joint range of config/robot.yaml plus margin)" if unit is None and j >= 3 else ""))
    return None


def bounds_problem(plan: Any, bounds: PlanBounds | None = None) -> str | None:
    """The first way ``plan`` leaves ``bounds`` (default :func:`default_bounds`), as one line
    starting with the field, or None. Expects a structurally valid plan (validate_plan)."""
    b = bounds or default_bounds()
    if len(plan.phases) > b.max_phases:
        return f"phases: {len(plan.phases)} phases exceed the bound {b.max_phases}"
    nodes = sum(len(ph.node_t) for ph in plan.phases)
    if nodes > b.max_nodes:
        return f"phases: {nodes} nodes in all exceed the bound {b.max_nodes}"
    msg = _states_problem(plan.initial_q, plan.initial_dq, "initial_state.q", "initial_state.dq", b, rows=False)
    if msg:
        return msg
    for k, ph in enumerate(plan.phases):
        w = f"phases[{k}]"
        if not 0.0 <= ph.t_start <= b.max_t_start_s:
            return f"{w}.t_start: {ph.t_start:.6g} s is outside [0, {b.max_t_start_s:g}] s"
        if not b.min_duration_s <= ph.duration <= b.max_duration_s:
            return f"{w}.duration: {ph.duration:.6g} s is outside [{b.min_duration_s:g}, {b.max_duration_s:g}] s"
        for foot, xz in ph.contacts.items():
            i = _first_outside(xz, -b.max_position_m, b.max_position_m)
            if i is not None:
                return (f"{w}.contacts.{foot}[{i}]: {float(np.asarray(xz, float)[i]):.6g} m is outside "
                        f"±{b.max_position_m:g} m")
        for foot, g in ph.grf.items():
            for axis in ("fx", "fz"):
                msg = _curve_problem(getattr(g, axis), f"{w}.grf.{foot}.{axis}", b.max_grf_n, "N", b)
                if msg:
                    return msg
        for j, c in ph.swing.items():
            msg = _curve_problem(c, f"{w}.swing.{j}", b.max_swing_rad, "rad", b)
            if msg:
                return msg
        if len(ph.node_t):
            msg = _states_problem(ph.node_q, ph.node_dq, f"{w}.nodes.q", f"{w}.nodes.dq", b, rows=True)
            if msg:
                return msg
    return None


def extras_problem(plan: Any) -> str | None:
    """The first place where the plan's unknown keys (top level, report, phases) are not finite
    JSON, named as in the file (``report.peak_torque_nm[2]: not finite ...``), or None."""
    owners = [("", plan.extra), ("report.", plan.report.extra)]
    owners += [(f"phases[{k}].", ph.extra) for k, ph in enumerate(plan.phases)]
    for prefix, extra in owners:
        if not isinstance(extra, dict):
            return f"{prefix or 'plan.'}extra: expected a mapping of extra keys, got {type(extra).__name__}"
        for key, value in extra.items():
            problem = (f"{prefix}{key!r}: extra keys must be strings" if not isinstance(key, str)
                       else json_value_problem(value, f"{prefix}{key}", 1))
            if problem is not None:
                return problem
    return None


def json_value_problem(value: Any, where: str, depth: int = 0) -> str | None:
    """Why ``value`` is not finite JSON (objects with string keys, arrays, strings, booleans,
    null, finite numbers, integers within ±2⁶³, at most :data:`MAX_JSON_DEPTH` levels deep),
    naming the offending place under ``where``; None if it is. Cycles count as too deep."""
    if depth > MAX_JSON_DEPTH:
        return f"{where}: nested deeper than {MAX_JSON_DEPTH} levels"
    if value is None or isinstance(value, (str, bool)):
        return None
    if isinstance(value, int):
        return None if -_INT_LIMIT <= value < _INT_LIMIT else f"{where}: integer beyond ±2^63"
    if isinstance(value, float):
        return None if math.isfinite(value) else f"{where}: not finite ({value}); JSON has no NaN or Infinity"
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                return f"{where}: key {k!r} is not a string"
            msg = json_value_problem(v, f"{where}.{k}", depth + 1)
            if msg:
                return msg
        return None
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            msg = json_value_problem(v, f"{where}[{i}]", depth + 1)
            if msg:
                return msg
        return None
    return f"{where}: {type(value).__name__} is not a JSON value"


#: a JSON string literal (the "unrolled loop" form: linear time, no backtracking)
_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)


def json_depth(text: str) -> int:
    """The bracket nesting depth of JSON text (brackets inside strings do not count), computed
    without recursion, so that deep input can be refused before a recursive parser sees it."""
    outside = _JSON_STRING.sub("", text).encode("utf-8", "replace")
    a = np.frombuffer(outside, dtype=np.uint8)
    step = np.zeros(a.size, dtype=np.int8)
    step[(a == ord("[")) | (a == ord("{"))] = 1
    step[(a == ord("]")) | (a == ord("}"))] = -1
    return int(np.cumsum(step, dtype=np.int32).max(initial=0))


def short_repr(value: Any) -> str:
    """repr() of a value cut to 60 characters (it may come from a crafted input)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200]


def load_json(text: str | bytes, where: str) -> Any:
    """Parse JSON text with bounds: at most :data:`MAX_PLAN_TEXT` characters and
    :data:`MAX_JSON_DEPTH` levels (checked before parsing: the parser recurses), UTF-8 if bytes.
    NaN and Infinity parse (the field checks name them). Raises only PlanError."""
    if isinstance(text, (bytes, bytearray)):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise PlanError(f"{where}: not UTF-8 text (byte {exc.start})") from None
    if not isinstance(text, str):
        raise PlanError(f"{where}: expected JSON text, got {type(text).__name__}")
    if len(text) > MAX_PLAN_TEXT:
        raise PlanError(f"{where}: {len(text)} characters exceed the limit of {MAX_PLAN_TEXT}")
    depth = json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise PlanError(f"{where}: JSON nested {depth} levels deep, more than {MAX_JSON_DEPTH}")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanError(f"{where} is not valid JSON: {exc}") from None
    except (ValueError, RecursionError, OverflowError) as exc:
        # e.g. an integer of more digits than Python converts (int max_str_digits)
        raise PlanError(f"{where} is not usable JSON: {_one_line(exc)}") from None


def read_text(path: Path) -> bytes:
    """The bytes of a plan file: a regular file (a FIFO or device is refused without blocking)
    of at most :data:`MAX_PLAN_TEXT` bytes. Raises only PlanError."""
    try:
        raw = safe_files.read_bounded(path, MAX_PLAN_TEXT)
    except safe_files.NotRegularFileError:
        raise PlanError(f"cannot read plan file {path}: not a regular file") from None
    except OSError as exc:
        raise PlanError(f"cannot read plan file {path}: {exc.strerror or exc}") from None
    if len(raw) > MAX_PLAN_TEXT:
        raise PlanError(f"plan file {path}: larger than {MAX_PLAN_TEXT} bytes")
    return raw


def only_plan_errors(parse: Callable[[Any], Any]) -> Callable[[Any], Any]:
    """Decorate a parser so that it raises only PlanError: its own checks name the field;
    whatever else malformed input provokes (any Python object can be passed) is worded here."""
    @functools.wraps(parse)
    def guarded(data: Any) -> Any:
        try:
            return parse(data)
        except PlanError:
            raise
        except RecursionError:
            raise PlanError("plan: nested too deeply (or self-referencing)") from None
        except (OverflowError, ValueError, TypeError, KeyError, IndexError, AttributeError) as exc:
            raise PlanError(f"plan: malformed ({type(exc).__name__}: {_one_line(exc)})") from None

    return guarded
