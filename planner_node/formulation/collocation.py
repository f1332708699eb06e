"""The node transcription both references of the paper's §3.2 share (``cm_collocation``,
``full_body``): the full state and each stance foot's GRF at every node, forward Euler between
nodes, the transitions of the proposed method; the two references differ only in the dynamics
rows between two nodes (an :data:`IntervalDynamics`). :func:`plan_phases` turns a solved
reference phase into plan phases that carry its piecewise controls exactly (see
``docs/planner.md``).
"""
from __future__ import annotations

from typing import Any, Callable

import casadi as ca
import numpy as np

from bezier_leap.model import PlanarModel
from bezier_leap.plan import STANCE_FEET, Grf, Phase
from planner_node.errors import TaskError
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import (
    JOINT_INDEX,
    NodeState,
    PhaseTranscript,
    Transcription,
    coordinate_bounds,
    initial_state_parameters,
    open_phase,
    phase_contacts,
    touchdown_impact,
)
from planner_node.initial import initial_state

#: interval dynamics: (nlp, model, phase, i, node_i, node_i+1, {foot: F[i] (2x1)}, h) -> None
IntervalDynamics = Callable[[NlpBuilder, PlanarModel, PhaseTranscript, int, NodeState, NodeState, dict, Any], None]


def angular_momentum(model: PlanarModel, q: ca.SX, dq: ca.SX) -> ca.SX:
    """``k = A_k(q) q̇`` (the first row of ``A_G``)."""
    return ca.mtimes(model.centroidal_matrix(q)[0, :], dq)


def _grf_box(axis: str, n: int) -> tuple[Callable[[dict], np.ndarray], Callable[[dict], np.ndarray]]:
    """The box of Table 3 for ``n`` node values of one GRF component (``axis``: fx or fz)."""
    def lb(task):
        return np.full(n, task["bounds"]["grf"][axis][0])

    def ub(task):
        return np.full(n, task["bounds"]["grf"][axis][1])
    return lb, ub


