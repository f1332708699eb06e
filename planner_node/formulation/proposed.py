"""The paper's formulation (§2–3, eq. 28–32): closed-form centroidal momentum from Bézier GRFs.

Per phase, each stance foot's GRF and each swing joint is a Bézier curve; the CoM and the
centroidal momentum are their closed-form integrals, exact between the nodes; at the nodes the
stance states are variables, tied to the closed form by the CM equality (29c); touchdowns apply
the impact map. The design notes: ``docs/planner.md`` ("The proposed formulation").
"""
from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from bezier_leap import bezier
from bezier_leap.model import PlanarModel
from bezier_leap.plan import STANCE_FEET
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import (
    JOINT_INDEX,
    NodeState,
    PhaseTranscript,
    Transcription,
    angular_momentum_row,
    coordinate_bounds,
    distance_origin,
    first_phase_contacts,
    first_step_bounds,
    initial_state_parameters,
    joint_range,
    open_phase,
    phase_contacts,
    stance_coordinates,
    start_feet,
    touchdown_impact,
)
from planner_node.backends import backend_of
from planner_node.initial import initial_state


def node_basis(n_nodes: int, degree: int) -> np.ndarray:
    """Bernstein basis of ``degree`` at the n_nodes equidistant normalized node times (N x d+1)."""
    s = np.linspace(0.0, 1.0, n_nodes)
    return np.vstack([bezier.bernstein_basis(degree, si) for si in s])


def at_nodes(coeffs: ca.SX, n_nodes: int) -> ca.SX:
    """Values of a Bézier curve (coefficients column) at the equidistant nodes (N x 1)."""
    return ca.mtimes(ca.DM(node_basis(n_nodes, coeffs.numel() - 1)), coeffs)


def bezier_degrees(nlp: NlpBuilder, k: int) -> tuple[int, int]:
    """(GRF degree, swing degree) of phase k, recorded as structure."""
    return (
        nlp.structural_fn(f"phases.{k}.grf_degree", lambda t, k=k: t["phases"][k].get("grf_degree", t["grf_degree"])),
        nlp.structural_fn(f"phases.{k}.swing_degree",
                          lambda t, k=k: t["phases"][k].get("swing_degree", t["swing_degree"])),
    )


