"""The plan-tracking law: executes one plan, tick by tick (paper §4, Table 5; ``docs/controller.md``).

Per tick and leg, with ``(x, z)`` = foot − hip and ``J`` its Jacobian (:mod:`.kinematics`):

* stance: ``τ = −Jᵀ F_des(t)`` from the planned GRF Bézier curves, plus a stance impedance
  ``τ += Jᵀ F_imp`` capped at ``stance_cap · |F_des|`` whose target is a :class:`StanceCorrection`;
* swing: ``τ = Jᵀ (Kp (p_d − p) + Kd (ṗ_d − ṗ))`` toward a :class:`SwingTarget`;
* plus the legs' own mass, a :class:`LegCompensation`.

Which correction, swing target and compensation a phase uses is decided once, when the law is
built (:class:`PhaseLaw`); a tick only evaluates them. After the plan the law hands over to its
post-plan law (:mod:`.post_plan`).
"""
from __future__ import annotations

import math
from typing import Sequence

from bezier_leap.command import MODE_TORQUE, ActuatorCommand
from bezier_leap.kinematics import (
    LEG_INDEX,
    LEGS,
    LegState,
    RobotGeometry,
    centroidal_from_legs,
    centroidal_state,
    foot_heights,
    impedance_joint_gains,
    leg_state,
)
from bezier_leap.plan import Plan
from bezier_leap.robot_params import RobotParams, load_robot_params

from .contact import ContactEstimator, ContactThresholds
from .gains import ControllerGains, LegGains
from .grf_distribution import distribute_two_feet
from .leg_dynamics import LegTable, leg_dynamics_tables, swing_com_tables
from .post_plan import BalanceLaw, HoldLaw
from .schedule import PhaseSchedule, PhaseTrack, build_tracks, grf_sum_curves

#: ``(cx, cz, cvx, cvz, k)`` of :func:`.kinematics.centroidal_from_legs`, or None when unused
Centroidal = tuple


# ----------------------------------------------------------------------------------------------
# stance corrections: the target of the capped stance impedance (law.stance_target)


class StanceCorrection:
    """The stance-impedance force ``F_imp`` per stance leg (the leg pushes the foot with it).

    ``forces`` returns, in the phase's leg order, ``(ix, iz)`` [N] for stance legs and None for
    swing legs; ``planned_com`` is the planned CoM (x, z) [m] it used at the last tick (for
    reporting), or None if it did not evaluate it.
    """

    needs_centroidal = False
    planned_com: tuple[float, float] | None = None

    def forces(self, tau: float, t_abs: float, q: Sequence[float], dq: Sequence[float], ct: float,
               st: float, kin: Sequence[LegState], cen: Centroidal | None) -> list:
        raise NotImplementedError


class MomentumCorrection(StanceCorrection):
    """``stance_target: momentum``: the GRF correction ``ΔF`` per stance foot that brings the CoM
    (``mom_kp``, ``mom_kd``) and the angular momentum about the CoM (``mom_kk``) back to the plan's
    closed form, least squares over the stance feet (``F_imp = −ΔF``). In a landing (a phase that
    begins with a touchdown) the moment also pulls the torso pitch toward the plan's node angle
    with ``mom_kth``: angular momentum alone lets the pitch error the flight brought stay."""

    needs_centroidal = True

    def __init__(self, track: PhaseTrack, gains: ControllerGains, robot: RobotGeometry, landing: bool = False):
        self.cx, self.cz = track.com
        self.k = track.k
        self.stance = track.stance
        if landing:
            self.kp, self.kd = gains.landing_mom_kp, gains.landing_mom_kd
        else:
            self.kp, self.kd = gains.mom_kp, gains.mom_kd
        self.kk = gains.mom_kk
        self.kth = gains.mom_kth
        self.torso = track.torso if (landing and gains.mom_kth > 0.0) else None
        self.l0h = robot.l0h

    def forces(self, tau, t_abs, q, dq, ct, st, kin, cen):
        mx, mz, mvx, mvz, mk = cen
        pcx, pvx = self.cx.value_and_derivative(tau)
        pcz, pvz = self.cz.value_and_derivative(tau)
        self.planned_com = (pcx, pcz)
        ax0, az0 = q[0] + mx, q[1] + mz          # world CoM
        avx, avz = dq[0] + mvx, dq[1] + mvz
        dfx = self.kp * (pcx - ax0) + self.kd * (pvx - avx)
        dfz = self.kp * (pcz - az0) + self.kd * (pvz - avz)
        dmom = self.kk * (self.k(tau) - mk)
        if self.torso is not None:
            dmom += self.kth * (self.torso.at(t_abs)[0] - q[2])
        l0h = self.l0h
        # feet relative to the CoM: hip offset + foot - hip - CoM offset
        dxf = l0h * ct + kin[0][4] - mx
        dzf = l0h * st + kin[0][5] - mz
        dxh = -l0h * ct + kin[1][4] - mx
        dzh = -l0h * st + kin[1][5] - mz
        if len(self.stance) == 2:
            u = distribute_two_feet(dfx, dfz, dmom, dxf, dzf, dxh, dzh)
            return [(-u[0], -u[1]), (-u[2], -u[3])]
        leg0 = self.stance[0]
        px_, pz_ = (dxf, dzf) if leg0 == "front" else (dxh, dzh)
        ax_, az_ = -pz_, px_                     # d x u = a . u
        n2 = ax_ * ax_ + az_ * az_
        w_ = 1.0 / n2 if n2 > 1e-4 else 1e4
        bx, bz = dfx + w_ * dmom * ax_, dfz + w_ * dmom * az_
        sc_ = w_ * (ax_ * bx + az_ * bz) / (1.0 + w_ * n2)
        f = (-(bx - sc_ * ax_), -(bz - sc_ * az_))
        return [f, None] if leg0 == "front" else [None, f]


