"""GRF bounds and friction cone (Table 3: F_x ∈ [−30, 30] N, F_z ∈ [0, 30] N, |F_x| ≤ μ F_z).

On ``grf_samples``: for the proposed method these are the Bézier control points, so by the
convex-hull property the bounds and the (convex) cone hold on the whole curve, not only at the
nodes (beyond the paper, which bounds node values); the box part is already a variable bound
there. With ``bounds.grf.on: nodes`` (and for the reference formulations) the node values are
constrained instead, as in the paper.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription


def validate(item: dict, where: str, task: dict) -> None:  # pragma: no cover - base piece
    pass


def build(nlp: NlpBuilder, tr: Transcription, item: dict | None = None) -> None:
    on_nodes = nlp.structural("bounds.grf.on") == "nodes" or tr.formulation != "proposed"
    mu = nlp.shared_parameter("friction", 1, lambda t: t["bounds"]["grf"]["friction"])
    for ph in tr.phases:
        for f in ph.stance:
            samples = ph.grf_nodes[f] if on_nodes else ph.grf_samples[f]
            fx = ca.vertcat(*[s[0] for s in samples])
            fz = ca.vertcat(*[s[1] for s in samples])
            nlp.constrain(f"friction_cone[{ph.index}].{f}", ca.vertcat(fx - mu * fz, -fx - mu * fz),
                          lb=-np.inf, ub=0.0)
            if on_nodes and tr.formulation == "proposed":
                n = fx.numel()
                nlp.constrain(f"grf_box[{ph.index}].{f}", ca.vertcat(fx, fz),
                              lb=lambda t, n=n: np.r_[np.full(n, t["bounds"]["grf"]["fx"][0]),
                                                      np.full(n, t["bounds"]["grf"]["fz"][0])],
                              ub=lambda t, n=n: np.r_[np.full(n, t["bounds"]["grf"]["fx"][1]),
                                                      np.full(n, t["bounds"]["grf"]["fz"][1])])