def build_collocation(nlp: NlpBuilder, model: PlanarModel, name: str, interval: IntervalDynamics) -> Transcription:
    """The node transcription both references share (``name``: the formulation); ``interval``
    adds the dynamics rows between two nodes."""
    types = nlp.structural_fn("phase_types", lambda t: [p["type"] for p in t["phases"]])
    n_phases = len(types)
    scheme = nlp.structural("integrator")
    if scheme != "euler":
        eq = 34 if name == "cm_collocation" else 35
        raise TaskError(f"integrator: the {name} reference is forward Euler (paper eq. {eq}); got {scheme!r}")
    m, g = model.mass, model.gravity
    q0, dq0 = initial_state_parameters(nlp, model)
    tr = Transcription(name, model, q0, dq0)

    def vmax(t):
        return t["bounds"]["joint_velocity"]

    def q0_num(t):
        return initial_state(t, model)[0]

    lb_body, ub_body = coordinate_bounds(model, (2, 3, 4, 5, 6))

    def q_lb(t):
        return np.r_[-np.inf, -np.inf, lb_body(t)]

    def q_ub(t):
        return np.r_[np.inf, np.inf, ub_body(t)]

    def dq_lb(t):
        return np.r_[-np.inf, -np.inf, np.full(5, -vmax(t))]

    def dq_ub(t):
        return np.r_[np.inf, np.inf, np.full(5, vmax(t))]

    t_start: Any = 0.0
    prev: PhaseTranscript | None = None
    for k in range(n_phases):
        ph, N = open_phase(nlp, types, k, t_start)
        T, lands = ph.T, ph.lands
        s = np.linspace(0.0, 1.0, N)
        h = T / (N - 1)

        # ---- node 0: initial state, previous phase's last node, or the impact map -------------
        if prev is None:
            q_first, dq_first = q0, dq0
            contacts, _ = phase_contacts(model, ph, None, q0)
        else:
            last = prev.nodes[-1]
            q_first = last.q
            contacts, new_feet = phase_contacts(model, ph, prev, q_first)
            if new_feet:
                dq_first, _, _ = touchdown_impact(nlp, model, ph, q_first, last.dq, m * last.dq[0:2],
                                                  angular_momentum(model, q_first, last.dq), contacts, new_feet)
                # the swing joints leave the impact within the velocity bound (as the proposed
                # method's swing curves, whose first derivative point is bounded)
                sw = [JOINT_INDEX[j] for j in ph.swing_joints]
                if sw:
                    vmax_p = nlp.shared_parameter("joint_velocity", 1, vmax)
                    v = ca.vertcat(*[dq_first[i] for i in sw])
                    nlp.constrain(f"impact_swing_velocity[{k}]", ca.vertcat(v - vmax_p, -v - vmax_p),
                                  lb=-np.inf, ub=0.0)
            else:
                dq_first = last.dq
        ph.contacts = contacts

        # ---- node GRFs (box of Table 3 as variable bounds; the cone is grf_limits) -----------
        for f in ph.stance:
            lbx, ubx = _grf_box("fx", N)
            lbz, ubz = _grf_box("fz", N)
            fx = nlp.variable(f"grf[{k}].{f}.fx", N, lb=lbx, ub=ubx, guess=0.0)
            fz = nlp.variable(f"grf[{k}].{f}.fz", N, lb=lbz, ub=ubz,
                              guess=lambda t, n=len(ph.stance): m * g / n)  # noqa: B008 - binds the foot count now
            ph.grf_nodes[f] = [(fx[i], fz[i]) for i in range(N)]
        ph.grf_samples = ph.grf_nodes

        # ---- nodes and the dynamics between them ---------------------------------------------
        nodes = [NodeState(t=t_start, q=q_first, dq=dq_first)]
        for i in range(1, N):
            q_i = nlp.variable(f"q[{k}][{i}]", 7, lb=q_lb, ub=q_ub, guess=q0_num)
            dq_i = nlp.variable(f"dq[{k}][{i}]", 7, lb=dq_lb, ub=dq_ub, guess=0.0)
            node = NodeState(t=t_start + s[i] * T, q=q_i, dq=dq_i)
            a = nodes[-1]
            nlp.constrain(f"integration[{k}][{i}]", q_i - a.q - h * a.dq)  # eq. 34a / 35a
            forces = {f: ca.vertcat(*ph.grf_nodes[f][i - 1]) for f in ph.stance}
            interval(nlp, model, ph, i - 1, a, node, forces, h)
            for f in ph.stance:  # J q̇ = 0
                nlp.constrain(f"contact_velocity[{k}][{i}].{f}", ca.mtimes(model.foot_jacobian(q_i, f), dq_i))
            nodes.append(node)
        ph.nodes = nodes

        # ---- lift-off / touchdown at the phase end (as in the proposed method) ---------------
        if k + 1 < n_phases:
            for f in ph.stance:
                if f not in STANCE_FEET[types[k + 1]]:
                    nlp.constrain(f"liftoff_force[{k}].{f}", ca.vertcat(*ph.grf_nodes[f][-1]))
        elif lands:
            qN, dqN = nodes[-1].q, nodes[-1].dq
            nlp.constrain(f"touchdown_height[{k}].{lands}", model.foot_position(qN, lands)[1])
            nlp.constrain(f"touchdown_descending[{k}].{lands}",
                          ca.mtimes(model.foot_jacobian(qN, lands)[1, :], dqN), lb=-np.inf, ub=0.0)

        last = nodes[-1]
        ph.com_end = last.q[0:2]
        ph.l_end = m * last.dq[0:2]
        ph.k_end = angular_momentum(model, last.q, last.dq)
        ph.export.update(
            rx=ca.vertcat(*[n.q[0] for n in nodes]), rz=ca.vertcat(*[n.q[1] for n in nodes]),
            lx=m * ca.vertcat(*[n.dq[0] for n in nodes]), lz=m * ca.vertcat(*[n.dq[1] for n in nodes]),
            k=ca.vertcat(*[angular_momentum(model, n.q, n.dq) for n in nodes]))
        tr.phases.append(ph)
        t_start = t_start + T
        prev = ph
    return tr


# --------------------------------------------------------------------------------------------
# solved reference phase -> plan phases


