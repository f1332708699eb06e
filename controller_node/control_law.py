"""The control law of the plan executor (paper §4, Table 5). ROS-free; floats only per tick.

State convention: the torso-base state of ``/joint_states`` (``bezier_leap.topics``)::

    q_t  = (x_t, z_t, q_tor, q_F1, q_F2, q_H1, q_H2)   torso centre [m], angles [rad]
    dq_t = its time derivative

Commands are in ``ACTUATED_JOINTS`` order ``(q_F1, q_F2, q_H1, q_H2)``. A :class:`Command`
carries a feed-forward torque ``effort`` plus optional joint-level targets and gains that the
bridge applies at its own rate (``tau = effort + kp (position − q) + kd (velocity − dq)``, see
``JointCommand.msg``).

Running a plan (``ControlLaw.tick``)
------------------------------------
With ``p = foot − hip`` in world axes and ``J = ∂p/∂(q_hip, q_knee)`` (``ṗ = J (q̇_tor + q̇_hip,
q̇_knee)``):

* **stance leg**: ``τ = −Jᵀ F_des(t)`` with ``F_des`` the planned GRF Bézier (the force of the
  ground on the foot), plus a small stance impedance ``τ += Jᵀ F_imp`` whose magnitude is capped
  at ``stance_cap`` (15 %) of ``|F_des|`` (paper §4). ``F_imp`` pushes the foot relative to the
  hip; the foot is on the ground, so it moves the body. What it regulates (``stance_target``):

  - ``leg`` (the paper's form): ``F_imp = Kp (p* − p) + Kd (ṗ* − ṗ)`` toward the foot-hip vector
    implied by the plan nodes (linear between nodes), Table 5 stance gains;
  - ``com``: toward the plan's closed-form CoM, Table 5 stance gains;
  - ``momentum`` (default): the GRF correction ``ΔF`` per stance foot that brings the CoM
    (``mom_kp``, ``mom_kd``) *and the angular momentum about the CoM* (``mom_kk``) back to the
    plan's closed form (``k = k₀ + ∫ Σ (c_i − r) × F_i``), least squares over the stance feet
    (``F_imp = −ΔF``). Why: the take-off pitch rate of the leap is set by the hind-stance moment
    ``(c − r) × F`` with ``F`` at its bounds (30 N, friction 0.7), so a 5 mm CoM error changes
    the landing pitch by ~0.4 rad; feed-forward plus a foot-hip impedance lands the leap 6–12 %
    short and falls, the momentum target lands it within 2 % (test_controller.py; the issue-5
    report has the comparison table).
* **swing leg**: Cartesian impedance ``τ = Jᵀ (Kp (p_d − p) + Kd (ṗ_d − ṗ))``, Table 5 gains,
  toward (``swing_frame``):

  - ``com`` (default): the planned foot position *relative to the CoM* (precomputed from the
    Bézier swing joints, the node torso angle and the stance legs' IK), minus the actual
    hip-to-CoM vector — the foot touches down when the CoM reaches its planned height, whatever
    the pitch error (the touchdown timing sets the landing distance);
  - ``world``: forward kinematics of the Bézier swing joints rotated by the planned torso angle;
  - ``torso``: the same rotated by the measured torso angle (pure joint-trajectory tracking; a
    lagging pitch then pushes a just-lifted foot into the ground).
* gains per phase type and leg from ``config/controller.yaml`` (Table 5; front stance mirrors
  hind stance).
* **leg compensation** (``leg_compensation``). ``τ = −JᵀF`` assumes massless legs; the legs
  are 0.35 kg each (thigh 0.32 kg, 16 % of the robot together). By d'Alembert the joint rows of
  the torso-base dynamics are exactly ``τ_j = Σ_distal (p_i − p_j) × m_i (a_i − g) + I_i α_i −
  J_jᵀ F``: each leg link needs the moment of its own "weight" under the *specific force*
  ``a_i − g`` it experiences. Options:

  - ``none``: the plain law (the paper's);
  - ``gravity``: ``a_i ≈ 0``, i.e. ``τ += ∂V_leg/∂q`` (static gravity torque of the leg);
  - ``specific_force`` (default): ``a_i ≈ a_CoM = ΣF_plan/m − g``, so the legs feel
    ``a_i − g = ΣF_plan(t)/m`` from the plan's own GRF curves — the weight under the planned
    acceleration in stance, and *zero in flight*, where everything falls together and a gravity
    compensation would wrongly lift the legs relative to the torso.

  - ``inverse_dynamics`` (default): the legs' joint-row inverse dynamics along the planned
    motion, precomputed per plan (:mod:`controller_node.leg_dynamics`; a table lookup per tick).

  Measured in MuJoCo (test_controller.py, offline closed loop): with ``none`` even a constant-GRF
  stand drifts by centimetres and falls (the 15 % capped stance impedance cannot make up the 16 %
  unmodelled leg weight); ``gravity`` holds a stand (< 0.1 mm) but mis-tracks the accelerating
  phases; ``inverse_dynamics`` tracks best (planner stand-up 1.2 mm, leap 2.9 mm RMS with the
  momentum target; ``specific_force`` 6.5 mm and 8–17 mm).

After the plan, before it and on faults (``HoldLaw``, ``damping``)
-----------------------------------------------------------------
* ``post_plan: balance`` (default, :class:`BalanceLaw`): contact-aware virtual model control —
  after a stand-up it holds the plan's final CoM and pitch with both feet; after a leap (which
  ends at front-foot touchdown) it shares the CoM/pitch wrench among the feet detected on the
  ground (one foot: a force through the CoM only), the airborne legs reach for a support posture
  under the hips. See the class docstring.
* ``post_plan: joint`` (:class:`HoldLaw`), the first design, kept as an option:
* **hold** (plan ended in stance — a stand-up): joint impedance to the final node posture with
  the final planned GRFs as feed-forward (``−JᵀF_end``) plus leg gravity: the posture and the
  force distribution the plan ended with. The joint PD runs in the bridge (``kp``/``kd`` of the
  command), at physics rate and without the controller's latency.
* **landing** (plan ended in flight — the leap ends at front-foot touchdown): joint impedance
  toward a landing posture with gravity feed-forward (measured: it lets the leap's landing fold a
  leg and touch the torso down; the balance law does not). Targets start at the touchdown posture (the
  last planned swing angles) and blend in ``landing_blend_s`` to the *landing posture* (the
  plan's initial stance posture by default: a known statically stable double stance, feet under
  the hips). Every foot detected on the ground (kinematic foot height) gets a share of the
  weight ``m g`` as feed-forward GRF, split by the moment balance about the CoM estimate (ramped
  in over ``landing_ff_ramp_s`` after its touchdown to avoid a torque step). Why this and not a
  force-controlled landing: after touchdown there is no plan to follow, the impact is a velocity
  jump the GRF planner never saw, and a pure force controller has no position authority; a joint
  impedance is passive (a spring-damper per joint; stable whatever the contact state), absorbs
  the impact through ``kd`` and, with the weight feed-forward, holds the stance without the
  steady sag of a pure PD. The pitch of the torso is bounded by the posture spring once both
  feet are down.
* **armed** (plan loaded, not started): ``HoldLaw`` at the plan's initial posture and initial
  GRFs, so a robot reset to the plan's start stays there until the start.
* **damping**: ``τ = −kd q̇`` (no plan, faults), as bridge-side gains.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from bezier_leap.plan import PHASE_TYPES, Plan
from bezier_leap.robot_params import RobotParams, config_dir, load_robot_params

from .schedule import LEG_INDEX, LEGS, PhaseSchedule, PhaseTrack, build_tracks, grf_sum_curves, leg_point

LEG_COMPENSATIONS = ("none", "gravity", "specific_force", "inverse_dynamics")
STANCE_TARGETS = ("leg", "com", "momentum")
SWING_FRAMES = ("world", "torso", "com")
MODE_TORQUE = 0
MODE_DAMPING = 1
_ZERO4 = (0.0, 0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------------------------
# gains and options


@dataclass(frozen=True)
class LegGains:
    kp: float   # [N/m]
    kd: float   # [N s/m]


@dataclass
class ControllerGains:
    """Controller gains and law options (``config/controller.yaml``, section ``gains`` etc.)."""

    #: phase type -> leg -> Cartesian impedance gains (Table 5)
    phase: dict[str, dict[str, LegGains]] = field(default_factory=dict)
    stance_cap: float = 0.15             # stance impedance effort cap, fraction of |F_des|
    stance_target: str = "momentum"      # leg: foot-hip from the plan nodes; com: the closed-form CoM;
                                         # momentum: CoM and angular momentum (closed form)
    mom_kp: float = 100.0                # momentum target: CoM stiffness [N/m]
    mom_kd: float = 20.0                 # [N s/m]
    mom_kk: float = 30.0                 # angular momentum gain [1/s]
    swing_frame: str = "com"             # world: planned joints rotated by the planned torso angle;
                                         # torso: ... by the measured one; com: the planned foot
                                         # position relative to the CoM (see ControlLaw)
    swing_clearance_m: float = 0.0       # > 0: swing-foot targets never below this height (world)
    leg_compensation: str = "inverse_dynamics"  # none | gravity | specific_force | inverse_dynamics
    damping_kd: float = 0.3              # [N m s/rad] damping mode
    hold_kp: float = 8.0                 # [N m/rad] joint impedance of hold/armed
    hold_kd: float = 0.2                 # [N m s/rad]
    landing_kp: float = 8.0              # [N m/rad] joint impedance after a landing
    landing_kd: float = 0.25             # [N m s/rad]
    landing_blend_s: float = 0.25        # [s] touchdown posture -> landing posture
    landing_ff_ramp_s: float = 0.03      # [s] weight feed-forward ramp after a foot touches
    landing_posture: str = "initial"     # "initial" (plan start posture) or a robot.yaml posture
    post_plan: str = "balance"           # after the plan: balance (VMC, see BalanceLaw) or joint (HoldLaw PD)
    bal_kp_x: float = 30.0               # [1/s^2] CoM x stiffness (per unit mass) of the balance law
    bal_kd_x: float = 8.0                # [1/s]
    bal_kp_z: float = 100.0              # [1/s^2]
    bal_kd_z: float = 14.0               # [1/s]
    bal_kp_pitch: float = 3.0            # [N m/rad]
    bal_kd_pitch: float = 0.25           # [N m s/rad]
    bal_mu: float = 0.6                  # friction coefficient used to clamp the distributed GRFs
    landing_height_m: float = 0.13       # CoM height the landing settles to [m]
    landing_swing_kp: float = 500.0      # [N/m] legs still in the air after the plan (Table 5 aerial)
    landing_swing_kd: float = 4.0        # [N s/m]
    contact_release_m: float = 0.01      # contact hysteresis: a foot counts as lifted above this [m]
    touchdown: str = "time"              # phase switch: "time" or "kinematic"
    touchdown_height_m: float = 0.004    # foot point height below which a foot counts as down
    touchdown_early_s: float = 0.03
    touchdown_late_s: float = 0.05

    def leg(self, phase_type: str, leg: str) -> LegGains:
        return self.phase[phase_type][leg]


def default_controller_config_path() -> Path:
    return config_dir() / "controller.yaml"


def gains_from_dict(data: Mapping[str, Any]) -> ControllerGains:
    """Parse the ``gains``/``law`` sections of controller.yaml (see that file)."""
    g = ControllerGains()
    table = data.get("gains")
    if not isinstance(table, Mapping):
        raise ValueError("controller config: missing 'gains' section (Table 5 per phase)")
    for ptype in PHASE_TYPES:
        if ptype not in table:
            raise ValueError(f"gains.{ptype}: missing (need all of {', '.join(PHASE_TYPES)})")
        g.phase[ptype] = {}
        for leg in LEGS:
            entry = table[ptype].get(leg) if isinstance(table[ptype], Mapping) else None
            if not isinstance(entry, Mapping) or "kp" not in entry or "kd" not in entry:
                raise ValueError(f"gains.{ptype}.{leg}: expected {{kp: N/m, kd: N s/m}}")
            kp, kd = float(entry["kp"]), float(entry["kd"])
            if not (math.isfinite(kp) and math.isfinite(kd) and kp >= 0 and kd >= 0):
                raise ValueError(f"gains.{ptype}.{leg}: kp and kd must be finite and >= 0")
            g.phase[ptype][leg] = LegGains(kp, kd)
    law = data.get("law", {}) or {}
    for name, cur in list(vars(g).items()):
        if name == "phase" or name not in law:
            continue
        v = law[name]
        if isinstance(cur, bool):
            g.__dict__[name] = bool(v)
        elif isinstance(cur, str):
            g.__dict__[name] = str(v)
        else:
            fv = float(v)
            if not math.isfinite(fv) or fv < 0:
                raise ValueError(f"law.{name}: must be finite and >= 0, got {v!r}")
            g.__dict__[name] = fv
    if g.leg_compensation not in LEG_COMPENSATIONS:
        raise ValueError(f"law.leg_compensation: expected one of {LEG_COMPENSATIONS}, got {g.leg_compensation!r}")
    if g.stance_target not in STANCE_TARGETS:
        raise ValueError(f"law.stance_target: expected one of {STANCE_TARGETS}, got {g.stance_target!r}")
    if g.swing_frame not in SWING_FRAMES:
        raise ValueError(f"law.swing_frame: expected one of {SWING_FRAMES}, got {g.swing_frame!r}")
    if g.post_plan not in ("balance", "joint"):
        raise ValueError(f"law.post_plan: expected 'balance' or 'joint', got {g.post_plan!r}")
    if g.touchdown not in ("time", "kinematic"):
        raise ValueError(f"law.touchdown: expected 'time' or 'kinematic', got {g.touchdown!r}")
    return g


def load_config(path: str | Path | None = None) -> dict[str, Any]:
    """The controller parameters of a YAML file: ``controller.ros__parameters`` (a ROS 2
    parameters file, like config/controller.yaml) or the top level (a plain gains file)."""
    import yaml

    path = Path(path) if path else default_controller_config_path()
    with open(path) as fh:
        data = yaml.safe_load(fh) or {}
    if not isinstance(data, Mapping):
        raise ValueError(f"{path}: expected a mapping")
    for key in ("controller", "/controller", "/**"):
        sec = data.get(key)
        if isinstance(sec, Mapping) and isinstance(sec.get("ros__parameters"), Mapping):
            return dict(sec["ros__parameters"])
    return dict(data)


def load_gains(path: str | Path | None = None) -> ControllerGains:
    return gains_from_dict(load_config(path))


# ----------------------------------------------------------------------------------------------
# command


class Command:
    """One joint command, ACTUATED_JOINTS order. ``tau`` is the torque the bridge will apply
    (before its clamp) computed on the state the command answers (for reporting)."""

    __slots__ = ("mode", "effort", "position", "velocity", "kp", "kd", "tau", "phase", "t")

    def __init__(self, mode: int, effort: Sequence[float], position: Sequence[float] = _ZERO4,
                 velocity: Sequence[float] = _ZERO4, kp: Sequence[float] = _ZERO4,
                 kd: Sequence[float] = _ZERO4, tau: Sequence[float] | None = None,
                 phase: int = -1, t: float = 0.0):
        self.mode = mode
        self.effort = effort
        self.position = position
        self.velocity = velocity
        self.kp = kp
        self.kd = kd
        self.tau = effort if tau is None else tau
        self.phase = phase
        self.t = t

    def __repr__(self) -> str:
        return (f"Command(mode={self.mode}, effort={tuple(round(x, 4) for x in self.effort)}, "
                f"tau={tuple(round(x, 4) for x in self.tau)}, phase={self.phase}, t={self.t:.4f})")


def damping_command(dq: Sequence[float] | None, kd: float, reason_phase: int = -1) -> Command:
    kds = (kd, kd, kd, kd)
    tau = _ZERO4 if dq is None else tuple(-kd * float(dq[i]) for i in range(3, 7))
    return Command(MODE_DAMPING, _ZERO4, _ZERO4, _ZERO4, _ZERO4, kds, tau, reason_phase)


# ----------------------------------------------------------------------------------------------
# robot geometry in floats


class _Robot:
    __slots__ = ("l0h", "l1", "l2", "m", "g", "mt", "ms", "mtor", "mA", "mB", "itor", "ith", "ish")

    def __init__(self, p: RobotParams):
        self.l0h = 0.5 * p.l0
        self.l1 = p.thigh.length
        self.l2 = p.shank.length
        self.mt = p.thigh.mass
        self.ms = p.shank.mass
        self.mtor = p.torso.mass
        self.itor, self.ith, self.ish = p.torso.inertia, p.thigh.inertia, p.shank.inertia
        self.m = p.total_mass
        self.g = p.gravity
        # leg "weight" moments under a specific force e = (ex, ez) [m/s^2]:
        #   tau_hip  = mA (cos a1 ez - sin a1 ex) + mB (cos a2 ez - sin a2 ex)
        #   tau_knee = mB (cos a2 ez - sin a2 ex)
        # (gravity: e = (0, g); thigh CoM at l1/2, shank CoM at l1 + l2/2 along the leg)
        self.mA = self.mt * 0.5 * self.l1 + self.ms * self.l1
        self.mB = self.ms * 0.5 * self.l2


def foot_heights(q: Sequence[float], robot: _Robot) -> tuple[float, float]:
    """World z of the (front, hind) foot points from the torso-base state (floats)."""
    z_t, q_tor = q[1], q[2]
    s = robot.l0h * math.sin(q_tor)
    l1, l2 = robot.l1, robot.l2
    a1 = q_tor + q[3]
    zf = z_t + s + l1 * math.sin(a1) + l2 * math.sin(a1 + q[4])
    a1 = q_tor + q[5]
    zh = z_t - s + l1 * math.sin(a1) + l2 * math.sin(a1 + q[6])
    return zf, zh


def com_estimate(q: Sequence[float], robot: _Robot) -> tuple[float, float]:
    """CoM (x, z) from the torso-base state (floats; the link CoMs at the link midpoints)."""
    x_t, z_t, q_tor = q[0], q[1], q[2]
    ct, st = math.cos(q_tor), math.sin(q_tor)
    l1, l2, mt, ms = robot.l1, robot.l2, robot.mt, robot.ms
    sx = sz = 0.0
    for sign, ih in ((1.0, 3), (-1.0, 5)):
        hx, hz = sign * robot.l0h * ct, sign * robot.l0h * st
        a1 = q_tor + q[ih]
        a2 = a1 + q[ih + 1]
        c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
        sx += mt * (hx + 0.5 * l1 * c1) + ms * (hx + l1 * c1 + 0.5 * l2 * c2)
        sz += mt * (hz + 0.5 * l1 * s1) + ms * (hz + l1 * s1 + 0.5 * l2 * s2)
    return x_t + sx / robot.m, z_t + sz / robot.m


def com_state(q: Sequence[float], dq: Sequence[float], robot: _Robot) -> tuple[float, float, float, float]:
    """CoM (x, z) and its velocity (vx, vz) from the torso-base state (floats)."""
    q_tor, w_tor = q[2], dq[2]
    ct, st = math.cos(q_tor), math.sin(q_tor)
    l1, l2, mt, ms = robot.l1, robot.l2, robot.mt, robot.ms
    h1, h2 = 0.5 * l1, 0.5 * l2
    sx = sz = svx = svz = 0.0
    for sign, ih in ((1.0, 3), (-1.0, 5)):
        hx, hz = sign * robot.l0h * ct, sign * robot.l0h * st
        hvx, hvz = -hz * w_tor, hx * w_tor
        a1 = q_tor + q[ih]
        a2 = a1 + q[ih + 1]
        w1 = w_tor + dq[ih]
        w2 = w1 + dq[ih + 1]
        c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
        sx += (mt + ms) * hx + (mt * h1 + ms * l1) * c1 + ms * h2 * c2
        sz += (mt + ms) * hz + (mt * h1 + ms * l1) * s1 + ms * h2 * s2
        svx += (mt + ms) * hvx - (mt * h1 + ms * l1) * s1 * w1 - ms * h2 * s2 * w2
        svz += (mt + ms) * hvz + (mt * h1 + ms * l1) * c1 * w1 + ms * h2 * c2 * w2
    im = 1.0 / robot.m
    return q[0] + sx * im, q[1] + sz * im, dq[0] + svx * im, dq[1] + svz * im


def _centroidal_rel(r: "_Robot", ct: float, st: float, w_tor: float, kin) -> tuple:
    """CoM offset (x, z) from the torso centre, its velocity relative to the torso centre, and
    the angular momentum about the CoM, from the tick's per-leg kinematics ``kin`` (front, hind:
    (cos a1, sin a1, .., .., .., .., .., .., cos a2, sin a2, ω_thigh, ω_shank))."""
    l0h, l1, mt, ms = r.l0h, r.l1, r.mt, r.ms
    h1 = 0.5 * l1
    h2 = 0.5 * r.l2
    M = r.m
    # link CoMs (m, px, pz, vx, vz, I, ω) relative to the torso centre
    kf, kh = kin[0], kin[1]
    hxf, hzf = l0h * ct, l0h * st
    hvxf, hvzf = -hzf * w_tor, hxf * w_tor
    c1, s1, ca2, sa2, w1, w2 = kf[0], kf[1], kf[8], kf[9], kf[10], kf[11]
    tfx, tfz = hxf + h1 * c1, hzf + h1 * s1
    tfvx, tfvz = hvxf - h1 * s1 * w1, hvzf + h1 * c1 * w1
    sfx, sfz = hxf + l1 * c1 + h2 * ca2, hzf + l1 * s1 + h2 * sa2
    sfvx, sfvz = hvxf - l1 * s1 * w1 - h2 * sa2 * w2, hvzf + l1 * c1 * w1 + h2 * ca2 * w2
    wtf, wsf = w1, w2
    c1, s1, ca2, sa2, w1, w2 = kh[0], kh[1], kh[8], kh[9], kh[10], kh[11]
    thx, thz = -hxf + h1 * c1, -hzf + h1 * s1
    thvx, thvz = -hvxf - h1 * s1 * w1, -hvzf + h1 * c1 * w1
    shx, shz = -hxf + l1 * c1 + h2 * ca2, -hzf + l1 * s1 + h2 * sa2
    shvx, shvz = -hvxf - l1 * s1 * w1 - h2 * sa2 * w2, -hvzf + l1 * c1 * w1 + h2 * ca2 * w2
    cx = (mt * (tfx + thx) + ms * (sfx + shx)) / M
    cz = (mt * (tfz + thz) + ms * (sfz + shz)) / M
    cvx = (mt * (tfvx + thvx) + ms * (sfvx + shvx)) / M
    cvz = (mt * (tfvz + thvz) + ms * (sfvz + shvz)) / M
    # k = Σ m (p − c) × (v − v_c) + I ω   (the torso CoM is the torso centre, p = v = 0)
    k = (r.mtor * ((-cx) * (-cvz) - (-cz) * (-cvx))
         + mt * ((tfx - cx) * (tfvz - cvz) - (tfz - cz) * (tfvx - cvx))
         + mt * ((thx - cx) * (thvz - cvz) - (thz - cz) * (thvx - cvx))
         + ms * ((sfx - cx) * (sfvz - cvz) - (sfz - cz) * (sfvx - cvx))
         + ms * ((shx - cx) * (shvz - cvz) - (shz - cz) * (shvx - cvx))
         + r.itor * w_tor + r.ith * (wtf + w1) + r.ish * (wsf + w2))
    return cx, cz, cvx, cvz, k


def centroidal_state(q: Sequence[float], dq: Sequence[float], robot: _Robot):
    """(x, z, vx, vz, k): CoM, CoM velocity and the angular momentum about the CoM (CCW
    positive, DESIGN.md §2) from the torso-base state, in floats."""
    q_tor, w_tor = q[2], dq[2]
    ct, st = math.cos(q_tor), math.sin(q_tor)
    l1, l2, mt, ms = robot.l1, robot.l2, robot.mt, robot.ms
    h1, h2 = 0.5 * l1, 0.5 * l2
    # link CoMs relative to the torso centre, their velocities relative to its velocity
    pts = []   # (m, px, pz, vx, vz, inertia, omega)
    pts.append((robot.mtor, 0.0, 0.0, 0.0, 0.0, robot.itor, w_tor))
    for sign, ih in ((1.0, 3), (-1.0, 5)):
        hx, hz = sign * robot.l0h * ct, sign * robot.l0h * st
        hvx, hvz = -hz * w_tor, hx * w_tor
        a1 = q_tor + q[ih]
        a2 = a1 + q[ih + 1]
        w1 = w_tor + dq[ih]
        w2 = w1 + dq[ih + 1]
        c1, s1, c2, s2 = math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)
        pts.append((mt, hx + h1 * c1, hz + h1 * s1, hvx - h1 * s1 * w1, hvz + h1 * c1 * w1, robot.ith, w1))
        kx, kz = hx + l1 * c1, hz + l1 * s1
        kvx, kvz = hvx - l1 * s1 * w1, hvz + l1 * c1 * w1
        pts.append((ms, kx + h2 * c2, kz + h2 * s2, kvx - h2 * s2 * w2, kvz + h2 * c2 * w2, robot.ish, w2))
    M = robot.m
    cx = sum(p[0] * p[1] for p in pts) / M
    cz = sum(p[0] * p[2] for p in pts) / M
    cvx = sum(p[0] * p[3] for p in pts) / M
    cvz = sum(p[0] * p[4] for p in pts) / M
    k = 0.0
    for mi, px, pz, vx, vz, ii, wi in pts:
        k += mi * ((px - cx) * (vz - cvz) - (pz - cz) * (vx - cvx)) + ii * wi
    return q[0] + cx, q[1] + cz, dq[0] + cvx, dq[1] + cvz, k


def foot_positions(q: Sequence[float], robot: _Robot) -> tuple[tuple[float, float], tuple[float, float]]:
    """World (x, z) of the (front, hind) foot points from the torso-base state."""
    out = []
    for sign, ih in ((1.0, 3), (-1.0, 5)):
        hx = q[0] + sign * robot.l0h * math.cos(q[2])
        hz = q[1] + sign * robot.l0h * math.sin(q[2])
        x, z, _ = leg_point(q[2], q[ih], q[ih + 1], robot.l1, robot.l2)
        out.append((hx + x, hz + z))
    return out[0], out[1]


# ----------------------------------------------------------------------------------------------
# the plan law


class ControlLaw:
    """Executes one plan. Build once (``ControlLaw(plan, gains)``), then ``tick`` every period.

    ``tick(t, q, dq)`` takes plan time t [s] (0 = plan start) and the torso-base state; it
    returns a :class:`Command`. After the plan's end it returns the hold/landing command.
    The only state is the phase schedule (touchdown shifts) and the landing bookkeeping, both
    functions of the ticks seen so far and idempotent for a repeated tick.
    """

    def __init__(self, plan: Plan, gains: ControllerGains, params: RobotParams | None = None):
        self.plan = plan
        self.gains = gains
        self.params = params if params is not None else load_robot_params()
        self.robot = _Robot(self.params)
        r = self.robot
        def k_of_node(qc, dqc):
            return centroidal_state((0.0, 0.0, *[float(v) for v in qc[2:7]]),
                                    (0.0, 0.0, *[float(v) for v in dqc[2:7]]), r)[4]

        self.tracks: list[PhaseTrack] = build_tracks(plan, r.l1, r.l2, r.m, r.g, k_of_node)
        self.schedule = PhaseSchedule(self.tracks, gains.touchdown, gains.touchdown_early_s,
                                      gains.touchdown_late_s)
        # per phase: ((leg, is_stance, ih, ik, kp, kd, payload), ...) in LEGS order
        self._legs_per_phase = []
        for tr in self.tracks:
            rows = []
            for leg in LEGS:
                lg = gains.leg(tr.type, leg)
                ih, ik = LEG_INDEX[leg]
                if leg in tr.stance:
                    rows.append((leg, True, ih, ik, lg.kp, lg.kd, tr.grf[leg], tr.stance_targets.get(leg)))
                else:
                    rows.append((leg, False, ih, ik, lg.kp, lg.kd, tr.swing[leg], None))
            self._legs_per_phase.append(tuple(rows))
        if gains.post_plan == "balance":
            self.hold = BalanceLaw.after_plan(plan, self.tracks, gains, self.robot)
        else:
            self.hold = HoldLaw.after_plan(plan, self.tracks, gains, self.robot, self.params)
        self.armed = HoldLaw.before_plan(plan, self.tracks, gains, self.robot)
        self.comp = gains.leg_compensation
        self._leg_tables = None
        if self.comp == "inverse_dynamics":
            from .leg_dynamics import LegTable, leg_dynamics_tables

            self._leg_tables = [LegTable(ts, rows) for ts, rows in leg_dynamics_tables(plan, self.tracks)]
        # per phase: sum of the stance GRFs (curves) for the specific-force compensation
        self._sum_f = []
        for tr in self.tracks:
            self._sum_f.append(grf_sum_curves(plan.phases[tr.index], tr.duration))
        self.stance_cap = gains.stance_cap
        self.com_target = gains.stance_target == "com"
        self.mom_target = gains.stance_target == "momentum"
        self.swing_world = gains.swing_frame == "world"
        self._swing_com = None
        if gains.swing_frame == "com":
            from .leg_dynamics import swing_com_tables

            self._swing_com = swing_com_tables(plan, self.tracks)
        self.clearance = gains.swing_clearance_m
        self.last_phase = -1
        self.last_com_planned = (math.nan, math.nan)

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

    def phase_type(self, k: int) -> str:
        return self.tracks[k].type if 0 <= k < len(self.tracks) else ""

    # -- the tick -------------------------------------------------------------------------
    def tick(self, t: float, q: Sequence[float], dq: Sequence[float]) -> Command:
        r = self.robot
        if self.schedule.touchdown == "kinematic":
            zf, zh = foot_heights(q, r)
            h = self.gains.touchdown_height_m
            k, tau_local = self.schedule.locate(t, zf <= h, zh <= h)
        else:
            k, tau_local = self.schedule.locate(t)
        if k < 0:
            self.last_phase = -1
            return self.hold.tick(tau_local, q, dq)
        self.last_phase = k
        tr = self.tracks[k]
        cx, cz = tr.com
        t_abs = tr.t_start + tau_local            # plan time of the unshifted plan (nodes)
        comp = self.comp
        if comp == "inverse_dynamics":
            ff = self._leg_tables[k].at(tau_local)
            comp_on = False
        elif comp == "specific_force":
            sfx, sfz = self._sum_f[k]
            inv_m = 1.0 / r.m
            ex = sfx(tau_local) * inv_m if sfx is not None else 0.0
            ez = sfz(tau_local) * inv_m if sfz is not None else 0.0
            comp_on = sfx is not None
        elif comp == "gravity":
            ex, ez = 0.0, r.g
            comp_on = True
        else:
            ex = ez = 0.0
            comp_on = False
        q_tor = q[2]
        w_tor = dq[2]
        l1, l2 = r.l1, r.l2
        ct = math.cos(q_tor)
        st = math.sin(q_tor)
        # pass 1: leg kinematics (foot - hip in world axes, its velocity), both legs
        kin = []
        for leg, stance, ih, ik, kp, kd, payload, target in self._legs_per_phase[k]:
            a1 = q_tor + q[ih]
            a2 = a1 + q[ik]
            c1 = math.cos(a1)
            s1 = math.sin(a1)
            ca2 = math.cos(a2)
            sa2 = math.sin(a2)
            c2 = l2 * ca2
            s2 = l2 * sa2
            x = l1 * c1 + c2
            z = l1 * s1 + s2
            wh = w_tor + dq[ih]
            wk = dq[ik]
            kin.append((c1, s1, c2, s2, x, z, -z * wh - s2 * wk, x * wh + c2 * wk, ca2, sa2, wh, wh + wk))
        mom_fb = self.mom_target and tr.stance and tr.k is not None
        com_fb = self.com_target and tr.stance
        swing_com = self._swing_com[k] if self._swing_com is not None and tr.swing_legs else None
        if mom_fb or swing_com or com_fb:
            # CoM and angular momentum about it, relative to the torso centre (the pass-1 trig)
            mx, mz, mvx, mvz, mk = _centroidal_rel(r, ct, st, w_tor, kin)
        if mom_fb or com_fb:
            pcx, pvx = cx.value_and_derivative(tau_local)
            pcz, pvz = cz.value_and_derivative(tau_local)
            self.last_com_planned = (pcx, pcz)
            ax0, az0 = q[0] + mx, q[1] + mz          # world CoM
            avx, avz = dq[0] + mvx, dq[1] + mvz
        else:
            self.last_com_planned = (cx(tau_local), cz(tau_local))
        if mom_fb:
            # centroidal-momentum stance impedance: the GRF correction that brings the CoM and
            # the angular momentum back to the plan's closed form, per stance foot
            g_ = self.gains
            dfx = g_.mom_kp * (pcx - ax0) + g_.mom_kd * (pvx - avx)
            dfz = g_.mom_kp * (pcz - az0) + g_.mom_kd * (pvz - avz)
            dmom = g_.mom_kk * (tr.k(tau_local) - mk)
            l0h = r.l0h
            # feet relative to the CoM: hip offset + foot - hip - CoM offset
            dxf = l0h * ct + kin[0][4] - mx
            dzf = l0h * st + kin[0][5] - mz
            dxh = -l0h * ct + kin[1][4] - mx
            dzh = -l0h * st + kin[1][5] - mz
            if len(tr.stance) == 2:
                u = _distribute(dfx, dfz, dmom, dxf, dzf, dxh, dzh)
                corr = {"front": (u[0], u[1]), "hind": (u[2], u[3])}
            else:
                leg0 = tr.stance[0]
                px_, pz_ = (dxf, dzf) if leg0 == "front" else (dxh, dzh)
                ax_, az_ = -pz_, px_                     # d x u = a . u
                n2 = ax_ * ax_ + az_ * az_
                w_ = 1.0 / n2 if n2 > 1e-4 else 1e4
                bx, bz = dfx + w_ * dmom * ax_, dfz + w_ * dmom * az_
                sc_ = w_ * (ax_ * bx + az_ * bz) / (1.0 + w_ * n2)
                corr = {leg0: (bx - sc_ * ax_, bz - sc_ * az_)}
        elif com_fb:
            share = 1.0 / len(tr.stance)
            e_x, e_z = (pcx - ax0) * share, (pcz - az0) * share
            e_vx, e_vz = (pvx - avx) * share, (pvz - avz) * share
        if tr.swing_legs and not swing_com:
            if self.swing_world and tr.torso is not None:
                th_ref, w_ref = tr.torso.at(t_abs)
            else:
                th_ref, w_ref = q_tor, w_tor
        # pass 2: torques
        mA, mB_l2 = r.mA, r.mB / l2
        out = [0.0, 0.0, 0.0, 0.0]
        j = 0
        for (leg, stance, ih, ik, kp, kd, payload, target), kn in zip(self._legs_per_phase[k], kin):
            c1, s1, c2, s2, x, z, vx, vz = kn[:8]
            if stance:
                cfx, cfz = payload
                fx = cfx(tau_local)
                fz = cfz(tau_local)
                th = z * fx - x * fz            # -J^T F
                tk = s2 * fx - c2 * fz
                if mom_fb:
                    ix, iz = corr[leg]
                    ix, iz = -ix, -iz            # the leg pushes the foot with -(GRF correction)
                elif com_fb:
                    ix = -(kp * e_x + kd * e_vx)
                    iz = -(kp * e_z + kd * e_vz)
                elif target is not None and (kp > 0.0 or kd > 0.0):
                    px, pz, pvx, pvz = target.at(t_abs)
                    ix = kp * (px - x) + kd * (pvx - vx)
                    iz = kp * (pz - z) + kd * (pvz - vz)
                else:
                    ix = iz = 0.0
                if ix != 0.0 or iz != 0.0:
                    cap = self.stance_cap * math.sqrt(fx * fx + fz * fz)
                    nrm = math.sqrt(ix * ix + iz * iz)
                    if nrm > cap:
                        sc = cap / nrm if nrm > 0.0 else 0.0
                        ix *= sc
                        iz *= sc
                    th += -z * ix + x * iz       # +J^T F_imp
                    tk += -s2 * ix + c2 * iz
            else:
                if swing_com:
                    # target foot - hip = planned (foot - CoM) - actual (hip - CoM), world axes
                    sgn = r.l0h if ih == 3 else -r.l0h
                    hx_, hz_ = sgn * ct, sgn * st
                    pfx, pfz, pfvx, pfvz = swing_com[leg].at(tau_local)
                    xd, zd = pfx - (hx_ - mx), pfz - (hz_ - mz)
                    vxd, vzd = pfvx - (-hz_ * w_tor - mvx), pfvz - (hx_ * w_tor - mvz)
                else:
                    xd, zd, vxd, vzd = self._swing_joint_target(payload, tau_local, th_ref, w_ref)
                if self.clearance > 0.0:
                    # ground guard: the target foot never below the clearance height (world)
                    sgn = r.l0h if ih == 3 else -r.l0h
                    z_hip = q[1] + sgn * st
                    if z_hip + zd < self.clearance:
                        zd = self.clearance - z_hip
                        if vzd < 0.0:
                            vzd = 0.0
                fx = kp * (xd - x) + kd * (vxd - vx)
                fz = kp * (zd - z) + kd * (vzd - vz)
                th = -z * fx + x * fz             # +J^T F
                tk = -s2 * fx + c2 * fz
            if comp_on:
                gk = mB_l2 * (c2 * ez - s2 * ex)
                th += mA * (c1 * ez - s1 * ex) + gk
                tk += gk
            out[j] = th
            out[j + 1] = tk
            j += 2
        if comp == "inverse_dynamics":
            out[0] += ff[0]
            out[1] += ff[1]
            out[2] += ff[2]
            out[3] += ff[3]
        return Command(MODE_TORQUE, out, phase=k, t=t)

    def _swing_joint_target(self, payload, tau_local: float, th_ref: float, w_ref: float):
        """Foot - hip (world) and its velocity from the Bézier swing joints rotated by th_ref."""
        l1, l2 = self.robot.l1, self.robot.l2
        ch, cknee = payload
        qhd, dqhd = ch.value_and_derivative(tau_local)
        qkd, dqkd = cknee.value_and_derivative(tau_local)
        b1 = th_ref + qhd
        b2 = b1 + qkd
        dc2 = l2 * math.cos(b2)
        ds2 = l2 * math.sin(b2)
        xd = l1 * math.cos(b1) + dc2
        zd = l1 * math.sin(b1) + ds2
        whd = w_ref + dqhd
        return xd, zd, -zd * whd - ds2 * dqkd, xd * whd + dc2 * dqkd

    def armed_tick(self, q: Sequence[float], dq: Sequence[float]) -> Command:
        """Command while the plan is loaded but not started: hold its initial posture."""
        return self.armed.tick(0.0, q, dq)


# ----------------------------------------------------------------------------------------------
# hold / landing


def leg_weight_torques(robot: _Robot, q_tor: float, qh: float, qk: float, ex: float = 0.0,
                       ez: float | None = None) -> tuple[float, float]:
    """(hip, knee) torques that carry the leg's own links under the specific force (ex, ez)
    [m/s²] (default: gravity, (0, g))."""
    if ez is None:
        ez = robot.g
    a1 = q_tor + qh
    a2 = a1 + qk
    gk = robot.mB * (math.cos(a2) * ez - math.sin(a2) * ex)
    return robot.mA * (math.cos(a1) * ez - math.sin(a1) * ex) + gk, gk


class HoldLaw:
    """Joint impedance to a target posture (bridge-side PD) + GRF / gravity feed-forward.

    ``fixed_ff``: ``{foot: (fx, fz)}`` feed-forward GRFs applied regardless of contact (hold
    after a stand-up, armed). ``weight_ff``: instead share ``m g`` among the feet detected on
    the ground (landing). ``blend``: targets move from ``start`` to ``target`` in ``blend_s``.
    """

    def __init__(self, start: Sequence[float], target: Sequence[float], kp: float, kd: float,
                 robot: _Robot, leg_comp: bool, fixed_ff: Mapping[str, tuple[float, float]] | None,
                 weight_ff: bool = False, blend_s: float = 0.0, ff_ramp_s: float = 0.0,
                 height_m: float = 0.004, kind: str = "hold"):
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
        self.height_m = height_m
        self.kind = kind
        self.reset()

    def reset(self) -> None:
        self.t_touch = {"front": math.inf, "hind": math.inf}

    @classmethod
    def after_plan(cls, plan: Plan, tracks: Sequence[PhaseTrack], gains: ControllerGains,
                   robot: _Robot, params: RobotParams) -> "HoldLaw":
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
                   ff_ramp_s=gains.landing_ff_ramp_s, height_m=gains.touchdown_height_m,
                   kind="landing")

    @classmethod
    def before_plan(cls, plan: Plan, tracks: Sequence[PhaseTrack], gains: ControllerGains,
                    robot: _Robot) -> "HoldLaw":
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

    def tick(self, t: float, q: Sequence[float], dq: Sequence[float]) -> Command:
        """t: time since the hold began [s]."""
        r = self.robot
        pos = self.targets(t)
        q_tor = q[2]
        eff = [0.0, 0.0, 0.0, 0.0]
        forces: dict[str, tuple[float, float]] = {}
        if self.fixed_ff:
            forces = self.fixed_ff
        elif self.weight_ff:
            zf, zh = foot_heights(q, r)
            down = {"front": zf <= self.height_m, "hind": zh <= self.height_m}
            for f in LEGS:
                if down[f] and self.t_touch[f] == math.inf:
                    self.t_touch[f] = t
                elif not down[f] and t < self.t_touch[f]:
                    pass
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
        return Command(MODE_TORQUE, eff, pos, _ZERO4, kp, kd, tau, -1, t)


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

    Each tick: the feet on the ground (kinematic foot height with hysteresis, or fixed) share a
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

    def __init__(self, robot: _Robot, gains: ControllerGains, kind: str,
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
                   robot: _Robot) -> "BalanceLaw":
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

    def tick(self, t: float, q: Sequence[float], dq: Sequence[float]) -> Command:
        r, g = self.robot, self.g
        q_tor, w_tor = q[2], dq[2]
        l1, l2 = r.l1, r.l2
        legs = []
        for leg, ih, sgn in (("front", 3, 1.0), ("hind", 5, -1.0)):
            a1 = q_tor + q[ih]
            a2 = a1 + q[ih + 1]
            c1, s1 = math.cos(a1), math.sin(a1)
            c2, s2 = l2 * math.cos(a2), l2 * math.sin(a2)
            x, z = l1 * c1 + c2, l1 * s1 + s2
            wh, wk = w_tor + dq[ih], dq[ih + 1]
            vx, vz = -z * wh - s2 * wk, x * wh + c2 * wk
            hx = q[0] + sgn * r.l0h * math.cos(q_tor)
            hz = q[1] + sgn * r.l0h * math.sin(q_tor)
            if not self.fixed_contact:
                zf = hz + z
                if zf <= g.touchdown_height_m:
                    self.contact[leg] = True
                elif zf > g.contact_release_m:
                    self.contact[leg] = False
            legs.append((leg, ih, a1, a2, c1, s1, c2, s2, x, z, vx, vz, hx + x, hz + z))
        down = [L for L in legs if self.contact[L[0]]]
        forces: dict[str, tuple[float, float]] = {}
        if down:
            cxm, czm, cvx, cvz = com_state(q, dq, r)
            m = r.m
            if self.x_ref is not None:
                x_ref = self.x_ref
            elif len(down) == 2:
                x_ref = 0.5 * (down[0][12] + down[1][12])
            else:
                x_ref = None
            fx_d = m * (-g.bal_kd_x * cvx + (g.bal_kp_x * (x_ref - cxm) if x_ref is not None else 0.0))
            fz_d = m * (r.g + g.bal_kp_z * (self.z_ref - czm) - g.bal_kd_z * cvz)
            if fz_d < 0.0:
                fz_d = 0.0
            if len(down) == 1:
                # one foot: only forces along the foot -> CoM line (no moment about the CoM, which
                # one contact cannot balance); the desired CoM force projected on that line
                ux, uz = cxm - down[0][12], czm - down[0][13]
                nrm = math.hypot(ux, uz)
                if nrm > 1e-6:
                    ux, uz = ux / nrm, uz / nrm
                    fn = fx_d * ux + fz_d * uz
                    fn = fn if fn > 0.0 else 0.0
                    forces[down[0][0]] = _friction_clamp(fn * ux, fn * uz, g.bal_mu)
            else:
                m_d = -g.bal_kp_pitch * (q_tor - self.pitch_ref) - g.bal_kd_pitch * w_tor
                (ff, hh) = down
                dxf, dzf = ff[12] - cxm, ff[13] - czm
                dxh, dzh = hh[12] - cxm, hh[13] - czm
                u = _distribute(fx_d, fz_d, m_d, dxf, dzf, dxh, dzh)
                forces[ff[0]] = _friction_clamp(u[0], u[1], g.bal_mu)
                forces[hh[0]] = _friction_clamp(u[2], u[3], g.bal_mu)
        eff = [0.0, 0.0, 0.0, 0.0]
        blend = 1.0 if g.landing_blend_s <= 0.0 else min(max(t / g.landing_blend_s, 0.0), 1.0)
        blend = blend * blend * (3.0 - 2.0 * blend)
        for j, L in enumerate(legs):
            leg, ih, a1, a2, c1, s1, c2, s2, x, z, vx, vz = L[:12]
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
            if down and g.leg_compensation != "none":
                gk = r.mB / l2 * c2 * r.g
                th += r.mA * c1 * r.g + gk
                tk += gk
            eff[2 * j] = th
            eff[2 * j + 1] = tk
        return Command(MODE_TORQUE, eff, phase=-1, t=t)


def _friction_clamp(fx: float, fz: float, mu: float) -> tuple[float, float]:
    if fz <= 0.0:
        return 0.0, 0.0
    lim = mu * fz
    return (lim if fx > lim else (-lim if fx < -lim else fx)), fz


def _distribute(fx: float, fz: float, mom: float, dxf: float, dzf: float, dxh: float, dzh: float):
    """Two-foot GRFs (fxf, fzf, fxh, fzh) with sum (fx, fz) and moment ``mom`` about the CoM,
    minimum-norm deviation from the even split (A u = b, u = u0 + Aᵀ (A Aᵀ)⁻¹ (b − A u0))."""
    u0 = (0.5 * fx, 0.5 * fz, 0.5 * fx, 0.5 * fz)
    # rows: [1 0 1 0], [0 1 0 1], [-dzf dxf -dzh dxh]
    r3 = (-dzf, dxf, -dzh, dxh)
    m0 = r3[0] * u0[0] + r3[1] * u0[1] + r3[2] * u0[2] + r3[3] * u0[3]
    e = (0.0, 0.0, mom - m0)              # the even split already meets the sums
    # A A^T
    a13 = -dzf - dzh
    a23 = dxf + dxh
    a33 = dzf * dzf + dxf * dxf + dzh * dzh + dxh * dxh
    # solve [[2,0,a13],[0,2,a23],[a13,a23,a33]] y = e (e1 = e2 = 0)
    det = 2.0 * (2.0 * a33 - a23 * a23) - a13 * (2.0 * a13)   # expansion along the first row
    if abs(det) < 1e-12:
        return u0
    y3 = e[2] * 4.0 / det
    y1 = -a13 * y3 / 2.0
    y2 = -a23 * y3 / 2.0
    return (u0[0] + y1 + r3[0] * y3, u0[1] + y2 + r3[1] * y3,
            u0[2] + y1 + r3[2] * y3, u0[3] + y2 + r3[3] * y3)
