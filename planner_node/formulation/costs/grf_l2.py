"""GRF regularization (paper eq. 36), weights ``weight_fx`` and ``weight_fz`` (1 and 0.6 in the paper).

``mode: integral`` (default): ``∫ (w_x F_x² + w_z F_z²) dt`` over every stance foot — the
integral of each formulation's own force profile: exact for the proposed method's Bézier GRFs
(the definite integral of the product curve) and ``h Σ_i F[i]²`` for the references, whose GRFs
are held constant between nodes.

``mode: sum``: eq. 36 as printed, ``Σ_i w_x F_x[i]² + w_z F_z[i]²`` over the nodes. With a free
duration this sum does not depend on time, and for the stand-up its minimum is a motion that
first squats deep (joints at their bounds) so the node forces can stay below the weight
(``docs/reproduce.md``); hence the integral is the default.
"""
from __future__ import annotations

import casadi as ca

from bezier_leap import bezier
from planner_node.errors import TaskError, check_keys, num
from planner_node.formulation.entries import entry, weight
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription

MODES = ("integral", "sum")


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"weight_fx", "weight_fz", "mode"})
    item["weight_fx"] = num(item.get("weight_fx", 1.0), f"{where}.weight_fx", 0.0, 1e6)
    item["weight_fz"] = num(item.get("weight_fz", 0.6), f"{where}.weight_fz", 0.0, 1e6)
    item.setdefault("mode", "integral")
    if item["mode"] not in MODES:
        raise TaskError(f"{where}.mode: expected one of {', '.join(MODES)}, got {item['mode']!r}")


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    wx, wz = weight(nlp, item, "weight_fx", 1.0), weight(nlp, item, "weight_fz", 0.6)
    mode = nlp.structural_fn(f"costs.{item['name']}.mode",
                             lambda t: entry(t, "costs", item["name"])["mode"])
    total = 0
    for ph in tr.phases:
        for f in ph.stance:
            if mode == "integral" and tr.formulation == "proposed":
                fx, fz = ph.grf_coeffs[f]
                total += wx * bezier.definite_integral(bezier.product(fx, fx), ph.T)
                total += wz * bezier.definite_integral(bezier.product(fz, fz), ph.T)
            elif mode == "integral":
                h = ph.T / (len(ph.nodes) - 1)
                for fx, fz in ph.grf_nodes[f][:-1]:  # held over [t_i, t_i+1)
                    total += h * (wx * fx ** 2 + wz * fz ** 2)
            else:
                for fx, fz in ph.grf_nodes[f]:
                    total += wx * fx ** 2 + wz * fz ** 2
    nlp.cost(item["name"], ca.SX(total))
