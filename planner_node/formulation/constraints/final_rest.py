"""End a phase (default: the last) at rest: linear and angular centroidal momentum zero. With the
contact constraints this stops every joint too (the node velocities are determined by the
momentum when the feet are held). For the proposed method the momentum is the closed form."""
from __future__ import annotations

import casadi as ca

from planner_node.formulation.constraints._common import built_phase, check_keys, phase_index


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"phase"})
    phase_index(item, where, task)


def build(nlp, tr, item: dict) -> None:
    k = built_phase(nlp, "constraints", item)
    ph = tr.phases[k]
    nlp.constrain(f"{item['name']}[{k}]", ca.vertcat(ph.l_end, ph.k_end))
    if tr.formulation != "proposed":
        # the references have no closed-form momentum: stop the last node's velocities directly
        nlp.constrain(f"{item['name']}_velocity[{k}]", ph.nodes[-1].dq[2:])
