"""Robustness trials (controller_node.trial, bezier_leap trial / bench robustness): a nominal
stand-up succeeds, a grossly perturbed one fails with a reason, trials are seeded and repeatable,
the benchmark does not depend on its pool, the re-planner hook is plumbed through, bad input is
refused naming the field (the same trial through the node processes: test/ros/test_stack_trial.py).
A few trials each, never the benchmark; no timing asserts."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from controller_node import trial as trial_mod
from controller_node.executor import PlanExecutor
from controller_node.gains import ControllerGains, load_gains
from controller_node.trial import (
    TrialOptions, evaluate_trial, run_benchmark, run_trial, trial_perturbation, trial_seed,
)
from bezier_leap.robot_params import load_robot_params
from bezier_leap.run_summary import flight_starts
from bezier_leap.sim.perturbation import Perturbation
from helpers import handmade_plans as handmade
from helpers.trials import ISSUE_KEYS, planned


@pytest.fixture(scope="module")
def standup():
    return planned("standup")


@pytest.fixture(scope="module")
def leap_land():
    return planned("leap_land")


@pytest.fixture(scope="module")
def hold():
    return handmade.hold_plan(duration=0.3)


def test_a_nominal_standup_succeeds(standup):
    r = run_trial(standup, keep_rows=True)
    for key in ISSUE_KEYS:
        assert key in r
    assert r["success"], r["failure"]
    assert not r["fell"] and r["rest_reached"] and 0.0 <= r["rest_time_s"] <= 1.0
    assert not r["travels"] and abs(r["planned_distance_m"]) < 0.02
    assert r["replans"] == 0 and r["replan_latencies_s"] == []
    assert r["controller_mode"] == "hold" and r["bridge_state"] == "ok"
    assert 0.0 < r["peak_torque_nm"] <= 10.0
    # the run covers the reset, the armed hold, the plan and the rest window + confirmation
    rows = r["_rows"]
    opts = TrialOptions()
    run_ns = int(round((standup.duration + opts.after_s) * 1e9)) // 250_000 * 250_000
    assert rows.ns[-1] - rows.ns[0] == 400 * 250_000 + run_ns
    # rest must last to the end: a robot still moving in the last state is not at rest
    moving = trial_mod.TrialRows(*(a.copy() for a in (rows.ns, rows.q_t, rows.tau, rows.contact, rows.body,
                                                       rows.com_q, rows.com_dq)))
    moving.com_dq[-1, 0] = 0.05
    t0 = int(rows.ns[0]) + 400 * 250_000
    assert evaluate_trial(standup, rows, t0)["rest_reached"]
    late = evaluate_trial(standup, moving, t0)
    assert not late["rest_reached"] and not late["success"] and "not at rest" in late["failure"]


@pytest.mark.slow
@pytest.mark.parametrize("task", ["leap_land", "jump"])
def test_the_landing_motions_land_and_rest_also_in_moderately_wrong_worlds(task):
    """The motions planned through their landings: in the nominal world they land within 10 % of
    the planned distance and come to rest on both feet within 1 s of the plan's end; over four
    seeded moderate worlds (masses, inertias, CoM offsets, torque constants, floor friction,
    latency, encoder noise — no re-planning, so the verdicts are deterministic) at least three of
    four do too, and the rest end with a reason."""
    plan = planned(task)
    if task == "leap_land":
        # the final double stance keeps both feet loaded (final_support): no foot's planned vertical
        # force falls below 30 % of the weight anywhere in the phase (the control points bound the curve)
        p = load_robot_params()
        last = plan.phases[-1]
        assert last.type == "double_stance"
        for foot, g in last.grf.items():
            assert min(g.fz) >= 0.3 * p.total_mass * p.gravity - 1e-6, (foot, min(g.fz))
    r = run_trial(plan, keep_rows=True)
    rows = r.pop("_rows")
    assert r["success"], r["failure"]
    assert r["travels"] and abs(r["distance_error_pct"]) <= 10.0 and r["rest_reached"]
    # both feet off the ground for two steps during the push-off is contact chatter, not the
    # flight: the distance is still the landing's
    t0 = int(rows.ns[0]) + 400 * 250_000
    chatter = trial_mod.TrialRows(*(a.copy() for a in (rows.ns, rows.q_t, rows.tau, rows.contact, rows.body,
                                                        rows.com_q, rows.com_dq)))
    k = int(np.searchsorted(rows.ns, t0 + 50_000_000))
    chatter.contact[k:k + 2] = False
    assert evaluate_trial(plan, chatter, t0)["achieved_distance_m"] == r["achieved_distance_m"]
    ok = 0
    for i in range(4):
        r = run_trial(plan, trial_perturbation(plan, "moderate", trial_seed(0, i)))
        ok += bool(r["success"])
        assert r["success"] or r["failure"]
    assert ok >= 3, f"{ok} of 4 moderate trials succeeded"


def _flights(rows: trial_mod.TrialRows, t0_ns: int) -> list[tuple[int, int]]:
    """(lift-off, front touchdown) row indices of the flights after ``t0_ns``
    (:func:`bezier_leap.run_summary.flight_starts`, on the ground-truth contacts), each with the
    first state after it with the front foot down."""
    off = ~rows.contact[:, 0] & ~rows.contact[:, 1] & (rows.ns >= t0_ns)
    out = []
    for s in flight_starts(off, (rows.ns - t0_ns) * 1e-9):
        e = s + int(np.argmin(off[s:]))                  # the first state with a foot down
        out.append((s, e + int(np.argmax(rows.contact[e:, 0]))))
    return out


@pytest.mark.slow
def test_a_bound_lands_each_of_its_three_leaps_where_planned_and_is_judged_at_the_last():
    """The bound — three leaps with their landings, planned as one problem of thirteen phases —
    in the nominal world: three flights, each landing on the front foot within 30 ms of its
    planned touchdown with the CoM within 2 cm of the plan's, then rest 0.5 m ahead. Its landing
    distance is the last flight's (the first lands a third of the way), and a bounce of the feet
    after that landing is not taken for the flight."""
    p = load_robot_params()
    plan = planned("bound")
    types = [ph.type for ph in plan.phases]
    assert len(types) == 13 and types.count("aerial") == 3 and types[-1] == "double_stance"
    starts = np.cumsum([0.0] + [ph.duration for ph in plan.phases])
    landings = [float(starts[k + 1]) for k, kind in enumerate(types) if kind == "aerial"]
    r = run_trial(plan, keep_rows=True)
    rows = r.pop("_rows")
    assert r["success"], r["failure"]
    assert r["replans"] == 0   # task_law.bound: not re-planned
    t0 = int(rows.ns[0]) + 400 * 250_000
    flights = _flights(rows, t0)
    assert len(flights) == 3, flights
    for (_, land), t_plan in zip(flights, landings):
        t = (rows.ns[land] - t0) * 1e-9
        assert abs(t - t_plan) <= 0.03, (t, t_plan)
        planned_com = plan.com_at(t, p.total_mass, p.gravity, from_grfs=True)
        assert np.linalg.norm(rows.com_q[land, :2] - planned_com) < 0.02, (t, rows.com_q[land, :2], planned_com)
    x0 = rows.com_q[int(np.searchsorted(rows.ns, t0)), 0]
    last = flights[-1][1]
    assert r["achieved_distance_m"] == pytest.approx(rows.com_q[last, 0] - x0, abs=0.01)
    assert abs(r["distance_error_pct"]) <= 10.0
    assert (rows.com_q[flights[0][1], 0] - x0) < 0.5 * r["achieved_distance_m"]
    assert rows.com_q[-1, 0] - x0 == pytest.approx(0.5, abs=0.03)
    bounce = trial_mod.TrialRows(*(a.copy() for a in (rows.ns, rows.q_t, rows.tau, rows.contact, rows.body,
                                                       rows.com_q, rows.com_dq)))
    k = last + 200                                  # 50 ms after the last landing, 20 ms off the ground
    bounce.contact[k:k + 80] = False
    assert evaluate_trial(plan, bounce, t0)["achieved_distance_m"] == r["achieved_distance_m"]


@pytest.mark.slow
@pytest.mark.parametrize("slope", [0.03, -0.03])
def test_a_leap_onto_a_sloped_floor_lands_in_the_frame_of_its_landed_foot(slope, leap_land):
    """On a 1.7° up- or downhill floor the front foot lands 1.6 cm above or below the plan's
    landing point. With the plan's frame moved onto the landed foot (``plan_frame: landing``) the
    robot comes to rest with its CoM at the planned height above the floor (within 6 mm); in the
    frame of the start it settles at the plan's height above the start's floor, 1.3–1.6 cm off."""
    import dataclasses
    from controller_node.gains import load_gains

    plan = leap_land
    height = plan.phases[-1].node_q[-1, 1]       # above the plan's floor, z = 0
    land = plan.phases[3]
    assert land.type == "front_stance" and plan.phases[2].type == "aerial"
    errors = {}
    for frame in ("landing", "start"):
        gains = dataclasses.replace(load_gains().for_task(plan.task), plan_frame=frame)
        r = run_trial(plan, Perturbation(ground_slope_rad=slope), gains=gains, keep_rows=True)
        assert r["success"], (frame, r["failure"])
        x, z = r["_rows"].com_q[-1, :2]
        errors[frame] = z - x * np.tan(slope) - height
        moved = [e for e in r["controller_events"] if "landing of phase 3" in e]
        assert len(moved) == (1 if frame == "landing" else 0), r["controller_events"]
        if moved:
            dx, dz = (float(v) for v in moved[0].split("offset (")[1].split(")")[0].split(","))
            # the frame is where the landed foot is: the floor's height at its x (mm)
            x_foot = land.contacts["front"][0] + 1e-3 * dx
            assert dz == pytest.approx(1e3 * x_foot * np.tan(slope), abs=3.0)
    assert abs(errors["landing"]) < 0.006, errors
    assert abs(errors["start"]) > 0.012 and np.sign(errors["start"]) == -np.sign(slope), errors


def _leap_land_law(**options) -> ControllerGains:
    """The shipped gains with ``options`` in place of ``task_law.leap_land``'s."""
    g = load_gains()
    return dataclasses.replace(g, task_law={**g.task_law, "leap_land": {**g.task_law["leap_land"], **options}})


