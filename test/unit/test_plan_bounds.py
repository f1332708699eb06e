"""Plans as untrusted input: parsing raises only PlanError (size and depth limits, numbers the
parser cannot convert, any Python object), extras are finite JSON, the plan file's temporary
file refuses planted symlinks, and validate_plan enforces physical bounds — which is what the
controller's check_plan rejects the issue's examples with (a 0.44 MB plan with degree-20000
GRFs, a 1e-300 s phase, contacts and states of 1e308; over the SetPlan service:
test/ros/test_plan_bounds_service.py)."""
from __future__ import annotations

import copy
import json
import os

import numpy as np
import pytest

from helpers import handmade_plans as handmade
from test_plan import sample_dict

from bezier_leap import bezier
from bezier_leap.plan import Plan, PlanError, plan_from_msg, plan_to_msg, validate_plan
from bezier_leap.plan_bounds import MAX_PLAN_TEXT, PlanBounds, bounds_problem, default_bounds


def _plan() -> Plan:
    return Plan.from_dict(sample_dict())


def _text(d: dict) -> str:
    return json.dumps(d)


# --------------------------------------------------------------------------------------------
# parsing raises only PlanError


def _with_report_value(raw: str) -> str:
    """Plan JSON text whose report.solve_time_s is the literal ``raw`` (any JSON number text)."""
    return _text(sample_dict()).replace('"solve_time_s": 0.21', f'"solve_time_s": {raw}')


BAD_TEXT = [
    ("integer beyond the float range (OverflowError)", _with_report_value("1" + "0" * 400),
     "report.solve_time_s: number too large"),
    ("integer of 5000 digits (ValueError)", _with_report_value("7" * 5000), "not usable JSON"),
    ("nesting 100000 deep (RecursionError)", "[" * 100_000 + "]" * 100_000, "nested 100000 levels deep"),
    ("nesting inside an extra key", _text(dict(sample_dict(), deep=json.loads("[" * 40 + "]" * 40))),
     "nested 41 levels deep"),
    ("larger than the limit", " " * (MAX_PLAN_TEXT + 1), "exceed the limit"),
    ("not UTF-8", b'{"format": "\xff"}', "not UTF-8"),
    ("not text (TypeError)", None, "expected JSON text, got NoneType"),
    ("a number, not an object", "3", "plan: expected an object"),
    ("a list as the phase type", _text(sample_dict()).replace('"type": "aerial"', '"type": [1, 2]'),
     "phases[2].type: unknown phase type [1, 2]"),
    ("NaN in an extra key", _text(sample_dict()).replace('"com_quadrature_err_m": 1e-12',
                                                          '"com_quadrature_err_m": NaN'),
     "self_check.com_quadrature_err_m: not finite"),
    ("Infinity in a phase's extra key", _text(sample_dict()).replace('"anything": [1, 2]', '"anything": [1, Infinity]'),
     r"phases[0].phase_note.anything[1]: not finite"),
    ("-Infinity in the report's extra key", _text(sample_dict()).replace('"peak_torque_nm": [1.0,',
                                                                         '"peak_torque_nm": [-Infinity,'),
     "report.peak_torque_nm[0]: not finite"),
    ("iterations beyond uint32", _text(sample_dict()).replace('"iterations": 33', '"iterations": 4294967296'),
     "report.iterations: expected an integer in [0, 4294967295]"),
]


@pytest.mark.parametrize("name,text,message", BAD_TEXT, ids=[b[0] for b in BAD_TEXT])
def test_bad_plan_text_raises_only_plan_error(name, text, message):
    with pytest.raises(PlanError) as err:
        Plan.from_json(text)
    assert type(err.value) is PlanError and message in str(err.value), str(err.value)
    assert "\n" not in str(err.value) and len(str(err.value)) < 400


def test_nan_in_extras_no_longer_breaks_to_json_later():
    # before: accepted by from_json, then to_json (allow_nan=False) raised ValueError
    d = sample_dict()
    d["phases"][0]["phase_note"] = {"x": float("nan")}
    with pytest.raises(PlanError, match=r"phases\[0\]\.phase_note\.x: not finite"):
        Plan.from_dict(d)
    plan = _plan()
    plan.report.extra["peak_torque_nm"] = [1.0, float("inf")]   # set after parsing
    with pytest.raises(PlanError, match=r"report\.peak_torque_nm\[1\]: not finite"):
        plan.validate()   # and so save and plan_to_msg, which validate first


