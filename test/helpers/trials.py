"""What the trial tests of both folders share: the keys every trial result carries and a planned task."""
from __future__ import annotations

import pytest

#: the keys every trial result carries (the issue's list)
ISSUE_KEYS = ("success", "fell", "fall_reason", "rest_reached", "rest_time_s", "planned_distance_m",
              "achieved_distance_m", "distance_error_pct", "peak_torque_nm", "replans", "replan_latencies_s")


def planned(task: str):
    """The plan of ``task`` from the planner (skips the test without one)."""
    requests = pytest.importorskip("planner_node.requests")
    solver = pytest.importorskip("planner_node.solver")
    ans = requests.handle_request(solver.Planner(), task=task)
    assert ans.success, ans.message
    return ans.plan