@pytest.mark.slow
def test_a_heavier_robot_on_a_slippery_floor_lands_with_the_landing_cap(leap_land):
    """A robot 10 % heavier than its model, with motors 5 % weaker, on a floor of friction 0.65: it
    enters the final double stance falling faster than planned. With 80 % of the planned force for
    the landing's correction (``task_law.leap_land.landing_cap``, shipped) the legs stop it with
    the knees clear of the floor and it rests; with half of it (the general default) the CoM sinks
    centimetres further, the hind knee folds to its stop and the hind thigh touches the floor."""
    world = Perturbation(link_mass_scale=(1.1,) * 5, torque_scale=(0.95,) * 4, ground_friction=0.65)
    assert load_gains().for_task("leap_land").landing_cap == 0.8 and load_gains().for_task("jump").landing_cap == 0.5
    r = run_trial(leap_land, world, keep_rows=True)
    assert r["success"], r["failure"]
    assert not r["fell"] and r["rest_reached"] and abs(r["distance_error_pct"]) <= 10.0
    rows = r["_rows"]
    after_landing = rows.ns >= rows.ns[0] + int(round((TrialOptions().arm_s + leap_land.phases[3].t_start) * 1e9))
    assert not rows.body[after_landing].any()
    r_half = run_trial(leap_land, world, gains=_leap_land_law(landing_cap=0.5), keep_rows=True)
    assert r_half["fell"] and not r_half["success"]
    # with half the correction the CoM sinks centimetres further after the landing
    rows_half = r_half["_rows"]
    assert np.array_equal(rows_half.ns, rows.ns)
    low, low_half = rows.com_q[after_landing, 1].min(), rows_half.com_q[after_landing, 1].min()
    assert low_half < low - 0.03, (low_half, low)
    # ... and the hind knee (q_H2) folds to its stop, where with the cap it keeps a margin
    knee_stop = load_robot_params().knee_range[0]
    assert rows_half.q_t[after_landing, 6].min() < knee_stop + 0.01
    assert rows.q_t[after_landing, 6].min() > knee_stop + 0.2


