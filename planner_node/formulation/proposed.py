"""The paper's formulation (§2–3, eq. 28–32): closed-form centroidal momentum from Bézier GRFs.

Per phase of duration ``T`` (a decision variable within its bounds):

* each stance foot's GRF ``(F_x, F_z)`` is a degree-M Bézier curve (decision variables: its
  control points);
* closed form (DESIGN.md §1, corrected Φ): ``l = ∫(ΣF − m g)`` (degree M+1) from the phase's
  initial momentum, the CoM ``r = ∫ l/m`` (degree M+2), ``k̇ = Σ (c_i − r) × F_i`` (Bézier
  products, degree 2M+2) and ``k = ∫ k̇`` (degree 2M+3). The aerial phase is the same with no
  feet: ballistic CoM, constant ``k``. Each phase starts from the previous phase's closed-form
  end values (plus the impact impulse at a touchdown), so the CoM and the centroidal momentum
  are exact polynomials over the whole motion — no integration error between nodes;
* each swing joint is a Bézier curve (decision variables: its control points);
* at N equidistant nodes the *stance states* (torso angle and the joints of the legs in
  contact) and their velocities are decision variables. The torso angle is integrated node to
  node with forward Euler (paper eq. 29b; optionally trapezoidal). The CoM at the nodes is the
  closed-form CoM — the constrained states of Table 2 computed in closed form instead of by
  Euler, so the plan's node CoM *is* the CoM the GRFs produce — and the stance-leg joints follow
  from the contact points ("geometric approaches", paper §2.2.2: ``foot(q_i) = c``), so the feet do
  not drift. ``constrained_states: euler`` instead integrates all stance states with Euler as in
  eq. 18/29a (the feet then drift by the Euler error). The contact constraint ``J q̇ = 0`` holds at
  every node (eq. 14/15), and the CM equality (29c) ``h_closed(t_i) = A_G(q_i) q̇_i``: with the CoM
  as base its linear rows are ``l = m ṙ`` and hold by construction, so the angular row is imposed;
* transitions (eq. 32): lift-off is continuous (the node at the boundary is shared by both
  phases; the new swing curves start at the joint state), touchdown applies the inelastic
  impact map (eq. 19–20, with the right-hand side ``D q̇⁻``) with the impulse as a variable,
  and the next phase starts from the impacted momentum.

Node 0 of every phase is determined by what came before (the initial state, the previous phase's
last node, or the impact map), so its node constraints are not repeated — repeating them would
add linearly dependent equalities.
"""
from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from bezier_leap import bezier
from bezier_leap.plan import STANCE_FEET
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import (
    FOOT_JOINTS,
    JOINT_INDEX,
    NodeState,
    PhaseTranscript,
    Transcription,
    at_nodes,
    phase_contacts,
    stance_coordinates,
)


def bezier_degrees(nlp: NlpBuilder, k: int) -> tuple[int, int]:
    """(GRF degree, swing degree) of phase k, recorded as structure."""
    return (
        nlp.structural_fn(f"phases.{k}.grf_degree", lambda t, k=k: t["phases"][k].get("grf_degree", t["grf_degree"])),
        nlp.structural_fn(f"phases.{k}.swing_degree", lambda t, k=k: t["phases"][k].get("swing_degree", t["swing_degree"])),
    )


def open_phase(nlp: NlpBuilder, types: list[str], k: int, t_start: Any) -> tuple[PhaseTranscript, int]:
    """Phase k's transcript (type, duration variable, start time, landing foot) and its number of
    nodes, recorded as structure; shared by every formulation."""
    N = nlp.structural_fn(f"phases.{k}.nodes", lambda t, k=k: t["phases"][k].get("nodes", t["nodes"]))
    lands = landing_foot(types, k, nlp.structural(f"phases.{k}.lands"))
    return PhaseTranscript(index=k, type=types[k], T=duration_variable(nlp, k), t0=t_start, lands=lands), N


def initial_state_parameters(nlp: NlpBuilder, model: Any) -> tuple[ca.SX, ca.SX]:
    from planner_node.initial import initial_state

    q0 = nlp.parameter("q0", 7, lambda task: initial_state(task, model)[0])
    dq0 = nlp.parameter("dq0", 7, lambda task: initial_state(task, model)[1])
    return q0, dq0