BAD_OBJECTS = [
    ("a set in extras", lambda d: d.update(tags={1, 2}), "tags: set is not a JSON value"),
    ("a numpy array in extras", lambda d: d.update(arr=np.zeros(3)), "arr: ndarray is not a JSON value"),
    ("a non-string key in extras", lambda d: d["report"].update({3: "x"}), "report.3: extra keys must be strings"),
    ("a cycle in extras", lambda d: d.update(loop=(lambda x: (x.append(x), x)[1])([])), "nested deeper than 32"),
    ("a huge integer as a duration", lambda d: d["phases"][0].update(duration=10 ** 400),
     "phases[0].duration: number too large"),
    ("an object as a contact", lambda d: d["phases"][0]["contacts"].update(hind=object()),
     "phases[0].contacts.hind: expected a list of numbers"),
    ("a list as the node table", lambda d: d["phases"][0].update(nodes=[1, 2]), "phases[0].nodes: expected an object"),
    ("bytes as coefficients", lambda d: d["phases"][0]["grf"]["hind"].update(fx=b"abc"),
     "phases[0].grf.hind.fx: expected a list of numbers"),
]


@pytest.mark.parametrize("name,mutate,message", BAD_OBJECTS, ids=[b[0] for b in BAD_OBJECTS])
def test_bad_python_objects_raise_only_plan_error(name, mutate, message):
    d = sample_dict()
    mutate(d)
    with pytest.raises(PlanError) as err:
        Plan.from_dict(d)
    assert type(err.value) is PlanError and message in str(err.value), str(err.value)


def test_deeply_nested_python_extras_raise_plan_error_not_recursion_error():
    d = sample_dict()
    deep: list = []
    for _ in range(100_000):
        deep = [deep]
    d["deep"] = deep
    with pytest.raises(PlanError, match="nested too deeply"):
        Plan.from_dict(d)


def test_plan_load_refuses_special_and_oversized_files_without_blocking(tmp_path):
    fifo = tmp_path / "plan.fifo"
    os.mkfifo(fifo)
    with pytest.raises(PlanError, match="not a regular file"):
        Plan.load(fifo)   # opened non-blocking: a FIFO with no writer does not hang the reader
    with pytest.raises(PlanError, match="Is a directory"):
        Plan.load(tmp_path)
    big = tmp_path / "big.json"
    big.write_bytes(b" " * (MAX_PLAN_TEXT + 1))
    with pytest.raises(PlanError, match="larger than"):
        Plan.load(big)
    with pytest.raises(PlanError, match="cannot read plan file"):
        Plan.load(tmp_path / "missing.json")


# --------------------------------------------------------------------------------------------
# Plan.save: <out>.tmp with O_EXCL|O_NOFOLLOW


@pytest.mark.parametrize("dangling", [False, True], ids=["to a file", "dangling"])
def test_plan_save_refuses_a_symlink_planted_at_its_temporary_file(tmp_path, dangling):
    victim = tmp_path / "victim.txt"
    if not dangling:
        victim.write_text("do not touch")
    out = tmp_path / "plan.json"
    (tmp_path / "plan.json.tmp").symlink_to(victim)
    with pytest.raises(PlanError, match=r"cannot write plan file .*plan\.json\.tmp: is a symbolic link"):
        _plan().save(out)
    assert not out.exists()
    assert (victim.read_text() == "do not touch") if not dangling else not victim.exists()
    (tmp_path / "plan.json.tmp").unlink()
    (tmp_path / "plan.json.tmp").write_text("a leftover of a killed save")   # ours: replaced
    _plan().save(out)
    assert Plan.load(out).to_dict() == sample_dict()
    assert not (tmp_path / "plan.json.tmp").exists()


# --------------------------------------------------------------------------------------------
# bounds


def _set(path, value):
    def mutate(d):
        target = d
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value(target[path[-1]]) if callable(value) else value
    return mutate


def _degree(n):
    def mutate(d):
        g = d["phases"][0]["grf"]["front"]
        g["fx"], g["fz"] = [0.0] * (n + 1), [5.0] * (n + 1)
    return mutate


def _phases(n):
    def mutate(d):
        ph = d["phases"][0]
        d["phases"] = []
        for k in range(n):
            p = copy.deepcopy(ph)
            p["t_start"], p["duration"] = 0.01 * k, 0.01
            p["nodes"]["t"] = [0.01 * k] * len(p["nodes"]["t"])
            d["phases"].append(p)
    return mutate


