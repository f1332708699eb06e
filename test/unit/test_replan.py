"""Re-planning the rest of a motion from a measured state (planner_node.replan): re-planned plans
pass the self-check of a cold plan, start at the measured state and continue the old time axis;
bad requests are refused naming the field; a failed re-plan leaves the old plan in force. No
timing is asserted (``bezier_leap bench planner`` measures speed)."""
from __future__ import annotations

import numpy as np
import pytest

from bezier_leap import bezier
from bezier_leap.model import default_model
from bezier_leap.plan import Q_NAMES, Plan
from planner_node.formulation.transcription import joint_range
from planner_node.perturb import perturbed_state, plan_state
from planner_node.replan import Replanner
from planner_node.selfcheck import self_check
from planner_node.solver import FEASIBILITY_TOL, Planner
from planner_node.tasks import load_task

MODEL = default_model()
M, G = MODEL.mass, MODEL.gravity


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner()


def _replanner(planner: Planner, name: str, overrides=()) -> Replanner:
    task = load_task(name, list(overrides))
    r = planner.solve(task)
    assert r.success, r.message
    return Replanner(planner, task, r.plan)


@pytest.fixture(scope="module")
def leap(planner) -> Replanner:
    rp = _replanner(planner, "leap")
    rp.prepare([1, 2])
    return rp


@pytest.fixture(scope="module")
def standup(planner) -> Replanner:
    return _replanner(planner, "standup")


def _time(plan: Plan, where: str) -> float:
    types = [p.type for p in plan.phases]
    if where == "half":
        return 0.5 * plan.duration
    if where == "hind_mid":
        ph = plan.phases[types.index("hind_stance")]
        return ph.t_start + 0.5 * ph.duration
    ph = plan.phases[types.index("aerial")]
    return ph.t_start + 0.002  # right after lift-off


def _check_starts_at(plan: Plan, t: float, q: np.ndarray, dq: np.ndarray, contacts: dict) -> None:
    """The re-planned curves start at the measured state at the re-plan time: its posture, CoM
    velocity, angular momentum and stance-leg velocities; a swing joint at the measured velocity,
    or (moving towards a joint limit faster than its curve can start) braked onto a slower one,
    the torso's rate taking up the difference."""
    ph = plan.phases[0]
    assert ph.t_start == pytest.approx(t, abs=1e-12)
    np.testing.assert_allclose(plan.initial_q, q, atol=1e-12)
    start = plan.initial_dq
    np.testing.assert_allclose(start[0:2], dq[0:2], atol=1e-12)
    assert MODEL.centroidal_momentum_np(q, start)[0] == pytest.approx(MODEL.centroidal_momentum_np(q, dq)[0], abs=1e-12)
    for i, name in enumerate(Q_NAMES[3:], start=3):
        if name in ph.swing and start[i] != dq[i]:
            assert 0.0 <= start[i] / dq[i] < 1.0, (name, start[i], dq[i])     # braked, not reversed
        else:
            assert start[i] == dq[i]
    c = plan.com_curves(0, M, G)
    np.testing.assert_allclose([c["rx"][0], c["rz"][0]], q[0:2], atol=1e-9)
    np.testing.assert_allclose([c["lx"][0] / M, c["lz"][0] / M], dq[0:2], atol=1e-9)
    for j, coeffs in ph.swing.items():
        i = Q_NAMES.index(j)
        assert bezier.evaluate(coeffs, 0.0, ph.duration) == pytest.approx(q[i], abs=1e-9)
        velocity = bezier.evaluate(bezier.derivative(coeffs, ph.duration), 0.0, ph.duration)
        assert velocity == pytest.approx(start[i], abs=1e-7)
    for f, xz in contacts.items():
        np.testing.assert_allclose(ph.contacts[f], xz, atol=1e-12)
    np.testing.assert_allclose(ph.node_q[0], q, atol=1e-9)


