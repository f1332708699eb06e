"""Plans constructed by hand (no optimizer), for tests.

* :func:`hold_plan` — double stance at a posture with constant GRFs that carry the weight with
  zero moment about the CoM (``fz`` split by the lever arms, ``fx = 0``).
* :func:`issue_examples` — the plans of the plan-bounds issue (degree-20000 GRFs, a 1e-300 s phase,
  values of 1e308), each with the reason it is refused.
* :func:`standup_plan` — double stance from the crouch to a CoM height: the CoM height follows a
  quintic (minimum-jerk) profile, so the total vertical GRF ``m (g + z̈)`` is a cubic — exactly a
  degree-3 Bézier; each foot's share keeps the moment about the (fixed-x) CoM zero. The node
  joint angles come from inverse kinematics with the torso level and the feet on their contact
  points (node velocities by differentiating the IK). The CoM part is exact (it is what the GRFs
  integrate to); the angular part is approximate (the leg motion's small angular momentum is not
  compensated), which the stance impedance absorbs.

These use the numeric model (CasADi functions): build time only, never in the loop.
"""
from __future__ import annotations

import math

import numpy as np

from bezier_leap.model import PlanarModel, default_model
from bezier_leap.plan import Grf, Phase, Plan, Report


def _weight_split(model: PlanarModel, q: np.ndarray, total_fz: float = None) -> tuple[float, float]:
    """(front, hind) vertical GRFs with zero moment about the CoM of configuration q."""
    W = model.mass * model.gravity if total_fz is None else total_fz
    xf = model.foot_position_np(q, "front")[0]
    xh = model.foot_position_np(q, "hind")[0]
    wf = (q[0] - xh) / (xf - xh)
    return W * wf, W * (1.0 - wf)


def hold_plan(duration: float = 1.0, posture: str = "crouch", x_com: float = 0.0,
              degree: int = 3, model: PlanarModel | None = None) -> Plan:
    """Double stance holding ``posture`` (feet on the ground) with constant GRFs."""
    model = model or default_model()
    q = model.posture_state(posture, x_com=x_com)
    ff, fh = _weight_split(model, q)
    contacts = {f: model.foot_position_np(q, f) for f in ("hind", "front")}
    n_nodes = 11
    ph = Phase(type="double_stance", t_start=0.0, duration=float(duration), contacts=contacts,
               grf={"front": Grf(np.zeros(degree + 1), np.full(degree + 1, ff)),
                    "hind": Grf(np.zeros(degree + 1), np.full(degree + 1, fh))},
               node_t=np.linspace(0.0, duration, n_nodes), node_q=np.tile(q, (n_nodes, 1)),
               node_dq=np.zeros((n_nodes, 7)))
    plan = Plan(task="hold", initial_q=q.copy(), initial_dq=np.zeros(7), phases=[ph],
                report=Report(status="handmade", success=True))
    return plan.validate()


def _monomial_to_bernstein(a: np.ndarray) -> np.ndarray:
    """Coefficients a_k of Σ a_k s^k (s in [0,1]) -> Bernstein coefficients of the same degree."""
    n = len(a) - 1
    return np.array([sum(math.comb(i, k) / math.comb(n, k) * a[k] for k in range(i + 1))
                     for i in range(n + 1)])


def ik_stance(model: PlanarModel, com: np.ndarray, q_tor: float, contacts: dict, q_guess: np.ndarray,
              iters: int = 50) -> np.ndarray:
    """Joint angles putting both feet on ``contacts`` with the CoM at ``com`` and the torso at
    ``q_tor`` (Newton on the 4 joints; CoM-base q)."""
    q = np.array(q_guess, dtype=float)
    q[0:2] = com
    q[2] = q_tor
    for _ in range(iters):
        e = np.concatenate([model.foot_position_np(q, f) - contacts[f] for f in ("front", "hind")])
        if np.max(np.abs(e)) < 1e-12:
            break
        J = np.vstack([model.foot_jacobian_np(q, f)[:, 3:7] for f in ("front", "hind")])
        q[3:7] -= np.linalg.solve(J, e)
    return q


