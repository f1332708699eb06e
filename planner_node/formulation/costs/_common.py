"""Helpers for cost pieces."""
from __future__ import annotations

from typing import Any


def weight(nlp: Any, item: dict, key: str, default: float) -> Any:
    """An NLP parameter holding ``item[key]`` (read from the task at solve time)."""
    name = item["name"]
    return nlp.parameter(f"{name}.{key}", 1,
                         lambda t: next(e for e in t["costs"] if e["name"] == name).get(key, default))
