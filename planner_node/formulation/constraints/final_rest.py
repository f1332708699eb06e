"""End a phase (default: the last) at rest: linear and angular centroidal momentum zero and the
swing joints stopped (the last two control points of each swing curve equal). With the contact
constraints this stops every joint (the stance velocities are determined by the momentum and
the swing velocities when the feet are held). For the proposed method the momentum is the
closed form."""
from __future__ import annotations

import casadi as ca

from planner_node.errors import check_keys, phase_index
from planner_node.formulation.entries import built_phase
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"phase"})
    phase_index(item, where, task)


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    k = built_phase(nlp, "constraints", item)
    ph = tr.phases[k]
    nlp.constrain(f"{item['name']}[{k}]", ca.vertcat(ph.l_end, ph.k_end))
    if ph.swing:
        nlp.constrain(f"{item['name']}_swing[{k}]", ca.vertcat(*[b[-1] - b[-2] for b in ph.swing.values()]))
    if tr.formulation != "proposed":
        # the references have no closed-form momentum: stop the last node's velocities directly
        nlp.constrain(f"{item['name']}_velocity[{k}]", ph.nodes[-1].dq[2:])