def build(nlp: NlpBuilder, model: PlanarModel) -> Transcription:
    """The proposed formulation of the task in ``nlp`` (see ``docs/planner.md``)."""
    types = nlp.structural_fn("phase_types", lambda t: [p["type"] for p in t["phases"]])
    n_phases = len(types)
    scheme = nlp.structural("integrator")
    geometric = nlp.structural("constrained_states") == "geometric"
    lean = nlp.structural_fn("lean_graph", lambda t: backend_of(t).lean_graph)
    m, g = model.mass, model.gravity
    q0, dq0 = initial_state_parameters(nlp, model)
    tr = Transcription("proposed", model, q0, dq0)
    vmax = lambda t: t["bounds"]["joint_velocity"]  # noqa: E731
    vmax_p = nlp.shared_parameter("joint_velocity", 1, vmax)

    def q0_num(t):
        return initial_state(t, model)[0]

    t_start: Any = 0.0
    prev: PhaseTranscript | None = None
    for k in range(n_phases):
        ph, N = open_phase(nlp, types, k, t_start)
        ptype, T, lands = ph.type, ph.T, ph.lands
        M, Ms = bezier_degrees(nlp, k)
        s = np.linspace(0.0, 1.0, N)
        h = T / (N - 1)

        # ---- boundary state (node 0) and initial centroidal quantities -------------------------
        if prev is None:
            q_first, dq_first = q0, dq0
            com0, l0 = q0[0:2], m * dq0[0:2]
            k0 = angular_momentum_row(model, q0, dq0, lean)
            contacts = first_phase_contacts(nlp, model, ph, q0)
        else:
            last = prev.nodes[-1]
            q_first = last.q
            com0, l0, k0 = prev.com_end, prev.l_end, prev.k_end
            contacts, new_feet = phase_contacts(model, ph, prev, q_first)
            if new_feet:
                # touchdown: inelastic impact (eq. 19-20) of the new feet, the old ones held
                dq_first, l0, k0 = touchdown_impact(nlp, model, ph, q_first, last.dq, l0, k0, contacts, new_feet)
            else:
                dq_first = last.dq
        ph.contacts = contacts

        # ---- GRF Bézier curves and the closed-form CM --------------------------------------
        fx_tot, fz_tot = ca.SX.zeros(1, 1), ca.SX.zeros(1, 1)  # degree-0 zero curves
        for f in ph.stance:
            fx = nlp.variable(f"grf[{k}].{f}.fx", M + 1, lb=_grf_bound("fx", 0), ub=_grf_bound("fx", 1),
                              guess=0.0)
            fz = nlp.variable(f"grf[{k}].{f}.fz", M + 1, lb=_grf_bound("fz", 0), ub=_grf_bound("fz", 1),
                              guess=lambda t, n=len(ph.stance): m * g / n)  # noqa: B008 - binds the foot count now
            ph.grf_coeffs[f] = (fx, fz)
            ph.grf_samples[f] = [(fx[j], fz[j]) for j in range(M + 1)]
            fxn, fzn = at_nodes(fx, N), at_nodes(fz, N)
            ph.grf_nodes[f] = [(fxn[i], fzn[i]) for i in range(N)]
            fx_tot = bezier.add(fx_tot, fx)
            fz_tot = bezier.add(fz_tot, fz)
        fz_tot = fz_tot - m * g  # a constant shifts every control point
        # CoM acceleration over each node interval, (v_{i+1} − v_i)/h = (N−1)/m ∫_{s_i}^{s_{i+1}} ΣF ds:
        # the node velocities' difference without the earlier phases' momentum, which cancels
        impulse_x = at_nodes(bezier.integrate(fx_tot, 1.0, 0.0), N)
        impulse_z = at_nodes(bezier.integrate(fz_tot, 1.0, 0.0), N)
        ph.com_accel = [(N - 1) / m * ca.vertcat(impulse_x[i + 1] - impulse_x[i], impulse_z[i + 1] - impulse_z[i])
                        for i in range(N - 1)]
        lx = bezier.integrate(fx_tot, T, l0[0])
        lz = bezier.integrate(fz_tot, T, l0[1])
        rx = bezier.integrate(lx / m, T, com0[0])
        rz = bezier.integrate(lz / m, T, com0[1])
        kdot = ca.SX.zeros(1, 1)
        for f in ph.stance:
            fx, fz = ph.grf_coeffs[f]
            c = contacts[f]
            kdot = bezier.add(kdot, bezier.product(c[0] - rx, fz) - bezier.product(c[1] - rz, fx))
        kc = bezier.integrate(kdot, T, k0)
        ph.export.update(lx=lx, lz=lz, rx=rx, rz=rz, k=kc)
        ph.com_end = ca.vertcat(rx[-1], rz[-1])
        ph.l_end = ca.vertcat(lx[-1], lz[-1])
        ph.k_end = kc[-1]
        rx_n, rz_n = at_nodes(rx, N), at_nodes(rz, N)
        vx_n, vz_n = at_nodes(lx, N) / m, at_nodes(lz, N) / m
        k_n = at_nodes(kc, N)

        # ---- swing joints -------------------------------------------------------------------
        swing_q, swing_dq = {}, {}
        for j in ph.swing_joints:
            idx = JOINT_INDEX[j]
            lo, hi = joint_range(model, idx)
            b = nlp.variable(f"swing[{k}].{j}", Ms + 1, lb=lo, ub=hi,
                             guess=lambda t, idx=idx: q0_num(t)[idx])
            ph.swing[j] = b
            swing_q[idx] = at_nodes(b, N)
            swing_dq[idx] = at_nodes(bezier.derivative(b, T), N)
            # joint velocity on the whole curve: derivative control points within ±v_max
            db = Ms * (b[1:] - b[:-1])
            nlp.constrain(f"swing_velocity[{k}].{j}", ca.vertcat(db - vmax_p * T, -db - vmax_p * T),
                          lb=-np.inf, ub=0.0)
            # continuity with the state at the phase start (eq. 27 / after the impact map)
            nlp.constrain(f"swing_start[{k}].{j}", ca.vertcat(b[0] - q_first[idx], swing_dq[idx][0] - dq_first[idx]))

        # ---- nodes ---------------------------------------------------------------------------
        st = stance_coordinates(ptype)
        lb_st, ub_st = coordinate_bounds(model, st)
        # integrated coordinates: with geometric constrained states only the torso angle (the
        # stance-leg joints follow from the contact points), else all stance states
        integ = [2] if geometric else list(st)
        replan_first = k == 0 and start_feet(nlp) is not None and scheme != "trapezoidal"
        nodes: list[NodeState] = []
        for i in range(N):
            q_i = [None] * 7
            dq_i = [None] * 7
            q_i[0], q_i[1], dq_i[0], dq_i[1] = rx_n[i], rz_n[i], vx_n[i], vz_n[i]
            for idx in swing_q:
                q_i[idx], dq_i[idx] = swing_q[idx][i], swing_dq[idx][i]
            if i == 0:
                for idx in st:
                    q_i[idx], dq_i[idx] = q_first[idx], dq_first[idx]
            else:
                lb_i, ub_i = (first_step_bounds(lb_st, ub_st, st, integ, N) if replan_first and i == 1
                              else (lb_st, ub_st))
                qs = nlp.variable(f"q[{k}][{i}]", len(st), lb=lb_i, ub=ub_i,
                                  guess=lambda t, st=st: q0_num(t)[list(st)])
                dqs = nlp.variable(f"dq[{k}][{i}]", len(st), lb=lambda t: -vmax(t), ub=vmax)
                for a, idx in enumerate(st):
                    q_i[idx], dq_i[idx] = qs[a], dqs[a]
            q_i, dq_i = ca.vertcat(*q_i), ca.vertcat(*dq_i)
            if i > 0:
                prev_node = nodes[-1]
                qst, qst_prev = q_i[integ], prev_node.q[integ]
                if scheme == "trapezoidal":
                    step = 0.5 * h * (prev_node.dq[integ] + dq_i[integ])
                else:  # forward Euler, eq. 29a/b
                    step = h * prev_node.dq[integ]
                nlp.constrain(f"integration[{k}][{i}]", qst - qst_prev - step)
                if geometric:
                    for f in ph.stance:  # the stance feet stay on their contact points
                        nlp.constrain(f"contact_position[{k}][{i}].{f}", model.foot_position(q_i, f) - contacts[f])
                for f in ph.stance:  # J q̇ = 0 (eq. 14)
                    nlp.constrain(f"contact_velocity[{k}][{i}].{f}", ca.mtimes(model.foot_jacobian(q_i, f), dq_i))
                # CM equality (29c), angular row (the linear rows hold by construction)
                nlp.constrain(f"cm_equality[{k}][{i}]", angular_momentum_row(model, q_i, dq_i, lean) - k_n[i])
            nodes.append(NodeState(t=t_start + s[i] * T, q=q_i, dq=dq_i))
        ph.nodes = nodes

        # ---- lift-off: the GRF of a foot that leaves the ground goes to zero at the phase end --
        if k + 1 < n_phases:
            for f in ph.stance:
                if f not in STANCE_FEET[types[k + 1]]:
                    fx, fz = ph.grf_coeffs[f]
                    nlp.constrain(f"liftoff_force[{k}].{f}", ca.vertcat(fx[-1], fz[-1]))
        elif lands:
            # the plan ends at touchdown of `lands` (e.g. the leap): foot on the ground, moving down
            qN, dqN = nodes[-1].q, nodes[-1].dq
            nlp.constrain(f"touchdown_height[{k}].{lands}", model.foot_position(qN, lands)[1])
            nlp.constrain(f"touchdown_descending[{k}].{lands}",
                          ca.mtimes(model.foot_jacobian(qN, lands)[1, :], dqN), lb=-np.inf, ub=0.0)
        tr.phases.append(ph)
        t_start = t_start + T
        prev = ph
    distance_origin(nlp, tr)
    return tr


def _grf_bound(axis: str, side: int):
    """Bounds of the GRF control points: the box of Table 3 when bounds are on the control
    points (the whole curve then stays inside it: convex hull), none when only the nodes are
    bounded (the grf_limits piece then constrains the node values)."""
    def fn(task):
        grf = task["bounds"]["grf"]
        if grf["on"] != "control_points":
            return -np.inf if side == 0 else np.inf
        return grf[axis][side]
    return fn


__all__ = ["build", "bezier_degrees", "node_basis", "at_nodes"]