def _check_like_a_cold_plan(plan: Plan) -> None:
    """The self-check of a cold plan: closed form vs quadrature, CM equality and J q̇ = 0 at the
    nodes, the stance feet fixed, the dense-grid bounds."""
    task = plan.extra["task_spec"]
    sc = self_check(plan, task, MODEL)
    assert sc["com_quadrature_err_m"] < 1e-9, sc
    assert sc["cm_equality_err"] < 1e-6, sc
    assert sc["contact_velocity_max_mps"] < 1e-6, sc
    assert sc["stance_foot_drift_m"] < 1e-7, sc
    assert sc["max_dense_violation"] <= FEASIBILITY_TOL, sc
    assert plan.report.success and plan.report.max_violation <= FEASIBILITY_TOL
    Plan.from_json(plan.to_json())  # a valid plan@1 file


@pytest.mark.parametrize("name,where", [("standup", "half"), ("leap", "hind_mid"), ("leap", "liftoff")])
def test_replans_from_perturbed_states_pass_the_self_check(request, name, where):
    rp = request.getfixturevalue("standup" if name == "standup" else "leap")
    t = _time(rp.original, where)
    rng = np.random.default_rng(7)
    good = 0
    for _ in range(4):
        q, dq, contacts = perturbed_state(MODEL, rp.original, t, rng)
        res = rp.replan(t, q, dq, contacts=contacts, adopt=False)
        if not res.success:
            # a state the task's bounds cannot accommodate is reported, never answered with a plan
            assert res.plan is None and res.message
            continue
        good += 1
        _check_starts_at(res.plan, t, q, dq, contacts)
        _check_like_a_cold_plan(res.plan)
        # the rest of the task's phases follow, on the continued time axis
        k = rp.original.phase_index_at(t)
        assert [p.type for p in res.plan.phases] == [p.type for p in rp.original.phases[k:]]
        assert res.phase_index == k and res.elapsed_s == pytest.approx(t - rp.original.phases[k].t_start)
    assert good >= 3
    assert rp.plan is rp.original  # adopt=False


def test_a_knee_extending_towards_its_limit_at_liftoff_is_braked_onto_its_curve(leap):
    """Right after lift-off the front knee 0.15 rad short of full extension, extending at 12 rad/s: a
    swing curve starting at that velocity would leave the joint range, so the re-plan starts it
    slower (at the same angular momentum) and the whole curve stays in the range."""
    old = leap.original
    t = _time(old, "liftoff")
    q, dq = plan_state(MODEL, old, t)
    lo, hi = joint_range(MODEL, 4)
    q[4], dq[4] = hi - 0.15, 12.0
    res = leap.replan(t, q, dq, adopt=False)
    assert res.success, res.message
    ph = res.plan.phases[0]
    knee = ph.swing["q_F2"]
    assert lo - 1e-9 <= knee.min() and knee.max() <= hi + 1e-9
    assert 0.0 < res.plan.initial_dq[4] < 12.0
    _check_starts_at(res.plan, t, q, dq, {})
    _check_like_a_cold_plan(res.plan)


def test_unperturbed_replan_continues_the_old_curves(leap):
    """From the old plan's own state the re-plan is continuous with it at the re-plan time, and
    a fixed-duration phase ends when it did."""
    old = leap.original
    t = _time(old, "hind_mid")
    q, dq = plan_state(MODEL, old, t)
    res = leap.replan(t, q, dq, adopt=False)
    assert res.success, res.message
    new = res.plan
    np.testing.assert_allclose(new.com_at(t, M, G), old.com_at(t, M, G), atol=1e-9)
    for j in ("q_F1", "q_F2"):  # the swing leg
        i = ("x_com", "z_com", "q_tor", "q_F1", "q_F2", "q_H1", "q_H2").index(j)
        assert bezier.evaluate(new.phases[0].swing[j], 0.0, new.phases[0].duration) == pytest.approx(q[i], abs=1e-9)
    # hind stance is 0.16 s fixed: the re-planned one ends at the planned lift-off
    assert new.phases[0].t_end == pytest.approx(old.phases[1].t_end, abs=1e-7)
    # the hind foot stays where it is
    np.testing.assert_allclose(new.phases[0].contacts["hind"], old.phases[1].contacts["hind"], atol=1e-12)
    _check_like_a_cold_plan(new)