def landing_foot(types: list[str], k: int, lands: str | None) -> str | None:
    """The foot that touches down at the end of phase k: the contact the next phase adds (None if
    it adds none); after the last phase, the task's ``lands``."""
    if k + 1 < len(types):
        new = [f for f in STANCE_FEET[types[k + 1]] if f not in STANCE_FEET[types[k]]]
        return new[0] if new else None
    return lands


def duration_variable(nlp: NlpBuilder, k: int) -> ca.SX:
    return nlp.variable(f"T[{k}]", 1,
                        lb=lambda t, k=k: t["phases"][k]["duration"]["min"],
                        ub=lambda t, k=k: t["phases"][k]["duration"]["max"],
                        guess=lambda t, k=k: t["phases"][k]["duration"]["guess"])


def _joint_range(model: Any, idx: int) -> tuple[float, float]:
    p = model.params
    return p.hip_range if idx in (3, 5) else p.knee_range


def coordinate_bounds(model: Any, indices: tuple[int, ...]) -> tuple[Any, Any]:
    """Bounds of the body coordinates ``indices`` (torso from the task, joints from the model)."""
    def lb(task):
        return [np.radians(task["bounds"]["torso_deg"][0]) if i == 2 else _joint_range(model, i)[0] for i in indices]

    def ub(task):
        return [np.radians(task["bounds"]["torso_deg"][1]) if i == 2 else _joint_range(model, i)[1] for i in indices]
    return lb, ub


def build(nlp: NlpBuilder, model: Any) -> Transcription:
    types = nlp.structural_fn("phase_types", lambda t: [p["type"] for p in t["phases"]])
    n_phases = len(types)
    scheme = nlp.structural("integrator")
    geometric = nlp.structural("constrained_states") == "geometric"
    m, g = model.mass, model.gravity
    q0, dq0 = initial_state_parameters(nlp, model)
    tr = Transcription("proposed", model, q0, dq0)
    vmax = lambda t: t["bounds"]["joint_velocity"]  # noqa: E731
    vmax_p = nlp.shared_parameter("joint_velocity", 1, vmax)

    from planner_node.initial import initial_state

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
            k0 = ca.mtimes(model.centroidal_matrix(q0)[0, :], dq0)
            contacts, _ = phase_contacts(model, ph, None, q0)
        else:
            last = prev.nodes[-1]
            q_first = last.q
            com0, l0, k0 = prev.com_end, prev.l_end, prev.k_end
            contacts, new_feet = phase_contacts(model, ph, prev, q_first)
            if new_feet:
                # touchdown: inelastic impact (eq. 19-20) of the new feet, the old ones held
                dq_first, l0, k0 = _impact(nlp, model, ph, q_first, last.dq, l0, k0, contacts, new_feet)
            else:
                dq_first = last.dq
        ph.contacts = contacts

        # ---- GRF Bézier curves and the closed-form CM --------------------------------------
        fx_tot, fz_tot = ca.SX.zeros(1, 1), ca.SX.zeros(1, 1)  # degree-0 zero curves
        for f in ph.stance:
            fx = nlp.variable(f"grf[{k}].{f}.fx", M + 1, lb=_grf_bound("fx", 0), ub=_grf_bound("fx", 1),
                              guess=0.0)
            fz = nlp.variable(f"grf[{k}].{f}.fz", M + 1, lb=_grf_bound("fz", 0), ub=_grf_bound("fz", 1),
                              guess=lambda t, n=len(ph.stance): m * g / n)
            ph.grf_coeffs[f] = (fx, fz)
            ph.grf_samples[f] = [(fx[j], fz[j]) for j in range(M + 1)]
            fxn, fzn = at_nodes(fx, N), at_nodes(fz, N)
            ph.grf_nodes[f] = [(fxn[i], fzn[i]) for i in range(N)]
            fx_tot = bezier.add(fx_tot, fx)
            fz_tot = bezier.add(fz_tot, fz)
        fz_tot = fz_tot - m * g  # a constant shifts every control point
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
            lo, hi = _joint_range(model, idx)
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
                qs = nlp.variable(f"q[{k}][{i}]", len(st), lb=lb_st, ub=ub_st,
                                  guess=lambda t, st=st: q0_num(t)[list(st)])
                dqs = nlp.variable(f"dq[{k}][{i}]", len(st), lb=lambda t: -vmax(t), ub=vmax)
                for a, idx in enumerate(st):
                    q_i[idx], dq_i[idx] = qs[a], dqs[a]
            q_i, dq_i = ca.vertcat(*q_i), ca.vertcat(*dq_i)
            if i > 0:
                prev_node = nodes[-1]
                # integrated coordinates: with geometric constrained states only the torso angle
                # (the stance-leg joints follow from the contact points), else all stance states
                integ = [2] if geometric else list(st)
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
                nlp.constrain(f"cm_equality[{k}][{i}]", ca.mtimes(model.centroidal_matrix(q_i)[0, :], dq_i) - k_n[i])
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


