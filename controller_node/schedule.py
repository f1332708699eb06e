"""Phase schedule and per-phase precomputation of a plan for the 4 kHz loop (ROS-free).

Everything that can be computed once per plan is computed here, at build time, so that a tick
only evaluates :class:`bezier_leap.bezier.BezierCurve` objects and a few trigonometric terms:

* per stance foot: ``BezierCurve``s of ``fx`` and ``fz`` on the phase's ``[0, duration]``;
* per swing joint: a ``BezierCurve`` (its derivative is evaluated by the same object);
* per stance foot: the foot position relative to its hip (world axes) and its velocity at every
  plan node, from the node states ``q``/``dq`` (the stance joints are only known at the nodes):
  the stance-impedance target is the linear interpolation between nodes;
* the planned CoM in closed form (:meth:`bezier_leap.plan.Plan.com_curves`): per
  phase ``l(t) = m·ṙ(0) + ∫(ΣF − m g)`` and ``r(t) = r(0) + ∫ l/m``, starting from the phase's
  node 0 (or the previous phase's end if a phase has no nodes), as ``BezierCurve``s for x and z.

:class:`PhaseSchedule` maps plan time to ``(phase index, local time)``. By default the switch is
on time (the plan's phase boundaries). With ``touchdown="kinematic"`` a boundary at which a
foot enters stance (e.g. aerial → front stance, or the end of a plan that ends in flight) waits
for that foot's detected contact: an early touchdown (up to ``early_s`` before the boundary)
switches at once, a late one holds the end of the swing phase for up to ``late_s``; the rest of
the schedule is shifted by the difference. The schedule is monotone and idempotent in ``t`` —
evaluating the same time twice gives the same answer — so lockstep answers stay deterministic.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from bezier_leap import bezier
from bezier_leap.bezier import BezierCurve
from bezier_leap.kinematics import LEG_INDEX, LEGS, leg_point
from bezier_leap.plan import LEG_JOINTS, STANCE_FEET, Plan

TOUCHDOWN_MODES = ("time", "kinematic")


@dataclass
class StanceTarget:
    """Foot − hip targets of one stance foot at the plan nodes of one phase (absolute times)."""

    t: list[float]
    px: list[float]
    pz: list[float]
    vx: list[float]
    vz: list[float]

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(px, pz, vx, vz) linearly interpolated between nodes, clamped at the ends."""
        ts = self.t
        n = len(ts)
        if n == 1 or t <= ts[0]:
            return self.px[0], self.pz[0], self.vx[0], self.vz[0]
        if t >= ts[-1]:
            return self.px[-1], self.pz[-1], self.vx[-1], self.vz[-1]
        i = bisect.bisect_right(ts, t) - 1
        t0, t1 = ts[i], ts[i + 1]
        if t1 <= t0:
            return self.px[i + 1], self.pz[i + 1], self.vx[i + 1], self.vz[i + 1]
        w = (t - t0) / (t1 - t0)
        u = 1.0 - w
        return (u * self.px[i] + w * self.px[i + 1], u * self.pz[i] + w * self.pz[i + 1],
                u * self.vx[i] + w * self.vx[i + 1], u * self.vz[i] + w * self.vz[i + 1])


