"""Tasks as data: the shipped files load; overrides address fields; bad input is rejected with
a message that names the field or bound (ROS-free)."""
from __future__ import annotations

import pytest

from planner_node.errors import TaskError
from planner_node.tasks import apply_override, available_tasks, load_task


def test_shipped_tasks_load():
    assert {"standup", "standup_smooth", "leap", "jump"} <= set(available_tasks())
    leap = load_task("leap")
    assert [p["type"] for p in leap["phases"]] == ["double_stance", "hind_stance", "aerial"]
    assert leap["phases"][0]["duration"] == {"min": 0.2, "max": 0.2, "guess": 0.2}
    assert leap["bounds"]["grf"] == {"fx": [-30.0, 30.0], "fz": [0.0, 30.0], "friction": 0.7, "on": "control_points"}


def test_overrides_address_by_index_and_by_name():
    t = load_task("standup", ["constraints.final_com.z=0.17", "phases.0.duration.max=2.5",
                              "bounds.grf.friction=0.6", "nodes=12"])
    assert t["constraints"][0]["z"] == 0.17
    assert t["phases"][0]["duration"]["max"] == 2.5
    assert t["bounds"]["grf"]["friction"] == 0.6 and t["nodes"] == 12
    # a scalar duration expands so one bound can be overridden alone
    t = load_task("leap", ["phases.1.duration.max=0.2"])
    assert t["phases"][1]["duration"] == {"min": 0.16, "max": 0.2, "guess": 0.16}


def test_a_new_phase_sequence_needs_no_code():
    spec = """
name: hop_and_land
phases:
  - {type: double_stance, duration: 0.25}
  - {type: front_stance, duration: {min: 0.08, max: 0.3, guess: 0.15}}
  - {type: aerial, duration: {min: 0.05, max: 0.3, guess: 0.1}}
  - {type: hind_stance, duration: {min: 0.1, max: 0.6, guess: 0.3}}
  - {type: double_stance, duration: {min: 0.2, max: 1.0, guess: 0.5}}
nodes: 10
bounds: {clearance: 0.005}
constraints: [final_rest]
costs: [{name: grf_l2, weight_fx: 1.0, weight_fz: 0.6}]
"""
    t = load_task(spec_text=spec)
    assert [p["type"] for p in t["phases"]][-1] == "double_stance"
    # and it solves: two touchdowns (hind, then front while the hind foot is held), at rest
    from planner_node.solver import Planner
    r = Planner().solve(t)
    assert r.success, r.message
    last = r.plan.phases[-1]
    assert "impulse" in r.plan.phases[3].extra and "impulse" in last.extra
    assert abs(last.node_dq[-1]).max() < 1e-6


BAD = [
    (dict(name="hop"), "unknown task 'hop'"),
    (dict(name="../robot"), "invalid task name"),
    (dict(name="standup", overrides=["constraints.final_com.z=.nan"]), "constraints.final_com.z: not finite"),
    (dict(name="standup", overrides=["constraints.final_com.z=.inf"]), "constraints.final_com.z: not finite"),
    (dict(name="standup", overrides=["phases.0.duration.min=-0.5"]), "phases[0].duration.min"),
    (dict(name="standup", overrides=["phases.0.duration.min=0"]), "phases[0].duration.min"),
    (dict(name="standup", overrides=["phases.0.duration.min=2.5", "phases.0.duration.max=1"]), "min 2.5 > max 1"),
    (dict(name="standup", overrides=["phases.0.type=hopping"]), "phases[0].type: unknown phase type 'hopping'"),
    (dict(name="leap", overrides=["phases.1.type=double_stance"]), "phases[1].type: double_stance repeats"),
    (dict(name="standup", overrides=["costs=[{name: comfort}]"]), "costs[0].name: unknown cost 'comfort'"),
    (dict(name="standup", overrides=["constraints=[{name: teleport}]"]), "constraints[0].name: unknown constraint"),
    (dict(name="standup", overrides=["initial.q=[0, 0.1, 0]"]), "initial.q: expected 7 numbers"),
    (dict(name="standup", overrides=["initial.q_b_deg=[0, 1]"]), "initial.q_b_deg: expected 5 body angles"),
    (dict(name="standup", overrides=["initial.posture=handstand"]), None),  # checked at solve: names the posture
    (dict(name="standup", overrides=["bounds.grf.friction=-1"]), "bounds.grf.friction"),
    (dict(name="standup", overrides=["bounds.grf.fz=[10, 5]"]), "bounds.grf.fz: lower bound 10.0 > upper bound 5.0"),
    (dict(name="standup", overrides=["nodes=2"]), "nodes: 2.0 is out of range"),
    (dict(name="standup", overrides=["nodes=3.5"]), "nodes: expected an integer"),
    (dict(name="standup", overrides=["constraints.final_com.z=0.5"]), "unreachable"),
    (dict(name="standup", overrides=["solver.max_iter=0"]), "solver.max_iter"),
    (dict(name="standup", overrides=["flavour=1"]), "flavour: unknown task key"),
    (dict(name="standup", overrides=["constraints.final_com.color=red"]), "constraints.final_com.color: unknown key"),
    (dict(name="standup", overrides=["nosuchlist.3=1"]), None),
    (dict(name="standup", overrides=["phases.7.type=aerial"]), "index 7 out of range"),
    (dict(name="standup", overrides=["novalue"]), "expected key=value"),
    (dict(name="standup", overrides=["formulation=magic"]), "formulation: unknown formulation"),
    (dict(name="leap_land", overrides=["constraints.final_support.min_share=0.6"]),
     "constraints.final_support.min_share: 0.6 is out of range"),
    (dict(name="leap_land", overrides=["constraints.final_support.whole_phase=yes please"]),
     "constraints.final_support.whole_phase: expected true or false"),
    (dict(name="leap_land", overrides=["constraints.final_support.phase=-2"]),
     "constraints.final_support.phase: phase 3 is front_stance"),
    (dict(spec="phases: [{type: aerial, duration: 0.2}]"), "phases[0].type: a task must start on the ground"),
    (dict(spec="- just a list"), "task_spec: expected a YAML mapping"),
    (dict(spec="phases: [oops"), "task_spec: not valid YAML"),
]


@pytest.mark.parametrize("case,needle", BAD, ids=[str(c)[:70] for c, _ in BAD])
def test_bad_tasks_are_rejected_naming_the_field(case, needle):
    with pytest.raises(TaskError) as err:
        task = load_task(case.get("name"), case.get("overrides", ()), spec_text=case.get("spec"))
        # some values are only checkable with the model: the solver's initial-state check
        from bezier_leap.model import default_model
        from planner_node.initial import initial_state
        initial_state(task, default_model())
    if needle:
        assert needle in str(err.value), str(err.value)


def test_inconsistent_initial_state_names_the_foot():
    from bezier_leap.model import default_model
    from planner_node.initial import initial_state
    q = [0.0, 0.2, 0.0, -0.349, -2.443, -0.349, -2.443]  # CoM too high: feet in the air
    with pytest.raises(TaskError, match="initial: the hind foot is"):
        initial_state(load_task("standup", [f"initial.q={q}"]), default_model())
    with pytest.raises(TaskError, match="initial.posture: unknown posture"):
        initial_state(load_task("standup", ["initial.posture=handstand"]), default_model())


def test_override_errors_leave_the_task_untouched():
    task = load_task("standup")
    before = repr(task)
    with pytest.raises(TaskError):
        apply_override(task, "phases.9.duration=1")
    assert repr(task) == before
