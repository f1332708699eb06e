"""CoM target at the end of a phase (default: the last): ``x`` [m] a number, ``"initial"``
(x_com(t_f) = x_com(t_0), Table 3) or null (free); ``z`` [m] a number, a range ``[lower, upper]``
or null (free). For the proposed method this is the closed-form CoM the GRFs produce."""
from __future__ import annotations

import casadi as ca

from bezier_leap.robot_params import load_robot_params
from planner_node.errors import TaskError, check_keys, num, pair, phase_index
from planner_node.formulation.entries import built_phase, entry
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription


def validate(item: dict, where: str, task: dict) -> None:
    check_keys(item, where, {"phase", "x", "z"})
    phase_index(item, where, task)
    x = item.get("x", "initial")
    if x != "initial" and x is not None:
        num(x, f"{where}.x", -100, 100)
    z = item.get("z")
    if z is not None:
        if isinstance(z, list):
            z = item["z"] = pair(z, f"{where}.z", 0.0, 100.0)
            lowest = z[0]
        else:
            lowest = z = num(z, f"{where}.z", 0.0, 100.0)
        k = phase_index(item, where, task)
        if task["phases"][k]["type"] != "aerial":
            # with a foot on the ground no hip is higher than the leg length and every link CoM
            # is below a hip or between the hips: a higher CoM is unreachable — say which bound
            p = load_robot_params()
            reach = p.thigh.length + p.shank.length
            if lowest >= reach:
                raise TaskError(f"{where}.z: {lowest} m is unreachable: with a foot on the ground the CoM "
                                f"stays below the leg reach (thigh + shank = {reach:.3f} m)")
    if x is None and z is None:
        raise TaskError(f"{where}: give x and/or z")
    item["x"] = x


def build(nlp: NlpBuilder, tr: Transcription, item: dict) -> None:
    k = built_phase(nlp, "constraints", item)
    name = item["name"]
    com = tr.phases[k].com_end
    x = nlp.structural_fn(f"constraints.{name}.x?", lambda t: _kind(entry(t, "constraints", name).get("x")))
    z_kind = nlp.structural_fn(f"constraints.{name}.z?", lambda t: _zkind(entry(t, "constraints", name).get("z")))
    rows = []
    if x == "initial":
        rows.append(com[0] - tr.x_origin)
    elif x == "value":
        rows.append(com[0] - nlp.parameter(f"{name}.x", 1, lambda t: entry(t, "constraints", name)["x"]))
    if z_kind == "value":
        rows.append(com[1] - nlp.parameter(f"{name}.z", 1, lambda t: entry(t, "constraints", name)["z"]))
    nlp.constrain(f"{name}[{k}]", ca.vertcat(*rows))
    if z_kind == "range":
        nlp.constrain(f"{name}_z_range[{k}]", com[1],
                      lb=lambda t: entry(t, "constraints", name)["z"][0],
                      ub=lambda t: entry(t, "constraints", name)["z"][1])


def _zkind(z):
    return None if z is None else ("range" if isinstance(z, list) else "value")


def _kind(x):
    return x if x in ("initial", None) else "value"
