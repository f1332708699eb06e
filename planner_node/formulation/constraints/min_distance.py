"""Travel at least ``distance`` [m] forward: CoM x at the end of a phase (default: the last)
minus the initial CoM x."""
from __future__ import annotations

import numpy as np

from planner_node.errors import check_keys, num, phase_index
from planner_node.formulation.entries import built_phase, entry
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"phase", "distance"})
    phase_index(item, where, task)
    item["distance"] = num(item.get("distance"), f"{where}.distance", -10, 10)


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    k = built_phase(nlp, "constraints", item)
    name = item["name"]
    d = nlp.parameter(f"{name}.distance", 1,
                      lambda t: entry(t, "constraints", name)["distance"])
    nlp.constrain(f"{name}[{k}]", tr.phases[k].com_end[0] - tr.x_origin - d, lb=0.0, ub=np.inf)
