"""Smooth swing legs: ``weight · Σ ∫ q̈_j² dt`` over every swing-joint Bézier curve [rad²/s³]
(exact: the integral of the squared second-derivative curve). Proposed formulation only."""
from __future__ import annotations

import casadi as ca

from bezier_leap import bezier
from planner_node.errors import TaskError, check_keys, num
from planner_node.formulation.entries import weight
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"weight"})
    item["weight"] = num(item.get("weight", 1e-4), f"{where}.weight", 0.0, 1e6)
    if task["formulation"] != "proposed":
        raise TaskError(f"{where}: swing Bézier curves exist only in the proposed formulation")


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    w = weight(nlp, item, "weight", 1e-4)
    total = 0
    for ph in tr.phases:
        for b in ph.swing.values():
            dd = bezier.derivative(bezier.derivative(b, ph.T), ph.T)
            total += bezier.definite_integral(bezier.product(dd, dd), ph.T)
    nlp.cost(item["name"], ca.SX(w * total))
