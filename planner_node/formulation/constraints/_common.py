"""Helpers shared by the constraint and cost pieces."""
from __future__ import annotations

from typing import Any

from planner_node.tasks import TaskError


def phase_index(item: dict, where: str, task: dict, default: int = -1) -> int:
    """The phase an entry refers to (``phase: k``, negative counts from the end), validated."""
    k = item.get("phase", default)
    n = len(task["phases"])
    if isinstance(k, bool) or not isinstance(k, int) or not -n <= k < n:
        raise TaskError(f"{where}.phase: expected a phase index in [{-n}, {n - 1}], got {k!r}")
    return k % n


def check_keys(item: dict, where: str, allowed: set[str]) -> None:
    extra = set(item) - allowed - {"name"}
    if extra:
        raise TaskError(f"{where}.{sorted(extra)[0]}: unknown key (known: {', '.join(sorted(allowed))})")


def entry(task: dict, kind: str, name: str) -> dict:
    """The named entry of a task's ``constraints`` or ``costs`` list (names are unique)."""
    return next(e for e in task[kind] if e["name"] == name)


def built_phase(nlp: Any, kind: str, item: dict) -> int:
    """The phase index of a named entry, recorded as structure of the built problem."""
    name = item["name"]

    def fn(task: dict) -> int:
        return phase_index(entry(task, kind, name), f"{kind}.{name}", task)
    return nlp.structural_fn(f"{kind}.{name}.phase", fn)
