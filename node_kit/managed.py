"""Managed-node conventions as data (ROS-free): the start-up state a node drives itself to, and
the diagnostics a node reports.

A managed (lifecycle) node of the stack starts *unconfigured* and, with the parameter
``autostart``, drives itself through ``configure`` (and ``activate``) before it serves — what a
simulation, the demo and the tests want. On a real robot ``autostart: inactive`` (or
``unconfigured``) leaves the last, explicit step to the operator or a lifecycle manager
(``ros2 lifecycle set /hw_bridge activate``).

A :class:`DiagnosticReport` is one ``diagnostic_msgs/DiagnosticStatus``;
:class:`node_kit.node.DiagnosticsPublisher` sends a list of them as one ``DiagnosticArray`` on
``/diagnostics``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .params import ParamSpec

__all__ = ["AUTOSTART_STATES", "DIAGNOSTICS_PARAM", "DiagnosticReport", "LIFECYCLE_PARAMS", "OK", "WARN", "ERROR",
           "STALE", "autostart_transitions"]

#: the states ``autostart`` may name, in the order the start-up transitions reach them
AUTOSTART_STATES = ("unconfigured", "inactive", "active")

#: diagnostic levels (the byte values of diagnostic_msgs/DiagnosticStatus)
OK, WARN, ERROR, STALE = 0, 1, 2, 3

#: the parameter row of every node that publishes /diagnostics
DIAGNOSTICS_PARAM = ParamSpec("diagnostics_period_s", 1.0, "[s] period of the node's /diagnostics report",
                              0.05, 60.0)

#: parameter rows every managed node of the stack declares
LIFECYCLE_PARAMS = (
    ParamSpec("autostart", "active", "lifecycle state the node drives itself to at start-up: active (configure "
              "and activate: simulation, demo, tests), inactive (configure only: torque needs an explicit "
              "activate), unconfigured (wait for a lifecycle manager)", choices=AUTOSTART_STATES),
    DIAGNOSTICS_PARAM,
)


def autostart_transitions(target: str) -> tuple[str, ...]:
    """The transitions (``configure``, ``activate``) that take an unconfigured node to ``target``."""
    if target not in AUTOSTART_STATES:
        raise ValueError(f"autostart: {target!r} is not one of {', '.join(AUTOSTART_STATES)}")
    return ("configure", "activate")[:AUTOSTART_STATES.index(target)]


@dataclass
class DiagnosticReport:
    """One diagnostic status: ``name`` (``node: part``), ``level`` (:data:`OK` … :data:`STALE`),
    a one-line ``message``, the ``hardware_id`` it concerns, and key/values (rendered with
    ``str``; floats with 6 significant digits)."""

    name: str
    level: int
    message: str
    hardware_id: str = ""
    values: dict[str, Any] = field(default_factory=dict)
