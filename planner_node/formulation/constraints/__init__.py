"""Constraint pieces, one module each: ``validate(item, where, task)`` checks a task entry and
``build(nlp, tr, item)`` adds its rows to the NLP through the Transcription interface, so it
works for every formulation. A new constraint is one module here and one line in CONSTRAINTS.

BASE pieces apply to every task; the others are named in a task's ``constraints`` list.
"""
from __future__ import annotations

from types import ModuleType

from planner_node.formulation.constraints import (
    final_com,
    final_com_velocity,
    final_rest,
    final_static,
    final_support,
    final_posture,
    grf_limits,
    ground_clearance,
    min_distance,
    torque_limits,
)

CONSTRAINTS: dict[str, ModuleType] = {
    "final_com": final_com,
    "final_com_velocity": final_com_velocity,
    "final_rest": final_rest,
    "final_static": final_static,
    "final_support": final_support,
    "final_posture": final_posture,
    "min_distance": min_distance,
}
BASE: tuple[ModuleType, ...] = (grf_limits, ground_clearance, torque_limits)
