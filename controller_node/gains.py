"""Controller gains and control-law options (``config/controller.yaml``, sections ``gains`` and
``law``): the Table 5 Cartesian impedance gains per phase type and leg, and the options that
select the pieces of the tracking and post-plan laws (see ``docs/controller.md``)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from bezier_leap.kinematics import LEGS
from bezier_leap.plan import PHASE_TYPES
from bezier_leap.robot_params import config_dir

LEG_COMPENSATIONS = ("none", "gravity", "specific_force", "inverse_dynamics")
STANCE_TARGETS = ("leg", "com", "momentum")
SWING_FRAMES = ("world", "torso", "com")
POST_PLAN_LAWS = ("balance", "joint")
TOUCHDOWN_MODES = ("time", "event")
PLAN_FRAMES = ("absolute", "start", "landing")


@dataclass(frozen=True)
class LegGains:
    """Cartesian impedance gains of one leg (foot relative to hip)."""

    kp: float   # [N/m]
    kd: float   # [N s/m]


def _option(default: Any, doc: str, lo: float | None = None, hi: float | None = None,
            choices: tuple[str, ...] | None = None) -> Any:
    """A law option: its default, description (with unit) and range or choices, which the node's
    parameter table (``controller_node/params.py``) and the docs are generated from."""
    return field(default=default, metadata={"doc": doc, "lo": lo, "hi": hi, "choices": choices})


@dataclass
class ControllerGains:
    """Controller gains and law options (``config/controller.yaml``, sections ``gains`` and ``law``)."""

    #: phase type -> leg -> Cartesian impedance gains (Table 5)
    phase: dict[str, dict[str, LegGains]] = field(default_factory=dict)
    #: task name -> law options that replace the ones above for that task's plans
    task_law: dict[str, dict[str, Any]] = field(default_factory=dict)
    stance_cap: float = _option(0.15, "stance impedance effort cap, fraction of |F_des|", 0.0, 1.0)
    stance_target: str = _option("momentum", "what the stance impedance regulates: leg (foot-hip from the "
                                 "plan nodes), com (the closed-form CoM), momentum (CoM and angular momentum)",
                                 choices=STANCE_TARGETS)
    mom_kp: float = _option(100.0, "[N/m] momentum target: CoM stiffness", 0.0, 1e4)
    mom_kd: float = _option(20.0, "[N s/m] momentum target: CoM damping", 0.0, 1e3)
    mom_kk: float = _option(30.0, "[1/s] momentum target: angular momentum gain", 0.0, 1e3)
    landing_mom_kp: float = _option(100.0, "[N/m] momentum target in the phases that begin with a touchdown: CoM "
                                    "stiffness", 0.0, 1e4)
    landing_mom_kd: float = _option(20.0, "[N s/m] momentum target in the phases that begin with a touchdown: "
                                    "CoM damping", 0.0, 1e3)
    mom_kth: float = _option(0.0, "[N m/rad] momentum target in landing phases: torso pitch gain (toward the "
                             "plan's node angle)",
                             0.0, 1e3)
    stance_cap_floor_n: float = _option(0.0, "[N] stance impedance cap floor: the cap is stance_cap |F_des| + this",
                                        0.0, 100.0)
    feedback_replan: bool = _option(True, "ask the planner to re-plan the rest of the motion (if the controller "
                                    "re-plans at all: parameter replan); off for a plan whose landing is left to "
                                    "the law after it")
    plan_frame: str = _option("landing", "where the plan's positions are: absolute (as planned), start (translated "
                              "onto the measured stance feet at the start, mean over the armed hold), landing "
                              "(also onto the feet that land after each flight)", choices=PLAN_FRAMES)
    weight_calibration: bool = _option(False, "scale every torque of the plan's run by the weight the armed hold "
                                       "measured (the stance legs' torques against the model's weight, latest 100 "
                                       "states, clamped to 0.75-1.33): a heavier robot or weaker motors get "
                                       "proportionally more")
    stance_reach: bool = _option(True, "a stance leg whose foot the contact estimate puts in the air holds the "
                                 "plan's foot - hip vector with the aerial gains instead of pushing its planned force")
    landing_cap: float = _option(0.15, "stance impedance effort cap in the phases that begin with a touchdown, "
                                 "fraction of |F_des|", 0.0, 2.0)
    swing_frame: str = _option("com", "swing-foot target: com (planned foot relative to the CoM), world "
                               "(planned joints rotated by the planned torso angle), torso (by the measured one)",
                               choices=SWING_FRAMES)
    command_gains: bool = _option(True, "the command carries the airborne legs' impedance as joint gains about the "
                                  "state it answers (position and velocity targets = that state): the bridge "
                                  "re-evaluates their stiffness and damping on every later state, so the "
                                  "controller's and the transport's latency do not delay them")
    swing_clearance_m: float = _option(0.0, "[m] > 0: swing-foot targets never below this height", 0.0, 0.2)
    leg_compensation: str = _option("inverse_dynamics", "how the legs' own mass is carried",
                                    choices=LEG_COMPENSATIONS)
    damping_kd: float = _option(0.3, "[N m s/rad] damping mode: tau = -kd dq", 0.0, 10.0)
    hold_kp: float = _option(8.0, "[N m/rad] joint impedance holding the start posture while armed", 0.0, 200.0)
    hold_kd: float = _option(0.2, "[N m s/rad] joint damping while armed", 0.0, 20.0)
    landing_kp: float = _option(8.0, "[N m/rad] post_plan joint: joint impedance after a landing", 0.0, 200.0)
    landing_kd: float = _option(0.25, "[N m s/rad] post_plan joint: joint damping after a landing", 0.0, 20.0)
    landing_blend_s: float = _option(0.25, "[s] airborne legs blend from the touchdown to the support posture",
                                     0.0, 5.0)
    landing_ff_ramp_s: float = _option(0.03, "[s] post_plan joint: weight feed-forward ramp after a foot touches",
                                       0.0, 1.0)
    landing_posture: str = _option("initial", "post_plan joint: landing posture, initial (the plan's start) or "
                                   "a config/robot.yaml posture")
    post_plan: str = _option("balance", "after the plan: balance (contact-aware VMC) or joint (joint PD)",
                             choices=POST_PLAN_LAWS)
    bal_kp_x: float = _option(30.0, "[1/s^2] balance: CoM x stiffness per unit mass", 0.0, 1e4)
    bal_kd_x: float = _option(8.0, "[1/s] balance: CoM x damping per unit mass", 0.0, 1e3)
    bal_kp_z: float = _option(100.0, "[1/s^2] balance: CoM z stiffness per unit mass", 0.0, 1e4)
    bal_kd_z: float = _option(14.0, "[1/s] balance: CoM z damping per unit mass", 0.0, 1e3)
    bal_kp_pitch: float = _option(3.0, "[N m/rad] balance: pitch stiffness", 0.0, 1e3)
    bal_kd_pitch: float = _option(0.25, "[N m s/rad] balance: pitch damping", 0.0, 1e2)
    bal_mu: float = _option(0.6, "friction coefficient the distributed GRFs are clamped to", 0.0, 2.0)
    landing_height_m: float = _option(0.13, "[m] CoM height a landing settles to", 0.0, 0.5)
    landing_swing_kp: float = _option(500.0, "[N/m] legs still in the air after the plan", 0.0, 1e4)
    landing_swing_kd: float = _option(4.0, "[N s/m] legs still in the air after the plan", 0.0, 1e3)
    contact_touch_height_m: float = _option(0.006, "[m] contact estimate: a stopped foot within this of the "
                                            "ground reference is down", 0.0, 0.1)
    contact_loaded_height_m: float = _option(0.025, "[m] contact estimate: a loaded foot within this of the "
                                             "ground reference is down", 0.0, 0.1)
    contact_release_m: float = _option(0.03, "[m] contact estimate: a foot above this is in the air", 0.0, 0.2)
    contact_stop_speed_m_s: float = _option(0.25, "[m/s] contact estimate: a foot slower than this has stopped",
                                            0.0, 5.0)
    contact_load_n: float = _option(4.0, "[N] contact estimate: a leg whose torques imply a larger vertical ground "
                                    "force is loaded", 0.0, 100.0)
    replan_blend_s: float = _option(0.01, "[s] after a re-plan the commands blend from the old plan's to the new "
                                    "plan's over this long", 0.0, 0.2)
    touchdown: str = _option("event", "phase switch: event (a touchdown detected from the measured state starts "
                             "the next phase) or time (the plan's clock)", choices=TOUCHDOWN_MODES)
    touchdown_early_s: float = _option(0.03, "[s] event: earliest switch before the planned touchdown", 0.0, 1.0)
    touchdown_late_s: float = _option(0.03, "[s] event: latest switch after the planned touchdown", 0.0, 1.0)

    def leg(self, phase_type: str, leg: str) -> LegGains:
        return self.phase[phase_type][leg]

    def for_task(self, task: str) -> "ControllerGains":
        """The gains for a plan of ``task`` (the plan's ``task`` name): these, with the task's
        ``task_law`` options in place of the general ones."""
        overrides = self.task_law.get(task)
        return dataclasses.replace(self, **overrides) if overrides else self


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
    options = law_options()
    for name, f in options.items():
        if name in law:
            g.__dict__[name] = _law_value(f, getattr(g, name), law[name], "law")
    _check_choices(g, "law")
    task_law = data.get("task_law", {}) or {}
    if not isinstance(task_law, Mapping):
        raise ValueError(f"task_law: expected a mapping of task name -> law options, got {task_law!r}")
    for task, section in task_law.items():
        where = f"task_law.{task}"
        if not isinstance(section, Mapping):
            raise ValueError(f"{where}: expected a mapping of law options, got {section!r}")
        overrides = {}
        for name, v in section.items():
            if name not in options:
                raise ValueError(f"{where}.{name}: not a law option (see law)")
            overrides[name] = _law_value(options[name], getattr(g, name), v, where)
        _check_choices(dataclasses.replace(g, **overrides), where)
        g.task_law[str(task)] = overrides
    return g


def law_options() -> dict[str, dataclasses.Field]:
    """The law options of :class:`ControllerGains` (its fields but the gain tables), by name."""
    return {f.name: f for f in dataclasses.fields(ControllerGains) if f.name not in ("phase", "task_law")}


def _law_value(option: dataclasses.Field, current: Any, v: Any, where: str) -> Any:
    """A law option's value from a YAML or parameter value, of the option's type and within its
    range (the metadata of :func:`_option`)."""
    name = option.name
    if isinstance(current, bool):
        return bool(v)
    if isinstance(current, str):
        return str(v)
    try:
        fv = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{where}.{name}: expected a number, got {v!r}") from None
    if not math.isfinite(fv) or fv < 0:
        raise ValueError(f"{where}.{name}: must be finite and >= 0, got {v!r}")
    lo, hi = option.metadata.get("lo"), option.metadata.get("hi")
    if (lo is not None and fv < lo) or (hi is not None and fv > hi):
        raise ValueError(f"{where}.{name}: {fv!r} outside [{lo}, {hi}]")
    return fv


def _check_choices(g: ControllerGains, where: str) -> None:
    for name, choices in (("leg_compensation", LEG_COMPENSATIONS), ("stance_target", STANCE_TARGETS),
                          ("swing_frame", SWING_FRAMES), ("post_plan", POST_PLAN_LAWS),
                          ("touchdown", TOUCHDOWN_MODES)):
        if getattr(g, name) not in choices:
            raise ValueError(f"{where}.{name}: expected one of {choices}, got {getattr(g, name)!r}")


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

