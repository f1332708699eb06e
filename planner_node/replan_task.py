"""The task of the rest of a motion: what a re-plan solves (see :mod:`planner_node.replan`).

From a task and a starting point — the phase the robot is in, the time elapsed in it, the
measured state and the measured contact points — :func:`remaining_task` makes a task whose
phases are the current phase (with its remaining duration) and the ones after it, and which
starts from the measured state (``task['start']``). Its structure depends only on the task and
the starting phase: the state, the contact points, the elapsed time and the distance origin are
parameters and bounds, so one built problem per starting phase serves every re-plan from it.

``start`` (a re-plan task's key; a task file cannot set it):

* ``q``, ``dq`` — the measured state (7 each, the plan's CoM-base coordinates);
* ``contacts`` — foot → ``[x, z]`` [m] for the stance feet of the current phase;
* ``x_origin`` — x_com [m] of the original plan's start, so that distances and the ``initial``
  CoM target keep measuring from where the motion began;
* ``phase_index``, ``elapsed_s`` — the starting point in the original task (for the report).
"""
from __future__ import annotations

from typing import Mapping, Sequence

from bezier_leap.plan import STANCE_FEET
from planner_node.errors import phase_index as resolve_phase

#: a current phase keeps at least this much time [s] (a phase whose planned end has passed is
#: ended as soon as the problem allows)
MIN_REMAINING_S = 0.02
#: a re-plan keeps the original plan's schedule within this much [s] per phase, or this fraction
#: of the phase's duration if that is more: room to adapt a landing to the measured flight, but no
#: drift (a task without a cost would otherwise move its end with every re-plan)
SCHEDULE_TOLERANCE_S = 0.02
SCHEDULE_TOLERANCE_FRACTION = 0.1


def remaining_duration(duration: Mapping[str, float], elapsed_s: float) -> dict[str, float]:
    """The current phase's duration bounds once ``elapsed_s`` of it has passed: a free duration
    stays free within its bounds minus the elapsed time, a fixed one is the fixed remainder;
    both at least :data:`MIN_REMAINING_S`."""
    lo = max(duration["min"] - elapsed_s, MIN_REMAINING_S)
    hi = max(duration["max"] - elapsed_s, MIN_REMAINING_S)
    guess = min(max(duration["guess"] - elapsed_s, lo), hi)
    return {"min": lo, "max": hi, "guess": guess}


def keep_schedule(duration: Mapping[str, float], planned_s: float, phase_s: float) -> dict[str, float]:
    """Duration bounds narrowed to the planned duration ``planned_s`` [s] ± the schedule
    tolerance of a phase of ``phase_s`` [s] (within the given bounds; those if they do not meet)."""
    tol = max(SCHEDULE_TOLERANCE_S, SCHEDULE_TOLERANCE_FRACTION * phase_s)
    lo, hi = max(duration["min"], planned_s - tol), min(duration["max"], planned_s + tol)
    if lo > hi:
        return dict(duration)
    return {"min": lo, "max": hi, "guess": min(max(planned_s, lo), hi)}


def remaining_task(task: dict, phase_index: int, elapsed_s: float, q: Sequence[float], dq: Sequence[float],
                   contacts: Mapping[str, Sequence[float]], x_origin: float,
                   schedule: Sequence[float] | None = None) -> dict:
    """The rest of ``task`` from ``elapsed_s`` [s] into phase ``phase_index``, starting from the
    measured state ``q``, ``dq`` (7 each) with the stance feet on ``contacts`` (foot -> (x, z)
    [m]); distances measured from ``x_origin`` [m]. ``schedule``: the original plan's durations
    [s] of the task's phases from ``phase_index`` on, the first one the time that remains of the
    current phase on the original plan's time axis (at least :data:`MIN_REMAINING_S`); each
    phase's duration then stays within the schedule tolerance of it, so the motion keeps the
    original schedule. ``task`` is a validated task; the inputs are checked by the caller. The
    result shares the unchanged parts of ``task`` (treat both as read-only)."""
    # a re-plan makes one of these per request: copy what changes, share the rest (read-only)
    out = dict(task)
    phases = [dict(ph) for ph in task["phases"][phase_index:]]
    phases[0]["duration"] = remaining_duration(phases[0]["duration"], elapsed_s)
    if schedule is not None:
        for j, (ph, planned) in enumerate(zip(phases, schedule)):
            whole = float(planned) + (elapsed_s if j == 0 else 0.0)   # the phase's planned length
            ph["duration"] = keep_schedule(ph["duration"], max(float(planned), MIN_REMAINING_S), whole)
    out["phases"] = phases
    for kind in ("constraints", "costs"):
        kept = []
        for item in (dict(e) for e in task[kind]):
            if "phase" in item:
                k = resolve_phase(item, f"{kind}.{item['name']}", task)
                if k < phase_index:
                    continue  # about a phase that is over
                item["phase"] = k - phase_index
            kept.append(item)
        out[kind] = kept
    feet = STANCE_FEET[phases[0]["type"]]
    out["start"] = {
        "q": [float(v) for v in q], "dq": [float(v) for v in dq],
        "contacts": {f: [float(v) for v in contacts[f]] for f in feet},
        "x_origin": float(x_origin), "phase_index": int(phase_index), "elapsed_s": float(elapsed_s),
    }
    return out

