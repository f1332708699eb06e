"""`bezier_leap validate PLAN.json`: check a plan file and print a one-screen summary."""
from __future__ import annotations

import argparse

from bezier_leap.plan import Plan, PlanError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("plan", help="plan file (bezier_leap/plan@1 JSON)")


def run(args: argparse.Namespace) -> int:
    try:
        plan = Plan.load(args.plan)
    except PlanError as exc:
        print(f"invalid plan {args.plan}: {exc}")
        return 2
    r = plan.report
    print(f"{args.plan}: valid plan for task '{plan.task}', {len(plan.phases)} phases, {plan.duration:.3f} s")
    for k, ph in enumerate(plan.phases):
        degrees = sorted({len(g.fx) - 1 for g in ph.grf.values()})
        print(f"  [{k}] {ph.type:14s} t = {ph.t_start:.3f} .. {ph.t_end:.3f} s  "
              f"stance: {', '.join(ph.stance_feet) or '-'}"
              f"  GRF degree: {degrees or '-'}  swing: {', '.join(ph.swing) or '-'}  nodes: {len(ph.node_t)}")
    print(f"  report: {r.status}, success={r.success}, {r.iterations} iterations, "
          f"{r.solve_time_s * 1e3:.1f} ms, max violation {r.max_violation:.2e}, cost {r.cost:.4g}")
    return 0