def _impact(nlp: NlpBuilder, model: Any, ph: PhaseTranscript, q: ca.SX, dq_minus: ca.SX, l_minus: ca.SX,
            k_minus: ca.SX, contacts: dict[str, ca.SX], new_feet: list[str]):
    """Touchdown of ``new_feet`` at the start of phase ``ph``: returns (dq⁺, l⁺, k⁺).

    Variables: the post-impact body velocities and the impulse Λ of every foot in contact after
    the impact (feet already in stance may take an impulse too). With the CoM as base the mass
    matrix is block diagonal (m I₂ for the CoM), so the impact map's CoM rows say
    ``l⁺ = l⁻ + ΣΛ`` and its body rows ``D_bb (q̇_b⁺ − q̇_b⁻) = Σ J_bᵀ Λ``; the feet in contact stop:
    ``J q̇⁺ = 0``. The angular momentum changes by ``Σ (c − r) × Λ``.
    """
    k = ph.index
    m = model.mass
    dqb = nlp.variable(f"dq_impact[{k}]", 5, lb=lambda t: -t["bounds"]["joint_velocity"] * 3,
                       ub=lambda t: t["bounds"]["joint_velocity"] * 3)
    impulses = {}
    for f in ph.stance:
        lam = nlp.variable(f"impulse[{k}].{f}", 2, lb=[-np.inf, 0.0], ub=[np.inf, np.inf])
        impulses[f] = lam
        mu = nlp.shared_parameter("friction", 1, lambda t: t["bounds"]["grf"]["friction"])
        nlp.constrain(f"impulse_cone[{k}].{f}", ca.vertcat(lam[0] - mu * lam[1], -lam[0] - mu * lam[1]),
                      lb=-np.inf, ub=0.0)
    lam_sum = sum((impulses[f] for f in ph.stance), ca.SX.zeros(2))
    l_plus = l_minus + lam_sum
    r = q[0:2]
    k_plus = k_minus + sum((contacts[f][0] - r[0]) * impulses[f][1] - (contacts[f][1] - r[1]) * impulses[f][0]
                           for f in ph.stance)
    dq_plus = ca.vertcat(l_plus / m, dqb)
    D = model.mass_matrix(q)
    rhs = sum((ca.mtimes(model.foot_jacobian(q, f)[:, 2:].T, impulses[f]) for f in ph.stance), ca.SX.zeros(5))
    nlp.constrain(f"impact_map[{k}]", ca.mtimes(D[2:, 2:], dqb - dq_minus[2:]) - rhs)
    for f in ph.stance:
        nlp.constrain(f"impact_contact_velocity[{k}].{f}", ca.mtimes(model.foot_jacobian(q, f), dq_plus))
    for f in new_feet:
        # the foot arrives on the ground (z = 0) moving down
        nlp.constrain(f"touchdown_height[{k}].{f}", contacts[f][1])
        nlp.constrain(f"touchdown_descending[{k}].{f}", ca.mtimes(model.foot_jacobian(q, f)[1, :], dq_minus),
                      lb=-np.inf, ub=0.0)
    ph.impulse = impulses
    return dq_plus, l_plus, k_plus


__all__ = ["build", "FOOT_JOINTS"]
