"""Cost pieces, one module each: ``validate(item, where, task)`` and ``build(nlp, tr, item)``
(adds ``nlp.cost(...)`` terms; weights are NLP parameters, so changing one needs no rebuild).
A new cost is one module here and one line in COSTS. No cost at all is the feasibility problem
of the paper's eq. 33."""
from __future__ import annotations

from types import ModuleType

from planner_node.formulation.costs import duration, grf_l2, swing_smoothness, travel_distance

COSTS: dict[str, ModuleType] = {
    "grf_l2": grf_l2,
    "travel_distance": travel_distance,
    "swing_smoothness": swing_smoothness,
    "duration": duration,
}
