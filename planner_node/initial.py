"""The task's initial state (q0, dq0) in the CoM-base order of ``docs/model.md``, checked
against the first phase's contacts; for a re-plan task, the measured state it starts from."""
from __future__ import annotations

import numpy as np

from bezier_leap.model import PlanarModel
from bezier_leap.plan import STANCE_FEET
from planner_node.errors import TaskError

#: a stance foot of the initial posture must be this close to the ground [m]
GROUND_TOL_M = 1e-6


def initial_state(task: dict, model: PlanarModel) -> tuple[np.ndarray, np.ndarray]:
    """(q0 (7,), dq0 (7,)) from ``task['initial']``: a named posture or body angles in degrees
    (placed with the lower stance foot on the ground at the given x_com), or an explicit q.

    A re-plan task (``task['start']``, :mod:`planner_node.replan_task`) starts from the measured
    state, which the re-plan checked when it made the task (a measured stance foot is never
    exactly on the ground, so the contact check below does not apply)."""
    start = task.get("start")
    if start is not None:
        return np.asarray(start["q"], dtype=float), np.asarray(start["dq"], dtype=float)
    init = task["initial"]
    feet = STANCE_FEET[task["phases"][0]["type"]]
    if "q" in init:
        q = np.asarray(init["q"], dtype=float)
    else:
        if "q_b_deg" in init:
            qb = np.radians(np.asarray(init["q_b_deg"], dtype=float))
        else:
            try:
                qb = np.asarray(model.params.posture(init["posture"]), dtype=float)
            except KeyError as exc:
                raise TaskError(f"initial.posture: {exc.args[0]}") from None
        q = np.concatenate([[init.get("x_com", 0.0), 0.0], qb])
        q[1] = -min(model.foot_position_np(q, f)[1] for f in feet)
    dq = np.asarray(init["dq"], dtype=float)
    for f in feet:
        z = model.foot_position_np(q, f)[1]
        if abs(z) > GROUND_TOL_M:
            raise TaskError(f"initial: the {f} foot is {z:+.4f} m from the ground, but phase 0 "
                            f"({task['phases'][0]['type']}) has it in contact")
        v = model.foot_velocity_np(q, dq, f)
        if np.max(np.abs(v)) > 1e-6:
            raise TaskError(f"initial.dq: the {f} foot moves ({v[0]:+.3f}, {v[1]:+.3f}) m/s but is in contact")
    return q, dq