def test_landing_is_replanned_from_liftoff_in_a_task_with_landing_phases(planner):
    """The jump lands on the front foot (impact map), then on the hind foot (impact map) and
    ends at rest: re-planned from right after lift-off."""
    rp = _replanner(planner, "jump")
    t = _time(rp.original, "liftoff")
    # the jump's min_distance is active: a measured state that flies shorter may not reach it,
    # so the state here is the plan's own (with the state errors of the joints only)
    q, dq = plan_state(MODEL, rp.original, t)
    rng = np.random.default_rng(3)
    q[3:] += rng.uniform(-1, 1, 4) * np.radians(1.0)
    dq[3:] += rng.uniform(-1, 1, 4) * 0.2
    contacts = {}
    res = rp.replan(t, q, dq, contacts=contacts)
    assert res.success, res.message
    plan = res.plan
    assert [p.type for p in plan.phases] == ["aerial", "front_stance", "double_stance"]
    _check_starts_at(plan, t, q, dq, contacts)
    _check_like_a_cold_plan(plan)
    # ballistic flight: the CoM is the parabola of the measured state, the angular momentum constant
    air = plan.phases[0]
    ts = np.linspace(0.0, air.duration, 7)
    r = plan.com_at(t + ts, M, G)
    np.testing.assert_allclose(r[:, 0], q[0] + dq[0] * ts, atol=1e-9)
    np.testing.assert_allclose(r[:, 1], q[1] + dq[1] * ts - 0.5 * G * ts ** 2, atol=1e-9)
    k = bezier.evaluate(np.asarray(air.extra["closed_form"]["k"]), ts, air.duration)
    np.testing.assert_allclose(k, MODEL.centroidal_momentum_np(q, dq)[0], atol=1e-9)
    # lands with the impact maps and ends at rest
    assert "impulse" in plan.phases[1].extra and "impulse" in plan.phases[2].extra
    np.testing.assert_allclose(plan.phases[-1].node_dq[-1], 0.0, atol=1e-6)
    # adopted: the next re-plan continues from it
    assert rp.plan is plan
    t2 = plan.phases[1].t_start + 0.05
    q2, dq2 = plan_state(MODEL, plan, t2)
    res2 = rp.replan(t2, q2, dq2)
    assert res2.success, res2.message
    assert res2.phase_index == 3 and res2.plan.phases[0].t_start == pytest.approx(t2)


def test_an_early_touchdown_replans_the_next_phase(planner):
    """The caller names the phase when an event moved the schedule: the jump's front stance
    re-planned from an (early) touchdown state, with the measured contact point."""
    rp = _replanner(planner, "jump")
    old = rp.original
    stance = old.phases[3]
    t = stance.t_start - 0.01  # 10 ms before the planned touchdown
    q, dq = stance.node_q[0].copy(), stance.node_dq[0].copy()
    contact = MODEL.foot_position_np(q, "front")
    res = rp.replan(t, q, dq, phase_index=3, phase_elapsed_s=0.0, contacts={"front": contact})
    assert res.success, res.message
    assert res.phase_index == 3 and res.plan.phases[0].type == "front_stance"
    assert res.plan.phases[0].t_start == pytest.approx(t)
    _check_like_a_cold_plan(res.plan)


BAD = [
    (dict(plan_time_s=float("nan")), "plan_time_s"),
    (dict(plan_time_s=-0.1), "plan_time_s"),
    (dict(plan_time_s=99.0), "plan_time_s"),
    (dict(q=[0.0] * 6), "q:"),
    (dict(q=lambda q: np.r_[q[:3], np.nan, q[4:]]), "q[3]"),
    (dict(dq=lambda dq: np.r_[dq[:6], np.inf]), "dq[6]"),
    (dict(q=lambda q: np.r_[q[:4], 3.5, q[5:]]), "q[4] (q_F2)"),  # knee outside its range
    (dict(dq=lambda dq: np.r_[dq[:5], 40.0, dq[6:]]), "dq[5] (q_H1)"),  # beyond the velocity bound
    (dict(phase_index=7), "phase_index"),
    (dict(phase_index=1, phase_elapsed_s=-0.01), "phase_elapsed_s"),
    (dict(contacts={"front": [0.1, 0.0]}), "contacts"),
    (dict(contacts={"hind": [0.5, 0.0]}), "contact point"),
]


