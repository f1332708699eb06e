"""Reference 1 of the paper's §3.2 (eq. 34): centroidal-momentum dynamics with the GRF as a free
value at every node — no closed form, the CM is the forward-Euler integral of coarse node GRFs.

Per phase of duration ``T`` (a decision variable within its bounds, as in the proposed method)
with ``N`` equidistant nodes, ``h = T/(N−1)``:

* node variables: the full generalized state ``q[i]`` (7) and ``q̇[i]`` (7) for ``i ≥ 1`` (node 0
  is the initial state, the previous phase's last node, or the impact map — as in the proposed
  method, its node constraints are not repeated), and each stance foot's GRF ``F[i] = (F_x, F_z)``
  for ``i = 0 … N−1``;
* eq. 34a, forward Euler on **all seven** coordinates (CoM included): ``q[i+1] = q[i] + h q̇[i]``;
* eq. 34b, the CM from the GRFs equals the CM of the state, ``h_G(i, F) = A_G(q[i]) q̇[i]``, where
  ``h_G(i, F)`` is the forward-Euler integral of ``l̇ = ΣF − m g``, ``k̇ = Σ (c − r) × F``
  ("numerical integration of coarse GRF"). Because the equality holds at every node, the recursion
  ``h_G(i+1) = h_G(i) + h ḣ(i)`` is written on the node momenta directly::

      m (ṙ[i+1] − ṙ[i]) = h (ΣF[i] − m g e_z)                       (2 rows; l = m ṙ, CoM base)
      A_k(q[i+1]) q̇[i+1] − A_k(q[i]) q̇[i] = h Σ (c − r[i]) × F[i]     (1 row)

  which is the same set of equations without the auxiliary momentum variables;
* ``J(q[i]) q̇[i] = 0`` for the stance feet at every node (no position constraint: the feet drift
  by the Euler error, as in eq. 18/34a); the contact points are the feet's positions at the phase
  start;
* GRF box of Table 3 as bounds of the node values; the friction cone is the shared ``grf_limits``
  piece on the node values; joint and velocity bounds on the node values;
* transitions as in the proposed method: lift-off is continuous (the last node is shared) and the
  lifting foot's GRF at the last node is zero; touchdown applies the same inelastic impact map
  (:func:`planner_node.formulation.proposed._impact`) with the impulse as a variable, and the
  swing joints leave it within the velocity bound (as the proposed method's swing curves do).

Implied controls between nodes (used by the re-simulation and the plan): forward Euler applies
``F[i]`` on ``[t_i, t_{i+1})`` — **piecewise constant** (zero-order hold). That is the one
interpolation under which the Euler momentum update is exact (``l`` is then exactly piecewise
linear and matches the nodes); the CoM update ``r[i+1] = r[i] + h ṙ[i]`` is still first order —
that is the reference's integration error. ``F[N−1]`` (the GRF at the phase end) only enters the
bounds, costs, ``final_static`` and the lift-off condition.

The same machinery (:func:`build_collocation`) builds reference 2 (``full_body``); the two differ
only in the per-interval dynamics rows. :func:`plan_phases` turns a solved reference phase into
plan phases (see there).
"""
from __future__ import annotations

from typing import Any, Callable

import casadi as ca
import numpy as np

from bezier_leap.plan import STANCE_FEET, Grf, Phase
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.proposed import (
    _impact,
    coordinate_bounds,
    initial_state_parameters,
    open_phase,
)
from planner_node.formulation.transcription import JOINT_INDEX, NodeState, PhaseTranscript, Transcription, phase_contacts
from planner_node.tasks import TaskError

#: interval dynamics: (nlp, model, phase, i, node_i, node_i+1, {foot: F[i] (2x1)}, h) -> None
IntervalDynamics = Callable[[NlpBuilder, Any, PhaseTranscript, int, NodeState, NodeState, dict, Any], None]


def build(nlp: NlpBuilder, model: Any) -> Transcription:
    return build_collocation(nlp, model, "cm_collocation", cm_interval)


def cm_interval(nlp: NlpBuilder, model: Any, ph: PhaseTranscript, i: int, a: NodeState, b: NodeState,
                forces: dict[str, ca.SX], h: Any) -> None:
    """Eq. 34b between nodes i and i+1: forward-Euler CM dynamics on the node momenta."""
    m, g = model.mass, model.gravity
    fsum = sum(forces.values(), ca.SX.zeros(2))
    linear = m * (b.dq[0:2] - a.dq[0:2]) - h * (fsum - ca.vertcat(0.0, m * g))
    r = a.q[0:2]
    torque = sum(((ph.contacts[f][0] - r[0]) * F[1] - (ph.contacts[f][1] - r[1]) * F[0] for f, F in forces.items()),
                 ca.SX(0.0))
    angular = (angular_momentum(model, b.q, b.dq) - angular_momentum(model, a.q, a.dq)) - h * torque
    nlp.constrain(f"cm_dynamics[{ph.index}][{i + 1}]", ca.vertcat(linear, angular))


def angular_momentum(model: Any, q: Any, dq: Any) -> ca.SX:
    """``k = A_k(q) q̇`` (the first row of ``A_G``)."""
    return ca.mtimes(model.centroidal_matrix(q)[0, :], dq)


def _grf_box(axis: str, n: int):
    def lb(task):
        return np.full(n, task["bounds"]["grf"][axis][0])

    def ub(task):
        return np.full(n, task["bounds"]["grf"][axis][1])
    return lb, ub


def build_collocation(nlp: NlpBuilder, model: Any, name: str, interval: IntervalDynamics) -> Transcription:
    """The shared node transcription of both references; ``interval`` adds the dynamics rows."""
    from planner_node.initial import initial_state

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
                dq_first, _, _ = _impact(nlp, model, ph, q_first, last.dq, m * last.dq[0:2],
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
                              guess=lambda t, n=len(ph.stance): m * g / n)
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


__all__ = ["build", "build_collocation", "cm_interval", "plan_phases", "export_expressions", "angular_momentum"]
