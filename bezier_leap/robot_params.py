"""Robot parameters of the planar five-link model, loaded from ``config/robot.yaml``.

This module is deliberately light (PyYAML + stdlib only) so that the 4 kHz controller, the
bridge and the description generators can use the parameters without importing CasADi.
``config/robot.yaml`` is the single source of truth (paper Table 1); the
symbolic model (``bezier_leap.model``), the URDF (Pinocchio) and the MJCF (MuJoCo) are all
derived from a :class:`RobotParams`.

Config lookup (:func:`config_dir`), first hit wins:

1. ``$BEZIER_LEAP_CONFIG_DIR`` (must exist if set),
2. the source-tree ``config/`` next to the package directory (``<repo>/config``),
3. ``<sys.prefix>/share/bezier_leap/config`` (installed package, ament layout),
4. ``<prefix>/share/bezier_leap/config`` for the install prefix holding this module (e.g. a
   colcon install space) and for each ``$AMENT_PREFIX_PATH`` entry.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from types import MappingProxyType
from pathlib import Path
from typing import Any, Mapping

import yaml

__all__ = [
    "RobotConfigError",
    "LinkParams",
    "MujocoParams",
    "RobotParams",
    "config_dir",
    "default_robot_config_path",
    "load_robot_params",
    "robot_params_from_dict",
]

CONFIG_ENV_VAR = "BEZIER_LEAP_CONFIG_DIR"
ROBOT_CONFIG_NAME = "robot.yaml"


class RobotConfigError(ValueError):
    """The robot YAML is missing a field or a field has an invalid value."""


def config_dir() -> Path:
    """Directory holding the project's YAML configuration (see the module docstring)."""
    env = os.environ.get(CONFIG_ENV_VAR)
    if env:
        p = Path(env).expanduser()
        if not p.is_dir():
            raise FileNotFoundError(f"${CONFIG_ENV_VAR}={env!r} is not a directory")
        return p
    here = Path(__file__).resolve()
    share = Path("share") / "bezier_leap" / "config"
    candidates = [here.parent.parent / "config", Path(sys.prefix) / share]
    # install prefix of this file (<prefix>/lib/pythonX.Y/site-packages/bezier_leap/...,
    # e.g. a colcon install space) and the ament prefixes
    if len(here.parents) > 4:
        candidates.append(here.parents[4] / share)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / share)
    for p in candidates:
        if (p / ROBOT_CONFIG_NAME).is_file():
            return p
    raise FileNotFoundError(
        "bezier_leap config directory not found; looked for "
        + ", ".join(str(c / ROBOT_CONFIG_NAME) for c in candidates)
        + f" (set ${CONFIG_ENV_VAR} to override)"
    )


def default_robot_config_path() -> Path:
    """Path of the default ``robot.yaml``."""
    return config_dir() / ROBOT_CONFIG_NAME


@dataclass(frozen=True)
class LinkParams:
    """One rigid link: absolute mass [kg], length [m], inertia about its CoM [kg m^2].

    The link CoM is at the link midpoint.
    """

    mass: float
    length: float
    inertia: float


@dataclass(frozen=True)
class MujocoParams:
    """Simulation-only geometry and contact settings (not part of the model dynamics)."""

    timestep: float = 0.00025
    foot_radius: float = 0.01
    link_radius: float = 0.008
    friction: float = 1.0
    solref: tuple[float, float] = (0.002, 1.0)
    solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    impratio: float = 10.0
    cone: str = "elliptic"


@dataclass(frozen=True)
class RobotParams:
    """All robot parameters in SI units (masses etc. absolute, not fractions of m0)."""

    name: str
    m0: float
    l0: float
    J0: float
    gravity: float
    torso: LinkParams
    thigh: LinkParams
    shank: LinkParams
    hip_range: tuple[float, float]      # [rad] thigh relative to the torso axis
    knee_range: tuple[float, float]     # [rad] shank relative to the thigh
    velocity_limit: float               # [rad/s]
    torque_limit: float                 # [N m]
    # named body postures q_b [rad]; read-only mapping, excluded from hashing
    postures: Mapping[str, tuple[float, ...]] = field(
        default_factory=lambda: MappingProxyType({}), hash=False)
    mujoco: MujocoParams = field(default_factory=MujocoParams)
    source: str = field(default="", compare=False)

    @property
    def total_mass(self) -> float:
        """Sum of the five link masses (31/30 m0 for Table 1; never m0 itself)."""
        return self.torso.mass + 2.0 * self.thigh.mass + 2.0 * self.shank.mass

    def posture(self, name: str) -> tuple[float, ...]:
        """Named body posture q_b = (q_tor, q_F1, q_F2, q_H1, q_H2) in radians."""
        try:
            return self.postures[name]
        except KeyError:
            raise KeyError(
                f"unknown posture {name!r}; known: {sorted(self.postures)}"
            ) from None


# ----------------------------------------------------------------------------- validation