def _last_duration(value):
    def mutate(d):
        d["phases"][2]["duration"] = value
        d["phases"][2]["nodes"]["t"] = [0.36] * 4
        d["phases"][2]["swing"] = {j: [0.0] for j in ("q_F1", "q_F2", "q_H1", "q_H2")}
    return mutate


BOUNDS = [
    ("GRF degree 33", _degree(33), "phases[0].grf.front.fx: Bézier degree 33 exceeds the bound 32"),
    ("33 phases", _phases(33), "phases: 33 phases exceed the bound 32"),
    ("a phase of 1e-300 s", _last_duration(1e-300), "phases[2].duration: 1e-300 s is outside [0.001, 10] s"),
    ("a phase of 11 s", _last_duration(11.0), "phases[2].duration: 11 s is outside [0.001, 10] s"),
    ("contact at 1e308 m", _set(("phases", 0, "contacts", "hind"), [1e308, 0.0]),
     "phases[0].contacts.hind[0]: 1e+308 m is outside ±10 m"),
    ("GRF of 1e308 N", _set(("phases", 0, "grf", "front", "fz", 3), 1e308),
     "phases[0].grf.front.fz[3]: 1e+308 N is outside ±1000 N"),
    ("swing control point of 100 rad", _set(("phases", 1, "swing", "q_F1", 2), 100.0),
     "phases[1].swing.q_F1[2]: 100 rad is outside ±6.28319 rad"),
    ("node CoM at 1e308 m", _set(("phases", 2, "nodes", "q", 1, 0), 1e308),
     "phases[2].nodes.q[1][0] (x_com): 1e+308 m is outside [-10, 10] m"),
    ("node knee straightened the wrong way", _set(("phases", 1, "nodes", "q", 2, 4), 0.5),
     "phases[1].nodes.q[2][4] (q_F2): 0.5 rad is outside [-3.06706, 0.01273] rad (joint range of config/robot.yaml"),
    ("node velocity of 1e308", _set(("phases", 0, "nodes", "dq", 0, 6), -1e308),
     "phases[0].nodes.dq[0][6] (q_H2): -1e+308 rad/s is outside [-60, 60] rad/s"),
    ("CoM velocity 11 m/s", _set(("phases", 0, "nodes", "dq", 3, 1), 11.0),
     "phases[0].nodes.dq[3][1] (z_com): 11 m/s is outside [-10, 10] m/s"),
    ("initial hip beyond its range", _set(("initial_state", "q", 5), 1.0),
     "initial_state.q[5] (q_H1): 1 rad is outside [-3.24159, 0.6236] rad"),
    ("initial torso angle 1e308", _set(("initial_state", "q", 2), 1e308), "initial_state.q[2] (q_tor)"),
]


@pytest.mark.parametrize("name,mutate,message", BOUNDS, ids=[b[0] for b in BOUNDS])
def test_plans_outside_the_physical_bounds_are_refused_naming_the_field(name, mutate, message):
    d = sample_dict()
    mutate(d)
    for parse in (lambda: Plan.from_dict(d), lambda: Plan.from_json(json.dumps(d))):
        with pytest.raises(PlanError) as err:
            parse()
        assert str(err.value).startswith(message), str(err.value)


def test_bounds_come_from_robot_yaml_and_are_configurable():
    from bezier_leap.robot_params import load_robot_params

    p = load_robot_params()
    b = default_bounds()
    assert b.hip_range == p.hip_range and b.knee_range == p.knee_range
    assert b.max_angular_velocity_rad_s == 2 * p.velocity_limit
    plan = _plan()
    validate_plan(plan)                                   # fz control points up to 20 N
    with pytest.raises(PlanError, match=r"phases\[0\]\.grf\.\w+\.fz\[\d\]: .* N is outside ±10 N"):
        validate_plan(plan, PlanBounds(max_grf_n=10.0))


def test_a_replanned_plan_may_start_after_zero_but_within_an_hour():
    # the bounds allow t_start in [0, 3600] s (the contiguity rule is validate_plan's own)
    plan = _plan()
    for ph in plan.phases:
        ph.t_start += 100.0
        ph.node_t = ph.node_t + 100.0
    assert bounds_problem(plan) is None
    for ph in plan.phases:
        ph.t_start += 3600.0
    assert bounds_problem(plan).startswith("phases[0].t_start: 3700 s is outside [0, 3600] s")
    plan = _plan()
    plan.phases[0].t_start = -1e-3
    assert bounds_problem(plan).startswith("phases[0].t_start: -0.001 s is outside")


