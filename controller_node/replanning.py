"""Feedback re-planning from the controller's side (ROS-free): when to ask for a new plan of the rest
of the motion, what the request holds, and the interface of whoever answers it.

The executor asks (:class:`ReplanPolicy`): at lift-off (once the feet have left the ground in an
aerial phase: the landing is re-planned from the actual ballistic state), at touchdown (shortly
after the impact, from the post-impact state) and periodically in stance phases. A
:class:`ReplanClient` answers — the planner in the same process (trials) or the planner node over
ROS — and says at which plan time the answer is in force: the request's time plus the wall time
the re-plan took (solve, law build, transport), never earlier, so a simulation in lockstep sees the
new plan when a real robot would. One request is in flight at a time; an answer that fails or
comes after its plan's phase has ended is dropped and counted, the current plan stays in force.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence

from bezier_leap.kinematics import RobotGeometry, centroidal_state, foot_positions
from bezier_leap.plan import Plan


@dataclass
class ReplanRequest:
    """The measured state of the robot at plan time ``t_s`` [s], in the plan's coordinates (CoM base
    ``q``/``dq``, 7 each), where the motion is (``phase_index`` of the task, ``phase_elapsed_s`` into
    it) and the current stance feet's contact points ``contacts`` (foot -> (x, z) [m])."""

    t_s: float
    q: tuple[float, ...]
    dq: tuple[float, ...]
    phase_index: int
    phase_elapsed_s: float
    contacts: dict[str, tuple[float, float]]
    reason: str                      # liftoff | touchdown | periodic


@dataclass
class ReplanAnswer:
    """A re-plan's outcome: the new plan and its built law (None on failure), the plan time at which
    it is in force, and how long it took."""

    request: ReplanRequest
    plan: Plan | None
    law: Any                          # the TrackingLaw built for ``plan`` (None on failure)
    message: str
    ready_at_s: float                 # plan time [s] from which the answer may be used
    latency_s: float                  # wall time of the whole re-plan [s]
    solve_s: float = math.nan         # of which the NLP solve [s]


class ReplanClient(Protocol):
    """Whoever answers re-plan requests. ``submit`` does not wait for the answer (a client may still
    compute it before returning, if it then dates the answer honestly); ``poll(t)`` returns the
    answer once its ``ready_at_s`` ≤ ``t`` (plan time), else None. ``phase_latency_s``: (task,
    task phase index) -> wall time of the fastest solved answer to a re-plan from that phase [s],
    kept by the executor across the runs the client serves. ``set_plan(plan)``: the executor starts a
    run of ``plan``; later re-plans continue ``plan``, an answer pending from an earlier run is dropped."""

    busy: bool
    phase_latency_s: dict[tuple[str, int], float]

    def bind(self, make_law: Callable[[Plan], Any]) -> None: ...

    def set_plan(self, plan: Plan) -> None: ...

    def submit(self, request: ReplanRequest) -> None: ...

    def poll(self, t_s: float) -> ReplanAnswer | None: ...


@dataclass
class ReplanPolicy:
    """When to ask: ``rate_hz`` in stance phases (0: never periodically), once at lift-off, once at
    each touchdown (``touchdown_delay_s`` after it, past the impact)."""

    rate_hz: float = 20.0
    on_liftoff: bool = True
    on_touchdown: bool = True
    touchdown_delay_s: float = 0.005
    min_remaining_s: float = 0.03     # no periodic re-plan this close to the end of a phase [s]


@dataclass
class ReplanStats:
    """What re-planning did in one run."""

    requested: int = 0
    adopted: int = 0
    failed: int = 0
    late: int = 0
    latencies_s: list = field(default_factory=list)
    messages: list = field(default_factory=list)

    def latency_median_s(self) -> float:
        """Median of :attr:`latencies_s` [s]; NaN before the first answer."""
        lat = sorted(self.latencies_s)
        n = len(lat)
        if n == 0:
            return math.nan
        return lat[n // 2] if n % 2 else 0.5 * (lat[n // 2 - 1] + lat[n // 2])


def measured_request(t_s: float, q_t: Sequence[float], dq_t: Sequence[float], robot: RobotGeometry,
                     phase_index: int, phase_elapsed_s: float, stance: Sequence[str], reason: str) -> ReplanRequest:
    """A request from the torso-base state ``q_t``/``dq_t``: the CoM base of the plan (the float
    kinematics' CoM and its velocity) and the measured stance feet positions as contact points."""
    cx, cz, cvx, cvz, _ = centroidal_state(q_t, dq_t, robot)
    q = (cx, cz, *[float(v) for v in q_t[2:7]])
    dq = (cvx, cvz, *[float(v) for v in dq_t[2:7]])
    front, hind = foot_positions(q_t, robot)
    feet = {"front": front, "hind": hind}
    return ReplanRequest(float(t_s), q, dq, int(phase_index), max(float(phase_elapsed_s), 0.0),
                         {f: (float(feet[f][0]), float(feet[f][1])) for f in stance}, reason)