def hermite(t: float, t0: float, t1: float, y0: float, y1: float, v0: float, v1: float) -> tuple[float, float]:
    """Cubic Hermite interpolation on ``[t0, t1]`` through values ``y0, y1`` with slopes ``v0, v1``:
    ``(value, derivative)`` at ``t`` (``(y1, v1)`` for an empty interval)."""
    h = t1 - t0
    if h <= 0.0:
        return y1, v1
    s = (t - t0) / h
    s2 = s * s
    s3 = s2 * s
    y = (2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * v0 + (-2 * s3 + 3 * s2) * y1 + (s3 - s2) * h * v1
    d = ((6 * s2 - 6 * s) * y0 + (3 * s2 - 4 * s + 1) * h * v0 + (-6 * s2 + 6 * s) * y1 + (3 * s2 - 2 * s) * h * v1) / h
    return y, d


class NodeCurve:
    """Cubic Hermite curve through node values and slopes, clamped at the ends. Used for what the
    plan only has at its nodes (the torso angle, the stance joints)."""

    __slots__ = ("t", "y", "v")

    def __init__(self, t: Sequence[float], y: Sequence[float], v: Sequence[float]):
        self.t = [float(x) for x in t]
        self.y = [float(x) for x in y]
        self.v = [float(x) for x in v]

    def at(self, t: float) -> tuple[float, float]:
        """(value, derivative) at time t (the times of the nodes)."""
        ts = self.t
        if len(ts) == 1 or t <= ts[0]:
            return self.y[0], (self.v[0] if len(ts) > 1 else 0.0)
        if t >= ts[-1]:
            return self.y[-1], self.v[-1]
        i = bisect.bisect_right(ts, t) - 1
        return hermite(t, ts[i], ts[i + 1], self.y[i], self.y[i + 1], self.v[i], self.v[i + 1])


@dataclass
class PhaseTrack:
    """One phase, precomputed for the loop."""

    index: int
    type: str
    t_start: float
    duration: float
    stance: tuple[str, ...]                      # stance feet, LEGS order
    swing_legs: tuple[str, ...]                  # legs not in stance, LEGS order
    grf: dict[str, tuple[BezierCurve, BezierCurve]] = field(default_factory=dict)  # foot -> (fx, fz)
    swing: dict[str, tuple[BezierCurve, BezierCurve]] = field(default_factory=dict)  # leg -> (hip, knee)
    stance_targets: dict[str, StanceTarget] = field(default_factory=dict)
    com: tuple[BezierCurve, BezierCurve] | None = None   # planned CoM (x, z) on [0, duration]
    com_coeffs: tuple[np.ndarray, np.ndarray] | None = None
    torso: NodeCurve | None = None      # planned torso angle (Hermite through the nodes)
    k: BezierCurve | None = None        # planned angular momentum about the CoM (closed form)

    @property
    def t_end(self) -> float:
        return self.t_start + self.duration


# ----------------------------------------------------------------------------------------------
# the GRF sum and the planned angular momentum in closed form (the planned CoM: Plan.com_curves)


def grf_sum_curves(ph, duration: float) -> tuple[BezierCurve | None, BezierCurve | None]:
    """(ΣFx, ΣFz) of a phase's stance feet as BezierCurves, (None, None) without stance."""
    if not ph.grf:
        return None, None
    sx, sz = ph.grf_sum()
    return BezierCurve(sx, duration), BezierCurve(sz, duration)


def planned_k_coeffs(plan: Plan, com: list, k_of_node) -> list[np.ndarray]:
    """Closed-form angular momentum about the CoM per phase: ``k = k₀ + ∫ Σ (c_i − r) × F_i``
    (Bézier products), ``k₀`` from the phase's node 0 (``k_of_node(q, dq)``), else
    the previous phase's end (the initial state for the first phase)."""
    out = []
    k0 = k_of_node(plan.initial_q, plan.initial_dq)
    for ph, (cx, cz) in zip(plan.phases, com):
        T = ph.duration
        if len(ph.node_t) and abs(ph.node_t[0] - ph.t_start) <= 1e-9 * max(1.0, T):
            k0 = k_of_node(ph.node_q[0], ph.node_dq[0])
        dk = np.zeros(1)
        for foot, g in ph.grf.items():
            c = ph.contacts[foot]
            ax = bezier.shift(-np.asarray(cx), float(c[0]))   # c_x - r_x
            az = bezier.shift(-np.asarray(cz), float(c[1]))   # c_z - r_z
            dk = bezier.add(dk, bezier.add(bezier.product(ax, g.fz), -bezier.product(az, g.fx)))
        kc = np.asarray(bezier.integrate(dk, T, k0), dtype=float)
        out.append(kc)
        k0 = float(kc[-1])
    return out


# ----------------------------------------------------------------------------------------------
# build


def build_tracks(plan: Plan, l1: float, l2: float, mass: float, gravity: float,
                 k_of_node=None) -> list[PhaseTrack]:
    """Precompute every phase of a (validated) plan for the loop."""
    com = []
    for k in range(len(plan.phases)):
        c = plan.com_curves(k, mass, gravity, from_grfs=True)
        com.append((c["rx"], c["rz"]))
    kcs = planned_k_coeffs(plan, com, k_of_node) if k_of_node is not None else None
    tracks = []
    for k, ph in enumerate(plan.phases):
        stance = tuple(f for f in LEGS if f in STANCE_FEET[ph.type])
        swing_legs = tuple(f for f in LEGS if f not in stance)
        tr = PhaseTrack(index=k, type=ph.type, t_start=float(ph.t_start), duration=float(ph.duration),
                        stance=stance, swing_legs=swing_legs)
        for foot in stance:
            g = ph.grf[foot]
            tr.grf[foot] = (BezierCurve(g.fx, ph.duration), BezierCurve(g.fz, ph.duration))
            if len(ph.node_t):
                tr.stance_targets[foot] = _stance_target(ph, foot, l1, l2)
        for leg in swing_legs:
            j_hip, j_knee = LEG_JOINTS[leg]
            tr.swing[leg] = (BezierCurve(ph.swing[j_hip], ph.duration),
                             BezierCurve(ph.swing[j_knee], ph.duration))
        if len(ph.node_t):
            tr.torso = NodeCurve(ph.node_t, ph.node_q[:, 2], ph.node_dq[:, 2])
        if kcs is not None:
            tr.k = BezierCurve(kcs[k], ph.duration)
        cx, cz = com[k]
        tr.com_coeffs = (cx, cz)
        tr.com = (BezierCurve(cx, ph.duration), BezierCurve(cz, ph.duration))
        tracks.append(tr)
    return tracks


def _stance_target(ph, foot: str, l1: float, l2: float) -> StanceTarget:
    ih, ik = LEG_INDEX[foot]
    ts, px, pz, vx, vz = [], [], [], [], []
    for t, q, dq in zip(ph.node_t, ph.node_q, ph.node_dq):
        x, z, J = leg_point(float(q[2]), float(q[ih]), float(q[ik]), l1, l2)
        w_h = float(dq[2] + dq[ih])
        w_k = float(dq[ik])
        ts.append(float(t))
        px.append(x)
        pz.append(z)
        vx.append(J[0][0] * w_h + J[0][1] * w_k)
        vz.append(J[1][0] * w_h + J[1][1] * w_k)
    return StanceTarget(ts, px, pz, vx, vz)


# ----------------------------------------------------------------------------------------------
# the schedule


class PhaseSchedule:
    """Plan time → (phase index, local time); see the module docstring for touchdown shifts.

    Args:
        tracks: the precomputed phases (contiguous, from :func:`build_tracks`).
        touchdown: ``"time"`` (switch on the plan's times) or ``"kinematic"`` (wait for contact
            of a foot entering stance, within ``[boundary − early_s, boundary + late_s]``).
    """

    def __init__(self, tracks: Sequence[PhaseTrack], touchdown: str = "time",
                 early_s: float = 0.03, late_s: float = 0.05):
        if touchdown not in TOUCHDOWN_MODES:
            raise ValueError(f"touchdown: expected one of {TOUCHDOWN_MODES}, got {touchdown!r}")
        self.tracks = list(tracks)
        self.touchdown = touchdown
        self.early_s = float(early_s)
        self.late_s = float(late_s)
        # feet that enter stance at the end of phase k (the boundary k -> k+1; the plan end for
        # the last phase: any leg still swinging lands)
        self._landing_feet: list[tuple[str, ...]] = []
        for k, tr in enumerate(self.tracks):
            nxt = self.tracks[k + 1].stance if k + 1 < len(self.tracks) else LEGS
            self._landing_feet.append(tuple(f for f in nxt if f not in tr.stance))
        self.reset()

    def reset(self) -> None:
        self.k = 0
        self.offset = 0.0          # schedule shift [s] (touchdown earlier < 0 < later)
        self.finished = False
        self.t_finished = math.inf  # plan time at which the plan ended
        self.touchdowns: list[tuple[int, float, float]] = []  # (boundary index, t, shift)

    @property
    def duration(self) -> float:
        return self.tracks[-1].t_end + self.offset

    def locate(self, t: float, contact_front: bool = False, contact_hind: bool = False) -> tuple[int, float]:
        """Advance to plan time ``t`` and return ``(k, local time)``; ``k = -1`` after the end."""
        if self.finished:
            return -1, t - self.t_finished
        tracks = self.tracks
        n = len(tracks)
        kin = self.touchdown == "kinematic"
        while True:
            tr = tracks[self.k]
            boundary = tr.t_end + self.offset
            landing = self._landing_feet[self.k] if kin else ()
            if landing:
                touched = (contact_front and "front" in landing) or (contact_hind and "hind" in landing)
                if touched and t >= boundary - self.early_s:
                    switch = True
                elif t >= boundary + self.late_s:
                    switch = True
                else:
                    switch = False
                if switch:
                    shift = max(t - boundary, -self.early_s)
                    self.touchdowns.append((self.k, t, shift))
                    self.offset += shift
                    boundary = tr.t_end + self.offset
            else:
                switch = t >= boundary
            if not switch:
                break
            if self.k + 1 >= n:
                self.finished = True
                self.t_finished = boundary
                return -1, t - boundary
            self.k += 1
        tr = tracks[self.k]
        return self.k, t - (tr.t_start + self.offset)
