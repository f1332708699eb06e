"""Maximize the distance travelled (paper §4): ``−weight · (x_com(end of phase) − x_com(0))``
[m], default phase: the last (for the leap, the touchdown)."""
from __future__ import annotations

from planner_node.errors import check_keys, num, phase_index
from planner_node.formulation.entries import built_phase, weight
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"weight", "phase"})
    phase_index(item, where, task)
    item["weight"] = num(item.get("weight", 1.0), f"{where}.weight", 0.0, 1e6)


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    k = built_phase(nlp, "costs", item)
    w = weight(nlp, item, "weight", 1.0)
    nlp.cost(item["name"], -w * (tr.phases[k].com_end[0] - tr.x_origin))