@pytest.mark.slow
def test_the_weight_calibration_lands_a_robot_heavier_and_weaker_than_its_model(leap_land):
    """10 % heavier and 10 % weaker motors: the plan's forces are about a fifth short of what the
    robot needs. With the weight calibration (``law.weight_calibration``, off as shipped) the armed
    hold measures it, every torque of the run is scaled by it and the leap lands and rests;
    without, it sinks after the landing and falls."""
    world = Perturbation(link_mass_scale=(1.1,) * 5, torque_scale=(0.9,) * 4)
    assert not load_gains().for_task("leap_land").weight_calibration
    r = run_trial(leap_land, world, gains=_leap_land_law(weight_calibration=True))
    assert r["success"], r["failure"]
    assert abs(r["distance_error_pct"]) <= 10.0 and r["rest_reached"]
    ratio = [e for e in r["controller_events"] if e.startswith("weight calibration")]
    assert len(ratio) == 1, r["controller_events"]
    measured = float(ratio[0].split("carried ")[1].split(" x")[0])
    assert 1.1 < measured < 1.3, ratio[0]          # 1.1 / 0.9 = 1.22 of the model's weight
    r_off = run_trial(leap_land, world)
    assert r_off["fell"] and not r_off["success"]


@pytest.mark.slow
def test_the_airborne_legs_gains_ride_with_the_command_and_outlast_command_latency(leap_land):
    """4 ms of command latency (the controller's computation and the transport to the bridge).
    With the airborne legs' stiffness and damping in the command as joint gains
    (``law.command_gains``), the bridge applies them on every state and the leap lands within
    10 % and rests; computed by the controller alone they act 4 ms late, the swing leg
    oscillates between the torque limits and the robot falls. Without latency the two are the
    same run, to the last bit."""
    lat = Perturbation(latency_s=0.004)
    with_gains = dataclasses.replace(load_gains(), command_gains=True)
    without = dataclasses.replace(load_gains(), command_gains=False)
    r = run_trial(leap_land, lat, gains=with_gains)
    assert r["success"], r["failure"]
    assert abs(r["distance_error_pct"]) <= 10.0 and r["rest_reached"] and not r["fell"]
    r = run_trial(leap_land, lat, gains=without)
    assert r["fell"] and not r["success"]
    a = run_trial(leap_land, gains=with_gains, keep_rows=True)["_rows"]
    b = run_trial(leap_land, gains=without, keep_rows=True)["_rows"]
    assert np.array_equal(a.q_t, b.q_t) and np.array_equal(a.tau, b.tau)


