"""Bridge parameters: names, defaults, ranges and descriptions, and the ``config/bridge.yaml`` loader.

``config/bridge.yaml`` is a ROS 2 parameters file (``hw_bridge: ros__parameters: {...}``), so it
also works with ``--ros-args --params-file``. :data:`PARAMS` is the single table the node declares
its parameters from (with descriptors and ranges) and the ROS-free code validates against.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import yaml

__all__ = ["ParamSpec", "PARAMS", "BridgeConfigError", "bridge_config_path", "load_bridge_config",
           "validate_bridge_config", "safety_overrides"]

NODE_NAME = "hw_bridge"


class BridgeConfigError(ValueError):
    """A bridge parameter is unknown or out of range."""


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    lo: Optional[float] = None        # numeric range (inclusive)
    hi: Optional[float] = None
    choices: Optional[tuple] = None   # allowed strings
    dynamic: bool = False             # may change while running


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("driver", "mujoco", "driver backend: mujoco (in-process simulation) or udp (wire protocol to a "
              "motor driver or bezier_leap_driver_sim)", choices=("mujoco", "udp")),
    ParamSpec("mode", "lockstep", "lockstep: simulated time advances one step per command (deterministic); "
              "realtime: steps at wall-clock pace with the latest command", choices=("lockstep", "realtime")),
    ParamSpec("command_timeout_s", 0.25, "[s] wall time without a valid command before damping", 0.001, 10.0,
              dynamic=True),
    ParamSpec("lockstep_resend_s", 0.005, "[s] lockstep: re-publish the current state if no answer within this "
              "wall time (best-effort messages may be lost)", 0.0005, 1.0, dynamic=True),
    ParamSpec("kd_safe", 0.5, "[N m s/rad] damping gain (tau = -kd_safe dq) used on timeout, e-stop, fault and "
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
    ParamSpec("joint_limit_margin", 0.03, "[rad] joint-limit guard zone inside each joint range", 0.0, 0.5,
              dynamic=True),
    ParamSpec("joint_limit_kp", 30.0, "[N m/rad] joint-limit guard spring", 0.0, 1000.0, dynamic=True),
    ParamSpec("joint_limit_kd", 0.3, "[N m s/rad] joint-limit guard damper (outward motion only)", 0.0, 10.0,
              dynamic=True),
    ParamSpec("kp_max", 1000.0, "[N m/rad] commands with kp above this are rejected", 0.0, 1.0e6, dynamic=True),
    ParamSpec("kd_max", 10.0, "[N m s/rad] commands with kd above this are rejected", 0.0, 1.0e4, dynamic=True),
    ParamSpec("udp_host", "127.0.0.1", "udp driver: address of the motor driver (driver_sim: 127.0.0.1)"),
    ParamSpec("udp_port", 47100, "udp driver: the driver's UDP port", 1, 65535),
    ParamSpec("udp_local_port", 0, "udp driver: local UDP port (0 = any free port)", 0, 65535),
    ParamSpec("udp_connect_timeout_s", 5.0, "[s] udp driver: give up at start-up if the driver does not answer",
              0.05, 600.0),
    ParamSpec("driver_timeout_s", 0.1, "[s] udp driver: no packet from the driver for this long = driver lost "
              "(fault + damping)", 0.005, 10.0),
)
_BY_NAME = {p.name: p for p in PARAMS}


def bridge_config_path() -> Path:
    from bezier_leap.robot_params import config_dir
    return config_dir() / "bridge.yaml"


def validate_bridge_config(values: dict) -> dict:
    """Defaults filled in, types and ranges checked; raises BridgeConfigError."""
    out = {p.name: p.default for p in PARAMS}
    for key, val in values.items():
        spec = _BY_NAME.get(key)
        if spec is None:
            raise BridgeConfigError(f"unknown bridge parameter {key!r}; known: {sorted(_BY_NAME)}")
        d = spec.default
        if isinstance(d, bool):
            if not isinstance(val, bool):
                raise BridgeConfigError(f"{key}: expected true/false, got {val!r}")
        elif isinstance(d, int):
            if isinstance(val, bool) or not isinstance(val, int):
                raise BridgeConfigError(f"{key}: expected an integer, got {val!r}")
        elif isinstance(d, float):
            if isinstance(val, bool) or not isinstance(val, (int, float)):
                raise BridgeConfigError(f"{key}: expected a number, got {val!r}")
            val = float(val)
        elif isinstance(d, str) and not isinstance(val, str):
            raise BridgeConfigError(f"{key}: expected a string, got {val!r}")
        if spec.choices is not None and val not in spec.choices:
            raise BridgeConfigError(f"{key}: {val!r} is not one of {spec.choices}")
        if spec.lo is not None and not (spec.lo <= val <= spec.hi):
            raise BridgeConfigError(f"{key}: {val!r} outside [{spec.lo}, {spec.hi}]")
        out[key] = val
    return out


def load_bridge_config(path: Optional[Path] = None) -> dict:
    """The ``hw_bridge.ros__parameters`` section of ``config/bridge.yaml`` (or ``path``), validated,
    defaults filled in. A missing default file gives the defaults."""
    if path is None:
        try:
            path = bridge_config_path()
        except FileNotFoundError:
            return validate_bridge_config({})
        if not path.is_file():
            return validate_bridge_config({})
    data = yaml.safe_load(Path(path).read_text()) or {}
    section = data.get(NODE_NAME, data.get("/" + NODE_NAME, {})) or {}
    params = section.get("ros__parameters", {}) or {}
    if not isinstance(params, dict):
        raise BridgeConfigError(f"{path}: hw_bridge.ros__parameters must be a mapping")
    return validate_bridge_config(params)


def safety_overrides(cfg: dict) -> dict:
    """SafetyConfig keyword arguments from bridge parameters."""
    kw = {"kd_safe": cfg["kd_safe"], "limit_margin": cfg["joint_limit_margin"],
          "limit_kp": cfg["joint_limit_kp"], "limit_kd": cfg["joint_limit_kd"],
          "kp_max": cfg["kp_max"], "kd_max": cfg["kd_max"], "command_timeout_s": cfg["command_timeout_s"]}
    if cfg.get("torque_limit", 0.0) > 0.0:
        kw["torque_limit"] = cfg["torque_limit"]
    return kw
