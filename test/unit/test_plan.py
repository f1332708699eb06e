"""The plan file: JSON and message round trips are lossless; bad input is rejected naming the field."""
from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from bezier_leap.plan import FORMAT, Plan, PlanError, plan_from_msg, plan_to_msg


def sample_dict() -> dict:
    """A three-phase leap-like plan with every kind of content, and extra keys."""
    rng = np.random.default_rng(3)
    q0 = [0.0, 0.0918, 0.0, -0.349, -2.443, -0.349, -2.443]

    def nodes(t0, t1, n=4):
        # states near the crouch (inside the joint ranges, as the bounds require)
        return {"t": np.linspace(t0, t1, n).tolist(), "q": (np.array(q0) + rng.normal(0, 0.05, (n, 7))).tolist(),
                "dq": rng.normal(size=(n, 7)).tolist()}

    grf = lambda: {"fx": rng.uniform(-5, 5, 6).tolist(), "fz": rng.uniform(0, 20, 6).tolist()}  # noqa: E731
    return {
        "format": FORMAT, "task": "leap",
        "initial_state": {"q": q0, "dq": [0.0] * 7},
        "phases": [
            {"type": "double_stance", "t_start": 0.0, "duration": 0.2,
             "contacts": {"hind": [-0.15, 0.0], "front": [0.15, 0.0]},
             "grf": {"hind": grf(), "front": grf()}, "swing": {}, "nodes": nodes(0.0, 0.2),
             "phase_note": {"anything": [1, 2]}},
            {"type": "hind_stance", "t_start": 0.2, "duration": 0.16,
             "contacts": {"hind": [-0.15, 0.0]}, "grf": {"hind": grf()},
             "swing": {"q_F1": rng.normal(size=5).tolist(), "q_F2": rng.normal(size=5).tolist()},
             "nodes": nodes(0.2, 0.36)},
            {"type": "aerial", "t_start": 0.36, "duration": 0.25, "contacts": {}, "grf": {},
             "swing": {j: rng.normal(size=5).tolist() for j in ("q_F1", "q_F2", "q_H1", "q_H2")},
             "nodes": nodes(0.36, 0.61)},
        ],
        "report": {"status": "Solve_Succeeded", "success": True, "solve_time_s": 0.21, "iterations": 33,
                   "max_violation": 3e-10, "cost": -0.42, "peak_torque_nm": [1.0, 2.0, 3.0, 4.0]},
        "self_check": {"com_quadrature_err_m": 1e-12},
    }


def test_dict_and_json_roundtrip_is_lossless():
    d = sample_dict()
    plan = Plan.from_dict(d)
    assert plan.to_dict() == d
    assert Plan.from_json(plan.to_json()).to_dict() == d
    assert json.loads(plan.to_json()) == d


def test_file_roundtrip(tmp_path):
    plan = Plan.from_dict(sample_dict())
    path = tmp_path / "plan.json"
    plan.save(path)
    assert Plan.load(path).to_dict() == sample_dict()


def test_message_roundtrip_is_lossless():
    from bezier_leap_msgs import msg as msgs
    from rclpy.serialization import deserialize_message, serialize_message

    d = sample_dict()
    m = plan_to_msg(Plan.from_dict(d), msgs)
    assert m.format == FORMAT and len(m.phases) == 3
    assert [g.foot for g in m.phases[0].grf] == ["hind", "front"]
    assert len(m.phases[0].node_q) == 4 * 7
    # through the wire format too
    m2 = deserialize_message(serialize_message(m), msgs.Trajectory)
    assert plan_from_msg(m2).to_dict() == d


def test_grf_at_evaluates_the_bezier_curve():
    plan = Plan.from_dict(sample_dict())
    ph = plan.phases[0]
    # endpoints are the first/last coefficients
    assert plan.grf_at(0.0, "hind") == pytest.approx((ph.grf["hind"].fx[0], ph.grf["hind"].fz[0]))
    assert plan.grf_at(0.2 - 1e-12, "front")[1] == pytest.approx(ph.grf["front"].fz[-1], abs=1e-6)
    # a swinging foot has no GRF; aerial phase has none at all
    assert plan.grf_at(0.3, "front") == (0.0, 0.0)
    assert plan.grf_at(0.5, "hind") == (0.0, 0.0)
    # midpoint equals the Bernstein sum
    c = ph.grf["hind"].fz
    n = len(c) - 1
    direct = sum(c[i] * math.comb(n, i) * 0.5 ** n for i in range(n + 1))
    assert plan.grf_at(0.1, "hind")[1] == pytest.approx(direct, rel=1e-12)