class ComCorrection(StanceCorrection):
    """``stance_target: com``: a Cartesian impedance (Table 5 stance gains) toward the plan's
    closed-form CoM, shared evenly among the stance feet."""

    needs_centroidal = True

    def __init__(self, track: PhaseTrack, rows: Sequence[tuple]):
        self.cx, self.cz = track.com
        self.share = 1.0 / len(track.stance)
        self.rows = rows

    def forces(self, tau, t_abs, q, dq, ct, st, kin, cen):
        mx, mz, mvx, mvz, _ = cen
        pcx, pvx = self.cx.value_and_derivative(tau)
        pcz, pvz = self.cz.value_and_derivative(tau)
        self.planned_com = (pcx, pcz)
        ax0, az0 = q[0] + mx, q[1] + mz
        avx, avz = dq[0] + mvx, dq[1] + mvz
        share = self.share
        e_x, e_z = (pcx - ax0) * share, (pcz - az0) * share
        e_vx, e_vz = (pvx - avx) * share, (pvz - avz) * share
        out = []
        for row in self.rows:
            if row.stance:
                kp, kd = row.kp, row.kd
                out.append((-(kp * e_x + kd * e_vx), -(kp * e_z + kd * e_vz)))
            else:
                out.append(None)
        return out


class LegCorrection(StanceCorrection):
    """``stance_target: leg`` (the paper's form): toward the foot − hip vector of the plan nodes
    (linear between nodes), Table 5 stance gains."""

    def __init__(self, rows: Sequence[tuple]):
        self.rows = rows

    def forces(self, tau, t_abs, q, dq, ct, st, kin, cen):
        out = []
        for row, kn in zip(self.rows, kin):
            if not row.stance:
                out.append(None)
                continue
            target, kp, kd = row.stance_target, row.kp, row.kd
            if target is not None and (kp > 0.0 or kd > 0.0):
                x, z, vx, vz = kn[4], kn[5], kn[6], kn[7]
                px, pz, pvx, pvz = target.at(t_abs)
                out.append((kp * (px - x) + kd * (pvx - vx), kp * (pz - z) + kd * (pvz - vz)))
            else:
                out.append((0.0, 0.0))
        return out


# ----------------------------------------------------------------------------------------------
# swing targets (law.swing_frame)


class SwingTarget:
    """The swing foot's target foot − hip (world axes) and its velocity: ``(xd, zd, vxd, vzd)``."""

    needs_centroidal = False

    def target(self, leg: str, ih: int, payload, tau: float, t_abs: float, q: Sequence[float],
               dq: Sequence[float], ct: float, st: float, cen: Centroidal | None) -> tuple:
        raise NotImplementedError


