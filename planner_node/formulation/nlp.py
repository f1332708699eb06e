"""A small NLP container: named variable blocks, parameters, constraint blocks and cost terms.

Numbers that may change between solves (bounds, targets, weights, the initial state) are read
from the task at solve time through callables; what the problem's structure depends on is
recorded (:meth:`NlpBuilder.structural`), so a later task reuses the built problem exactly when
its structure is the same (``docs/planner.md``, "Build once, solve many").
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np

from planner_node.errors import BuildStopped

Value = Callable[[dict], Any]  # task -> number or array


def get_path(task: Any, path: str) -> Any:
    """``get_path(task, "phases.0.duration.min")``; KeyError/IndexError if absent."""
    node = task
    for part in path.split("."):
        if isinstance(node, list):
            if part.lstrip("-").isdigit():
                node = node[int(part)]
            else:
                node = next(e for e in node if isinstance(e, dict) and e.get("name") == part)
        else:
            node = node[part]
    return node


def _const(v: Any) -> Value:
    return v if callable(v) else (lambda task, v=v: v)


@dataclass
class VarBlock:
    name: str
    sym: ca.SX
    lb: Value
    ub: Value
    guess: Value
    offset: int = 0
    size: int = 0


@dataclass
class ConBlock:
    name: str
    expr: ca.SX
    lb: Value
    ub: Value
    offset: int = 0
    size: int = 0


@dataclass
class ParamBlock:
    name: str
    sym: ca.SX
    value: Value
    offset: int = 0
    size: int = 0


@dataclass
class NlpBuilder:
    """Collects the NLP. Pieces call :meth:`variable`, :meth:`parameter`, :meth:`constrain`,
    :meth:`cost`; the solver calls :meth:`finalize`. ``should_stop``: polled at every block
    declared; once it returns True the build stops with :class:`~planner_node.errors.BuildStopped`."""

    task: dict
    variables: list[VarBlock] = field(default_factory=list)
    constraints: list[ConBlock] = field(default_factory=list)
    params: list[ParamBlock] = field(default_factory=list)
    costs: list[tuple[str, ca.SX]] = field(default_factory=list)
    structure: dict[str, Any] = field(default_factory=dict)
    derivers: dict[str, Callable[[dict], Any]] = field(default_factory=dict)
    _names: set = field(default_factory=set)
    should_stop: Callable[[], bool] | None = None

    # ---- task access ---------------------------------------------------------------------
    def structural(self, path: str, default: Any = None) -> Any:
        """Read a task value the problem's structure depends on (recorded for cache reuse)."""
        try:
            value = get_path(self.task, path)
        except (KeyError, IndexError, StopIteration, TypeError):
            value = default
        self.structure[path] = copy.deepcopy(value)
        return value

    def structural_fn(self, name: str, fn: Callable[[dict], Any]) -> Any:
        """Record a structural value derived from the task by ``fn(task)`` (e.g. the list of
        phase types) and return it."""
        value = fn(self.task)
        self.structure[name] = copy.deepcopy(value)
        self.derivers[name] = fn
        return value

    # ---- declarations ----------------------------------------------------------------------
    def _unique(self, name: str) -> str:
        if self.should_stop is not None and self.should_stop():
            raise BuildStopped(f"the NLP build stopped at block {name!r}")
        if name in self._names:
            raise ValueError(f"duplicate NLP block name {name!r}")
        self._names.add(name)
        return name

    def variable(self, name: str, n: int, lb: Any = -np.inf, ub: Any = np.inf, guess: Any = 0.0) -> ca.SX:
        """A block of n decision variables. lb/ub/guess: numbers, arrays or callables(task)."""
        sym = ca.SX.sym(self._unique(name), n)
        self.variables.append(VarBlock(name, sym, _const(lb), _const(ub), _const(guess)))
        return sym

    def parameter(self, name: str, n: int, value: Any) -> ca.SX:
        """A block of n parameters, filled at solve time from ``value(task)``."""
        sym = ca.SX.sym(self._unique("p:" + name), n)
        self.params.append(ParamBlock(name, sym, _const(value)))
        return sym

    def shared_parameter(self, name: str, n: int, value: Any) -> ca.SX:
        """Like :meth:`parameter`, but returns the existing block if ``name`` was declared."""
        for b in self.params:
            if b.name == name:
                return b.sym
        return self.parameter(name, n, value)

    def constrain(self, name: str, expr: Any, lb: Any = 0.0, ub: Any = 0.0) -> None:
        """``lb <= expr <= ub`` (numbers, arrays or callables(task)); equality by default."""
        expr = ca.vec(ca.SX(expr)) if not isinstance(expr, ca.SX) else ca.vec(expr)
        if expr.numel() == 0:
            return
        self.constraints.append(ConBlock(self._unique(name), expr, _const(lb), _const(ub)))

    def cost(self, name: str, expr: Any) -> None:
        self.costs.append((self._unique("cost:" + name), ca.SX(expr)))

    # ---- assembly --------------------------------------------------------------------------
    def finalize(self) -> "NlpLayout":
        off = 0
        for b in self.variables:
            b.size = b.sym.numel()
            b.offset, off = off, off + b.size
        off = 0
        for c in self.constraints:
            c.size = c.expr.numel()
            c.offset, off = off, off + c.size
        off = 0
        for p in self.params:
            p.size = p.sym.numel()
            p.offset, off = off, off + p.size
        x = ca.vertcat(*[b.sym for b in self.variables])
        g = ca.vertcat(*[c.expr for c in self.constraints]) if self.constraints else ca.SX(0, 1)
        p = ca.vertcat(*[b.sym for b in self.params]) if self.params else ca.SX(0, 1)
        f = sum((e for _, e in self.costs), ca.SX(0))
        return NlpLayout(x=x, g=g, p=p, f=f, variables=self.variables, constraints=self.constraints,
                         params=self.params, costs=self.costs, structure=dict(self.structure),
                         derivers=dict(self.derivers))