def test_a_grossly_perturbed_standup_fails_with_a_reason(standup):
    shove = Perturbation.from_dict({"torque_scale": [0.6] * 4, "pushes": [
        {"t_s": 0.5, "force_n": [80.0, 0.0], "duration_s": 0.05, "link": "torso"}]})
    r = run_trial(standup, shove)
    assert not r["success"] and r["fell"]
    assert "touched the ground" in r["fall_reason"] or "torso angle" in r["fall_reason"], r["fall_reason"]
    assert r["failure"].startswith("fell: ")


def test_trials_are_seeded_and_repeatable(hold):
    spec = trial_perturbation(hold, "hard", trial_seed(0, 1))
    assert spec.pushes and 0.1 <= spec.pushes[0].t_s <= 0.1 + hold.duration   # within the motion
    a, b = run_trial(hold, spec), run_trial(hold, spec)
    assert a["motion_digest"] == b["motion_digest"] and a["perturbation"] == spec.to_dict()
    c = run_trial(hold, trial_perturbation(hold, "hard", trial_seed(0, 2)))
    assert c["motion_digest"] != a["motion_digest"]
    assert len({trial_seed(0, i) for i in range(100)}) == 100 and trial_seed(1, 0) != trial_seed(0, 0)


def test_the_benchmark_does_not_depend_on_the_pool(hold):
    plans = {"hold": hold}
    seen = []
    serial = run_benchmark(plans, levels=("nominal", "moderate"), trials=2, workers=1,
                           on_result=lambda task, level, r: seen.append((level, r["index"])))
    pooled = run_benchmark(plans, levels=("nominal", "moderate"), trials=2, workers=2)
    assert json.dumps(serial) == json.dumps(pooled)
    assert sorted(seen) == [("moderate", 0), ("moderate", 1), ("nominal", 0)]   # nominal is deterministic: 1
    m = serial["hold"]["moderate"]
    for key in ("success_rate", "trials", "falls", "rest_rate", "distance_error_median_pct",
                "distance_error_p90_pct", "failed"):
        assert key in m
    assert m["trials"] == 2 and serial["hold"]["nominal"]["trials"] == 1


