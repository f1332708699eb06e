"""Perturbations of the simulated world (ROS-free): the spec, its validation, the benchmark levels,
and how a spec is applied to the MuJoCo simulation.

A :class:`Perturbation` describes a world that is not the model: link masses, inertias and CoM
positions, actuator torque constants and latency, joint damping and Coulomb friction, the ground
(friction, height, slope), sensor noise and encoder quantization, and pushes. Every field is
optional; the default is the nominal world, and a nominal spec leaves the simulation bit-identical
to no spec. :meth:`Perturbation.from_dict` refuses bad input naming the field.
:func:`sample_level` draws a seeded spec of a benchmark level (``nominal``, ``moderate``,
``hard``), scaled by a size knob. :class:`PerturbedWorld` is what
:class:`~bezier_leap.sim.mujoco_driver.MujocoDriver` runs with a spec: the model edits, the
measured (noisy) state, the pushes and the placement of reset states on the perturbed ground.
The command latency is the command path's: the bridge's guard delays each command by
:meth:`Perturbation.latency_steps` (the driver's ``command_delay_steps``). Fields, units, ranges
and the semantics: ``docs/robustness.md``.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import mujoco
import numpy as np

__all__ = [
    "LINKS", "JOINTS", "LEVELS", "RANGES", "Push", "Perturbation", "PerturbationError",
    "PerturbedWorld", "load_perturbation", "sample_level", "level_bounds",
]

#: links in URDF order (MJCF body names are the same)
LINKS = ("torso", "front_thigh", "front_shank", "hind_thigh", "hind_shank")
#: actuated joints, the command order
JOINTS = ("front_hip", "front_knee", "hind_hip", "hind_knee")
LEVELS = ("nominal", "moderate", "hard")

#: accepted values per field: (lo, hi), inclusive. Physical bounds, not benchmark levels: wide
#: enough for any plausible model error, narrow enough that the simulation stays meaningful (a
#: positive mass, a CoM inside its link, a latency below a control-relevant 20 ms, ...).
RANGES: dict[str, tuple[float, float]] = {
    "link_mass_scale": (0.5, 2.0),          # [-]
    "link_inertia_scale": (0.25, 4.0),      # [-]
    "link_com_offset_m": (-0.05, 0.05),     # [m] along the link (the shortest half-link is 0.075 m)
    "torque_scale": (0.5, 1.5),             # [-]
    "joint_damping": (0.0, 1.0),            # [N m s/rad]
    "joint_friction_nm": (0.0, 1.0),        # [N m]
    "ground_friction": (0.1, 2.0),          # [-]
    "ground_height_m": (-0.05, 0.05),       # [m]
    "ground_slope_rad": (-0.2, 0.2),        # [rad]
    "latency_s": (0.0, 0.02),               # [s]
    "q_noise_rad": (0.0, 0.1),              # [rad] standard deviation
    "dq_noise_rad_s": (0.0, 5.0),           # [rad/s] standard deviation
    "encoder_counts_per_rev": (16, 2 ** 24),  # [-] (0 = ideal encoders, also accepted)
    "push.t_s": (0.0, 600.0),               # [s] after the reset
    "push.force_n": (-200.0, 200.0),        # [N] per component
    "push.duration_s": (0.0, 1.0),          # [s] (> 0)
    "seed": (0, 2 ** 63 - 1),
}
MAX_PUSHES = 100

_VECTORS = {"link_mass_scale": (5, 1.0), "link_inertia_scale": (5, 1.0), "link_com_offset_m": (5, 0.0),
            "torque_scale": (4, 1.0), "joint_damping": (4, 0.0), "joint_friction_nm": (4, 0.0)}
_SCALARS = ("ground_height_m", "ground_slope_rad", "latency_s", "q_noise_rad", "dq_noise_rad_s")


class PerturbationError(ValueError):
    """A perturbation spec is malformed; the message names the field."""


@dataclass(frozen=True)
class Push:
    """A force ``force_n = (fx, fz)`` [N] (world axes) at the CoM of ``link`` (a URDF link name) over
    ``[t_s, t_s + duration_s)`` [s] of simulation time after the last reset (rounded to whole
    physics steps)."""

    t_s: float
    force_n: tuple[float, float]
    duration_s: float
    link: str = "torso"

    @property
    def impulse_ns(self) -> tuple[float, float]:
        """Nominal impulse (fx, fz) · duration [N s] (the applied one counts whole steps)."""
        return (self.force_n[0] * self.duration_s, self.force_n[1] * self.duration_s)


def _five(v: float) -> tuple[float, ...]:
    return (v,) * 5


def _four(v: float) -> tuple[float, ...]:
    return (v,) * 4


@dataclass(frozen=True)
class Perturbation:
    """One perturbed world. Defaults = the nominal world; arrays per link (:data:`LINKS`) or per
    joint (:data:`JOINTS`). ``ground_friction`` None: the model's (``config/robot.yaml``
    ``mujoco.friction``); ``encoder_counts_per_rev`` 0: ideal encoders; ``seed``: the noise
    stream. Build from user input with :meth:`from_dict` (validated)."""

    link_mass_scale: tuple[float, ...] = _five(1.0)
    link_inertia_scale: tuple[float, ...] = _five(1.0)
    link_com_offset_m: tuple[float, ...] = _five(0.0)
    torque_scale: tuple[float, ...] = _four(1.0)
    joint_damping: tuple[float, ...] = _four(0.0)
    joint_friction_nm: tuple[float, ...] = _four(0.0)
    ground_friction: Optional[float] = None
    ground_height_m: float = 0.0
    ground_slope_rad: float = 0.0
    latency_s: float = 0.0
    q_noise_rad: float = 0.0
    dq_noise_rad_s: float = 0.0
    encoder_counts_per_rev: int = 0
    pushes: tuple[Push, ...] = field(default_factory=tuple)
    seed: int = 0

    # -- input ------------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Any) -> "Perturbation":
        """A validated spec from a JSON-like mapping; raises :class:`PerturbationError` naming
        the field (unknown keys, wrong lengths or types, non-finite or out-of-range values)."""
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise PerturbationError(f"perturbation: expected an object, got {type(data).__name__}")
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(str(k) for k in data if k not in known)
        if unknown:
            raise PerturbationError(f"{unknown[0]}: unknown field (known: {', '.join(sorted(known))})")
        kw: dict[str, Any] = {}
        for name, (n, _default) in _VECTORS.items():
            if name in data:
                kw[name] = _vector(data[name], name, n, RANGES[name])
        for name in _SCALARS:
            if name in data:
                kw[name] = _number(data[name], name, RANGES[name])
        if "ground_friction" in data and data["ground_friction"] is not None:
            kw["ground_friction"] = _number(data["ground_friction"], "ground_friction", RANGES["ground_friction"])
        if "encoder_counts_per_rev" in data:
            c = _integer(data["encoder_counts_per_rev"], "encoder_counts_per_rev")
            lo, hi = RANGES["encoder_counts_per_rev"]
            if c != 0 and not lo <= c <= hi:
                raise PerturbationError(f"encoder_counts_per_rev: {c} outside [{lo}, {hi}] (0 = ideal encoders)")
            kw["encoder_counts_per_rev"] = c
        if "seed" in data:
            s = _integer(data["seed"], "seed")
            lo, hi = RANGES["seed"]
            if not lo <= s <= hi:
                raise PerturbationError(f"seed: {s} outside [{lo}, {hi}]")
            kw["seed"] = s
        if "pushes" in data:
            kw["pushes"] = _pushes(data["pushes"])
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        """The spec as a JSON-ready dict (every field; :meth:`from_dict` reads it back)."""
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        d["pushes"] = [{"t_s": p.t_s, "force_n": list(p.force_n), "duration_s": p.duration_s, "link": p.link}
                       for p in self.pushes]
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    # -- queries ----------------------------------------------------------------------------------
    def is_nominal(self) -> bool:
        """True if the spec changes nothing (the seed aside): then the simulation runs exactly as
        without a spec."""
        return replace(self, seed=0) == Perturbation() or (
            replace(self, seed=0, pushes=()) == Perturbation()
            and all(p.force_n == (0.0, 0.0) for p in self.pushes))

    def latency_steps(self, dt: float) -> int:
        """Command latency in whole physics steps of ``dt`` [s] (``latency_s`` rounded)."""
        return int(round(self.latency_s / dt))


def load_perturbation(path: str | Path) -> Perturbation:
    """A validated spec from a JSON file; raises :class:`PerturbationError` (also for unreadable
    or malformed files)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise PerturbationError(f"perturbation file {p}: {exc.strerror or exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PerturbationError(f"perturbation file {p}: not JSON: {exc}") from None
    return Perturbation.from_dict(data)


# -- validation helpers ----------------------------------------------------------------------------

def _number(v: Any, name: str, rng: tuple[float, float]) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise PerturbationError(f"{name}: expected a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise PerturbationError(f"{name}: expected a finite number, got {v!r}")
    lo, hi = rng
    if not lo <= x <= hi:
        raise PerturbationError(f"{name}: {x!r} outside [{lo}, {hi}]")
    return x


def _integer(v: Any, name: str) -> int:
    if isinstance(v, bool):
        raise PerturbationError(f"{name}: expected an integer, got {v!r}")
    if isinstance(v, float) and math.isfinite(v) and v == int(v):
        v = int(v)
    if not isinstance(v, int):
        raise PerturbationError(f"{name}: expected an integer, got {v!r}")
    return v


def _vector(v: Any, name: str, n: int, rng: tuple[float, float]) -> tuple[float, ...]:
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence):
        raise PerturbationError(f"{name}: expected a list of {n} numbers, got {v!r}")
    if len(v) != n:
        what = "links " + ", ".join(LINKS) if n == 5 else "joints " + ", ".join(JOINTS)
        raise PerturbationError(f"{name}: expected {n} values ({what}), got {len(v)}")
    return tuple(_number(x, f"{name}[{i}]", rng) for i, x in enumerate(v))


def _pushes(v: Any) -> tuple[Push, ...]:
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence):
        raise PerturbationError(f"pushes: expected a list of objects, got {v!r}")
    if len(v) > MAX_PUSHES:
        raise PerturbationError(f"pushes: more than {MAX_PUSHES} entries")
    out = []
    for i, p in enumerate(v):
        where = f"pushes[{i}]"
        if not isinstance(p, Mapping):
            raise PerturbationError(f"{where}: expected an object, got {p!r}")
        keys = {"t_s", "force_n", "duration_s", "link"}
        extra = sorted(str(k) for k in p if k not in keys)
        if extra:
            raise PerturbationError(f"{where}.{extra[0]}: unknown field (known: {', '.join(sorted(keys))})")
        for k in ("t_s", "force_n", "duration_s"):
            if k not in p:
                raise PerturbationError(f"{where}.{k}: missing")
        t = _number(p["t_s"], f"{where}.t_s", RANGES["push.t_s"])
        dur = _number(p["duration_s"], f"{where}.duration_s", RANGES["push.duration_s"])
        if dur <= 0.0:
            raise PerturbationError(f"{where}.duration_s: must be > 0, got {dur!r}")
        f = p["force_n"]
        if isinstance(f, (str, bytes)) or not isinstance(f, Sequence) or len(f) != 2:
            raise PerturbationError(f"{where}.force_n: expected [fx, fz] (2 numbers), got {f!r}")
        force = (_number(f[0], f"{where}.force_n[0]", RANGES["push.force_n"]),
                 _number(f[1], f"{where}.force_n[1]", RANGES["push.force_n"]))
        link = p.get("link", "torso")
        if link not in LINKS:
            raise PerturbationError(f"{where}.link: {link!r} is not one of {', '.join(LINKS)}")
        out.append(Push(t, force, dur, link))
    return tuple(out)


