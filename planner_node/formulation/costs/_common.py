"""Helpers for cost pieces."""
from __future__ import annotations

from typing import Any

from planner_node.formulation.constraints._common import entry


def weight(nlp: Any, item: dict, key: str, default: float) -> Any:
    """An NLP parameter holding ``item[key]`` (read from the task at solve time)."""
    name = item["name"]
    return nlp.parameter(f"{name}.{key}", 1,
                         lambda t: entry(t, "costs", name).get(key, default))