def test_a_trial_with_the_in_process_replanner_adopts_replans_honestly(monkeypatch):
    """Feedback re-planning in a trial, with the real planner: the stand-up re-planned in stance;
    every adopted answer came into force no earlier than its request plus its measured wall time."""
    from bezier_leap.cli.inprocess_replanner import ReplannerFactory
    from planner_node.requests import handle_request
    from planner_node.solver import Planner

    plan = handle_request(Planner(), task="standup").plan
    rp = ReplannerFactory()(plan)
    adoptions = []
    original = PlanExecutor._adopt

    def adopt(self, ans, t):
        adoptions.append((ans.request.t_s, ans.latency_s, t, ans.plan is not None))
        return original(self, ans, t)

    monkeypatch.setattr(PlanExecutor, "_adopt", adopt)
    r = run_trial(plan, replanner=rp)
    assert r["success"], r["failure"]
    assert r["replans"] >= 1 and len(r["replan_latencies_s"]) == len(adoptions)
    for t_req, latency, t_in_force, _ok in adoptions:
        assert latency > 0.0 and t_in_force >= t_req + latency - 1e-9



def _replanning_leap():
    """The controller's gains with the paper's leap re-planned (the shipped ``task_law`` leaves its
    landing to the post-plan law and does not re-plan it)."""
    import dataclasses

    from controller_node.gains import load_gains

    g = load_gains()
    return dataclasses.replace(g, task_law={k: v for k, v in g.task_law.items() if k != "leap"})


def test_no_replanner_is_built_for_a_task_whose_law_does_not_replan(hold):
    """The benchmark's and the trial's in-process re-planner is built per task from its law: for
    a plan of a task with ``feedback_replan`` false (the bound, the paper's leap) none is built,
    so none of its re-plan problems is (``leap_land``'s law re-plans)."""
    from bezier_leap.cli.inprocess_replanner import ReplannerFactory

    gains = load_gains()
    for task in ("bound", "leap"):
        assert gains.for_task(task).feedback_replan is False
        assert ReplannerFactory()(dataclasses.replace(hold, task=task)) is None
    assert gains.for_task("leap_land").feedback_replan is True


def test_a_replan_that_arrives_after_its_phase_is_dropped(monkeypatch):
    """An answer whose phase is over when it arrives starts from a state that no longer exists:
    the leap re-planned with a transport time longer than its phases' remaining time; no answer
    is put in force outside the phase it was asked in, and such answers are counted as late and
    say so."""
    from bezier_leap.cli.inprocess_replanner import InProcessReplanner
    from planner_node.solver import Planner
    from planner_node.tasks import load_task

    planner = Planner()
    task = load_task("leap")
    plan = planner.solve(task).plan
    rp = InProcessReplanner(planner, task, plan, transport_s=0.2)
    seen = []
    original = PlanExecutor._adopt

    def adopt(self, ans, t):
        law = self.law
        phase_now = law.task_phase0 + law.last_phase
        before = self.replan_stats.adopted
        original(self, ans, t)
        seen.append((ans.request.phase_index, phase_now, self.replan_stats.adopted > before,
                     self.replan_stats.messages[-1] if self.replan_stats.messages else ""))

    monkeypatch.setattr(PlanExecutor, "_adopt", adopt)
    r = run_trial(plan, replanner=rp, gains=_replanning_leap())
    late = [s for s in seen if s[0] != s[1]]
    assert late, seen                      # 0.2 s of transport outlasts the 0.2 s and 0.16 s stances
    for asked, now, adopted, message in late:
        assert not adopted and f"(phase {asked})" in message and "dropped" in message, (asked, now, message)
    assert r["replans"] == sum(1 for s in seen if s[2])
    # the client remembers how long a re-plan from each phase took: the next run does not ask
    # what cannot arrive within its phase (and would hold the request slot meanwhile)
    assert min(rp.phase_latency_s[("leap", k)] for k, _n, _a, _m in late) >= 0.2
    rp.reset()
    seen.clear()
    run_trial(plan, replanner=rp, gains=_replanning_leap())
    assert not [s for s in seen if s[0] != s[1]], seen