class ComFrameSwing(SwingTarget):
    """``swing_frame: com``: the planned foot position relative to the CoM (precomputed tables),
    minus the actual hip-to-CoM vector — the foot touches down when the CoM reaches its planned
    height, whatever the pitch error."""

    needs_centroidal = True

    def __init__(self, tables: dict[str, LegTable], l0h: float):
        self.tables = tables
        self.l0h = l0h

    def target(self, leg, ih, payload, tau, t_abs, q, dq, ct, st, cen):
        mx, mz, mvx, mvz = cen[0], cen[1], cen[2], cen[3]
        w_tor = dq[2]
        sgn = self.l0h if ih == 3 else -self.l0h
        hx_, hz_ = sgn * ct, sgn * st
        pfx, pfz, pfvx, pfvz = self.tables[leg].at(tau)
        return (pfx - (hx_ - mx), pfz - (hz_ - mz),
                pfvx - (-hz_ * w_tor - mvx), pfvz - (hx_ * w_tor - mvz))


class JointSwing(SwingTarget):
    """``swing_frame: world`` (the Bézier swing joints rotated by the planned torso angle) or
    ``torso`` (rotated by the measured one: pure joint-trajectory tracking)."""

    def __init__(self, track: PhaseTrack, world: bool, l1: float, l2: float):
        self.torso = track.torso if world else None
        self.l1, self.l2 = l1, l2

    def target(self, leg, ih, payload, tau, t_abs, q, dq, ct, st, cen):
        if self.torso is not None:
            th_ref, w_ref = self.torso.at(t_abs)
        else:
            th_ref, w_ref = q[2], dq[2]
        l1, l2 = self.l1, self.l2
        ch, cknee = payload
        qhd, dqhd = ch.value_and_derivative(tau)
        qkd, dqkd = cknee.value_and_derivative(tau)
        b1 = th_ref + qhd
        b2 = b1 + qkd
        dc2 = l2 * math.cos(b2)
        ds2 = l2 * math.sin(b2)
        xd = l1 * math.cos(b1) + dc2
        zd = l1 * math.sin(b1) + ds2
        whd = w_ref + dqhd
        return xd, zd, -zd * whd - ds2 * dqkd, xd * whd + dc2 * dqkd


# ----------------------------------------------------------------------------------------------
# leg compensation (law.leg_compensation)


class LegCompensation:
    """The legs' own mass, which ``τ = −JᵀF`` ignores.

    ``specific_force(tau)`` — ``(ex, ez)`` [m/s²]: each leg link's weight under this specific force
    is added per leg (``None``: nothing per leg); ``feedforward(tau)`` — four joint torques [N m]
    added at the end (``None``: nothing).
    """

    def specific_force(self, tau: float) -> tuple[float, float] | None:
        return None

    def feedforward(self, tau: float) -> tuple[float, float, float, float] | None:
        return None


class InverseDynamicsCompensation(LegCompensation):
    """``inverse_dynamics``: the legs' joint-row inverse dynamics along the planned motion
    (:mod:`.leg_dynamics`, precomputed per plan; a table lookup per tick)."""

    def __init__(self, table: LegTable):
        self.table = table

    def feedforward(self, tau):
        return self.table.at(tau)


class SpecificForceCompensation(LegCompensation):
    """``specific_force``: the legs feel ``a − g = ΣF_plan(t)/m``, the planned GRFs over the mass
    (their weight under the planned acceleration in stance, nothing in flight)."""

    def __init__(self, sum_curves: tuple, mass: float):
        self.sfx, self.sfz = sum_curves
        self.inv_m = 1.0 / mass

    def specific_force(self, tau):
        sfx, sfz = self.sfx, self.sfz
        if sfx is None:
            return None
        ex = sfx(tau) * self.inv_m
        ez = sfz(tau) * self.inv_m if sfz is not None else 0.0
        return ex, ez


class GravityCompensation(LegCompensation):
    """``gravity``: the static weight of the legs, ``a ≈ 0``."""

    def __init__(self, g: float):
        self.e = (0.0, g)

    def specific_force(self, tau):
        return self.e


# ----------------------------------------------------------------------------------------------
# the law


class LegRow:
    """One leg in one phase: stance or swing, joint indices, Table 5 gains, and the planned curves
    (stance: the GRF curves ``(fx, fz)``; swing: the joint curves ``(hip, knee)``)."""

    __slots__ = ("leg", "stance", "ih", "ik", "kp", "kd", "payload", "stance_target", "reach")

    def __init__(self, leg: str, stance: bool, ih: int, ik: int, kp: float, kd: float, payload, stance_target,
                 reach: LegGains | None = None):
        self.leg, self.stance, self.ih, self.ik = leg, stance, ih, ik
        self.kp, self.kd, self.payload, self.stance_target = kp, kd, payload, stance_target
        self.reach = reach  # stance: gains toward stance_target while the foot is in the air (None: off)


