"""Controller benchmark (ROS-free): tick compute on a real plan, and a real-time 4 kHz run.

1. **Tick compute**: the plan is executed once in closed loop against MuJoCo in one process
   (:mod:`controller_node.closed_loop`) to obtain a realistic state sequence (every phase, the
   touchdown, the hold/landing after the plan). Then the full controller tick —
   ``PlanExecutor.update`` (mode machine, state checks, phase schedule, control law, command) —
   is timed on every state of that sequence, three passes: ``tick_p50_us``, ``tick_p99_us``.
2. **Real-time run**: :class:`controller_node.loop.DeadlineLoop` at ``rate_hz`` for ``seconds``,
   each tick running the same controller tick on the recorded states (cycling, the plan restarted
   at each wrap): ``rate_hz_mean`` (ticks / elapsed), ``period_p99_us``, ``period_max_us``,
   ``overruns`` (ticks starting more than a period after their deadline), ``skipped``.

Targets: tick p99 ≤ 20 µs; mean rate within 0.1 % of 4 kHz; p99 period ≤ 300 µs. The plan is
given by the caller (``bezier_leap bench controller`` passes the planner's ``leap``).

``python -m controller_node.bench PLAN.json [--seconds 10] [--json]``.
"""
from __future__ import annotations

import argparse
import gc
import json
import sys
import time
from typing import Sequence

import numpy as np

from bezier_leap.plan import Plan

from .closed_loop import run_closed_loop
from .executor import PlanExecutor
from .gains import load_gains
from .loop import DeadlineLoop, LoopStats


def bench_controller(plan: Plan, seconds: float = 10.0, rate_hz: float = 4000.0,
                     spin_margin_us: float = 80.0, rt_priority: int = 20, max_catch_up: int = 40,
                     source: str | None = None) -> dict:
    """Run the benchmark on ``plan``: tick compute percentiles [µs], the real-time run's rate [Hz],
    periods [µs], overruns and skipped ticks. ``source`` names the plan in the result (default:
    "given plan '<task>'")."""
    if source is None:
        source = f"given plan '{plan.task}'"
    gains = load_gains()
    rec, _ = run_closed_loop(plan, gains, settle_s=0.0, after_s=0.25)
    states = list(zip(rec.t, rec.q_t, rec.dq_t))
    n = len(states)

    # -- 1. tick compute on the plan's ticks ---------------------------------------------------
    sup = PlanExecutor(gains, state_timeout_s=1e9)
    sup.set_plan(plan)
    clock = time.perf_counter_ns
    samples = []
    gc.collect()
    for _ in range(3):
        sup.start()
        for t, q, dq in states:
            t0 = clock()
            sup.update(t, q, dq)
            samples.append(clock() - t0)
    ticks_us = np.asarray(samples, dtype=float) * 1e-3

    # -- 2. the real-time run --------------------------------------------------------------------
    sup.start()
    idx = [0]
    t_step = 1.0 / rate_hz

    def tick(now_ns: int) -> None:
        i = idx[0]
        if i >= n:
            i = 0
            sup.start()
        t, q, dq = states[i]
        sup.update(i * t_step, q, dq)
        idx[0] = i + 1

    stats = LoopStats(capacity=int(seconds * rate_hz) + 1024)
    loop = DeadlineLoop(tick, rate_hz, spin_margin_us, stats, max_catch_up=max_catch_up,
                        rt_priority=rt_priority)
    gc.collect()
    gc.freeze()
    try:
        loop.run(seconds)
    finally:
        gc.unfreeze()
    s = stats.snapshot()
    return {
        "tick_p50_us": float(np.percentile(ticks_us, 50)),
        "tick_p99_us": float(np.percentile(ticks_us, 99)),
        "tick_max_us": float(np.max(ticks_us)),
        "rate_hz_mean": float(s["rate_hz_mean"]),
        "rate_hz_target": float(rate_hz),
        "period_p50_us": float(s["period_p50_us"]),
        "period_p99_us": float(s["period_p99_us"]),
        "period_max_us": float(s["period_max_us"]),
        "overruns": int(s["overruns"]),
        "skipped": int(s["skipped"]),
        "loop_tick_p99_us": float(s["tick_p99_us"]),
        "duration_s": float(s["duration_s"]),
        "ticks": int(s["ticks"]),
        "plan": source,
        "plan_ticks": n,
        "rt_priority": rt_priority if not loop.rt_note else 0,
        "note": loop.rt_note,
    }


def targets_met(r: dict) -> dict[str, bool]:
    return {
        "tick_p99_us <= 20": r["tick_p99_us"] <= 20.0,
        "rate within 0.1 %": abs(r["rate_hz_mean"] - r["rate_hz_target"]) <= 1e-3 * r["rate_hz_target"],
        "period_p99_us <= 300": r["period_p99_us"] <= 300.0,
    }


def format_table(r: dict) -> str:
    rows = [("tick compute p50", f"{r['tick_p50_us']:.2f} us"), ("tick compute p99", f"{r['tick_p99_us']:.2f} us"),
            ("tick compute max", f"{r['tick_max_us']:.1f} us"),
            ("rate mean", f"{r['rate_hz_mean']:.2f} Hz (target {r['rate_hz_target']:.0f})"),
            ("period p50 / p99 / max",
             f"{r['period_p50_us']:.1f} / {r['period_p99_us']:.1f} / {r['period_max_us']:.1f} us"),
            ("overruns / skipped", f"{r['overruns']} / {r['skipped']} of {r['ticks']} ticks"),
            ("duration", f"{r['duration_s']:.2f} s"), ("plan", f"{r['plan']} ({r['plan_ticks']} ticks)"),
            ("SCHED_FIFO priority", str(r["rt_priority"]) + (f" ({r['note']})" if r["note"] else ""))]
    w = max(len(a) for a, _ in rows)
    lines = [f"{a:<{w}}  {b}" for a, b in rows]
    for k, ok in targets_met(r).items():
        lines.append(f"{'target ' + k:<{w}}  {'met' if ok else 'NOT met'}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:  # pragma: no cover - manual tool
    ap = argparse.ArgumentParser(description="controller benchmark")
    ap.add_argument("plan", help="plan file to execute (bezier_leap/plan@1)")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rt-priority", type=int, default=20, help="SCHED_FIFO priority, 0 = normal scheduling")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    r = bench_controller(Plan.load(args.plan), args.seconds, rt_priority=args.rt_priority)
    print(json.dumps(r) if args.json else format_table(r))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