# -- benchmark levels ------------------------------------------------------------------------------

#: per level: the ranges values are drawn from, uniformly (± half-widths around nominal, or
#: [lo, hi]); fixed values for the noise and the encoder; the push's largest impulse [N s].
_LEVELS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "moderate": {"mass": 0.05, "inertia": 0.05, "com": 0.003, "torque": 0.05, "joint_friction": 0.0,
                 "ground_friction": (0.7, 1.0), "height": 0.0, "slope": 0.0, "latency": 0.0005,
                 "q_noise": 0.002, "dq_noise": 0.05, "counts": 0, "push_impulse": 0.0},
    "hard": {"mass": 0.10, "inertia": 0.10, "com": 0.005, "torque": 0.10, "joint_friction": 0.05,
             "ground_friction": (0.6, 1.0), "height": 0.01, "slope": math.radians(2.0), "latency": 0.001,
             "q_noise": 0.005, "dq_noise": 0.2, "counts": 1024, "push_impulse": 0.3},
}
#: how long a sampled push lasts [s] (the force is impulse / duration)
PUSH_DURATION_S = 0.02
#: nominal ground friction the scaled ranges start from (the simulator's, config/robot.yaml)
_NOMINAL_FRICTION = 1.0


def level_bounds(level: str) -> dict[str, Any]:
    """The sampling ranges of a level (see the module's ``_LEVELS``); KeyError names the level."""
    if level not in _LEVELS:
        raise KeyError(f"unknown level {level!r}; expected one of {', '.join(LEVELS)}")
    return dict(_LEVELS[level])


