"""Measured states for re-plan tests and benchmarks: a plan's state at a time, perturbed.

:func:`plan_state` is a plan's state at an absolute time (the closed-form CoM and its
velocity, the swing curves, the node states of the other coordinates interpolated).
:func:`perturbed_state` adds seeded uniform errors (CoM ±1 cm, CoM velocity ±0.1 m/s, torso
±3°, joints ±2°, joint velocities ±0.5 rad/s by default) and then makes the state one a robot
can be in: the legs in contact are put back on their contact points (their joint angles by
inverse kinematics, their joint velocities from ``J q̇ = 0``), and a state with a foot or knee
below the ground is lifted onto it. In double stance the CoM and the torso fix both legs, so
their joint errors are replaced by what the contacts imply.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bezier_leap import bezier
from bezier_leap.model import PlanarModel
from bezier_leap.plan import FEET, LEG_JOINTS, Plan, Q_NAMES
from planner_node.formulation.transcription import joint_range


@dataclass(frozen=True)
class StatePerturbation:
    """Half-widths of the uniform errors added to a plan's state (a measured state for re-plan tests
    and benchmarks; the perturbed simulated world is :class:`bezier_leap.sim.perturbation.Perturbation`)."""

    com_m: float = 0.01
    com_velocity_mps: float = 0.1
    torso_rad: float = np.radians(3.0)
    joint_rad: float = np.radians(2.0)
    joint_velocity_radps: float = 0.5


def plan_state(model: PlanarModel, plan: Plan, t: float) -> tuple[np.ndarray, np.ndarray]:
    """The plan's state ``(q, dq)`` (7 each) at absolute time t [s]: the closed-form CoM, the
    swing curves, the other coordinates interpolated between the nodes and then the legs in
    contact put on their contact points (:func:`put_on_contacts`)."""
    mass, gravity = model.mass, model.gravity
    k = plan.phase_index_at(t)
    ph = plan.phases[k]
    tau = min(max(t - ph.t_start, 0.0), ph.duration)
    q = np.array([np.interp(t, ph.node_t, ph.node_q[:, j]) for j in range(7)])
    dq = np.array([np.interp(t, ph.node_t, ph.node_dq[:, j]) for j in range(7)])
    c = plan.com_curves(k, mass, gravity)
    q[0:2] = [bezier.evaluate(c["rx"], tau, ph.duration), bezier.evaluate(c["rz"], tau, ph.duration)]
    dq[0:2] = np.array([bezier.evaluate(c["lx"], tau, ph.duration), bezier.evaluate(c["lz"], tau, ph.duration)]) / mass
    for j, coeffs in ph.swing.items():
        i = Q_NAMES.index(j)
        q[i] = bezier.evaluate(coeffs, tau, ph.duration)
        dq[i] = bezier.evaluate(bezier.derivative(coeffs, ph.duration), tau, ph.duration)
    placed = put_on_contacts(model, q, dq, {f: np.asarray(c, dtype=float) for f, c in ph.contacts.items()})
    return placed if placed is not None else (q, dq)


def put_on_contacts(model: PlanarModel, q: np.ndarray, dq: np.ndarray, contacts: dict[str, np.ndarray],
                    iterations: int = 30) -> tuple[np.ndarray, np.ndarray] | None:
    """``q``, ``dq`` with the legs in ``contacts`` moved so that their feet are on their contact
    points and do not move: Newton on those legs' hips and knees (all together: with the CoM as
    base every joint moves every foot), then ``J q̇ = 0`` for their velocities. None if the legs
    cannot reach their points within their joint ranges."""
    if not contacts:
        return q.copy(), dq.copy()
    q, dq = q.copy(), dq.copy()
    feet = list(contacts)
    idx = [Q_NAMES.index(j) for f in feet for j in LEG_JOINTS[f]]
    other = [i for i in range(7) if i not in idx]
    target = np.concatenate([np.asarray(contacts[f], dtype=float) for f in feet])
    for _ in range(iterations):
        err = np.concatenate([model.foot_position_np(q, f) for f in feet]) - target
        if np.max(np.abs(err)) < 1e-12:
            break
        J = np.vstack([model.foot_jacobian_np(q, f) for f in feet])[:, idx]
        q[idx] -= np.linalg.solve(J, err)
    else:
        return None
    for i in idx:
        lo, hi = joint_range(model, i)
        if not lo <= q[i] <= hi:
            return None
    J = np.vstack([model.foot_jacobian_np(q, f) for f in feet])
    dq[idx] = np.linalg.solve(J[:, idx], -J[:, other] @ dq[other])
    return q, dq


def lift_above_ground(model: PlanarModel, q: np.ndarray, feet: tuple[str, ...]) -> np.ndarray:
    """``q`` raised so that no foot in ``feet`` and no knee is below the ground."""
    low = min(min(model.foot_position_np(q, f)[1] for f in feet) if feet else np.inf,
              min(model.knee_position_np(q, f)[1] for f in FEET))
    q = q.copy()
    if low < 0.0:
        q[1] -= low
    return q


def perturbed_state(model: PlanarModel, plan: Plan, t: float, rng: np.random.Generator,
                    size: StatePerturbation = StatePerturbation(), max_tries: int = 50
                    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """A perturbed, physically consistent state at plan time t: ``(q, dq, contacts)`` with the
    contact points of the current phase's stance feet (the plan's)."""
    ph = plan.phases[plan.phase_index_at(t)]
    q_nom, dq_nom = plan_state(model, plan, t)
    contacts = {f: np.asarray(c, dtype=float) for f, c in ph.contacts.items()}
    swing_feet = tuple(f for f in FEET if f not in ph.stance_feet)
    for _ in range(max_tries):
        dq_err = np.r_[rng.uniform(-1, 1, 2) * size.com_velocity_mps, rng.uniform(-1, 1, 5) * size.joint_velocity_radps]
        q_err = np.r_[rng.uniform(-1, 1, 2) * size.com_m, rng.uniform(-1, 1) * size.torso_rad,
                      rng.uniform(-1, 1, 4) * size.joint_rad]
        q, dq = q_nom + q_err, dq_nom + dq_err
        for i in range(3, 7):
            lo, hi = joint_range(model, i)
            q[i] = min(max(q[i], lo), hi)
        placed = put_on_contacts(model, q, dq, contacts)
        if placed is None:
            continue
        q, dq = placed
        if ph.stance_feet:
            # the feet in contact carry the robot: a knee or swing foot below the ground is a
            # posture the robot cannot be in; draw again
            if any(model.knee_position_np(q, f)[1] < 0 for f in FEET) or \
                    any(model.foot_position_np(q, f)[1] < 0 for f in swing_feet):
                continue
        else:
            q = lift_above_ground(model, q, swing_feet)
        return q, dq, contacts
    raise RuntimeError(f"no consistent perturbed state at t = {t} s in {max_tries} draws")