def _mutate(path, value):
    d = sample_dict()
    target = d
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return d


BAD = [
    (("format",), "bezier_leap/plan@0", "format"),
    (("task",), "", "task"),
    (("initial_state", "q"), [0.0] * 6, "initial_state.q"),
    (("initial_state", "dq"), [0.0] * 6 + [float("nan")], "initial_state.dq[6]"),
    (("initial_state", "q"), [0.0] * 6 + [float("inf")], "initial_state.q[6]"),
    (("phases", 1, "type"), "hopping", "phases[1].type"),
    (("phases", 0, "duration"), -0.2, "phases[0].duration"),
    (("phases", 0, "duration"), 0.0, "phases[0].duration"),
    (("phases", 1, "t_start"), 0.1, "phases[1].t_start"),      # overlap
    (("phases", 2, "t_start"), 0.5, "phases[2].t_start"),      # gap
    (("phases", 0, "t_start"), -0.05, "phases[0].t_start"),    # must start at t >= 0
    (("phases", 0, "grf", "front"), KeyError, "phases[0].grf"),
    (("phases", 1, "grf", "front"), {"fx": [1.0], "fz": [1.0]}, "phases[1].grf"),
    (("phases", 0, "grf", "hind", "fz"), [1.0, 2.0], "phases[0].grf.hind"),
    (("phases", 0, "grf", "hind", "fx"), [], "phases[0].grf.hind.fx"),
    (("phases", 0, "grf", "hind", "fx"), [1.0, "a"], "phases[0].grf.hind.fx[1]"),
    (("phases", 1, "swing", "q_F2"), KeyError, "phases[1].swing"),
    (("phases", 1, "swing", "q_H1"), [0.0, 1.0], "phases[1].swing"),
    (("phases", 1, "contacts", "hind"), [0.0], "phases[1].contacts.hind"),
    (("phases", 2, "nodes", "q"), [[0.0] * 7] * 3, "phases[2].nodes.q"),
    (("phases", 2, "nodes", "t"), [0.0, 0.4, 0.5, 0.6], "phases[2].nodes.t"),
    (("phases",), [], "phases"),
    (("report", "success"), "yes", "report.success"),
    (("report", "iterations"), -1, "report.iterations"),
]


@pytest.mark.parametrize("path,value,field", BAD, ids=[f"{'.'.join(map(str, p))}={v!r}"[:60] for p, v, _ in BAD])
def test_bad_plans_are_rejected_naming_the_field(path, value, field):
    with pytest.raises(PlanError) as err:
        Plan.from_dict(_mutate(path, value))
    assert field in str(err.value), str(err.value)


def test_a_plan_may_start_later_than_zero():
    # a re-plan continues the time axis of the plan it replaces: its first phase starts at the
    # re-plan time; the phases stay contiguous from there
    d = _mutate(("phases", 0, "t_start"), 0.0)
    shift = 0.125
    for ph in d["phases"]:
        ph["t_start"] += shift
        ph["nodes"]["t"] = [t + shift for t in ph["nodes"]["t"]]
    plan = Plan.from_dict(d)
    assert plan.phases[0].t_start == shift and plan.duration == pytest.approx(0.61 + shift)
    assert Plan.from_json(plan.to_json()).phases[0].t_start == shift


def test_nan_in_json_text_is_rejected():
    text = json.dumps(sample_dict()).replace('"solve_time_s": 0.21', '"solve_time_s": NaN')
    assert "NaN" in text
    with pytest.raises(PlanError, match="report.solve_time_s: not finite"):
        Plan.from_json(text)
    with pytest.raises(PlanError, match="not valid JSON"):
        Plan.from_json("{")


