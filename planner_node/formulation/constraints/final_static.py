"""End a stance phase (default: the last) in static balance: the GRFs at the end sum to the
weight, without horizontal force or moment about the CoM — so holding the final GRFs keeps the
robot still (beyond Table 3; useful for execution)."""
from __future__ import annotations

import casadi as ca

from planner_node.errors import TaskError, check_keys, phase_index
from planner_node.formulation.entries import built_phase
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"phase"})
    k = phase_index(item, where, task)
    if task["phases"][k]["type"] == "aerial":
        raise TaskError(f"{where}.phase: phase {k} is aerial; static balance needs a stance phase")


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    k = built_phase(nlp, "constraints", item)
    ph = tr.phases[k]
    r = ph.com_end
    fx = sum(ph.grf_nodes[f][-1][0] for f in ph.stance)
    fz = sum(ph.grf_nodes[f][-1][1] for f in ph.stance)
    moment = sum((ph.contacts[f][0] - r[0]) * ph.grf_nodes[f][-1][1]
                 - (ph.contacts[f][1] - r[1]) * ph.grf_nodes[f][-1][0]
                 for f in ph.stance)
    nlp.constrain(f"{item['name']}[{k}]", ca.vertcat(fx, fz - tr.mass * tr.model.gravity, moment))
