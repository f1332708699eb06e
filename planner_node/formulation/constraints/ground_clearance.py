"""No ground penetration (eq. 31): knees at every node stay at least ``bounds.knee_clearance``
above the ground (z = 0), and swing feet at every node after the phase start at least
``bounds.clearance``. A foot that just lifted off starts on the ground, so its first node is
exempt; a landing foot is exempt at its touchdown node (it must be on the ground there). A
re-plan's first node is the measured state, not a plan value, so its knees are not constrained
there either."""
from __future__ import annotations

import casadi as ca
import numpy as np

from bezier_leap.plan import FEET
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription, start_feet


def validate(item: dict, where: str, task: dict) -> None:  # pragma: no cover - base piece
    pass


def build(nlp: NlpBuilder, tr: Transcription, item: dict | None = None) -> None:
    model = tr.model
    clearance = nlp.shared_parameter("clearance", 1, lambda t: t["bounds"]["clearance"])
    knee_clearance = nlp.shared_parameter("knee_clearance", 1, lambda t: t["bounds"]["knee_clearance"])
    replan = start_feet(nlp) is not None
    for ph in tr.phases:
        knees, feet = [], []
        n = len(ph.nodes)
        for i, node in enumerate(ph.nodes):
            for f in FEET:
                if not (replan and ph.index == 0 and i == 0):
                    knees.append(model.knee_position(node.q, f)[1] - knee_clearance)
                if f not in ph.stance and i > 0 and not (ph.lands == f and i == n - 1):
                    feet.append(model.foot_position(node.q, f)[1] - clearance)
        nlp.constrain(f"knee_clearance[{ph.index}]", ca.vertcat(*knees), lb=0.0, ub=np.inf)
        if feet:
            nlp.constrain(f"swing_foot_clearance[{ph.index}]", ca.vertcat(*feet), lb=0.0, ub=np.inf)
