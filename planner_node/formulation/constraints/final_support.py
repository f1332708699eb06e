"""Keep both feet of a double-stance phase (default: the last) loaded: every stance foot's vertical
GRF at least ``min_share`` (default 0.3) of the weight m g — at the phase's end, or with
``whole_phase: true`` over the whole phase (on the Bézier control points, so on the whole curve).
A cost that rewards travel otherwise ends the motion with the CoM above the front foot and the
hind foot nearly unloaded: at rest in the model, but a foot that carries almost nothing lifts at
the first pitch error, and the robot tips over the other (beyond Table 3; useful for execution)."""
from __future__ import annotations

import casadi as ca
import numpy as np

from planner_node.errors import TaskError, check_keys, num, phase_index
from planner_node.formulation.entries import built_phase, entry
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription

DEFAULT_MIN_SHARE = 0.3


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"phase", "min_share", "whole_phase"})
    k = phase_index(item, where, task)
    if task["phases"][k]["type"] != "double_stance":
        raise TaskError(f"{where}.phase: phase {k} is {task['phases'][k]['type']}; a weight share between "
                        f"the feet needs a double_stance phase")
    whole = item.setdefault("whole_phase", False)
    if not isinstance(whole, bool):
        raise TaskError(f"{where}.whole_phase: expected true or false, got {whole!r}")
    item["min_share"] = num(item.get("min_share", DEFAULT_MIN_SHARE), f"{where}.min_share", 0.0, 0.5)


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    k = built_phase(nlp, "constraints", item)
    ph = tr.phases[k]
    name = item["name"]
    weight = tr.mass * tr.model.gravity
    whole = nlp.structural_fn(f"constraints.{name}.whole_phase",
                              lambda t: bool(entry(t, "constraints", name).get("whole_phase", False)))
    for f in ph.stance:
        # whole phase: the control points, which bound the whole curve (convex hull); else the end value
        rows = ca.vertcat(*[s[1] for s in ph.grf_samples[f]]) if whole else ph.grf_nodes[f][-1][1]
        n = rows.numel()
        nlp.constrain(f"{name}[{k}].{f}", rows,
                      lb=lambda t, n=n: np.full(n, entry(t, "constraints", name)["min_share"] * weight),
                      ub=np.full(n, np.inf))
