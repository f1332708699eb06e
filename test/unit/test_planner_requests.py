"""Planner requests are bounded (ROS-free): YAML aliases, anchors and tags, the number of phases
and nodes, the build cache (solver numbers are not structural; bytes), the wall-time limit and
cancellation of a build; and the JointTrajectory samples of a plan against the Bézier plan and an
independent Jᵀ F computation with the model."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest
import yaml

from bezier_leap import bezier
from bezier_leap.cli import main as cli_main
from bezier_leap.joint_trajectory import hermite, joint_samples, joint_samples_at, samples_to_dict
from bezier_leap.model import default_model
from bezier_leap.plan import JOINT_NAMES, Plan
from bezier_leap.topics import ACTUATED_JOINTS
from planner_node.errors import TaskError
from planner_node.requests import handle_request
from planner_node.solver import Planner
from planner_node.tasks import MAX_PHASES, MAX_TOTAL_NODES, load_task


def alias_bomb(levels: int = 14) -> str:
    """A YAML "billion laughs": each level lists the previous one nine times (9^levels leaves)."""
    lines = ['laughs00: &laughs00 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels):
        lines.append(f"laughs{i:02d}: &laughs{i:02d} [" + ", ".join([f"*laughs{i - 1:02d}"] * 9) + "]")
    return "\n".join(lines) + f"\nname: bomb\nphases: *laughs{levels - 1:02d}\n"


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner()


def test_alias_bomb_is_refused_before_expansion(planner):
    spec = alias_bomb()
    assert 1000 < len(spec) < 2000
    t0 = time.perf_counter()
    answer = handle_request(planner, task_spec=spec)
    assert time.perf_counter() - t0 < 0.5
    assert not answer.success and "task_spec" in answer.message and "anchor" in answer.message
    assert "line 1" in answer.message


@pytest.mark.parametrize("spec, needle", [
    ("name: x\nphases: *undefined\n", "alias"),
    ("name: !!python/object:os.system x\n", "tag"),
    ("name: !custom x\n", "tag"),
    ("name: x\nphases: &p []\n", "anchor"),
    ("\x0cname: x\n", "not valid YAML"),
])
def test_yaml_aliases_anchors_and_tags_are_refused_in_specs(spec, needle):
    with pytest.raises(TaskError, match=f"task_spec: .*{needle}"):
        load_task(spec_text=spec)


def test_yaml_aliases_and_tags_are_refused_in_overrides():
    with pytest.raises(TaskError, match=r"override nodes: .*tag"):
        load_task("standup", ["nodes=!!int 12"])
    with pytest.raises(TaskError, match=r"override initial: .*anchor"):
        load_task("standup", ["initial=&a {posture: crouch}"])


def _phases(n: int) -> list[dict]:
    types = ["double_stance", "hind_stance"]
    return [{"type": types[k % 2], "duration": 0.1} for k in range(n)]


def test_too_many_phases_are_refused_naming_the_field_and_bound():
    spec = yaml.safe_dump({"name": "long", "phases": _phases(MAX_PHASES + 1)})
    with pytest.raises(TaskError, match=rf"^phases: {MAX_PHASES + 1} phases exceed the bound of {MAX_PHASES}"):
        load_task(spec_text=spec)
    load_task(spec_text=yaml.safe_dump({"name": "ok", "phases": _phases(MAX_PHASES)}))


def test_too_many_nodes_are_refused_naming_the_field_and_bound():
    spec = yaml.safe_dump({"name": "dense", "nodes": 100, "phases": _phases(21)})
    with pytest.raises(TaskError, match=rf"^nodes: 2100 nodes over all phases exceed the bound of {MAX_TOTAL_NODES}"):
        load_task(spec_text=spec)
    six = yaml.safe_dump({"name": "six", "phases": _phases(6)})
    load_task(spec_text=six, overrides=[f"phases.{k}.nodes=300" for k in range(6)])
    with pytest.raises(TaskError, match=r"^nodes: 2400 nodes over all phases exceed the bound"):   # by overrides
        load_task(spec_text=six, overrides=[f"phases.{k}.nodes=400" for k in range(6)])


def test_solver_numbers_reuse_the_built_problem(planner):
    before = planner.builds
    first = planner.solve(load_task("standup"))
    n = planner.builds
    assert n <= before + 1
    again = planner.solve(load_task("standup", ["solver.tol=1.0e-7", "solver.max_iter=500",
                                                "solver.mu_strategy=monotone", "solver.max_wall_s=30"]))
    assert planner.builds == n, "a distinct tol, max_iter, mu_strategy or max_wall_s rebuilt the NLP"
    assert again.reused_build and again.built is first.built and again.success
    assert len(first.built.solvers) >= 2  # one solver per set of solver numbers
    planner.solve(load_task("standup", ["solver.hessian=limited-memory", "solver.max_iter=3000"]))
    assert planner.builds == n + 1, "the Hessian mode changes the problem"


def test_build_cache_is_bounded_in_bytes():
    p = Planner(max_cached=64)
    bp, _ = p.problem_for(load_task("standup"))
    one = bp.size_bytes()
    assert one > 0 and bp.graph_nodes > 0
    p.max_cache_bytes = int(2.5 * one)
    for nodes in (12, 14, 16, 18):
        p.problem_for(load_task("standup", [f"nodes={nodes}"]))
        assert p.cache_bytes() <= p.max_cache_bytes or p.cached_problems() == 1
    assert p.cached_problems() < 5
    bigger, _ = p.problem_for(load_task("standup", ["nodes=40"]))
    assert bigger.size_bytes() > one  # the estimate grows with the problem


def test_a_problem_beyond_the_cache_bound_is_refused_before_its_solvers_are_made():
    p = Planner(max_cache_bytes=64 * 2 ** 20)
    t0 = time.perf_counter()
    answer = handle_request(p, task="jump", overrides=["nodes=150"])
    assert time.perf_counter() - t0 < 60.0
    assert not answer.success
    assert answer.message.startswith("nodes: the problem's estimated size of ")
    assert "exceeds the build-cache bound of 64 MiB (max_cache_mib)" in answer.message
    assert p.cached_problems() == 0


def test_wall_limit_stops_a_build_and_the_planner_keeps_serving(planner):
    t0 = time.perf_counter()
    answer = handle_request(planner, task="jump", overrides=["nodes=60"], max_wall_s=0.05)
    assert time.perf_counter() - t0 < 5.0
    assert not answer.success
    assert answer.message.startswith("max_request_wall_s: the request exceeded its wall-time limit of 0.05 s")
    assert "building" in answer.message
    ok = handle_request(planner, task="standup", max_wall_s=120.0)
    assert ok.success, ok.message


def test_cancel_stops_a_build():
    answer = handle_request(Planner(), task="jump", should_stop=lambda: True)
    assert not answer.success and answer.message == "cancelled while building the NLP"


# ---- JointTrajectory ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def leap_plan(planner) -> Plan:
    r = planner.solve(load_task("leap"))
    assert r.success, r.message
    return r.plan


def _phase_at(plan: Plan, t: float) -> int:
    return plan.phase_index_at(t)


def test_joint_trajectory_samples_follow_the_plan(leap_plan):
    s = joint_samples(leap_plan, 200.0)
    assert s.joint_names == tuple(ACTUATED_JOINTS)
    assert s.t[0] == 0.0 and s.t[-1] == pytest.approx(leap_plan.duration - leap_plan.phases[0].t_start)
    assert np.allclose(np.diff(s.t)[:-1], 1 / 200.0)
    checked_swing = checked_nodes = 0
    for i, t in enumerate(s.t + s.t_start):
        ph = leap_plan.phases[_phase_at(leap_plan, t)]
        tau = t - ph.t_start
        for j, name in enumerate(JOINT_NAMES):
            if name in ph.swing:   # the swing curve and its derivative
                c = ph.swing[name]
                assert s.positions[i, j] == pytest.approx(bezier.evaluate(c, tau, ph.duration), abs=1e-12)
                assert s.velocities[i, j] == pytest.approx(
                    bezier.evaluate(bezier.derivative(c, ph.duration), tau, ph.duration), abs=1e-9)
                checked_swing += 1
    # at the node times the stance joints are the node states (positions and velocities)
    for ph in leap_plan.phases:
        nt = np.asarray(ph.node_t)
        inside = nt[nt < ph.t_end - 1e-9]
        at = joint_samples_at(leap_plan, inside)
        for n in range(len(inside)):
            for j, name in enumerate(JOINT_NAMES):
                if name not in ph.swing:
                    assert at.positions[n, j] == pytest.approx(ph.node_q[n, 3 + j], abs=1e-12)
                    assert at.velocities[n, j] == pytest.approx(ph.node_dq[n, 3 + j], abs=1e-9)
                    checked_nodes += 1
    assert checked_swing > 50 and checked_nodes > 50
    # between the nodes the samples are continuous: no jump beyond what the velocity allows
    step = np.abs(np.diff(s.positions, axis=0))
    assert np.all(step <= np.abs(s.velocities[:-1]).max() * 2 / 200.0 + 1e-6)


def test_joint_trajectory_efforts_are_minus_j_transpose_f(leap_plan):
    model = default_model()
    s = joint_samples(leap_plan, 100.0)
    legs = {"front": (0, 1), "hind": (2, 3)}
    checked = 0
    for i, t in enumerate(s.t + s.t_start):
        ph = leap_plan.phases[_phase_at(leap_plan, t)]
        for leg, (a, b) in legs.items():
            if leg not in ph.grf:
                assert s.efforts[i, a] == 0.0 and s.efforts[i, b] == 0.0
                continue
            # the leg Jacobian ∂(foot − hip)/∂(q_hip, q_knee) by central differences of the model
            q = np.zeros(7)
            q[2] = _torso_angle(ph, t)
            q[3:7] = s.positions[i]
            jac = np.zeros((2, 2))
            for c, idx in enumerate((3 + a, 3 + b)):
                dq = np.zeros(7)
                dq[idx] = 1e-6
                jac[:, c] = (_leg_vector(model, q + dq, leg) - _leg_vector(model, q - dq, leg)) / 2e-6
            F = np.array(leap_plan.grf_at(t, leg)) if t < ph.t_end else np.array(
                [bezier.evaluate(ph.grf[leg].fx, ph.duration, ph.duration),
                 bezier.evaluate(ph.grf[leg].fz, ph.duration, ph.duration)])
            assert np.allclose(s.efforts[i, [a, b]], -jac.T @ F, atol=1e-6), (t, leg)
            checked += 1
    assert checked > 20


def _leg_vector(model, q: np.ndarray, leg: str) -> np.ndarray:
    """foot − hip [m] of ``leg`` at the (CoM-base) configuration ``q`` (7,), from the model."""
    return model.foot_position_np(q, leg) - model.hip_position_np(q, leg)


def _torso_angle(ph, t: float) -> float:
    return float(hermite(np.array([t]), np.asarray(ph.node_t), ph.node_q[:, 2], ph.node_dq[:, 2])[0][0])


def test_export_writes_the_same_samples(tmp_path, leap_plan):
    plan_file = tmp_path / "leap.json"
    leap_plan.save(plan_file)
    expected = samples_to_dict(joint_samples(Plan.load(plan_file), 50.0))
    for suffix in (".json", ".yaml"):
        out = tmp_path / f"jt{suffix}"
        assert cli_main(["export", str(plan_file), "--joint-trajectory", str(out), "--rate", "50"]) == 0
        data = json.loads(out.read_text()) if suffix == ".json" else yaml.safe_load(out.read_text())
        assert data["joint_names"] == list(ACTUATED_JOINTS)
        assert len(data["points"]) == len(expected["points"])
        assert np.allclose([p["effort"] for p in data["points"]], [p["effort"] for p in expected["points"]])
        assert np.allclose([p["positions"] for p in data["points"]], [p["positions"] for p in expected["points"]])
    assert cli_main(["export", str(plan_file), "--joint-trajectory", str(tmp_path / "x.txt")]) == 2
