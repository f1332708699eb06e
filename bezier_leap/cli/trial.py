"""``bezier_leap trial TASK|PLAN.json [--perturb SPEC.json | --level L --seed S] [--stack] [--json]``:
one robustness trial of a motion, judged with the simulation's ground truth.

TASK is planned first (in this process); a PLAN.json file is executed as it is. The world is the
nominal one, a perturbation spec file, or a seeded draw of a benchmark level. By default the
trial runs in one process (:func:`controller_node.trial.run_trial`); ``--stack`` runs the same
trial through the separate node processes (the demo's orchestration, lockstep, the bridge
simulating the perturbed world through its ``perturbation_file`` parameter) and judges it the
same way. Definitions: ``docs/robustness.md``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from bezier_leap.plan import Plan, PlanError
from bezier_leap.robot_params import load_robot_params
from bezier_leap.run_summary import json_ready
from bezier_leap.sim.perturbation import LEVELS, Perturbation, PerturbationError, load_perturbation
from bezier_leap.cli.inprocess_replanner import ReplannerFactory
from planner_node.tasks import available_tasks
from controller_node.trial import TrialOptions, TrialRows, evaluate_trial, run_trial, trial_perturbation

#: the bridge publishes the ground truth of every state in a stack trial (the demo's default is
#: every 2nd), so both paths judge the same rows
STACK_GROUND_TRUTH_EVERY = 1
#: real time: every 2nd (the demo's rate): the trial's own client takes the stream beside the loop
REALTIME_GROUND_TRUTH_EVERY = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("target", metavar="TASK|PLAN.json",
                        help="a task name (config/tasks; planned first) or a plan file")
    world = parser.add_mutually_exclusive_group()
    world.add_argument("--perturb", metavar="SPEC.json", type=Path, help="perturbation spec (docs/robustness.md)")
    world.add_argument("--level", choices=LEVELS, help="draw the perturbation of a benchmark level")
    parser.add_argument("--seed", type=int, default=0, help="with --level: the draw's seed (default 0)")
    parser.add_argument("--scale", type=float, default=1.0, help="with --level: size, 0 = nominal … 1 = the level")
    parser.add_argument("--no-replan", action="store_true", help="in-process trial without feedback re-planning")
    parser.add_argument("--realtime", action="store_true", help="with --stack: the controller and the bridge in "
                        "real time (wall-clock paced) instead of lockstep")
    parser.add_argument("--stack", action="store_true", help="run through the node processes (lockstep) instead of "
                                                             "in one process")
    parser.add_argument("--driver", choices=("mujoco", "udp"), default="mujoco",
                        help="with --stack: the bridge's driver (udp: the driver simulator over the wire protocol, "
                             "the nominal world only)")
    parser.add_argument("--arm", type=float, default=TrialOptions.arm_s, help="[s] armed hold before the start")
    parser.add_argument("--confirm", type=float, default=TrialOptions.confirm_s,
                        help="[s] run on this long past the rest window (rest must last)")
    parser.add_argument("--save-plan", type=Path, metavar="FILE", help="write the executed plan here")
    parser.add_argument("--out", type=Path, metavar="DIR", help="--stack: output directory (logs)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def load_target(target: str) -> Plan:
    """The plan of ``target``: a plan file (it exists, or ends in .json), else a task to plan.
    Raises PlanError or RuntimeError (planning failed)."""
    path = Path(target)
    if path.suffix == ".json" or path.is_file():
        return Plan.load(path)
    from planner_node.requests import handle_request
    from planner_node.solver import Planner

    answer = handle_request(Planner(), task=target)
    if not answer.success:
        raise RuntimeError(f"planning '{target}' failed: {answer.message}")
    return answer.plan


def world(args: argparse.Namespace, plan: Plan, options: TrialOptions) -> Perturbation:
    """The perturbation the arguments ask for. Raises PerturbationError."""
    if args.perturb is not None:
        return load_perturbation(args.perturb)
    if args.level is not None:
        return trial_perturbation(plan, args.level, args.seed, args.scale, options)
    return Perturbation()


def run(args: argparse.Namespace) -> int:
    def log(text: str) -> None:
        print(f"trial: {text}", file=sys.stderr, flush=True)

    options = TrialOptions(arm_s=args.arm, confirm_s=args.confirm)
    try:
        plan = load_target(args.target)
    except PlanError as exc:
        print(f"invalid plan {args.target}: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(str(exc), file=sys.stderr)
        return 1
    try:
        spec = world(args, plan, options)
    except PerturbationError as exc:
        print(f"invalid perturbation: {exc}", file=sys.stderr)
        return 2
    if args.save_plan:
        plan.save(args.save_plan)
    try:
        if args.stack:
            result = run_stack_trial(plan, spec, options, out_dir=args.out, log=log, realtime=args.realtime,
                                     driver=args.driver)
        else:
            replanner = None
            if not args.no_replan:
                if plan.task in available_tasks():
                    replanner = ReplannerFactory()(plan)
                    if replanner is None:
                        log(f"no re-planning: task_law.{plan.task}.feedback_replan is false")
                else:
                    log(f"no re-planning: '{plan.task}' is not a task of config/tasks")
            result = run_trial(plan, spec, options=options, replanner=replanner)
    except (ValueError, RuntimeError) as exc:
        print(f"trial failed to run: {exc}", file=sys.stderr)
        return 1
    result.update(level=args.level, seed=args.seed if args.level else spec.seed,
                  scale=args.scale if args.level else None)
    if args.json:
        print(json.dumps(json_ready(result), allow_nan=False))
    else:
        print(format_trial(result))
    return 0 if result["success"] else 3


def format_trial(r: dict[str, Any]) -> str:
    """Human-readable lines of a trial result."""
    def f(v: Any, fmt: str = ".4f", unit: str = "") -> str:
        return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:{fmt}}{unit}"

    lines = [f"trial {r.get('task')} ({r.get('path')}): {'SUCCESS' if r['success'] else 'FAILED — ' + r['failure']}",
             f"  fell: {'yes — ' + r['fall_reason'] if r['fell'] else 'no'} (torso max "
             f"{f(r.get('torso_max_abs_rad'), '.2f', ' rad')})",
             f"  at rest: {'yes' if r['rest_reached'] else 'no'} ({f(r.get('rest_time_s'), '.3f', ' s')} after the "
             f"plan's end; final CoM speed {f(r.get('final_com_speed_m_s', math.nan) * 100, '.2f', ' cm/s')})",
             f"  distance: planned {f(r.get('planned_distance_m'), '.4f', ' m')}, achieved "
             f"{f(r.get('achieved_distance_m'), '.4f', ' m')} ({f(r.get('distance_error_pct'), '+.1f', ' %')})",
             f"  peak torque {f(r.get('peak_torque_nm'), '.2f', ' N m')}, clamps {r.get('torque_clamps', 'n/a')}, "
             f"re-plans {r.get('replans', 0)}",
             *([f"  real time: loop {f((r.get('loop') or {}).get('rate_hz_mean'), '.0f', ' Hz')}, overruns "
                f"{(r.get('loop') or {}).get('overruns')}, simulation at {f(r.get('sim_rate'), '.2f')}x wall time"]
               if r.get("path") == "stack-realtime" else []),
             f"  controller {r.get('controller_mode')}"
             f"{' (' + r['controller_fault'] + ')' if r.get('controller_fault') else ''}, "
             f"digest {r.get('motion_digest')}, wall {f(r.get('wall_s'), '.1f', ' s')}"]
    return "\n".join(lines)


# -- through the node processes ------------------------------------------------------------------------

LOCKSTEP_COMMAND_TIMEOUT_S = 2.0   # [s, wall] the bridge's command timeout in a lockstep stack trial


def run_stack_trial(plan: Plan, spec: Perturbation, options: Optional[TrialOptions] = None,
                    out_dir: Optional[Path] = None, log: Callable[[str], None] = lambda s: None,
                    realtime: bool = False, driver: str = "mujoco") -> dict[str, Any]:
    """The trial through planner-less node processes: the demo's orchestration
    (:func:`bezier_leap.cli.demo_stack.run_demo`; lockstep, or with ``realtime`` the controller's
    deadline loop against a wall-clock paced bridge) with the bridge simulating ``spec`` (its
    ``perturbation_file``) and publishing the ground truth of every state (real time: every
    2nd); judged by :func:`controller_node.trial.evaluate_trial` on the rows it recorded. The
    result adds the controller's loop statistics (``loop``) and, in real time, the bridge's pace
    (``sim_rate``: simulated seconds per wall second). ``driver``: the bridge's, ``mujoco`` or
    ``udp`` (the driver simulator over the wire protocol; it simulates the nominal world only, and
    sends the ground truth of every 2nd state). Raises RuntimeError if the stack did not run,
    ValueError for a perturbed world over ``udp``."""
    from bezier_leap.cli.demo_stack import run_demo   # rclpy: only when the stack runs

    t_wall = time.perf_counter()
    options = options or TrialOptions()
    if driver == "udp" and not spec.is_nominal():
        raise ValueError("--driver udp: the driver simulator runs the nominal world only (no --perturb, --level)")
    tmp = None
    if out_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="bezier_leap_trial_")
        out_dir = Path(tmp.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    spec_file = out_dir / "perturbation.json"
    spec_file.write_text(spec.to_json() + "\n")
    box: dict[str, Any] = {}

    def keep_client(client: Any, procs: dict) -> bool:
        box["client"] = client     # its recordings stay readable after the run
        return False

    try:
        bridge_args = [] if driver == "udp" else [
            "-p", f"perturbation_file:={spec_file}",
            "-p", f"ground_truth_every:={REALTIME_GROUND_TRUTH_EVERY if realtime else STACK_GROUND_TRUTH_EVERY}"]
        if not realtime:
            # a lockstep trial measures the world, not the host: a stall of the host longer than
            # the bridge's command timeout would damp-step the simulation in the middle of it
            bridge_args += ["-p", f"command_timeout_s:={LOCKSTEP_COMMAND_TIMEOUT_S}"]
        s = run_demo(task=plan.task, driver=driver, plan=plan, out_dir=out_dir, record=False, plots=False,
                     arm_s=options.arm_s, settle_s=options.after_s,
                     controller_mode="realtime" if realtime else "lockstep", bridge_args=bridge_args,
                     log=log, during=keep_client)
        client = box.get("client")
        t0_ns = client.plan_start_ns() if client is not None else None
        if client is None or t0_ns is None or not client.gt:
            raise RuntimeError(f"the stack run recorded no motion (logs: {s.get('logs')})")
        # from the reset on: states of before it (the idle bridge's) may still sit in the queue
        dt_ns = int(round(float(load_robot_params().mujoco.timestep) * 1e9))
        reset_ns = t0_ns - int(round(options.arm_s * 1e9 / dt_ns)) * dt_ns
        rows = stack_rows(client.js, [g for g in client.gt if g[0] >= reset_ns])
        out = evaluate_trial(plan, rows, t0_ns, options)
        bridge = s.get("bridge_final") or {}
        ctrl = s.get("controller_final") or {}
        out.update(path="stack-realtime" if realtime else "stack", driver=driver, steps=int(len(rows.ns)),
                   sim_s=float((rows.ns[-1] - rows.ns[0]) * 1e-9),
                   torque_clamps=bridge.get("torque_clamps"), joint_limit_hits=bridge.get("joint_limit_hits"),
                   commands_rejected=bridge.get("commands_rejected"), bridge_state=bridge.get("state"),
                   bridge_fault=bridge.get("fault", ""), controller_mode=ctrl.get("mode"),
                   controller_fault=ctrl.get("fault", ""), exit_codes=s.get("exit_codes"),
                   perturbation=spec.to_dict(), options=asdict(options), loop=s.get("loop"),
                   sim_rate=sim_rate(client.bridge, rows.ns[0] * 1e-9, rows.ns[-1] * 1e-9) if realtime else None,
                   logs=None if tmp is not None else s.get("logs"), wall_s=time.perf_counter() - t_wall)
        for key, label in (("incomplete", "incomplete run"), ("stopped_early", "the plan was cut off")):
            if s.get(key):
                out["success"] = False
                out["failure"] = "; ".join(x for x in (out["failure"], f"{label}: {s[key]}") if x)
        return out
    finally:
        if tmp is not None:
            tmp.cleanup()


def sim_rate(bridge: list[dict], t0_s: float, t1_s: float) -> Optional[float]:
    """Simulated seconds per wall second of the bridge between the sim times ``t0_s`` and ``t1_s``
    [s], from its status messages (``sim_time`` and the wall time ``rx_s`` they were received at);
    None with fewer than two of them."""
    pts = [(b["sim_time"], b["rx_s"]) for b in bridge if "rx_s" in b and t0_s <= b["sim_time"] <= t1_s]
    if len(pts) < 2 or pts[-1][1] <= pts[0][1]:
        return None
    return (pts[-1][0] - pts[0][0]) / (pts[-1][1] - pts[0][1])


def stack_rows(js: list[tuple], gt: list[tuple]) -> TrialRows:
    """:class:`TrialRows` from the demo client's recordings: ``gt`` rows (stamp, q, contact_front,
    contact_hind, body_contact, dq, torso_position) joined with the joint states' applied torques
    ``js`` (stamp, q, tau) by stamp (duplicates of re-published states dropped)."""
    tau = {int(r[0]): r[2] for r in js}
    seen: dict[int, tuple] = {}
    for g in gt:
        seen.setdefault(int(g[0]), g)
    ns = np.array(sorted(seen), np.int64)
    rows = [seen[k] for k in ns]
    n = len(rows)
    q_t = np.zeros((n, 7))
    com_q = np.array([r[1] for r in rows], float).reshape(n, 7)
    com_dq = np.array([r[5] for r in rows], float).reshape(n, 7)
    q_t[:, 0:2] = np.array([r[6] for r in rows], float).reshape(n, 2)
    q_t[:, 2:] = com_q[:, 2:]
    return TrialRows(ns=ns, q_t=q_t, tau=np.array([tau.get(int(k), np.zeros(4)) for k in ns], float).reshape(n, 4),
                     contact=np.array([(r[2], r[3]) for r in rows], bool).reshape(n, 2),
                     body=np.array([r[4] for r in rows], bool), com_q=com_q, com_dq=com_dq)