def export_expressions(ph: PhaseTranscript) -> dict[str, ca.SX]:
    """What the plan needs from a reference phase beyond the shared exports (see solver.py):
    the node GRFs (N x 2 per foot) and any per-interval controls the formulation keeps in
    ``ph.export`` besides the node CM (e.g. the full-body torques)."""
    out = {}
    for f, samples in ph.grf_nodes.items():
        out[f"grf_nodes.{f}"] = ca.horzcat(ca.vertcat(*[s[0] for s in samples]), ca.vertcat(*[s[1] for s in samples]))
    for key, e in ph.export.items():
        if key not in ("rx", "rz", "lx", "lz", "k") and not key.startswith("_"):
            out[f"x.{key}"] = e
    return out


def plan_phases(ph: PhaseTranscript, formulation: str, values: dict[str, np.ndarray], t0: float) -> list[Phase]:
    """A solved reference phase as N−1 consecutive plan phases of the same type, one per node
    interval, that represent the reference's piecewise controls *exactly*:

    * GRFs: degree-0 Bézier curves ``F[i]`` (the zero-order hold forward Euler integrates);
    * swing joints: degree-1 curves from ``q[i]`` to ``q[i+1]`` (the Euler-implied positions);
    * nodes: the interval's two end nodes;
    * ``extra.closed_form``: degree-1 curves through the node CoM, linear momentum (exact under
      the hold) and angular momentum — the reference's own trajectory between nodes;
    * ``extra.swing_ddq``: the constant swing-joint acceleration ``(q̇[i+1] − q̇[i]) / h`` the
      re-simulation applies (the velocity update of eq. 35b / the node velocities of eq. 34);
    * ``extra.grf_next``: the GRF at the next node (for a linear-interpolation variant);
    * ``extra.reference``: formulation, phase index, interval index, node count;
    * ``extra.tau`` (full body): the interval's joint torques τ[i] [N m];
    * the first interval carries the phase's touchdown impulse (``extra.impulse``).
    """
    k = ph.index
    T = float(values[f"{k}.T"].ravel()[0])
    q = values[f"{k}.q"]
    n = q.shape[0] // 7 if q.ndim == 1 else q.shape[0]
    q = q.reshape(n, 7)
    dq = values[f"{k}.dq"].reshape(n, 7)
    h = T / (n - 1)
    contacts = {f: values[f"{k}.contact.{f}"].ravel() for f in ph.stance}
    grf = {f: values[f"{k}.grf_nodes.{f}"].reshape(n, 2) for f in ph.stance}
    cf = {key: values[f"{k}.cf.{key}"].ravel() for key in ("rx", "rz", "lx", "lz", "k")}
    tau = values.get(f"{k}.x.tau")
    if tau is not None:
        tau = tau.reshape(n - 1, 4)
    out = []
    for i in range(n - 1):
        t_i = t0 + i * h
        extra: dict[str, Any] = {
            "closed_form": {key: [float(cf[key][i]), float(cf[key][i + 1])] for key in cf},
            "swing_ddq": {j: float((dq[i + 1, JOINT_INDEX[j]] - dq[i, JOINT_INDEX[j]]) / h) for j in ph.swing_joints},
            "grf_next": {f: grf[f][i + 1].tolist() for f in ph.stance},
            "reference": {"formulation": formulation, "phase": k, "interval": i, "nodes": n,
                          "interpolation": "zoh"},
        }
        if tau is not None:
            extra["tau"] = tau[i].tolist()
        if i == 0 and ph.impulse:
            extra["impulse"] = {f: values[f"{k}.impulse.{f}"].ravel().tolist() for f in ph.impulse}
        out.append(Phase(
            type=ph.type, t_start=t_i, duration=h, contacts=dict(contacts),
            grf={f: Grf(fx=np.array([grf[f][i, 0]]), fz=np.array([grf[f][i, 1]])) for f in ph.stance},
            swing={j: np.array([q[i, JOINT_INDEX[j]], q[i + 1, JOINT_INDEX[j]]]) for j in ph.swing_joints},
            node_t=np.array([t_i, t_i + h]), node_q=q[i:i + 2].copy(), node_dq=dq[i:i + 2].copy(),
            extra=extra))
    return out


__all__ = ["IntervalDynamics", "angular_momentum", "build_collocation", "export_expressions", "plan_phases"]