def test_the_node_count_is_bounded():
    plan = _plan()
    ph = plan.phases[0]
    n = 4097
    ph.node_t = np.linspace(0.0, ph.duration, n)
    ph.node_q = np.tile(plan.initial_q, (n, 1))
    ph.node_dq = np.zeros((n, 7))
    with pytest.raises(PlanError, match="phases: 4105 nodes in all exceed the bound 4096"):   # 4097 + 2 x 4
        plan.validate()


def test_messages_with_the_issues_examples_are_refused():
    from bezier_leap_msgs import msg as msgs

    good = plan_to_msg(_plan(), msgs)
    bad = copy.deepcopy(good)
    bad.phases[0].grf[1].fx.coefficients = [0.0] * 20001
    bad.phases[0].grf[1].fz.coefficients = [5.0] * 20001
    with pytest.raises(PlanError, match=r"phases\[0\]\.grf\.front\.fx: Bézier degree 20000 exceeds the bound 32"):
        plan_from_msg(bad)
    bad = copy.deepcopy(good)
    bad.phases[0].grf[0].contact = [0.0, 1e308]
    with pytest.raises(PlanError, match=r"phases\[0\]\.contacts\.hind\[1\]: 1e\+308 m"):
        plan_from_msg(bad)
    bad = copy.deepcopy(good)
    bad.initial_q = [1e308] + list(bad.initial_q[1:])
    with pytest.raises(PlanError, match=r"initial_state\.q\[0\] \(x_com\): 1e\+308 m"):
        plan_from_msg(bad)
    bad = copy.deepcopy(good)
    bad.phases = [copy.deepcopy(good.phases[0]) for _ in range(1000)]
    with pytest.raises(PlanError, match="phases: 1000 phases exceed the bound 32"):
        plan_from_msg(bad)
    for text, why in (("[" * 50000 + "]" * 50000, "nested 50000 levels deep"), ('{"a": NaN}', "a: not finite"),
                      ('{"a": ' + "9" * 5000 + "}", "not usable JSON"), ("{", "not valid JSON")):
        bad = copy.deepcopy(good)
        bad.phases[1].extra_json = text
        with pytest.raises(PlanError) as err:
            plan_from_msg(bad)
        assert type(err.value) is PlanError and why in str(err.value), str(err.value)


# --------------------------------------------------------------------------------------------
# the bezier caches


def test_bezier_caches_are_bounded_in_entries_and_degree():
    caches = (bezier._binomials, bezier._difference_matrix, bezier._cumsum_matrix)
    for fn in caches:
        fn.cache_clear()
    for n in range(300):
        c = np.ones(n + 1)
        bezier.evaluate(c, 0.3, 1.0)
        bezier.derivative(c, 1.0)
        bezier.integrate(c, 1.0)
        bezier.elevate(c, 1)
    for fn in caches + (bezier._elevation_matrix,):
        assert fn.cache_info().currsize <= fn.cache_info().maxsize == 64
    # a degree beyond the cached range is computed every time and never kept
    bezier._elevation_matrix.cache_clear()
    np.testing.assert_allclose(bezier.elevate(np.full(501, 2.0), 3), np.full(504, 2.0))
    assert bezier._elevation_matrix.cache_info().currsize == 0
    a, b = np.ones(3), np.ones(4)
    bezier.product(a, b)
    assert bezier._product_weights.cache_info().currsize >= 1


# --------------------------------------------------------------------------------------------
# the controller's plan checks


@pytest.mark.parametrize("index", range(5), ids=[e[0] for e in handmade.issue_examples()])
def test_check_plan_rejects_the_issues_examples(index):
    from controller_node.plan_checks import PlanLimits, check_plan

    name, plan, reason = handmade.issue_examples()[index]
    if index == 0:
        assert 350_000 < len(plan.to_json(indent=None)) < 500_000   # the issue's 0.44 MB
    bezier._elevation_matrix.cache_clear()
    got = check_plan(plan, PlanLimits())
    assert got is not None and got.startswith("phases[0]." if index < 4 else "initial_state.") and reason in got, got
    assert bezier._elevation_matrix.cache_info().currsize == 0   # refused before any law is built
