"""Node parameters as data (ROS-free): one table per node, from which the node declares its ROS
parameters (:func:`node_kit.node.declare_parameters`), the ROS-free code validates values, and the
documentation table is generated (``bezier_leap params --markdown`` writes ``docs/parameters.md``).

A row (:class:`ParamSpec`) gives the name, the default (whose Python type is the parameter's
type: bool, int, float, str or a list of str), a description with the unit, a numeric range or
a set of choices, and whether the parameter may change while the node runs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Sequence

import yaml

__all__ = ["ParamSpec", "ParamError", "validate_values", "validate_value", "markdown_table",
           "read_ros_parameters"]


class ParamError(ValueError):
    """A parameter is unknown, of the wrong type or out of range (the message names it)."""


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter. ``default``'s type is the parameter's type; ``lo``/``hi`` an inclusive
    numeric range, ``choices`` the allowed strings; ``dynamic``: may change while the node runs
    (else read-only after start-up)."""

    name: str
    default: Any
    description: str
    lo: Optional[float] = None
    hi: Optional[float] = None
    choices: Optional[tuple[str, ...]] = None
    dynamic: bool = False

    @property
    def kind(self) -> str:
        """``bool``, ``int``, ``float``, ``str`` or ``str[]``."""
        d = self.default
        if isinstance(d, bool):
            return "bool"
        if isinstance(d, int):
            return "int"
        if isinstance(d, float):
            return "float"
        if isinstance(d, (list, tuple)):
            return "str[]"
        return "str"


def validate_value(spec: ParamSpec, value: Any, where: str = "") -> Any:
    """``value`` converted to the parameter's type and checked against its range or choices;
    raises :class:`ParamError` naming ``where + spec.name``."""
    name = f"{where}{spec.name}"
    kind = spec.kind
    if kind == "bool":
        if not isinstance(value, bool):
            raise ParamError(f"{name}: expected true/false, got {value!r}")
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(f"{name}: expected an integer, got {value!r}")
    elif kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{name}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{name}: expected a finite number, got {value!r}")
    elif kind == "str[]":
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ParamError(f"{name}: expected a list of strings, got {value!r}")
        value = list(value)
    elif not isinstance(value, str):
        raise ParamError(f"{name}: expected a string, got {value!r}")
    if spec.choices is not None and value not in spec.choices:
        raise ParamError(f"{name}: {value!r} is not one of {', '.join(spec.choices)}")
    if spec.lo is not None and not (spec.lo <= value <= spec.hi):
        raise ParamError(f"{name}: {value!r} outside [{spec.lo}, {spec.hi}]")
    return value


def validate_values(table: Sequence[ParamSpec], values: Mapping[str, Any], where: str = "") -> dict[str, Any]:
    """Every parameter of ``table``: its value in ``values`` (validated) or its default. An unknown
    key raises :class:`ParamError`."""
    by_name = {p.name: p for p in table}
    out = {p.name: p.default for p in table}
    for key, val in values.items():
        spec = by_name.get(key)
        if spec is None:
            raise ParamError(f"unknown parameter {where}{key!r}; known: {', '.join(sorted(by_name))}")
        out[key] = validate_value(spec, val, where)
    return out


def read_ros_parameters(path: str | Path, node_names: Iterable[str]) -> dict[str, Any]:
    """The ``ros__parameters`` mapping of the first of ``node_names`` (e.g. ``controller``,
    ``/controller``, ``/**``) in a ROS 2 parameters file, nested keys flattened with dots
    (``gains: {aerial: {front: {kp: 1}}}`` -> ``gains.aerial.front.kp``); {} if none is there.
    Raises ValueError for an unreadable file."""
    with open(path) as fh:
        data = yaml.safe_load(fh) or {}
    if not isinstance(data, Mapping):
        raise ValueError(f"{path}: expected a mapping at the top level")
    for key in node_names:
        sec = data.get(key)
        if isinstance(sec, Mapping) and isinstance(sec.get("ros__parameters"), Mapping):
            return dict(sec["ros__parameters"])
    return {}


def _cell(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(repr(x) for x in v) + "]"
    if isinstance(v, str):
        return f"`{v}`" if v else "`\"\"`"
    return f"`{v}`"


def markdown_table(table: Sequence[ParamSpec]) -> str:
    """The table as Markdown: name, type, default, range or choices, dynamic, description."""
    lines = ["| name | type | default | range | dynamic | description |",
             "| --- | --- | --- | --- | --- | --- |"]
    for p in table:
        if p.choices is not None:
            rng = " \\| ".join(p.choices)
        elif p.lo is not None:
            rng = f"[{p.lo:g}, {p.hi:g}]"
        else:
            rng = ""
        desc = p.description.replace("|", "\\|")
        lines.append(f"| `{p.name}` | {p.kind} | {_cell(p.default)} | {rng} | {'yes' if p.dynamic else ''} | {desc} |")
    return "\n".join(lines)