# ----------------------------------------------------------------------------------------------
# the command line


def _cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "bezier_leap.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=str(ROOT))


def test_trial_cli_runs_a_plan_file_and_refuses_a_bad_spec(tmp_path, hold):
    plan = tmp_path / "hold.json"
    hold.save(plan)
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"ground_friction": 0.8, "q_noise_rad": 0.001, "seed": 3}))
    p = _cli("trial", str(plan), "--perturb", str(spec), "--json")
    assert p.returncode == 0, p.stderr[-2000:]
    r = json.loads(p.stdout)
    for key in ISSUE_KEYS:
        assert key in r
    assert r["success"] and r["perturbation"]["ground_friction"] == 0.8 and r["path"] == "in-process"
    spec.write_text(json.dumps({"torque_scale": [1, 1, 1]}))
    p = _cli("trial", str(plan), "--perturb", str(spec))
    assert p.returncode == 2 and "torque_scale: expected 4 values" in p.stderr, p.stderr


def test_bench_robustness_cli_prints_the_issue_keys(tmp_path):
    pytest.importorskip("planner_node.solver")
    p = _cli("bench", "robustness", "--tasks", "standup", "no_such_task", "--trials", "1", "--levels", "moderate",
             "--workers", "1", "--json")
    assert p.returncode == 0, p.stderr[-2000:]
    doc = json.loads(p.stdout)["robustness"]
    r = doc["tasks"]["standup"]["moderate"]
    for key in ("success_rate", "trials", "falls", "rest_rate", "distance_error_median_pct", "distance_error_p90_pct"):
        assert key in r
    assert r["trials"] == 1
    assert "error" in doc["tasks"]["no_such_task"]          # any task name is accepted; a bad one is reported
    assert doc["replanning"] and doc["date"] and doc["machine"]


def test_bench_robustness_compares_replanning_over_a_sweep_and_plots_it(tmp_path):
    """``--compare --sweep 0 1 --plot``: every scale with and without re-planning on the same
    seeds; scale 0 is the nominal world (one deterministic trial), the figure is written."""
    pytest.importorskip("planner_node.solver")
    png = tmp_path / "sweep.png"
    p = _cli("bench", "robustness", "--tasks", "standup", "--trials", "1", "--levels", "moderate",
             "--sweep", "0", "1", "--compare", "--plot", str(png), "--workers", "1", "--json")
    assert p.returncode == 0, p.stderr[-2000:]
    runs = json.loads(p.stdout)["robustness"]["runs"]
    assert [(r["replanning"].split(" ")[0], r["scale"]) for r in runs] == [("on", 0.0), ("on", 1.0),
                                                                          ("off", 0.0), ("off", 1.0)]
    for r in runs:
        res = r["tasks"]["standup"]["moderate"]
        assert res["trials"] == 1 and 0.0 <= res["success_rate"] <= 1.0
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_no_stance_replan_is_asked_while_a_stance_foot_is_in_the_air(monkeypatch, standup):
    """A stance foot the contact estimate has in the air is no contact point: while the estimate
    says the hind foot is up (forced over a window of ticks), the periodic re-plans of the
    stand-up's double stance are not asked; before and after it they are, at their rate."""
    from bezier_leap.cli.inprocess_replanner import ReplannerFactory
    from controller_node.contact import ContactEstimator
    from controller_node.replanning import ReplanPolicy

    window = (600, 1100)                  # estimator ticks (4 kHz): 0.125 s of the 0.5 s stand-up
    calls = {"n": 0}
    update = ContactEstimator.update

    def lifted(self, q, dq, tau):
        update(self, q, dq, tau)
        calls["n"] += 1
        if window[0] <= calls["n"] < window[1]:
            self.contact[1] = False
        return self.contact[0], self.contact[1]

    asked = []
    rp = ReplannerFactory()(standup)
    submit = rp.submit

    def record(request):
        asked.append((calls["n"], request.reason))
        submit(request)

    monkeypatch.setattr(ContactEstimator, "update", lifted)
    monkeypatch.setattr(rp, "submit", record)
    run_trial(standup, replanner=rp)
    assert ReplanPolicy().rate_hz > 0.0
    inside = [n for n, _ in asked if window[0] <= n < window[1]]
    assert not inside, asked
    assert [n for n, _ in asked if n < window[0]] and [n for n, _ in asked if n >= window[1]], asked


