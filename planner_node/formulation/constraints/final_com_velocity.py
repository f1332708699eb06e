"""CoM velocity at the end of a phase (default: the last) within ranges [m/s]: ``vx``, ``vz``
(each ``[lower, upper]``, optional) — e.g. bound the sink rate at touchdown so the landing
controller can take the impact. For the proposed method this is the closed-form ``l/m``."""
from __future__ import annotations

import casadi as ca

from planner_node.errors import TaskError, check_keys, pair, phase_index
from planner_node.formulation.entries import built_phase, entry
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription

_AXES = {"vx": 0, "vz": 1}


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"phase", *_AXES})
    phase_index(item, where, task)
    if not any(a in item for a in _AXES):
        raise TaskError(f"{where}: give vx and/or vz")
    for a in _AXES:
        if a in item:
            item[a] = pair(item[a], f"{where}.{a}", -100.0, 100.0)


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    k = built_phase(nlp, "constraints", item)
    name = item["name"]

    axes = nlp.structural_fn(f"constraints.{name}.axes",
                             lambda t: [a for a in _AXES if a in entry(t, "constraints", name)])
    v = tr.phases[k].l_end / tr.mass
    nlp.constrain(f"{name}[{k}]", ca.vertcat(*[v[_AXES[a]] for a in axes]),
                  lb=lambda t: [entry(t, "constraints", name)[a][0] for a in axes],
                  ub=lambda t: [entry(t, "constraints", name)[a][1] for a in axes])