@dataclass
class NlpLayout:
    """The assembled NLP and where every named block sits in x, g and p."""

    x: ca.SX
    g: ca.SX
    p: ca.SX
    f: ca.SX
    variables: Sequence[VarBlock]
    constraints: Sequence[ConBlock]
    params: Sequence[ParamBlock]
    costs: Sequence[tuple[str, ca.SX]]
    structure: dict[str, Any]
    derivers: dict[str, Callable[[dict], Any]]

    def __post_init__(self) -> None:
        self.n_x, self.n_g, self.n_p = self.x.numel(), self.g.numel(), self.p.numel()
        # block starts for the per-block maxima of violations() (blocks are never empty)
        self._g_starts = np.array([c.offset for c in self.constraints], dtype=int)
        self._x_starts = np.array([b.offset for b in self.variables], dtype=int)

    @staticmethod
    def _fill(blocks: Sequence[Any], size: int, attr: str, task: dict) -> np.ndarray:
        # called for every solve: block sizes are cached, a scalar is broadcast by assignment
        out = np.empty(size)
        for b in blocks:
            v = getattr(b, attr)(task)
            if not isinstance(v, (int, float)):
                v = np.asarray(v, dtype=float).reshape(-1)
            out[b.offset:b.offset + b.size] = v
        return out

    def bounds(self, task: dict) -> dict[str, np.ndarray]:
        return {
            "lbx": self._fill(self.variables, self.n_x, "lb", task),
            "ubx": self._fill(self.variables, self.n_x, "ub", task),
            "lbg": self._fill(self.constraints, self.n_g, "lb", task),
            "ubg": self._fill(self.constraints, self.n_g, "ub", task),
        }

    def guess(self, task: dict) -> np.ndarray:
        return self._fill(self.variables, self.n_x, "guess", task)

    def param_values(self, task: dict) -> np.ndarray:
        return self._fill(self.params, self.n_p, "value", task)

    def matches(self, task: dict) -> bool:
        """True if ``task`` has the structure this problem was built for."""
        for path, value in self.structure.items():
            try:
                other = self.derivers[path](task) if path in self.derivers else get_path(task, path)
            except (KeyError, IndexError, StopIteration, TypeError):
                other = None
            if other != value:
                return False
        return True

    def block(self, x: np.ndarray, name: str) -> np.ndarray:
        for b in self.variables:
            if b.name == name:
                return x[b.offset:b.offset + b.size]
        raise KeyError(name)

    def violations(self, g: np.ndarray, x: np.ndarray, task: dict,
                   bounds: dict[str, np.ndarray] | None = None) -> list[tuple[str, float]]:
        """Per named constraint block (and variable bounds), the max violation, worst first
        (``bounds``: :meth:`bounds` of ``task`` if already computed)."""
        bd = bounds if bounds is not None else self.bounds(task)
        vg = np.maximum(bd["lbg"] - g, g - bd["ubg"])
        vx = np.maximum(bd["lbx"] - x, x - bd["ubx"])
        mg = np.maximum.reduceat(vg, self._g_starts) if self._g_starts.size else np.zeros(0)
        mx = np.maximum.reduceat(vx, self._x_starts) if self._x_starts.size else np.zeros(0)
        out = [(c.name, float(v)) for c, v in zip(self.constraints, mg)]
        out += [("bounds:" + b.name, float(v)) for b, v in zip(self.variables, mx)]
        return sorted(out, key=lambda kv: -kv[1])
