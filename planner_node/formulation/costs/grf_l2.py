"""GRF regularization (paper eq. 36): ``Σ_i w_x F_x[i]² + w_z F_z[i]²`` over the nodes of every
stance foot, weights 1 and 0.6 in the paper. ``mode: integral`` instead integrates the squared
force over time, ``∫ (w_x F_x² + w_z F_z²) dt`` — exact for Bézier GRFs (∫ of a product curve)."""
from __future__ import annotations

import casadi as ca

from bezier_leap import bezier
from planner_node.formulation.constraints._common import check_keys
from planner_node.formulation.costs._common import weight
from planner_node.tasks import TaskError, num


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"weight_fx", "weight_fz", "mode"})
    item["weight_fx"] = num(item.get("weight_fx", 1.0), f"{where}.weight_fx", 0.0, 1e6)
    item["weight_fz"] = num(item.get("weight_fz", 0.6), f"{where}.weight_fz", 0.0, 1e6)
    item.setdefault("mode", "nodes")
    if item["mode"] not in ("nodes", "integral"):
        raise TaskError(f"{where}.mode: expected 'nodes' or 'integral', got {item['mode']!r}")
    if item["mode"] == "integral" and task["formulation"] != "proposed":
        raise TaskError(f"{where}.mode: 'integral' needs the proposed formulation's Bézier GRFs")


def build(nlp, tr, item: dict) -> None:
    wx, wz = weight(nlp, item, "weight_fx", 1.0), weight(nlp, item, "weight_fz", 0.6)
    mode = nlp.structural_fn(f"costs.{item['name']}.mode",
                             lambda t: next(e for e in t["costs"] if e["name"] == item["name"])["mode"])
    total = 0
    for ph in tr.phases:
        for f in ph.stance:
            if mode == "integral":
                fx, fz = ph.grf_coeffs[f]
                total += wx * bezier.definite_integral(bezier.product(fx, fx), ph.T)
                total += wz * bezier.definite_integral(bezier.product(fz, fz), ph.T)
            else:
                for fx, fz in ph.grf_nodes[f]:
                    total += wx * fx ** 2 + wz * fz ** 2
    nlp.cost(item["name"], ca.SX(total))