class PhaseLaw:
    """Everything a tick needs for one phase, with the law's choices resolved."""

    __slots__ = ("track", "rows", "correction", "swing", "compensation", "needs_centroidal", "cap")

    def __init__(self, track: PhaseTrack, rows: tuple[LegRow, ...], correction: StanceCorrection,
                 swing: SwingTarget | None, compensation: LegCompensation, cap: float):
        self.track = track
        self.cap = cap      # stance impedance cap: fraction of |F_des|
        self.rows = rows
        self.correction = correction
        self.swing = swing
        self.compensation = compensation
        self.needs_centroidal = correction.needs_centroidal or (swing is not None and swing.needs_centroidal)


class TrackingLaw:
    """Executes one plan. Build once (``TrackingLaw(plan, gains)``), then ``tick`` every period.

    ``tick(t, q, dq)`` takes plan time t [s] (0 = plan start) and the torso-base state; it
    returns an :class:`~bezier_leap.command.ActuatorCommand`. After the plan's end it returns the
    post-plan law's command.
    The only state is the phase schedule (touchdown shifts) and the post-plan law's contact
    bookkeeping, both functions of the ticks seen so far and idempotent for a repeated tick.
    """

    def __init__(self, plan: Plan, gains: ControllerGains, params: RobotParams | None = None):
        self.plan = plan
        self.gains = gains
        self.params = params if params is not None else load_robot_params()
        self.robot = r = RobotGeometry(self.params)

        def k_of_node(qc, dqc):
            return centroidal_state((0.0, 0.0, *[float(v) for v in qc[2:7]]),
                                    (0.0, 0.0, *[float(v) for v in dqc[2:7]]), r)[4]

        self.tracks: list[PhaseTrack] = build_tracks(plan, r.l1, r.l2, r.m, r.g, k_of_node)
        self.schedule = PhaseSchedule(self.tracks, gains.touchdown, gains.touchdown_early_s,
                                      gains.touchdown_late_s)
        self.event_touchdown = gains.touchdown == "event"
        self.contacts = ContactEstimator(r, ContactThresholds(
            touch_height_m=gains.contact_touch_height_m, loaded_height_m=gains.contact_loaded_height_m,
            release_height_m=gains.contact_release_m,
            stop_speed_m_s=gains.contact_stop_speed_m_s, load_n=gains.contact_load_n))
        self._contacts_started = False
        if gains.post_plan == "balance":
            self.hold = BalanceLaw.after_plan(plan, self.tracks, gains, r)
        else:
            self.hold = HoldLaw.after_plan(plan, self.tracks, gains, r, self.params)
        self.armed = HoldLaw.before_plan(plan, self.tracks, gains, r)
        self.phases = self._phase_laws(plan, gains)
        self.cap_floor = gains.stance_cap_floor_n
        self.clearance = gains.swing_clearance_m
        self.command_gains = gains.command_gains
        self.last_phase = -1
        self.last_phase_time = 0.0      # time into the current phase [s] at the last tick
        self.last_com_planned = (math.nan, math.nan)
        # the task phase this plan's phase 0 is (a re-planned plan starts mid-task)
        self.task_phase0 = int((plan.extra.get("replan") or {}).get("phase_index", 0))

    def _phase_laws(self, plan: Plan, gains: ControllerGains) -> list[PhaseLaw]:
        r = self.robot
        comp = gains.leg_compensation
        id_tables = ([LegTable(ts, rows) for ts, rows in leg_dynamics_tables(plan, self.tracks, self.params)]
                     if comp == "inverse_dynamics" else None)
        com_tables = swing_com_tables(plan, self.tracks, self.params) if gains.swing_frame == "com" else None
        out = []
        for tr in self.tracks:
            rows = []
            for leg in LEGS:
                lg = gains.leg(tr.type, leg)
                ih, ik = LEG_INDEX[leg]
                if leg in tr.stance:
                    target = tr.stance_targets.get(leg)
                    reach = gains.leg("aerial", leg) if gains.stance_reach and target is not None else None
                    rows.append(LegRow(leg, True, ih, ik, lg.kp, lg.kd, tr.grf[leg], target, reach))
                else:
                    rows.append(LegRow(leg, False, ih, ik, lg.kp, lg.kd, tr.swing[leg], None))
            rows = tuple(rows)
            prev = self.tracks[tr.index - 1].stance if tr.index > 0 else LEGS
            landing = any(f not in prev for f in tr.stance)
            if gains.stance_target == "momentum" and tr.stance and tr.k is not None:
                correction: StanceCorrection = MomentumCorrection(tr, gains, r, landing)
            elif gains.stance_target == "com" and tr.stance:
                correction = ComCorrection(tr, rows)
            else:
                correction = LegCorrection(rows)
            swing: SwingTarget | None = None
            if tr.swing_legs:
                if com_tables is not None:
                    swing = ComFrameSwing(com_tables[tr.index], r.l0h)
                else:
                    swing = JointSwing(tr, gains.swing_frame == "world" and tr.torso is not None, r.l1, r.l2)
            if comp == "inverse_dynamics":
                compensation: LegCompensation = InverseDynamicsCompensation(id_tables[tr.index])
            elif comp == "specific_force":
                compensation = SpecificForceCompensation(grf_sum_curves(plan.phases[tr.index], tr.duration), r.m)
            elif comp == "gravity":
                compensation = GravityCompensation(r.g)
            else:
                compensation = LegCompensation()
            out.append(PhaseLaw(tr, rows, correction, swing, compensation,
                                gains.landing_cap if landing else gains.stance_cap))
        return out

    @property
    def duration(self) -> float:
        return self.schedule.duration

    @property
    def finished(self) -> bool:
        return self.schedule.finished

    def reset(self) -> None:
        self.schedule.reset()
        self.hold.reset()
        self.last_phase = -1
        self._contacts_started = False

    def adopt_state_from(self, old: "TrackingLaw") -> None:
        """Continue ``old``'s run with this law (a re-plan of it): the contact estimate carries over."""
        est = self.contacts
        est.ground_z = old.contacts.ground_z
        est.contact = list(old.contacts.contact)
        est.vz = list(old.contacts.vz)
        self._contacts_started = True

    def _start_contacts(self, q: Sequence[float]) -> None:
        """The contact estimate at the plan start: the first phase's stance feet down, the ground
        reference their measured height."""
        stance = self.tracks[0].stance
        zf, zh = foot_heights(q, self.robot)
        feet = [z for leg, z in (("front", zf), ("hind", zh)) if leg in stance]
        self.contacts.reset(("front" in stance, "hind" in stance),
                            sum(feet) / len(feet) if feet else None)
        self._contacts_started = True

    def phase_type(self, k: int) -> str:
        return self.tracks[k].type if 0 <= k < len(self.tracks) else ""

    def tick(self, t: float, q: Sequence[float], dq: Sequence[float],
             effort: Sequence[float] | None = None) -> ActuatorCommand:
        """``t`` plan time [s], ``q``/``dq`` the torso-base state (7 each), ``effort`` the joint
        torques applied over the last step [N m] (4; None when the driver does not report them:
        the contact estimate then uses kinematics only)."""
        r = self.robot
        if not self._contacts_started:
            self._start_contacts(q)
        contact = self.contacts.update(q, dq, effort)
        if self.event_touchdown:
            k, tau = self.schedule.locate(t, contact[0], contact[1])
        else:
            k, tau = self.schedule.locate(t)
        if k < 0:
            self.last_phase = -1
            return self.hold.tick(tau, q, dq, contact)
        self.last_phase = k
        self.last_phase_time = tau
        pl = self.phases[k]
        tr = pl.track
        t_abs = tr.t_start + tau            # plan time of the unshifted plan (nodes)
        ex_ez = pl.compensation.specific_force(tau)
        q_tor = q[2]
        w_tor = dq[2]
        l1, l2 = r.l1, r.l2
        ct = math.cos(q_tor)
        st = math.sin(q_tor)
        kin = [leg_state(q_tor, w_tor, q[row.ih], q[row.ik], dq[row.ih], dq[row.ik], l1, l2) for row in pl.rows]
        cen = centroidal_from_legs(r, ct, st, w_tor, kin) if pl.needs_centroidal else None
        correction = pl.correction
        imp = correction.forces(tau, t_abs, q, dq, ct, st, kin, cen)
        planned = correction.planned_com if correction.needs_centroidal else None
        if planned is None:
            cx, cz = tr.com
            planned = (cx(tau), cz(tau))
        self.last_com_planned = planned
        mA, mB_l2 = r.mA, r.mB / l2
        swing = pl.swing
        out = [0.0, 0.0, 0.0, 0.0]
        # a stance foot in the air (a bounce after the touchdown, a touchdown still to come): its
        # planned force would fold the free leg, so the leg holds the planned foot − hip vector and
        # lands again as the body comes down; the feet still down share its planned force, so the
        # body's support does not drop with it
        air = [row.stance and row.reach is not None and not contact[0 if row.ih == 3 else 1] for row in pl.rows]
        share_x = share_z = 0.0
        if True in air:
            n_down = sum(1 for row, a in zip(pl.rows, air) if row.stance and not a)
            if n_down:
                for row, a in zip(pl.rows, air):
                    if a:
                        share_x += row.payload[0](tau) / n_down
                        share_z += row.payload[1](tau) / n_down
        gains_out = self.command_gains
        if gains_out:
            kq = [0.0, 0.0, 0.0, 0.0]
            dq_gain = [0.0, 0.0, 0.0, 0.0]
        j = 0
        for row, kn, f_imp, in_air in zip(pl.rows, kin, imp, air):
            c1, s1, c2, s2, x, z, vx, vz = kn[:8]
            if in_air:
                xd, zd, vxd, vzd = row.stance_target.at(t_abs)
                kp, kd = row.reach.kp, row.reach.kd
                fx = kp * (xd - x) + kd * (vxd - vx)
                fz = kp * (zd - z) + kd * (vzd - vz)
                th = -z * fx + x * fz             # +J^T F
                tk = -s2 * fx + c2 * fz
                if gains_out:
                    kq[j], kq[j + 1], dq_gain[j], dq_gain[j + 1] = impedance_joint_gains(kp, kd, x, z, l2)
            elif row.stance:
                cfx, cfz = row.payload
                fx = cfx(tau) + share_x
                fz = cfz(tau) + share_z
                th = z * fx - x * fz            # -J^T F
                tk = s2 * fx - c2 * fz
                ix, iz = f_imp
                if ix != 0.0 or iz != 0.0:
                    cap = pl.cap * math.sqrt(fx * fx + fz * fz) + self.cap_floor
                    nrm = math.sqrt(ix * ix + iz * iz)
                    if nrm > cap:
                        sc = cap / nrm if nrm > 0.0 else 0.0
                        ix *= sc
                        iz *= sc
                    th += -z * ix + x * iz       # +J^T F_imp
                    tk += -s2 * ix + c2 * iz
            else:
                xd, zd, vxd, vzd = swing.target(row.leg, row.ih, row.payload, tau, t_abs, q, dq, ct, st, cen)
                if self.clearance > 0.0:
                    # ground guard: the target foot never below the clearance height (world)
                    sgn = r.l0h if row.ih == 3 else -r.l0h
                    z_hip = q[1] + sgn * st
                    if z_hip + zd < self.clearance:
                        zd = self.clearance - z_hip
                        if vzd < 0.0:
                            vzd = 0.0
                kp, kd = row.kp, row.kd
                fx = kp * (xd - x) + kd * (vxd - vx)
                fz = kp * (zd - z) + kd * (vzd - vz)
                th = -z * fx + x * fz             # +J^T F
                tk = -s2 * fx + c2 * fz
                if gains_out:
                    kq[j], kq[j + 1], dq_gain[j], dq_gain[j + 1] = impedance_joint_gains(kp, kd, x, z, l2)
            if ex_ez is not None:
                ex, ez = ex_ez
                gk = mB_l2 * (c2 * ez - s2 * ex)
                th += mA * (c1 * ez - s1 * ex) + gk
                tk += gk
            out[j] = th
            out[j + 1] = tk
            j += 2
        ff = pl.compensation.feedforward(tau)
        if ff is not None:
            out[0] += ff[0]
            out[1] += ff[1]
            out[2] += ff[2]
            out[3] += ff[3]
        if gains_out:
            # the linearization about the state this command answers: its position and velocity
            # targets are that state, so the bridge adds nothing there and restores toward it
            # with the legs' own stiffness and damping on every later state
            return ActuatorCommand(out, (q[3], q[4], q[5], q[6]), (dq[3], dq[4], dq[5], dq[6]), kq, dq_gain,
                                   mode=MODE_TORQUE, phase=k, t=t)
        return ActuatorCommand(out, mode=MODE_TORQUE, phase=k, t=t)

    def armed_tick(self, q: Sequence[float], dq: Sequence[float]) -> ActuatorCommand:
        """Command while the plan is loaded but not started: hold its initial posture."""
        return self.armed.tick(0.0, q, dq)
