"""Prefer short (weight > 0) motions: ``weight · Σ T_p`` [s]."""
from __future__ import annotations

from planner_node.formulation.constraints._common import check_keys
from planner_node.formulation.costs._common import weight
from planner_node.tasks import num


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"weight"})
    item["weight"] = num(item.get("weight", 1.0), f"{where}.weight", -1e6, 1e6)


def build(nlp, tr, item: dict) -> None:
    nlp.cost(item["name"], weight(nlp, item, "weight", 1.0) * sum(ph.T for ph in tr.phases))
