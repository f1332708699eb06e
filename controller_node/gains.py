"""Controller gains and control-law options (``config/controller.yaml``, sections ``gains`` and
``law``): the Table 5 Cartesian impedance gains per phase type and leg, and the options that
select the pieces of the tracking and post-plan laws (see ``docs/controller.md``)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from bezier_leap.plan import PHASE_TYPES
from bezier_leap.robot_params import config_dir

from .kinematics import LEGS

LEG_COMPENSATIONS = ("none", "gravity", "specific_force", "inverse_dynamics")
STANCE_TARGETS = ("leg", "com", "momentum")
SWING_FRAMES = ("world", "torso", "com")
POST_PLAN_LAWS = ("balance", "joint")
TOUCHDOWN_MODES = ("time", "kinematic")


@dataclass(frozen=True)
class LegGains:
    """Cartesian impedance gains of one leg (foot relative to hip)."""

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
    """``config/controller.yaml`` of the installed package."""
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
    if g.post_plan not in POST_PLAN_LAWS:
        raise ValueError(f"law.post_plan: expected one of {POST_PLAN_LAWS}, got {g.post_plan!r}")
    if g.touchdown not in TOUCHDOWN_MODES:
        raise ValueError(f"law.touchdown: expected one of {TOUCHDOWN_MODES}, got {g.touchdown!r}")
    return g


def load_config(path: str | Path | None = None) -> dict[str, Any]:
    """The controller parameters of a YAML file: ``controller.ros__parameters`` (a ROS 2
    parameters file, like config/controller.yaml) or the top level (a plain gains file)."""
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
    """:class:`ControllerGains` of a controller YAML file (default ``config/controller.yaml``)."""
    return gains_from_dict(load_config(path))

