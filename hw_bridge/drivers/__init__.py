"""Drivers of the bridge (ROS-free). ``make_driver(name, ...)`` builds one by name."""
from __future__ import annotations

from .base import DRIVER_NAMES, Driver, DriverError, GroundTruth, RobotState

__all__ = ["DRIVER_NAMES", "Driver", "DriverError", "GroundTruth", "RobotState", "make_driver"]


def make_driver(name: str, **kwargs) -> Driver:
    """``make_driver("mujoco", params=None)`` or ``make_driver("udp", host=..., port=..., ...)``.

    Keyword arguments go to the driver's constructor. Imports are lazy (MuJoCo only when used).
    """
    if name == "mujoco":
        from .mujoco_driver import MujocoDriver
        return MujocoDriver(**kwargs)
    if name == "udp":
        from .udp_driver import UdpDriver
        return UdpDriver(**kwargs)
    raise ValueError(f"unknown driver {name!r}; expected one of {DRIVER_NAMES}")
