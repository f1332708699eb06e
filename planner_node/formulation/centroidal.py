"""The centroidal angular momentum written for the lean graph (see :mod:`planner_node.backends`).

``k = A_k(q) q̇`` about the CoM does not depend on the CoM's position or velocity. The model's
``A_k`` row (:class:`bezier_leap.model.PlanarModel`) is built from world positions, whose CoM
terms cancel only numerically, so in the NLP every node's angular momentum would depend on the
closed-form CoM curve (every GRF coefficient). :func:`angular_momentum` is the same quantity
from the body angles and rates alone, with positions relative to the torso centre:

    k = Σ_i m_i p_i × ṗ_i − m c × ċ + Σ_i I_i ω_i,     c = Σ_i m_i p_i / m

(``p_i`` link CoM relative to the torso centre, ``ω_i`` the absolute link rate), which is
``Σ_i m_i (p_i − c) × (ṗ_i − ċ) + I_i ω_i`` expanded: fewer operations than the generic row,
and a Hessian that is a dense 10 x 10 block per node instead of one that couples the nodes
through the GRFs. The test suite checks it against the model.
"""
from __future__ import annotations

from typing import Any

import casadi as ca

from bezier_leap.model import PlanarModel


def _cross(a: tuple[Any, Any], b: tuple[Any, Any]) -> Any:
    return a[0] * b[1] - a[1] * b[0]


def angular_momentum(model: PlanarModel, q_body: ca.SX, dq_body: ca.SX) -> ca.SX:
    """``k`` [kg m²/s] from the body angles ``q_body`` = (q_tor, q_F1, q_F2, q_H1, q_H2) [rad]
    and their rates ``dq_body`` (5 each). Built once per model as a CasADi function: a call
    inlines it in one step instead of a few hundred Python operations per node."""
    fn = _FUNCTIONS.get(id(model))
    if fn is None or fn[0] is not model:
        qb, dqb = ca.SX.sym("q_b", 5), ca.SX.sym("dq_b", 5)
        fn = _FUNCTIONS[id(model)] = (model, ca.Function("angular_momentum", [qb, dqb],
                                                          [_angular_momentum(model, qb, dqb)]))
    return fn[1](q_body, dq_body)


#: id(model) -> (model, its angular-momentum function)
_FUNCTIONS: dict[int, tuple[PlanarModel, ca.Function]] = {}


def _angular_momentum(model: PlanarModel, q_body: ca.SX, dq_body: ca.SX) -> ca.SX:
    p = model.params
    l0, l1, l2 = p.l0, p.thigh.length, p.shank.length
    th, w = q_body[0], dq_body[0]
    ct, st = ca.cos(th), ca.sin(th)
    # (mass, inertia, position (x, z), velocity (x, z), absolute rate) per link
    links = [(p.torso.mass, p.torso.inertia, (0.0, 0.0), (0.0, 0.0), w)]
    for side, (i1, i2) in ((1.0, (1, 2)), (-1.0, (3, 4))):
        hip = (side * 0.5 * l0 * ct, side * 0.5 * l0 * st)
        hip_v = (-side * 0.5 * l0 * st * w, side * 0.5 * l0 * ct * w)
        a1, w1 = th + q_body[i1], w + dq_body[i1]
        c1, s1 = ca.cos(a1), ca.sin(a1)
        a2, w2 = a1 + q_body[i2], w1 + dq_body[i2]
        c2, s2 = ca.cos(a2), ca.sin(a2)
        thigh = (hip[0] + 0.5 * l1 * c1, hip[1] + 0.5 * l1 * s1)
        thigh_v = (hip_v[0] - 0.5 * l1 * s1 * w1, hip_v[1] + 0.5 * l1 * c1 * w1)
        knee = (hip[0] + l1 * c1, hip[1] + l1 * s1)
        knee_v = (hip_v[0] - l1 * s1 * w1, hip_v[1] + l1 * c1 * w1)
        shank = (knee[0] + 0.5 * l2 * c2, knee[1] + 0.5 * l2 * s2)
        shank_v = (knee_v[0] - 0.5 * l2 * s2 * w2, knee_v[1] + 0.5 * l2 * c2 * w2)
        links.append((p.thigh.mass, p.thigh.inertia, thigh, thigh_v, w1))
        links.append((p.shank.mass, p.shank.inertia, shank, shank_v, w2))
    m = model.mass
    k = 0.0
    cx = cz = vx = vz = 0.0
    for mass, inertia, pos, vel, rate in links:
        k = k + mass * _cross(pos, vel) + inertia * rate
        cx, cz = cx + mass * pos[0], cz + mass * pos[1]
        vx, vz = vx + mass * vel[0], vz + mass * vel[1]
    return k - (cx * vz - cz * vx) / m
