"""Body angles at the end of a phase (default: the last) within ranges [deg]: ``torso_deg``,
``hip_deg``, ``knee_deg`` (each ``[lower, upper]``, optional; the joint ranges apply to both legs)
— e.g. to land with the torso near level and the legs ready to take the impact."""
from __future__ import annotations

import casadi as ca
import numpy as np

from planner_node.errors import TaskError, check_keys, pair, phase_index
from planner_node.formulation.entries import built_phase, entry
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription

_RANGES = {"torso_deg": (2,), "hip_deg": (3, 5), "knee_deg": (4, 6)}


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"phase", *_RANGES})
    phase_index(item, where, task)
    if not any(k in item for k in _RANGES):
        raise TaskError(f"{where}: give at least one of {', '.join(_RANGES)}")
    for key in _RANGES:
        if key in item:
            item[key] = pair(item[key], f"{where}.{key}", -360, 360)


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    k = built_phase(nlp, "constraints", item)
    name = item["name"]
    keys = nlp.structural_fn(f"constraints.{name}.keys",
                             lambda t: sorted(key for key in _RANGES if key in entry(t, "constraints", name)))
    q = tr.phases[k].nodes[-1].q
    rows, lo, hi = [], [], []
    for key in keys:
        for idx in _RANGES[key]:
            rows.append(q[idx])
            lo.append((key, 0))
            hi.append((key, 1))
    nlp.constrain(f"{name}[{k}]", ca.vertcat(*rows),
                  lb=lambda t: [np.radians(entry(t, "constraints", name)[a][b]) for a, b in lo],
                  ub=lambda t: [np.radians(entry(t, "constraints", name)[a][b]) for a, b in hi])
