"""Bridge parameters: names, defaults, ranges and descriptions, and the ``config/bridge.yaml`` loader.

``config/bridge.yaml`` is a ROS 2 parameters file (``hw_bridge: ros__parameters: {...}``), so it
also works with ``--ros-args --params-file``. :data:`PARAMS` is the single table the node declares
its parameters from (with descriptors and ranges) and the ROS-free code validates against. The
command guard's knobs among them take their defaults from
:class:`~bezier_leap.sim.command_guard.GuardConfig`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Optional

from bezier_leap.robot_params import RobotParams
from bezier_leap.sim.command_guard import (
    BRIDGE_NODE, GuardConfig, bridge_config_path, guard_overrides, read_bridge_parameters,
)
from node_kit.managed import LIFECYCLE_PARAMS
from node_kit.params import ParamError, ParamSpec, validate_values

__all__ = ["PARAMS", "BridgeConfigError", "bridge_config_path", "load_bridge_config",
           "validate_bridge_config", "guard_config"]

NODE_NAME = BRIDGE_NODE


class BridgeConfigError(ParamError):
    """A bridge parameter is unknown or out of range."""


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("driver", "mujoco", "driver backend: mujoco (in-process simulation) or udp (wire protocol to a "
              "motor driver or bezier_leap_driver_sim)", choices=("mujoco", "udp")),
    ParamSpec("mode", "lockstep", "lockstep: simulated time advances one step per command (deterministic); "
              "realtime: steps at wall-clock pace with the latest command", choices=("lockstep", "realtime")),
    ParamSpec("command_timeout_s", GuardConfig.command_timeout_s,
              "[s] wall time without a valid command before damping; realtime: a command whose stamp is older "
              "than the newest state by more than this is refused as stale", 0.001, 10.0, dynamic=True),
    ParamSpec("estop_heartbeat_timeout_s", 0.0, "[s, wall] dead-man mode: no /estop message (true or false) for "
              "this long engages the e-stop, and a release is refused until messages flow again; 0 = off",
              0.0, 60.0, dynamic=True),
    ParamSpec("lockstep_resend_s", 0.005, "[s] lockstep: re-publish the current state if no answer within this "
              "wall time (best-effort messages may be lost)", 0.0005, 1.0, dynamic=True),
    ParamSpec("kd_safe", GuardConfig.kd_safe,
              "[N m s/rad] damping gain (tau = -kd_safe dq) used on timeout, e-stop, fault and "
              "DAMPING commands; above ~0.9 the explicit 0.25 ms step can ring on the light shank",
              0.0, 0.9, dynamic=True),
    ParamSpec("initial_posture", "crouch", "posture of config/robot.yaml the simulation starts in"),
    ParamSpec("hold_until_first_command", True, "lockstep: do not advance (nor damp-step on timeout) before the "
              "first valid command after start or reset, so a simulation waits for its controller"),
    ParamSpec("ground_truth_every", 10, "publish /hw_bridge/ground_truth every N steps (0 = never); simulation "
              "drivers only (udp: every state bezier_leap_driver_sim sends with ground truth, its "
              "--ground-truth-every; any N > 0 enables it)", 0, 1000000),
    ParamSpec("status_rate_hz", 50.0, "[Hz] BridgeStatus rate (also published on every state change)",
              0.1, 1000.0),
    ParamSpec("publish_clock", True, "publish /clock (simulation time) on every step (simulated drivers)"),
    ParamSpec("torque_limit", 0.0, "[N m] torque clamp; 0 = joints.torque_limit of config/robot.yaml",
              0.0, 1000.0),
    ParamSpec("joint_limit_margin", GuardConfig.limit_margin,
              "[rad] joint-limit guard zone inside each joint range", 0.0, 0.5, dynamic=True),
    ParamSpec("joint_limit_kp", GuardConfig.limit_kp, "[N m/rad] joint-limit guard spring", 0.0, 1000.0,
              dynamic=True),
    ParamSpec("joint_limit_kd", GuardConfig.limit_kd,
              "[N m s/rad] joint-limit guard damper (outward motion only)", 0.0, 10.0, dynamic=True),
    ParamSpec("kp_max", GuardConfig.kp_max, "[N m/rad] commands with kp above this are rejected", 0.0, 1.0e6,
              dynamic=True),
    ParamSpec("kd_max", GuardConfig.kd_max, "[N m s/rad] commands with kd above this are rejected", 0.0, 1.0e4,
              dynamic=True),
    ParamSpec("perturbation_file", "", "mujoco driver: a perturbation spec (JSON, docs/robustness.md) the "
              "simulation runs with: model errors, actuator latency and torque scale, sensor noise, ground, "
              "pushes; the published joint states are then the measured (noisy) ones, the ground truth stays "
              "exact; empty = the nominal world"),
    ParamSpec("udp_host", "127.0.0.1", "udp driver: address of the motor driver (driver_sim: 127.0.0.1)"),
    ParamSpec("udp_port", 47100, "udp driver: the driver's UDP port", 1, 65535),
    ParamSpec("udp_local_port", 0, "udp driver: local UDP port (0 = any free port)", 0, 65535),
    ParamSpec("udp_connect_timeout_s", 5.0, "[s] udp driver: give up at start-up if the driver does not answer",
              0.05, 600.0),
    ParamSpec("driver_timeout_s", 0.1, "[s] udp driver: no packet from the driver for this long = driver lost "
              "(fault + damping)", 0.005, 10.0),
    ParamSpec("udp_key_file", "", "udp driver: pre-shared key file of the wire protocol (64 hex digits, mode 0600, "
              "the same file on the driver; create one with: python -m hw_bridge.link_key new FILE); required "
              "with driver:=udp"),
    ParamSpec("udp_clock_tolerance_s", 0.5, "[s] udp driver: a state whose stamp runs ahead of the host clock (a "
              "real driver: ahead or behind, plus 0.1 % drift) by more than this is implausible (driver fault)",
              0.001, 60.0),
    ParamSpec("udp_joint_margin", 0.5, "[rad] udp driver: a state with a joint further than this outside its "
              "range (config/robot.yaml) is implausible (driver fault)", 0.0, 3.2),
    ParamSpec("udp_max_joint_velocity", 300.0, "[rad/s] udp driver: a state with a joint or torso pitch rate "
              "above this is implausible (driver fault)", 1.0, 1.0e4),
    ParamSpec("udp_max_base_speed", 20.0, "[m/s] udp driver: a state with a torso speed component above this is "
              "implausible (driver fault)", 0.1, 1000.0),
    *LIFECYCLE_PARAMS,
)


def validate_bridge_config(values: Mapping[str, Any]) -> dict:
    """Defaults filled in, types and ranges checked; raises BridgeConfigError."""
    try:
        return validate_values(PARAMS, values)
    except ParamError as exc:
        raise BridgeConfigError(str(exc)) from None


def load_bridge_config(path: Optional[Path] = None) -> dict:
    """The ``hw_bridge.ros__parameters`` section of ``config/bridge.yaml`` (or ``path``), validated,
    defaults filled in. A missing default file gives the defaults. Raises BridgeConfigError."""
    try:
        values = read_bridge_parameters(None if path is None else Path(path))
    except BridgeConfigError:
        raise
    except ValueError as exc:
        raise BridgeConfigError(str(exc)) from None
    return validate_bridge_config(values)


def guard_config(values: Mapping[str, Any], params: Optional[RobotParams] = None) -> GuardConfig:
    """The guard configuration of validated bridge parameters ``values``: limits of ``params``
    (default ``config/robot.yaml``), the guard's knobs from ``values``."""
    return GuardConfig.from_params(params, **guard_overrides(values))
