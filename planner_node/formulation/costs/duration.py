"""Prefer short (weight > 0) motions: ``weight · Σ T_p`` [s]."""
from __future__ import annotations

from planner_node.errors import check_keys, num
from planner_node.formulation.entries import weight
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"weight"})
    item["weight"] = num(item.get("weight", 1.0), f"{where}.weight", -1e6, 1e6)


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    nlp.cost(item["name"], weight(nlp, item, "weight", 1.0) * sum(ph.T for ph in tr.phases))
