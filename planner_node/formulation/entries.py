"""A task's named constraint and cost entries as the pieces read them while building the NLP.

An entry is looked up by name at solve time (:func:`entry`), so a changed value needs no rebuild;
what the problem's structure depends on (:func:`built_phase`) is recorded as structure; a cost
weight is an NLP parameter (:func:`weight`).
"""
from __future__ import annotations

import casadi as ca

from planner_node.errors import phase_index
from planner_node.formulation.nlp import NlpBuilder


def entry(task: dict, kind: str, name: str) -> dict:
    """The named entry of a task's ``constraints`` or ``costs`` list (names are unique)."""
    return next(e for e in task[kind] if e["name"] == name)


def built_phase(nlp: NlpBuilder, kind: str, item: dict) -> int:
    """The phase index of a named entry, recorded as structure of the built problem."""
    name = item["name"]

    def fn(task: dict) -> int:
        return phase_index(entry(task, kind, name), f"{kind}.{name}", task)
    return nlp.structural_fn(f"{kind}.{name}.phase", fn)


def weight(nlp: NlpBuilder, item: dict, key: str, default: float) -> ca.SX:
    """An NLP parameter holding the cost entry's ``item[key]`` (read from the task at solve time)."""
    name = item["name"]
    return nlp.parameter(f"{name}.{key}", 1,
                         lambda t: entry(t, "costs", name).get(key, default))