def test_message_with_bad_content_is_rejected():
    from bezier_leap_msgs import msg as msgs

    good = plan_to_msg(Plan.from_dict(sample_dict()), msgs)

    bad = copy.deepcopy(good)
    bad.phases[0].grf[0].fz.coefficients[2] = float("nan")
    with pytest.raises(PlanError, match=r"phases\[0\].grf.hind.fz: not finite"):
        plan_from_msg(bad)
    bad = copy.deepcopy(good)
    bad.phases[0].node_q = bad.phases[0].node_q[:-1]
    with pytest.raises(PlanError, match=r"phases\[0\].node_q"):
        plan_from_msg(bad)
    bad = copy.deepcopy(good)
    bad.phases[1].swing[0].name = "q_X"
    with pytest.raises(PlanError, match=r"phases\[1\].swing\[0\].name"):
        plan_from_msg(bad)
    bad = copy.deepcopy(good)
    bad.phases[1].swing[0].duration = 0.5
    with pytest.raises(PlanError, match=r"phases\[1\].swing\[0\].duration"):
        plan_from_msg(bad)
    bad = copy.deepcopy(good)
    bad.phases[2].duration = -1.0
    with pytest.raises(PlanError, match=r"phases\[2\]"):
        plan_from_msg(bad)
    bad = copy.deepcopy(good)
    bad.extra_json = "[1]"
    with pytest.raises(PlanError, match="extra_json"):
        plan_from_msg(bad)
    # the plan being saved must be valid too
    plan = Plan.from_dict(sample_dict())
    plan.phases[0].duration = float("nan")
    with pytest.raises(PlanError, match=r"phases\[0\].duration"):
        plan_to_msg(plan, msgs)


def test_com_curves_from_grfs_match_the_planners_closed_form():
    from bezier_leap.model import default_model
    from planner_node.solver import Planner
    from planner_node.tasks import load_task

    m = default_model()
    plan = Planner().solve(load_task("leap")).plan
    stripped = Plan.from_dict(plan.to_dict())
    for ph in stripped.phases:
        del ph.extra["closed_form"]  # a plan from elsewhere: only GRFs and nodes
    t = np.linspace(0.0, plan.duration, 97)
    np.testing.assert_allclose(stripped.com_at(t, m.mass, m.gravity), plan.com_at(t, m.mass, m.gravity), atol=1e-9)
    assert plan.com_at(0.0, m.mass, m.gravity) == pytest.approx(plan.initial_q[0:2])


def test_com_curves_start_at_the_first_node_and_can_ignore_stored_curves():
    from bezier_leap import bezier

    d = sample_dict()
    d["phases"][1]["nodes"]["t"] = np.linspace(0.25, 0.36, 4).tolist()   # first node after the start
    plan = Plan.from_dict(d)
    m, g = 2.0, 9.81
    ph = plan.phases[1]
    c = plan.com_curves(1, m, g)
    tau0 = 0.25 - ph.t_start
    assert bezier.evaluate(c["rx"], tau0, ph.duration) == pytest.approx(ph.node_q[0, 0], abs=1e-12)
    assert bezier.evaluate(c["rz"], tau0, ph.duration) == pytest.approx(ph.node_q[0, 1], abs=1e-12)
    assert bezier.evaluate(c["lx"], tau0, ph.duration) == pytest.approx(m * ph.node_dq[0, 0], abs=1e-12)
    fx, fz = ph.grf_sum()
    np.testing.assert_array_equal(fx, ph.grf["hind"].fx)
    np.testing.assert_allclose(bezier.derivative(c["lz"], ph.duration), fz - m * g, atol=1e-9)
    # stored curves win unless from_grfs
    ph.extra["closed_form"] = {"rx": [1.0, 1.0], "rz": [2.0, 2.0], "lx": [0.0, 0.0], "lz": [0.0, 0.0]}
    assert plan.com_at(0.3, m, g) == pytest.approx([1.0, 2.0])
    for key in ("rx", "rz", "lx", "lz"):
        np.testing.assert_array_equal(plan.com_curves(1, m, g, from_grfs=True)[key], c[key])
    aerial = plan.phases[2]
    assert [a.tolist() for a in aerial.grf_sum()] == [[0.0], [0.0]]