def test_one_liftoff_replan_per_flight_although_each_answer_is_a_new_law(monkeypatch):
    """The lift-off is one event of the task: an adopted re-plan is a new law whose phase 0 is the
    flight it was asked in, and it must not count as another lift-off (a chain of re-plans of the
    same flight, each re-optimizing the landing). The paper's leap at nominal, re-planned at its
    events only (no periodic requests that could hold the request slot at lift-off): one request,
    at lift-off, adopted."""
    import functools

    from bezier_leap.cli.inprocess_replanner import ReplannerFactory
    from controller_node import executor as executor_mod
    from controller_node.replanning import ReplanPolicy

    monkeypatch.setattr(executor_mod, "ReplanPolicy", functools.partial(ReplanPolicy, rate_hz=0.0))
    plan = planned("leap")
    gains = _replanning_leap()
    rp = ReplannerFactory(gains=gains)(plan)
    asked = []
    submit = rp.submit

    def record(request):
        asked.append((request.reason, request.phase_index))
        submit(request)

    monkeypatch.setattr(rp, "submit", record)   # the factory keeps its clients: undone after the test
    r = run_trial(plan, replanner=rp, gains=gains)
    assert asked == [("liftoff", 2)], asked
    assert r["replans"] == 1
    # the shipped configuration leaves this leap's landing to the post-plan law: no re-plans
    asked.clear()
    rp.reset()
    r = run_trial(plan, replanner=rp)
    assert asked == [] and r["replans"] == 0 and r["success"], (asked, r["failure"])


def test_a_restart_runs_the_plan_not_the_last_replan(standup):
    """A plan run again (start after it finished, no new set_plan) starts from its own law at
    t = 0, not from the re-plan adopted late in the last run (whose curves begin at that re-plan's
    time)."""
    from bezier_leap.cli.inprocess_replanner import ReplannerFactory
    from controller_node.closed_loop import run_closed_loop
    from controller_node.gains import load_gains

    rp = ReplannerFactory()(standup)
    sup = PlanExecutor(load_gains(), load_robot_params(), state_timeout_s=1e9, replanner=rp)
    run_closed_loop(standup, executor=sup)
    assert sup.replans >= 1 and sup.law.plan is not standup
    assert sup.law.plan.phases[0].t_start > 0.0
    ok, msg = sup.start()
    assert ok, msg
    assert sup.law.plan is standup and sup.law.plan.phases[0].t_start == 0.0


def test_a_plan_cut_off_by_a_fault_is_reported_whatever_the_states_show():
    """A run whose controller did not reach its post-plan hold was cut off: the summary says why
    (mode, plan time, the controller's and the bridge's faults), so that a demo or a stack trial
    whose bridge faulted mid-motion is not reported as a landing. A run that ended holding is not."""
    from bezier_leap.run_summary import stopped_early

    assert stopped_early({"mode": "hold", "plan_time": 1.9, "fault": ""}, {"state": "ok", "fault": ""}, 0.91) == ""
    why = stopped_early({"mode": "damping", "plan_time": 0.2828, "fault": "the bridge reports fault"},
                        {"state": "fault", "fault": "implausible state from the driver (dropped): velocity q_F2"},
                        0.9123)
    assert "damping at plan time 0.283 s of 0.912 s" in why and "the bridge reports fault" in why, why
    assert "the bridge is in fault: implausible state" in why, why
    assert "the controller ended in no reported mode" in stopped_early({}, {}, 1.0)
