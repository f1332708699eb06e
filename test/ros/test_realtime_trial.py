"""Real time through the node processes (``bezier_leap trial --stack --realtime``): the bridge paced
by the wall clock, the controller's deadline loop, on this machine's two cores. The stand-up
succeeds; the leap with its landings touches down where planned and ends in the hold without a
fault, with the MuJoCo driver and over the wire protocol to the driver simulator (its full
verdict — no tumble after the landing, rest without any body contact — is measured by
``bench robustness --realtime`` and reported in docs/robustness.md, not asserted: it is not yet
reliable in real time). No timing asserts: the loop rate and the simulation's pace are only
checked to be reported."""
from __future__ import annotations

import pytest

from bezier_leap.sim.perturbation import Perturbation
from helpers.trials import planned

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _realtime_trial(task: str, tmp_path, driver: str = "mujoco") -> dict:
    pytest.importorskip("rclpy")
    from bezier_leap.cli.trial import run_stack_trial

    r = run_stack_trial(planned(task), Perturbation(), out_dir=tmp_path / "stack", realtime=True, driver=driver)
    procs = {"controller": 0, "bridge": 0} if driver == "mujoco" else {"controller": 0, "bridge": 0, "driver_sim": 0}
    assert r["path"] == "stack-realtime" and r["driver"] == driver and r["exit_codes"] == procs, r
    assert r["loop"]["mode"] == "realtime" and r["loop"]["rate_hz_mean"] > 0 and r["sim_rate"] > 0
    return r


@pytest.mark.flaky(reruns=1)
def test_a_realtime_standup_through_the_nodes_succeeds(tmp_path):
    r = _realtime_trial("standup", tmp_path)
    assert r["success"], r["failure"]
    assert not r["fell"] and r["rest_reached"] and r["controller_mode"] == "hold"


@pytest.mark.flaky(reruns=1)
def test_a_realtime_leap_land_through_the_nodes_lands_where_planned(tmp_path):
    r = _realtime_trial("leap_land", tmp_path)
    # the touchdown: where the plan puts it (what happens after it, in real time, sometimes a
    # tumble, is the benchmark's to measure)
    assert r["travels"] and abs(r["distance_error_pct"]) <= 10.0, r
    assert r["controller_mode"] == "hold" and not r["controller_fault"], r
    assert r["bridge_state"] == "ok" and r["commands_rejected"] == 0, r


@pytest.mark.flaky(reruns=2)
def test_a_realtime_leap_land_over_the_wire_protocol_lands_where_planned(tmp_path):
    """The same over UDP: the driver simulator steps at wall pace on its own, whatever the host
    does, and applies each command's joint stiffness and damping on every one of its steps. The
    leap lands within 10 % of the plan without a fall, the bridge never faults on the driver's
    states and the plan runs to its hold. (A host that stalls has a few commands refused as stale
    by the bridge, which keeps the previous one: degraded, counted, not a failure. One run in
    several still falls here, docs/robustness.md, "In real time": hence the reruns.)"""
    r = _realtime_trial("leap_land", tmp_path, driver="udp")
    assert not r["fell"], r["fall_reason"]
    assert r["travels"] and abs(r["distance_error_pct"]) <= 10.0, r
    assert r["controller_mode"] == "hold" and not r["controller_fault"], r
    assert r["bridge_state"] == "ok" and not r["bridge_fault"], r
    assert r["commands_rejected"] <= 0.01 * r["loop"]["ticks"], r
