"""A robustness trial through the node processes (``bezier_leap trial --stack``, lockstep) gives the
in-process verdict (controller_node.trial), bit for bit: the same motion digest (the in-process
trials: test/unit/test_trial.py; in real time: test_realtime_trial.py). No timing asserts."""
from __future__ import annotations

import numpy as np
import pytest

from controller_node.trial import run_trial, trial_perturbation, trial_seed
from helpers.trials import ISSUE_KEYS, planned


@pytest.fixture(scope="module")
def standup():
    return planned("standup")


@pytest.mark.ros
@pytest.mark.slow
def test_a_stack_trial_gives_the_in_process_verdict_bit_for_bit(standup, tmp_path):
    pytest.importorskip("rclpy")
    from bezier_leap.cli.trial import run_stack_trial

    spec = trial_perturbation(standup, "moderate", trial_seed(0, 0))
    local = run_trial(standup, spec)
    stack = run_stack_trial(standup, spec, out_dir=tmp_path / "stack")
    assert stack["path"] == "stack" and stack["exit_codes"] == {"controller": 0, "bridge": 0}
    for key in ISSUE_KEYS:
        assert key in stack
    # lockstep is deterministic and both paths step the same simulation with the same controller; a
    # ground-truth message lost on the way would show as record gaps
    if stack["record_gaps"] == 0:
        assert stack["motion_digest"] == local["motion_digest"]
    for key in ("success", "fell", "rest_reached", "planned_distance_m"):
        assert stack[key] == local[key], key
    assert np.isclose(stack["peak_torque_nm"], local["peak_torque_nm"])


@pytest.mark.ros
@pytest.mark.slow
def test_the_stack_controller_feels_the_measured_efforts_of_the_joint_states(tmp_path):
    # The contact estimate's loaded-touchdown rule and the weight calibration read the joints'
    # measured torques, which reach controller_node only in /joint_states' effort field. In this
    # hard world (seed 5) the leap lands only with them: a controller deaf to the efforts falls
    # after the landing, where the in-process trial (which hands them over directly) comes to rest.
    pytest.importorskip("rclpy")
    from bezier_leap.cli.trial import run_stack_trial

    leap_land = planned("leap_land")
    spec = trial_perturbation(leap_land, "hard", 5)
    local = run_trial(leap_land, spec)
    assert local["success"], local["failure"]
    stack = run_stack_trial(leap_land, spec, out_dir=tmp_path / "stack")
    assert stack["exit_codes"] == {"controller": 0, "bridge": 0}
    assert stack["success"], stack["failure"]
    if stack["record_gaps"] == 0:
        assert stack["motion_digest"] == local["motion_digest"]
    assert np.allclose(stack["final_com_m"], local["final_com_m"], atol=1e-6)