@pytest.mark.parametrize("change,field", BAD, ids=[f for _, f in BAD])
def test_bad_requests_are_refused_naming_the_field(leap, change, field):
    old = leap.plan
    t = _time(old, "hind_mid")
    q, dq = plan_state(MODEL, old, t)
    args = dict(plan_time_s=t, q=q, dq=dq)
    for key, value in change.items():
        args[key] = value(args[key]) if callable(value) else value
    res = leap.replan(**args)
    assert not res.success and res.plan is None
    assert field in res.message, res.message
    assert leap.plan is old


def test_repeated_replans_keep_the_schedule(planner):
    """A cost-free task (the stand-up: any feasible duration is optimal) re-planned again and
    again from perturbed states: its end stays within the schedule tolerance of the original
    plan's end instead of moving with every re-plan."""
    from planner_node.replan_task import SCHEDULE_TOLERANCE_FRACTION, SCHEDULE_TOLERANCE_S

    rp = _replanner(planner, "standup")
    end0 = rp.original.duration
    tol = max(SCHEDULE_TOLERANCE_S, SCHEDULE_TOLERANCE_FRACTION * end0)
    rng = np.random.default_rng(7)
    t = 0.05
    ends = []
    while t < 0.8 * end0:
        q, dq, contacts = perturbed_state(MODEL, rp.plan, t, rng)
        res = rp.replan(t, q, dq, contacts=contacts)
        assert res.success, res.message
        ends.append(res.plan.duration)
        t += 0.05
    assert len(ends) >= 5
    assert max(abs(e - end0) for e in ends) <= tol + 1e-9, (end0, ends)


def test_a_failed_replan_says_why_and_keeps_the_old_plan(planner, standup):
    old = standup.plan
    # the same task with a two-iteration limit cannot converge from the measured state
    task = load_task("standup", ["solver.max_iter=2"])
    rp = Replanner(planner, task, old)
    t = _time(old, "half")
    q, dq, contacts = perturbed_state(MODEL, old, t, np.random.default_rng(1))
    res = rp.replan(t, q, dq, contacts=contacts)
    assert not res.success and res.plan is None
    assert "failed" in res.message and "iteration limit" in res.message and res.phase_index == 0
    assert rp.plan is old
    # and it keeps serving: the original task's re-planner answers the same request
    assert standup.replan(t, q, dq, contacts=contacts, adopt=False).success


def test_the_plan_registry_remembers_a_bounded_number_of_plans(planner, standup):
    from planner_node.plan_registry import PlanRegistry
    reg = PlanRegistry(planner, max_plans=2, prepare=False)
    task = standup.task
    ids = [reg.register(task, planner.solve(task).plan) for _ in range(3)]
    assert reg.ids() == ids[1:]  # the oldest is forgotten
    t = 0.3
    old = reg.replanner(ids[2]).plan
    q, dq = plan_state(MODEL, old, t)
    forgotten = reg.replan(ids[0], t, q, dq)
    assert not forgotten.success and "plan_id" in forgotten.message
    ans = reg.replan(ids[2], t, q, dq)
    assert ans.success and ans.plan_id and ans.result.plan.extra["plan_id"] == ans.plan_id
    assert reg.replan(ans.plan_id, t + 0.1, *plan_state(MODEL, ans.result.plan, t + 0.1)).success
    # a reference formulation's plan is remembered, and its re-plan refused with the reason
    ref = load_task("standup", ["formulation=cm_collocation", "nodes=8"])
    rid = reg.register(ref, planner.solve(ref).plan)
    ans = reg.replan(rid, t, q, dq)
    assert not ans.success and "proposed formulation" in ans.message