def standup_plan(duration: float = 0.7, z_final: float = 0.18, posture: str = "crouch",
                 x_com: float = 0.0, n_nodes: int = 21, model: PlanarModel | None = None) -> Plan:
    """Double-stance stand-up from ``posture`` to CoM height ``z_final`` in ``duration`` s."""
    model = model or default_model()
    m, g = model.mass, model.gravity
    q0 = model.posture_state(posture, x_com=x_com)
    contacts = {f: model.foot_position_np(q0, f) for f in ("hind", "front")}
    z0 = float(q0[1])
    dz = z_final - z0
    T = float(duration)
    # z(s) = z0 + dz (10 s^3 - 15 s^4 + 6 s^5); z'' = dz/T^2 (60 s - 180 s^2 + 120 s^3)
    fz_total = m * np.array([g, 60.0 * dz / T**2, -180.0 * dz / T**2, 120.0 * dz / T**2])
    xf, xh = contacts["front"][0], contacts["hind"][0]
    wf = (x_com - xh) / (xf - xh)
    fz_bern = _monomial_to_bernstein(fz_total)
    grf = {"front": Grf(np.zeros(4), wf * fz_bern), "hind": Grf(np.zeros(4), (1.0 - wf) * fz_bern)}

    def z_of(t):
        s = t / T
        return z0 + dz * (10 * s**3 - 15 * s**4 + 6 * s**5)

    ts = np.linspace(0.0, T, n_nodes)
    qs = []
    guess = q0
    for t in ts:
        guess = ik_stance(model, np.array([x_com, z_of(t)]), 0.0, contacts, guess)
        qs.append(guess.copy())
    qs = np.array(qs)
    h = 1e-5
    dqs = []
    for t, q in zip(ts, qs):
        qa = ik_stance(model, np.array([x_com, z_of(min(t + h, T))]), 0.0, contacts, q)
        qb = ik_stance(model, np.array([x_com, z_of(max(t - h, 0.0))]), 0.0, contacts, q)
        dqs.append((qa - qb) / (min(t + h, T) - max(t - h, 0.0)))
    dqs = np.array(dqs)
    dqs[0] = 0.0
    dqs[-1] = 0.0
    ph = Phase(type="double_stance", t_start=0.0, duration=T, contacts=contacts, grf=grf,
               node_t=ts, node_q=qs, node_dq=dqs)
    plan = Plan(task="standup", initial_q=q0.copy(), initial_dq=np.zeros(7), phases=[ph],
                report=Report(status="handmade", success=True))
    return plan.validate()


def repeated_plan(plan: Plan, times: int) -> Plan:
    """``plan``'s phases ``times`` over, back to back (each repetition starts again from the plan's
    initial posture, so only its start is a motion to execute): a plan the checks accept whose
    control law takes about ``times`` as long to build — 32 phases is the bound on phases."""
    phases = [Phase(**{**vars(ph), "t_start": ph.t_start + plan.duration * i, "node_t": ph.node_t + plan.duration * i})
              for i in range(times) for ph in plan.phases]
    return Plan(task=plan.task, initial_q=plan.initial_q.copy(), initial_dq=plan.initial_dq.copy(), phases=phases,
                report=plan.report).validate()


def issue_examples() -> list[tuple[str, Plan, str]]:
    """The plan-bounds issue's examples (name, plan, the reason it is refused), built on a valid
    hand-made plan (:func:`hold_plan`: double stance holding the crouch)."""
    out = []
    p = hold_plan()
    for foot in ("hind", "front"):
        fz = round(float(p.phases[0].grf[foot].fz[0]), 1)
        p.phases[0].grf[foot] = Grf(np.zeros(20001), np.full(20001, fz))
    # (the foot named first depends on the order the feet are stored in: either is right)
    out.append(("0.44 MB plan of degree-20000 GRFs", p, ".fx: Bézier degree 20000 exceeds the bound 32"))
    p = hold_plan()
    p.phases[0].duration = 1e-300
    p.phases[0].node_t = np.zeros(len(p.phases[0].node_t))
    out.append(("a phase of 1e-300 s", p, "phases[0].duration: 1e-300 s is outside [0.001, 10] s"))
    p = hold_plan()
    p.phases[0].contacts["front"] = np.array([1e308, 0.0])
    out.append(("contacts of 1e308", p, "phases[0].contacts.front[0]: 1e+308 m is outside ±10 m"))
    p = hold_plan()
    p.phases[0].node_q[4, 1] = 1e308
    out.append(("node states of 1e308", p, "phases[0].nodes.q[4][1] (z_com): 1e+308 m is outside"))
    p = hold_plan()
    p.initial_dq[3] = 1e308
    out.append(("initial velocity of 1e308", p, "initial_state.dq[3] (q_F1): 1e+308 rad/s is outside"))
    return out