def _get(d: Any, key: str, path: str) -> Any:
    if not isinstance(d, Mapping):
        raise RobotConfigError(f"{path or '<root>'}: expected a mapping, got {type(d).__name__}")
    if key not in d:
        raise RobotConfigError(f"{_join(path, key)}: required field is missing")
    return d[key]


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _num(v: Any, path: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RobotConfigError(f"{path}: expected a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise RobotConfigError(f"{path}: expected a finite number, got {v!r}")
    if positive and not x > 0.0:
        raise RobotConfigError(f"{path}: expected a positive number, got {v!r}")
    if nonneg and x < 0.0:
        raise RobotConfigError(f"{path}: expected a non-negative number, got {v!r}")
    return x


def _num_list(v: Any, n: int, path: str, *, positive: bool = False) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise RobotConfigError(f"{path}: expected a list of {n} numbers, got {v!r}")
    return tuple(_num(x, f"{path}[{i}]", positive=positive) for i, x in enumerate(v))


def _range(d: Any, path: str) -> tuple[float, float]:
    lo = _num(_get(d, "lower", path), _join(path, "lower"))
    hi = _num(_get(d, "upper", path), _join(path, "upper"))
    if not lo < hi:
        raise RobotConfigError(f"{path}: lower ({lo}) must be < upper ({hi})")
    return lo, hi


def robot_params_from_dict(data: Any, source: str = "<dict>") -> RobotParams:
    """Validate a parsed robot YAML document and build :class:`RobotParams`.

    Raises :class:`RobotConfigError` naming the offending field (dotted path).
    """
    try:
        return _from_dict(data, source)
    except RobotConfigError as e:
        raise RobotConfigError(f"{source}: {e}") from None


def _from_dict(data: Any, source: str) -> RobotParams:
    if not isinstance(data, Mapping):
        raise RobotConfigError(f"<root>: expected a mapping, got {type(data).__name__}")
    name = str(data.get("name", "robot"))
    ref = _get(data, "reference", "")
    m0 = _num(_get(ref, "m0", "reference"), "reference.m0", positive=True)
    l0 = _num(_get(ref, "l0", "reference"), "reference.l0", positive=True)
    J0 = m0 * l0 * l0 / 12.0
    if "J0" in ref:  # optional explicit value must agree with the Table 1 definition
        J0_given = _num(ref["J0"], "reference.J0", positive=True)
        if abs(J0_given - J0) > 1e-12 * J0:
            raise RobotConfigError(f"reference.J0: {J0_given} != m0 l0^2 / 12 = {J0}")
    g = _num(_get(data, "gravity", ""), "gravity", positive=True)

    links_d = _get(data, "links", "")
    links = {}
    for ln in ("torso", "thigh", "shank"):
        p = _join("links", ln)
        ld = _get(links_d, ln, "links")
        links[ln] = LinkParams(
            mass=m0 * _num(_get(ld, "mass", p), _join(p, "mass"), positive=True),
            length=l0 * _num(_get(ld, "length", p), _join(p, "length"), positive=True),
            inertia=J0 * _num(_get(ld, "inertia", p), _join(p, "inertia"), positive=True),
        )

    jd = _get(data, "joints", "")
    hip = _range(_get(jd, "hip", "joints"), "joints.hip")
    knee = _range(_get(jd, "knee", "joints"), "joints.knee")
    vlim = _num(_get(jd, "velocity_limit", "joints"), "joints.velocity_limit", positive=True)
    tlim = _num(_get(jd, "torque_limit", "joints"), "joints.torque_limit", positive=True)

    postures: dict[str, tuple[float, ...]] = {}
    pd = data.get("postures", {}) or {}
    if not isinstance(pd, Mapping):
        raise RobotConfigError(f"postures: expected a mapping, got {pd!r}")
    for pname, vals in pd.items():
        deg = _num_list(vals, 5, f"postures.{pname}")
        postures[str(pname)] = tuple(math.radians(x) for x in deg)

    mj = MujocoParams()
    md = data.get("mujoco")
    if md is not None:
        if not isinstance(md, Mapping):
            raise RobotConfigError(f"mujoco: expected a mapping, got {md!r}")
        known = set(MujocoParams.__dataclass_fields__)
        unknown = set(md) - known
        if unknown:
            raise RobotConfigError(f"mujoco.{sorted(unknown)[0]}: unknown field (known: {sorted(known)})")
        kw: dict[str, Any] = {}
        for key in ("timestep", "foot_radius", "link_radius", "impratio"):
            if key in md:
                kw[key] = _num(md[key], f"mujoco.{key}", positive=True)
        if "friction" in md:
            kw["friction"] = _num(md["friction"], "mujoco.friction", nonneg=True)
        if "solref" in md:
            kw["solref"] = _num_list(md["solref"], 2, "mujoco.solref")
        if "solimp" in md:
            kw["solimp"] = _num_list(md["solimp"], 3, "mujoco.solimp")
        if "cone" in md:
            if md["cone"] not in ("elliptic", "pyramidal"):
                raise RobotConfigError(f"mujoco.cone: expected 'elliptic' or 'pyramidal', got {md['cone']!r}")
            kw["cone"] = md["cone"]
        mj = MujocoParams(**kw)
        if mj.link_radius >= mj.foot_radius:
            raise RobotConfigError(
                f"mujoco.link_radius: must be smaller than mujoco.foot_radius "
                f"({mj.link_radius} >= {mj.foot_radius}) so only the foot spheres touch in stance"
            )

    return RobotParams(
        name=name, m0=m0, l0=l0, J0=J0, gravity=g,
        torso=links["torso"], thigh=links["thigh"], shank=links["shank"],
        hip_range=hip, knee_range=knee, velocity_limit=vlim, torque_limit=tlim,
        postures=MappingProxyType(postures), mujoco=mj, source=source,
    )


def load_robot_params(path: str | os.PathLike[str] | None = None) -> RobotParams:
    """Load and validate ``robot.yaml`` (default: :func:`default_robot_config_path`)."""
    p = Path(path) if path is not None else default_robot_config_path()
    with open(p, "r", encoding="utf-8") as f:
        try:
            data = yaml.safe_load(f)
        except yaml.YAMLError as e:
            raise RobotConfigError(f"{p}: not valid YAML: {e}") from None
    return robot_params_from_dict(data, source=str(p))
