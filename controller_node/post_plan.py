"""The laws after (and before) the plan: what the controller does when no plan phase is running.

* :class:`BalanceLaw` (``post_plan: balance``, the default): contact-aware virtual model control
  — after a stand-up it holds the plan's final CoM and pitch with both feet; after a plan that ends
  in flight it shares the CoM/pitch wrench among the feet detected on the ground while the airborne
  legs reach for a support posture under the hips.
* :class:`HoldLaw`: joint impedance (the bridge runs the PD at physics rate) to a posture plus GRF
  or weight feed-forward — the armed hold at the plan's start, and ``post_plan: joint``.

``docs/controller.md`` explains the choices.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

from bezier_leap.command import MODE_TORQUE, ActuatorCommand
from bezier_leap.kinematics import (
    LEG_INDEX,
    LEGS,
    RobotGeometry,
    com_estimate,
    com_state,
    foot_positions,
    impedance_joint_gains,
    leg_point,
    leg_state,
    leg_weight_torques,
)
from bezier_leap.plan import Plan
from bezier_leap.robot_params import RobotParams

from .gains import ControllerGains
from .grf_distribution import distribute_two_feet, friction_clamp
from .schedule import PhaseTrack

_ZERO4 = (0.0, 0.0, 0.0, 0.0)


class HoldLaw:
    """Joint impedance to a target posture (bridge-side PD) + GRF / gravity feed-forward.

    ``fixed_ff``: ``{foot: (fx, fz)}`` feed-forward GRFs applied regardless of contact (hold
    after a stand-up, armed). ``weight_ff``: instead share ``m g`` among the feet detected on
    the ground (landing). ``blend``: targets move from ``start`` to ``target`` in ``blend_s``.
    """

    def __init__(self, start: Sequence[float], target: Sequence[float], kp: float, kd: float,
                 robot: RobotGeometry, leg_comp: bool, fixed_ff: Mapping[str, tuple[float, float]] | None,
                 weight_ff: bool = False, blend_s: float = 0.0, ff_ramp_s: float = 0.0,
                 kind: str = "hold"):
        self.start = tuple(float(v) for v in start)
        self.target = tuple(float(v) for v in target)
        self.kp4 = (kp,) * 4
        self.kd4 = (kd,) * 4
        self.robot = robot
        self.leg_comp = leg_comp
        self.fixed_ff = dict(fixed_ff or {})
        self.weight_ff = weight_ff
        self.blend_s = blend_s
        self.ff_ramp_s = ff_ramp_s
        self.kind = kind
        self.reset()

    def reset(self) -> None:
        self.t_touch = {"front": math.inf, "hind": math.inf}

    @classmethod
    def after_plan(cls, plan: Plan, tracks: Sequence[PhaseTrack], gains: ControllerGains,
                   robot: RobotGeometry, params: RobotParams) -> "HoldLaw":
        last = tracks[-1]
        final = _final_joints(plan)
        if last.stance and not last.swing_legs:
            # ended in full stance (stand-up): keep the final posture and the final GRFs
            ff = {f: (last.grf[f][0](last.duration), last.grf[f][1](last.duration)) for f in last.stance}
            return cls(final, final, gains.hold_kp, gains.hold_kd, robot, gains.leg_compensation != "none", ff,
                       kind="hold")
        # ended with a leg (or both) in the air: landing
        if gains.landing_posture == "initial":
            landing = tuple(float(v) for v in plan.initial_q[3:7])
        else:
            qb = params.posture(gains.landing_posture)
            landing = tuple(float(v) for v in qb[1:5])
        return cls(final, landing, gains.landing_kp, gains.landing_kd, robot, gains.leg_compensation != "none",
                   None, weight_ff=True, blend_s=gains.landing_blend_s,
                   ff_ramp_s=gains.landing_ff_ramp_s,
                   kind="landing")

    @classmethod
    def before_plan(cls, plan: Plan, tracks: Sequence[PhaseTrack], gains: ControllerGains,
                    robot: RobotGeometry) -> "HoldLaw":
        first = tracks[0]
        init = tuple(float(v) for v in plan.initial_q[3:7])
        # static equilibrium at the start: the weight split between the stance feet of the first
        # phase with zero moment about the CoM (the plan's t = 0 GRFs may already accelerate)
        W = robot.m * robot.g
        ph = plan.phases[0]
        ff: dict[str, tuple[float, float]] = {}
        if len(first.stance) == 2:
            xf, xh = float(ph.contacts["front"][0]), float(ph.contacts["hind"][0])
            span = xf - xh
            wf = (float(plan.initial_q[0]) - xh) / span if abs(span) > 1e-3 else 0.5
            wf = min(max(wf, 0.0), 1.0)
            ff = {"front": (0.0, W * wf), "hind": (0.0, W * (1.0 - wf))}
        elif len(first.stance) == 1:
            ff = {first.stance[0]: (0.0, W)}
        return cls(init, init, gains.hold_kp, gains.hold_kd, robot, gains.leg_compensation != "none", ff,
                   kind="armed")

    def targets(self, t: float) -> tuple[float, ...]:
        if self.blend_s <= 0.0 or t >= self.blend_s:
            return self.target
        if t <= 0.0:
            return self.start
        w = t / self.blend_s
        w = w * w * (3.0 - 2.0 * w)   # smoothstep
        return tuple(a + w * (b - a) for a, b in zip(self.start, self.target))

    def tick(self, t: float, q: Sequence[float], dq: Sequence[float],
             contact: tuple[bool, bool] = (True, True)) -> ActuatorCommand:
        """``t``: time since the hold began [s]; ``contact``: (front, hind) feet on the ground (the
        controller's contact estimate; used by the landing's weight feed-forward)."""
        r = self.robot
        pos = self.targets(t)
        q_tor = q[2]
        eff = [0.0, 0.0, 0.0, 0.0]
        forces: dict[str, tuple[float, float]] = {}
        if self.fixed_ff:
            forces = self.fixed_ff
        elif self.weight_ff:
            down = {"front": contact[0], "hind": contact[1]}
            for f in LEGS:
                if down[f] and self.t_touch[f] == math.inf:
                    self.t_touch[f] = t
            feet = [f for f in LEGS if down[f]]
            if feet:
                W = r.m * r.g
                if len(feet) == 1:
                    shares = {feet[0]: W}
                else:
                    (xf, _), (xh, _) = foot_positions(q, r)
                    xc, _ = com_estimate(q, r)
                    span = xf - xh
                    wf = (xc - xh) / span if abs(span) > 1e-3 else 0.5
                    wf = min(max(wf, 0.0), 1.0)
                    shares = {"front": W * wf, "hind": W * (1.0 - wf)}
                for f, fz in shares.items():
                    ramp = 1.0
                    if self.ff_ramp_s > 0.0:
                        ramp = min(max((t - self.t_touch[f]) / self.ff_ramp_s, 0.0), 1.0)
                    forces[f] = (0.0, fz * ramp)
        j = 0
        for leg in LEGS:
            ih, ik = LEG_INDEX[leg]
            th = tk = 0.0
            F = forces.get(leg)
            if F is not None:
                x, z, J = leg_point(q_tor, q[ih], q[ik], r.l1, r.l2)
                th = -(J[0][0] * F[0] + J[1][0] * F[1])
                tk = -(J[0][1] * F[0] + J[1][1] * F[1])
            if self.leg_comp and (forces or self.fixed_ff or not self.weight_ff):
                # on the ground (or holding): the legs' weight; in the air before a landing the
                # legs are weightless relative to the falling torso
                gh, gk = leg_weight_torques(r, q_tor, q[ih], q[ik])
                th += gh
                tk += gk
            eff[j], eff[j + 1] = th, tk
            j += 2
        kp, kd = self.kp4, self.kd4
        tau = [eff[i] + kp[i] * (pos[i] - q[3 + i]) - kd[i] * dq[3 + i] for i in range(4)]
        return ActuatorCommand(eff, pos, _ZERO4, kp, kd, mode=MODE_TORQUE, tau=tau, phase=-1, t=t)


def _final_joints(plan: Plan) -> tuple[float, float, float, float]:
    """Joint angles at the plan's end: the swing curves' end values for swing joints, else the
    last node of the last phase (else the initial state)."""
    ph = plan.phases[-1]
    out = []
    last_q = ph.node_q[-1] if len(ph.node_t) else plan.initial_q
    for i, name in enumerate(("q_F1", "q_F2", "q_H1", "q_H2")):
        if name in ph.swing:
            out.append(float(ph.swing[name][-1]))
        else:
            out.append(float(last_q[3 + i]))
    return tuple(out)


# ----------------------------------------------------------------------------------------------
# balance (after the plan)


class BalanceLaw:
    """Contact-aware balance by virtual model control (after the plan: landing or hold).

    Each tick: the feet on the ground (the controller's contact estimate, or fixed) share a
    desired wrench on the CoM,

        Fx = m (kp_x (x_ref − x) − kd_x ẋ),   Fz = m (g + kp_z (z_ref − z) − kd_z ż),
        M  = −kp_θ (θ − θ_ref) − kd_θ θ̇,

    distributed with the minimum-norm deviation from an even split (3×4 least squares in floats,
    then clamped to ``fz ≥ 0`` and ``|fx| ≤ μ fz``); each contact leg applies ``−Jᵀ F_i`` plus its
    own weight torques; with no foot down the legs are weightless. Legs in the air follow a Cartesian impedance
    (Table 5 aerial gains) from their foot-hip vector at the plan end to a support vector below the
    hip (world axes) — the foot reaches the ground under the hip and becomes a contact leg.
    With one foot down the force is the desired CoM force projected on the foot → CoM line (a
    GRF through the CoM: no moment, which one contact could not balance — a vertical push on a
    front foot far ahead of the CoM would flip the robot backwards).
    ``x_ref`` is the midpoint of the feet in contact (landing) or the plan's final CoM x (hold).
    """

    kind = "balance"

    def __init__(self, robot: RobotGeometry, gains: ControllerGains, kind: str,
                 start_vec: Mapping[str, tuple[float, float]], support_vec: Mapping[str, tuple[float, float]],
                 x_ref: float | None, z_ref: float, pitch_ref: float, fixed_contact: bool):
        self.robot = robot
        self.g = gains
        self.kind = kind
        self.start_vec = dict(start_vec)
        self.support_vec = dict(support_vec)
        self.x_ref = x_ref
        self.z_ref = z_ref
        self.pitch_ref = pitch_ref
        self.fixed_contact = fixed_contact
        self.reset()

    def reset(self) -> None:
        self.contact = {"front": self.fixed_contact, "hind": self.fixed_contact}

    @classmethod
    def after_plan(cls, plan: Plan, tracks: Sequence[PhaseTrack], gains: ControllerGains,
                   robot: RobotGeometry) -> "BalanceLaw":
        last = tracks[-1]
        ph = plan.phases[-1]
        qf = ph.node_q[-1] if len(ph.node_t) else plan.initial_q
        joints = _final_joints(plan)
        th = float(qf[2])
        start = {}
        for leg, (a, b) in (("front", (0, 1)), ("hind", (2, 3))):
            x, z, _ = leg_point(th, joints[a], joints[b], robot.l1, robot.l2)
            start[leg] = (x, z)
        cx, cz = last.com_coeffs
        if last.stance and not last.swing_legs:
            return cls(robot, gains, "hold", start, start, float(cx[-1]), float(cz[-1]), th, True)
        h = gains.landing_height_m + 0.01
        support = {"front": (0.0, -h), "hind": (0.0, -h)}
        return cls(robot, gains, "landing", start, support, None, gains.landing_height_m, 0.0, False)

    def tick(self, t: float, q: Sequence[float], dq: Sequence[float],
             contact: tuple[bool, bool] = (True, True)) -> ActuatorCommand:
        """``t``: time since the plan ended [s]; ``contact``: (front, hind) feet on the ground (the
        controller's contact estimate), unless the law holds fixed contacts (after a stand-up)."""
        r, g = self.robot, self.g
        q_tor, w_tor = q[2], dq[2]
        l1, l2 = r.l1, r.l2
        legs = []   # (leg, state, foot x, foot z)
        for leg, ih, sgn in (("front", 3, 1.0), ("hind", 5, -1.0)):
            ls = leg_state(q_tor, w_tor, q[ih], q[ih + 1], dq[ih], dq[ih + 1], l1, l2)
            x, z = ls[4], ls[5]
            hx = q[0] + sgn * r.l0h * math.cos(q_tor)
            hz = q[1] + sgn * r.l0h * math.sin(q_tor)
            if not self.fixed_contact:
                self.contact[leg] = contact[0] if leg == "front" else contact[1]
            legs.append((leg, ls, hx + x, hz + z))
        down = [L for L in legs if self.contact[L[0]]]
        forces: dict[str, tuple[float, float]] = {}
        if down:
            cxm, czm, cvx, cvz = com_state(q, dq, r)
            m = r.m
            if self.x_ref is not None:
                x_ref = self.x_ref
            elif len(down) == 2:
                x_ref = 0.5 * (down[0][2] + down[1][2])
            else:
                x_ref = None
            fx_d = m * (-g.bal_kd_x * cvx + (g.bal_kp_x * (x_ref - cxm) if x_ref is not None else 0.0))
            fz_d = m * (r.g + g.bal_kp_z * (self.z_ref - czm) - g.bal_kd_z * cvz)
            if fz_d < 0.0:
                fz_d = 0.0
            if len(down) == 1:
                # one foot: only forces along the foot -> CoM line (no moment about the CoM, which
                # one contact cannot balance); the desired CoM force projected on that line
                ux, uz = cxm - down[0][2], czm - down[0][3]
                nrm = math.hypot(ux, uz)
                if nrm > 1e-6:
                    ux, uz = ux / nrm, uz / nrm
                    fn = fx_d * ux + fz_d * uz
                    fn = fn if fn > 0.0 else 0.0
                    forces[down[0][0]] = friction_clamp(fn * ux, fn * uz, g.bal_mu)
            else:
                m_d = -g.bal_kp_pitch * (q_tor - self.pitch_ref) - g.bal_kd_pitch * w_tor
                (ff, hh) = down
                dxf, dzf = ff[2] - cxm, ff[3] - czm
                dxh, dzh = hh[2] - cxm, hh[3] - czm
                u = distribute_two_feet(fx_d, fz_d, m_d, dxf, dzf, dxh, dzh)
                forces[ff[0]] = friction_clamp(u[0], u[1], g.bal_mu)
                forces[hh[0]] = friction_clamp(u[2], u[3], g.bal_mu)
        eff = [0.0, 0.0, 0.0, 0.0]
        kq = dq_gain = None
        blend = 1.0 if g.landing_blend_s <= 0.0 else min(max(t / g.landing_blend_s, 0.0), 1.0)
        blend = blend * blend * (3.0 - 2.0 * blend)
        for j, (leg, ls, _, _) in enumerate(legs):
            c1, s1, c2, s2, x, z, vx, vz = ls[:8]
            F = forces.get(leg)
            if F is not None:
                th = z * F[0] - x * F[1]       # -J^T F
                tk = s2 * F[0] - c2 * F[1]
            elif self.contact[leg]:
                th = tk = 0.0                  # on the ground but no force (fz clamped to 0)
            else:
                sx, sz = self.start_vec[leg]
                ux, uz = self.support_vec[leg]
                tx, tz = sx + blend * (ux - sx), sz + blend * (uz - sz)
                fx = g.landing_swing_kp * (tx - x) - g.landing_swing_kd * vx
                fz = g.landing_swing_kp * (tz - z) - g.landing_swing_kd * vz
                th = -z * fx + x * fz          # +J^T F
                tk = -s2 * fx + c2 * fz
                if g.command_gains:           # as the tracking law's airborne legs
                    if kq is None:
                        kq, dq_gain = [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]
                    kq[2 * j], kq[2 * j + 1], dq_gain[2 * j], dq_gain[2 * j + 1] = impedance_joint_gains(
                        g.landing_swing_kp, g.landing_swing_kd, x, z, l2)
            if down and g.leg_compensation != "none":
                gk = r.mB / l2 * c2 * r.g
                th += r.mA * c1 * r.g + gk
                tk += gk
            eff[2 * j] = th
            eff[2 * j + 1] = tk
        if kq is not None:
            return ActuatorCommand(eff, (q[3], q[4], q[5], q[6]), (dq[3], dq[4], dq[5], dq[6]), kq, dq_gain,
                                   mode=MODE_TORQUE, phase=-1, t=t)
        return ActuatorCommand(eff, mode=MODE_TORQUE, phase=-1, t=t)