def sample_level(level: str, seed: int, scale: float = 1.0, motion_s: tuple[float, float] = (0.0, 1.0),
                 dt: float = 0.00025, nominal_friction: float = _NOMINAL_FRICTION) -> Perturbation:
    """A spec of ``level`` drawn from ``seed`` (reproducible), every range shrunk towards the
    nominal world by ``scale`` (0 = nominal, 1 = the level). ``motion_s``: the window [s after
    the reset] a push falls in; ``dt``: the physics step [s] (latencies are whole steps, drawn
    uniformly among 0 … the level's maximum); ``nominal_friction``: the simulator's ground
    friction (scale 0).

    The draws are made in a fixed order from normalized variables, so one seed gives the same
    "direction" at every level and scale (a success-vs-size sweep per seed is smooth)."""
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and 0.0 <= scale <= 1.0):
        raise PerturbationError(f"scale: expected a number in [0, 1], got {scale!r}")
    b = level_bounds(level)
    seed = int(seed)
    if not b or scale == 0.0:
        return Perturbation(seed=seed)
    rng = np.random.default_rng([seed, 0])     # stream 0: the level draws (stream 1: the noise)
    u = rng.uniform(-1.0, 1.0, size=(5 * 3 + 4 * 2))    # masses, inertias, CoMs, torques, joint friction
    w = rng.uniform(0.0, 1.0, size=8)                  # friction, height, slope, latency, push ×4
    s = float(scale)
    mass = tuple(1.0 + s * b["mass"] * u[i] for i in range(5))
    inertia = tuple(1.0 + s * b["inertia"] * u[5 + i] for i in range(5))
    com = tuple(s * b["com"] * u[10 + i] for i in range(5))
    torque = tuple(1.0 + s * b["torque"] * u[15 + i] for i in range(4))
    jfric = tuple(s * b["joint_friction"] * 0.5 * (1.0 + u[19 + i]) for i in range(4))
    flo, fhi = b["ground_friction"]
    flo = nominal_friction + s * (flo - nominal_friction)
    fhi = nominal_friction + s * (fhi - nominal_friction)
    friction = flo + (fhi - flo) * w[0]
    height = s * b["height"] * (2.0 * w[1] - 1.0)
    slope = s * b["slope"] * (2.0 * w[2] - 1.0)
    max_steps = int(math.floor(s * b["latency"] / dt + 1e-9))
    latency = min(int(w[3] * (max_steps + 1)), max_steps) * dt
    counts = 0
    if b["counts"]:
        # the resolution scales with the size: 2π/counts · s  ->  counts / s
        c = int(round(b["counts"] / s))
        counts = c if c <= RANGES["encoder_counts_per_rev"][1] else 0
    pushes: tuple[Push, ...] = ()
    if b["push_impulse"] > 0.0:
        impulse = s * b["push_impulse"] * w[4]
        angle = 2.0 * math.pi * w[5]
        t0, t1 = motion_s
        t_push = t0 + max(0.0, t1 - t0 - PUSH_DURATION_S) * w[6]
        f = impulse / PUSH_DURATION_S
        pushes = (Push(float(t_push), (float(f * math.cos(angle)), float(f * math.sin(angle))), PUSH_DURATION_S,
                       "torso"),)
    def fl(v: Sequence[float]) -> tuple[float, ...]:
        return tuple(float(x) for x in v)

    return Perturbation(
        link_mass_scale=fl(mass), link_inertia_scale=fl(inertia), link_com_offset_m=fl(com), torque_scale=fl(torque),
        joint_damping=_four(0.0), joint_friction_nm=fl(jfric), ground_friction=float(friction),
        ground_height_m=float(height), ground_slope_rad=float(slope), latency_s=float(latency),
        q_noise_rad=float(s * b["q_noise"]), dq_noise_rad_s=float(s * b["dq_noise"]), encoder_counts_per_rev=counts,
        pushes=pushes, seed=seed)


