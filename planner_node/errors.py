"""The planner's request error and the value checks that raise it.

:class:`TaskError` is what every bad task, spec text or override raises; its message names the
field. The checks (:func:`num`, :func:`pair`, :func:`check_keys`, :func:`phase_index`) are shared
by the task validation (:mod:`planner_node.tasks`) and the constraint and cost pieces
(:mod:`planner_node.formulation.constraints`, :mod:`planner_node.formulation.costs`).
"""
from __future__ import annotations

import math
from typing import Any


class TaskError(ValueError):
    """A task (file, spec text or override) is invalid. The message names the field."""


class BuildStopped(RuntimeError):
    """A build or solve was stopped on request (cancelled, or out of its wall time)."""


def num(value: Any, where: str, lo: float = -math.inf, hi: float = math.inf, integer: bool = False,
        strict_lo: bool = False) -> float:
    """``value`` as a finite number in ``[lo, hi]`` (``(lo, hi]`` with ``strict_lo``; an ``int``
    with ``integer``); raises :class:`TaskError` naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TaskError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise TaskError(f"{where}: not finite ({value})")
    if integer and v != int(v):
        raise TaskError(f"{where}: expected an integer, got {value}")
    if v < lo or (strict_lo and v <= lo) or v > hi:
        rng = f"({lo}, {hi}]" if strict_lo else f"[{lo}, {hi}]"
        raise TaskError(f"{where}: {v} is out of range {rng}")
    return int(v) if integer else v


def pair(value: Any, where: str, lo: float = -math.inf, hi: float = math.inf) -> list[float]:
    """``value`` as a range ``[lower, upper]`` of two numbers in ``[lo, hi]`` with lower <= upper."""
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise TaskError(f"{where}: expected [lower, upper], got {value!r}")
    a, b = (num(v, f"{where}[{i}]", lo, hi) for i, v in enumerate(value))
    if a > b:
        raise TaskError(f"{where}: lower bound {a} > upper bound {b}")
    return [a, b]


def check_keys(item: dict, where: str, allowed: set[str]) -> None:
    """A constraint or cost entry has no key besides ``name`` and ``allowed``."""
    extra = set(item) - allowed - {"name"}
    if extra:
        raise TaskError(f"{where}.{sorted(extra)[0]}: unknown key (known: {', '.join(sorted(allowed))})")


def phase_index(item: dict, where: str, task: dict, default: int = -1) -> int:
    """The phase an entry refers to (``phase: k``, negative counts from the end), validated;
    returns the index in ``[0, number of phases)``."""
    k = item.get("phase", default)
    n = len(task["phases"])
    if isinstance(k, bool) or not isinstance(k, int) or not -n <= k < n:
        raise TaskError(f"{where}.phase: expected a phase index in [{-n}, {n - 1}], got {k!r}")
    return k % n