# -- the perturbed simulation ----------------------------------------------------------------------

#: [m] how far below the perturbed ground surface a reset puts the feet (see PerturbedWorld.place)
PLACE_SINK_M = 1e-9
_NOISE_BLOCK = 1024   # noise rows drawn at once (one row per state)
_ANGLES = slice(2, 7)  # root_pitch and the four joints: the angular coordinates of the torso-base state


class PerturbedWorld:
    """A spec applied to one compiled MuJoCo model (owned by a :class:`MujocoDriver`).

    :meth:`edit_spec` edits the model before compilation, :meth:`bind` resolves the pushes
    on the compiled one; the driver calls :meth:`on_reset`, :meth:`place` (reset
    states onto the perturbed ground), :meth:`before_step` (the pushes of the coming step) and
    :meth:`measure` (the state the driver reports).
    ``dt``: the physics step [s]; ``foot_radius``: [m] (the MJCF ground plane sits that far below
    the foot points' contact surface)."""

    def __init__(self, spec: Perturbation, dt: float, foot_radius: float):
        self.spec = spec
        self.dt = float(dt)
        self.foot_radius = float(foot_radius)
        self._noisy = spec.q_noise_rad > 0.0 or spec.dq_noise_rad_s > 0.0
        self._quant = (2.0 * math.pi / spec.encoder_counts_per_rev) if spec.encoder_counts_per_rev else 0.0
        self._sigma = np.array([spec.q_noise_rad] * 5 + [spec.dq_noise_rad_s] * 5)
        self._rng: Optional[np.random.Generator] = None
        self._block = -1
        self._rows = np.zeros((_NOISE_BLOCK, 10))
        self._pushes: list[tuple[int, int, int, np.ndarray]] = []   # (body, first step, end step, force6)
        self._push_bodies: list[int] = []
        self._pushing = False

    # -- the model ---------------------------------------------------------------------------------
    def edit_spec(self, spec: mujoco.MjSpec) -> None:
        """Edit the model before it is compiled (so MuJoCo derives every dependent constant, the
        contact bounding volumes included, as for a robot built that way): masses, inertias, CoM
        offsets, actuator gears (torque scale), joint damping and friction loss, the friction of
        every geom (MuJoCo takes the larger of a pair's frictions), the ground plane's height
        and slope."""
        sp = self.spec
        for i, name in enumerate(LINKS):
            b = spec.body(name)
            b.mass = b.mass * sp.link_mass_scale[i]
            b.inertia = np.asarray(b.inertia) * sp.link_inertia_scale[i]
            # each link body's local x axis runs along the link (torso: hind -> front hip,
            # thigh/shank: proximal -> distal joint), so "along the link" is a local x shift
            ipos = np.array(b.ipos, dtype=float)
            ipos[0] += sp.link_com_offset_m[i]
            b.ipos = ipos
        for i, name in enumerate(JOINTS):
            a = spec.actuator(name)
            gear = np.array(a.gear, dtype=float)
            gear[0] = sp.torque_scale[i]
            a.gear = gear
            j = spec.joint(name)
            damping = np.array(j.damping, dtype=float)   # MuJoCo 4: a polynomial; [0] the linear term
            damping[0] = sp.joint_damping[i]
            j.damping = damping
            j.frictionloss = sp.joint_friction_nm[i]
        if sp.ground_friction is not None:
            for g in spec.geoms:
                fr = np.array(g.friction, dtype=float)
                fr[0] = sp.ground_friction
                g.friction = fr
        if sp.ground_height_m != 0.0 or sp.ground_slope_rad != 0.0:
            g = spec.geom("ground")
            s, h, rf = sp.ground_slope_rad, sp.ground_height_m, self.foot_radius
            # the foot points' contact surface is z = h + x tan(s); the plane lies foot_radius
            # below it along its normal n = (-sin s, cos s); rotating by -s about +y lifts +x.
            # (Moving the plane of a compiled model would leave the world's collision bounding
            # volume where it was: contacts above the old plane would be missed.)
            g.pos = np.array([rf * math.sin(s), 0.0, h - rf * math.cos(s)])
            g.quat = np.array([math.cos(-0.5 * s), 0.0, math.sin(-0.5 * s), 0.0])

    def bind(self, m: mujoco.MjModel) -> None:
        """Resolve the pushes on the compiled model: bodies and step ranges."""
        self._pushes = []
        for p in self.spec.pushes:
            if p.force_n == (0.0, 0.0):
                continue
            k0 = int(round(p.t_s / self.dt))
            n = max(1, int(round(p.duration_s / self.dt)))
            f6 = np.array([p.force_n[0], 0.0, p.force_n[1], 0.0, 0.0, 0.0])
            self._pushes.append((m.body(p.link).id, k0, k0 + n, f6))
        self._push_bodies = sorted({b for b, *_ in self._pushes})

    # -- reset -------------------------------------------------------------------------------------
    def on_reset(self) -> None:
        """Back to the state right after a reset: noise stream restarted from
        the seed (so the run after a reset depends on the reset state alone), no push active."""
        if self._noisy:
            self._rng = np.random.default_rng([self.spec.seed, 1])
            self._block = -1
        self._pushing = False

    def ground_z(self, x: float) -> float:
        """[m] height of the foot points' contact surface at world ``x``."""
        return self.spec.ground_height_m + x * math.tan(self.spec.ground_slope_rad)

    def place(self, qt: np.ndarray, dqt: np.ndarray, foot_x: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """A torso-base reset state (7, 7) on the nominal ground moved onto the perturbed one: rotated
        by the slope about the midpoint of its feet (world x ``foot_x`` = (front, hind) at the
        nominal ground z = 0) and lifted to the ground height there, so feet on the nominal
        ground are on the perturbed ground, joint angles unchanged."""
        s = self.spec.ground_slope_rad
        h = self.spec.ground_height_m
        if s == 0.0 and h == 0.0:
            return qt, dqt
        qt, dqt = qt.copy(), dqt.copy()
        xm = 0.5 * (foot_x[0] + foot_x[1])
        c, sn = math.cos(s), math.sin(s)
        dx, dz = qt[0] - xm, qt[1]
        qt[0] = xm + c * dx - sn * dz
        # 1 nm into the ground: rounding would otherwise leave feet 1e-17 m above it, without the
        # contact a reset onto the nominal ground has from its first step on
        qt[1] = self.ground_z(xm) + sn * dx + c * dz - PLACE_SINK_M
        qt[2] += s
        vx, vz = dqt[0], dqt[1]
        dqt[0], dqt[1] = c * vx - sn * vz, sn * vx + c * vz
        return qt, dqt

    # -- stepping ----------------------------------------------------------------------------------
    def before_step(self, d: mujoco.MjData, step: int) -> None:
        """Set up the step ``step`` -> ``step + 1`` (steps since the reset): the forces of the
        pushes active during this step."""
        if self._pushes:
            xf = d.xfrc_applied
            if self._pushing:
                xf[self._push_bodies] = 0.0
            self._pushing = False
            for body, k0, k1, f6 in self._pushes:
                if k0 <= step < k1:
                    xf[body] += f6
                    self._pushing = True

    def measure(self, qpos: np.ndarray, qvel: np.ndarray, step: int, q_out: np.ndarray, dq_out: np.ndarray) -> None:
        """The measured torso-base state of the state ``step`` after the reset: the angular
        coordinates (root_pitch and the joints) with Gaussian noise, then quantized to the
        encoder resolution; their rates with Gaussian noise; root_x/root_z exact. The noise of a
        state is a function of the seed and ``step`` alone (several reads of one state agree)."""
        q_out[:] = qpos
        dq_out[:] = qvel
        if self._noisy:
            row = self._noise_row(step)
            q_out[_ANGLES] += row[:5]
            dq_out[_ANGLES] += row[5:]
        if self._quant:
            r = self._quant
            q_out[_ANGLES] = np.round(q_out[_ANGLES] / r) * r

    def _noise_row(self, step: int) -> np.ndarray:
        blk = step // _NOISE_BLOCK
        if blk < self._block or self._rng is None:       # a step from before: restart the stream
            self._rng = np.random.default_rng([self.spec.seed, 1])
            self._block = -1
        while self._block < blk:                          # blocks are drawn in order: reproducible
            self._rows = self._rng.standard_normal((_NOISE_BLOCK, 10)) * self._sigma
            self._block += 1
        return self._rows[step % _NOISE_BLOCK]
