"""The paper's §3.2 comparison (Fig. 5–7, Table 4) measured on this machine, in one run.

:func:`measure` solves the stand-up for each formulation × GRF variant (builds untimed, solves
interleaved round-robin), re-simulates every plan (:func:`planner_node.resimulation.resimulate`)
and assembles the table rows; :func:`run_sweep` repeats it over node counts (mesh sensitivity);
:func:`compare_with_paper` footnotes where the measurement disagrees with the paper;
:func:`format_table` and :func:`write_figures` are the outputs of ``bezier_leap reproduce``.
The method and how to read the table: ``docs/reproduce.md``; the command: ``bezier_leap reproduce``.
"""
from __future__ import annotations

import datetime as _dt
import math
import platform
import statistics
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from bezier_leap import bezier
from planner_node.errors import TaskError
from planner_node.resimulation import resimulate
from planner_node.solver import Planner
from planner_node.tasks import load_task

FORMULATIONS = ("proposed", "cm_collocation", "full_body")
GRF_TASKS = {"coarse": "standup", "smooth": "standup_smooth"}
LABELS = {"proposed": "proposed (closed-form Bézier GRF)", "cm_collocation": "ref. 1: CM collocation",
          "full_body": "ref. 2: full-body collocation"}
COLORS = {"proposed": "black", "cm_collocation": "tab:red", "full_body": "tab:blue"}

#: the paper's numbers (§3.2 text and Table 4): solve time [s] (GPOPS + SNOPT, i7-8550U) and CoT
PAPER = {
    ("proposed", "coarse"): {"solve_s": 0.5005, "cot": 1.101},
    ("cm_collocation", "coarse"): {"solve_s": 0.7203, "cot": 1.287},
    ("full_body", "coarse"): {"solve_s": 0.7904, "cot": 1.363},
    ("proposed", "smooth"): {"solve_s": 5.7028, "cot": 1.087},
    ("cm_collocation", "smooth"): {"solve_s": 3.3498, "cot": 1.087},
    ("full_body", "smooth"): {"solve_s": 21.5129, "cot": 1.087},
}
SWEEP_NODES = (5, 10, 20, 40, 80)


@dataclass
class Row:
    """One row of the table: a formulation × GRF variant, measured and re-simulated."""

    formulation: str
    grf: str
    solve_s: float  # median over the repeats [s]
    iterations: int
    max_com_height_err_m: float
    max_torso_err_rad: float
    cot: float | None  # eq. 37 from the re-simulation; None if the re-simulation diverged
    # beyond the documented keys
    solve_s_all: list[float] = field(default_factory=list)
    success: bool = False
    status: str = ""
    nodes: int = 0
    duration_s: float = 0.0
    build_s: float = 0.0
    n_variables: int = 0
    n_constraints: int = 0
    cot_plan: float | None = None  # eq. 37 from the plan's node inverse dynamics (self-check)
    final_com_m: list[float] = field(default_factory=list)
    plan_foot_drift_m: float = 0.0  # stance-foot drift of the plan's node states (Euler error)
    plan_com_quadrature_err_m: float = 0.0  # plan CoM vs quadrature of its own GRFs
    resim_completed: bool = True
    resim_diverged_at_s: float | None = None
    resim_min_dynamics_sv: float = 0.0
    resim_s: float = 0.0
    paper_solve_s: float = float("nan")
    paper_cot: float = float("nan")
    linear_interp: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return _jsonable(asdict(self))


@dataclass
class Run:
    """A whole measurement: the rows, the solves and re-simulations behind them, the sweep."""

    rows: list[Row]
    results: dict[tuple[str, str], Any]  # (formulation, grf) -> SolveResult
    resims: dict[tuple[str, str], Any]  # (formulation, grf) -> Resimulation
    meta: dict[str, Any]
    sweep: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"rows": [r.as_dict() for r in self.rows], "sweep": _jsonable(self.sweep),
                "notes": self.notes, "meta": _jsonable(self.meta),
                "paper": [{"formulation": f, "grf": g, **v} for (f, g), v in PAPER.items()]}


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def _finite(x: Any) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


# --------------------------------------------------------------------------------------------
# measuring


def solve_interleaved(planner: Planner, tasks: dict[Any, dict], repeats: int,
                      log: Callable[[str], None] = lambda s: None) -> tuple[dict, dict, dict]:
    """Build every task's problem (untimed), then solve each ``repeats`` times, round-robin with a
    rotating start. Returns (last result, solve times, build times) per key."""
    keys = list(tasks)
    build = {}
    for key in keys:
        t0 = time.perf_counter()
        planner.problem_for(tasks[key])
        build[key] = time.perf_counter() - t0
        log(f"built {key}: {build[key]:.2f} s")
    times: dict[Any, list[float]] = {k: [] for k in keys}
    results: dict[Any, Any] = {}
    for rep in range(repeats):
        order = keys[rep % len(keys):] + keys[:rep % len(keys)]
        for key in order:
            try:
                r = planner.solve(tasks[key])
            except TaskError as exc:  # pragma: no cover - the shipped tasks are valid
                raise RuntimeError(f"{key}: {exc}") from exc
            times[key].append(r.plan.report.solve_time_s)
            results[key] = r
    return results, times, build


def measure(repeats: int = 3, nodes: int | None = None, linear_check: bool = False, points: int = 2000,
            log: Callable[[str], None] = lambda s: None) -> Run:
    """Solve the six problems, re-simulate each plan and assemble the table rows."""
    t_start = time.perf_counter()
    planner = Planner(max_cached=16)
    tasks = {}
    for g, name in GRF_TASKS.items():
        for f in FORMULATIONS:
            tasks[(f, g)] = load_task(name, [f"formulation={f}"] + ([f"nodes={nodes}"] if nodes else []))
    results, times, build = solve_interleaved(planner, tasks, repeats, log)
    rows, resims = [], {}
    for (f, g), r in results.items():
        t0 = time.perf_counter()
        res = resimulate(r.plan, planner.model, points=points)
        resim_s = time.perf_counter() - t0
        resims[(f, g)] = res
        rep = r.plan.report
        sc = rep.extra["self_check"]
        row = Row(formulation=f, grf=g, solve_s=statistics.median(times[(f, g)]), iterations=rep.iterations,
                  max_com_height_err_m=res.max_com_height_err_m, max_torso_err_rad=res.max_torso_err_rad,
                  cot=_finite(res.cot), solve_s_all=times[(f, g)], success=r.success, status=rep.status,
                  nodes=tasks[(f, g)]["nodes"], duration_s=r.plan.duration, build_s=build[(f, g)],
                  n_variables=rep.extra["n_variables"], n_constraints=rep.extra["n_constraints"],
                  cot_plan=_finite(sc["cot"]), final_com_m=list(sc["final_com_m"]),
                  plan_foot_drift_m=sc["stance_foot_drift_m"], plan_com_quadrature_err_m=sc["com_quadrature_err_m"],
                  resim_completed=res.completed, resim_diverged_at_s=res.diverged_at_s,
                  resim_min_dynamics_sv=res.sim.min_dynamics_sv, resim_s=resim_s,
                  paper_solve_s=PAPER[(f, g)]["solve_s"], paper_cot=PAPER[(f, g)]["cot"])
        if linear_check and f != "proposed":
            lin = resimulate(r.plan, planner.model, grf_interpolation="linear", points=points)
            row.linear_interp = {"max_com_height_err_m": lin.max_com_height_err_m,
                                 "max_torso_err_rad": lin.max_torso_err_rad, "cot": _finite(lin.cot),
                                 "resim_diverged_at_s": lin.diverged_at_s}
        log(f"{f} {g}: solve {row.solve_s * 1e3:.1f} ms, resim {resim_s:.2f} s"
            + ("" if res.completed else f" (diverged at {res.diverged_at_s:.3f} s)"))
        rows.append(row)
    order = {(f, g): i for i, (g, f) in enumerate((g, f) for g in GRF_TASKS for f in FORMULATIONS)}
    rows.sort(key=lambda r: order[(r.formulation, r.grf)])
    notes = compare_with_paper(rows)
    meta = {"date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"), "repeats": repeats,
            "nodes": nodes or tasks[("proposed", "coarse")]["nodes"], "solver": "IPOPT (MUMPS), exact Hessian",
            "tol": tasks[("proposed", "coarse")]["solver"]["tol"], "machine": platform.platform(),
            "python": platform.python_version(), "resim": "DOP853 rtol 1e-10 atol 1e-12, GRF drive",
            "elapsed_s": time.perf_counter() - t_start}
    return Run(rows=rows, results=results, resims=resims, meta=meta, notes=notes)


def run_sweep(nodes: Sequence[int] = SWEEP_NODES, grfs: Sequence[str] = ("coarse",), repeats: int = 3,
              points: int = 1500, log: Callable[[str], None] = lambda s: None) -> list[dict[str, Any]]:
    """Mesh sensitivity: ``standup`` (coarse) and/or ``standup_smooth`` for each node count and
    formulation (the three formulations of one node count solved interleaved)."""
    out = []
    for grf in grfs:
        out += _sweep_one(nodes, grf, repeats, points, log)
    return out


def _sweep_one(nodes: Sequence[int], grf: str, repeats: int, points: int,
               log: Callable[[str], None]) -> list[dict[str, Any]]:
    out = []
    for n in nodes:
        planner = Planner(max_cached=4)
        tasks = {f: load_task(GRF_TASKS[grf], [f"formulation={f}", f"nodes={n}"]) for f in FORMULATIONS}
        results, times, build = solve_interleaved(planner, tasks, repeats)
        for f in FORMULATIONS:
            r = results[f]
            res = resimulate(r.plan, planner.model, points=points)
            entry = {"nodes": n, "formulation": f, "grf": grf, "success": r.success,
                     "solve_s": statistics.median(times[f]), "iterations": r.plan.report.iterations,
                     "build_s": build[f], "duration_s": r.plan.duration,
                     "max_com_height_err_m": res.max_com_height_err_m, "max_torso_err_rad": res.max_torso_err_rad,
                     "cot": _finite(res.cot), "resim_completed": res.completed,
                     "resim_diverged_at_s": res.diverged_at_s,
                     "plan_foot_drift_m": r.plan.report.extra["self_check"]["stance_foot_drift_m"]}
            out.append(entry)
            log(f"sweep {grf} N={n} {f}: solve {entry['solve_s'] * 1e3:.1f} ms, "
                f"CoM err {entry['max_com_height_err_m']:.2e}, "
                f"torso err {entry['max_torso_err_rad']:.2e}" + ("" if res.completed else
                                                                  f", diverged at {res.diverged_at_s:.3f} s"))
    return out


# --------------------------------------------------------------------------------------------
# comparing with the paper


#: solve-time ratios within this factor of 1 count as "as fast" (timing noise on a shared machine)
TIE = 0.10


def _relation(ratio: float) -> str:
    return "faster" if ratio < 1 - TIE else "slower" if ratio > 1 + TIE else "as fast"


def _than(relation: str) -> str:
    return "as fast as (within 10 %)" if relation == "as fast" else relation + " than"


def compare_with_paper(rows: list[Row]) -> list[str]:
    """Footnotes where our measurement contradicts the paper's claims; also attached to the rows
    (``Row.notes`` holds the footnote numbers). Claims checked, per GRF variant: the solve-time
    relation of each reference to the proposed method (the paper: both slower with cost 0; with
    eq. 36 the CM reference *faster*, the full-body one slower), the proposed method's CoM height
    and torso angle the most accurate, the references' CoT higher with cost 0 and equal (1.087) with
    eq. 36, and the re-simulation completing."""
    by = {(r.formulation, r.grf): r for r in rows}
    notes: list[str] = []

    def note(row: Row, text: str) -> None:
        notes.append(f"[{len(notes) + 1}] {row.formulation} {row.grf}: {text}")
        row.notes.append(f"[{len(notes)}]")

    for g in GRF_TASKS:
        p = by.get(("proposed", g))
        if p is None:
            continue
        if not p.resim_completed:
            note(p, f"the full-body re-simulation of the proposed plan diverged at t = {p.resim_diverged_at_s:.3f} s "
                    f"of {p.duration_s:.3f} s (the plan passes a configuration where the GRF-driven dynamics are "
                    "singular, "
                    f"min σ(W) = {p.resim_min_dynamics_sv:.1e}); torso error and CoT cover the part simulated only — "
                    "the paper re-simulates all three to the end")
        for f in FORMULATIONS[1:]:
            r = by.get((f, g))
            if r is None:
                continue
            ratio = r.solve_s / p.solve_s
            paper_ratio = PAPER[(f, g)]["solve_s"] / PAPER[("proposed", g)]["solve_s"]
            ours, theirs = _relation(ratio), _relation(paper_ratio)
            if ours != theirs:
                note(r, f"solves {_than(ours)} the proposed method here ({r.solve_s * 1e3:.1f} vs "
                        f"{p.solve_s * 1e3:.1f} ms, ×{ratio:.2f}); the paper has it {theirs} (×{paper_ratio:.2f}: "
                        f"{PAPER[(f, g)]['solve_s']} vs {PAPER[('proposed', g)]['solve_s']} s)")
            if r.max_com_height_err_m < p.max_com_height_err_m:
                note(r, "CoM height more accurate than the proposed method (the paper: less accurate)")
            torso_ok = (r.max_torso_err_rad >= p.max_torso_err_rad) or (p.resim_completed and not r.resim_completed)
            if not torso_ok:
                note(r, "torso angle more accurate than the proposed method over the part simulated "
                        "(the paper: less accurate)")
            # CoT: from the re-simulations where both completed, else the plans' node inverse dynamics
            if r.cot is not None and p.cot is not None:
                mine, base, src = r.cot, p.cot, "re-simulated"
            elif r.cot_plan is not None and p.cot_plan is not None:
                mine, base, src = r.cot_plan, p.cot_plan, "plan (node inverse dynamics)"
            else:
                continue
            paper_higher = PAPER[(f, g)]["cot"] > PAPER[("proposed", g)]["cot"] + 1e-9
            rel = mine / base - 1.0
            if paper_higher and rel < 0.05:
                note(r, f"CoT ({src}) {mine:.3f} vs the proposed method's {base:.3f} ({rel:+.1%}); the paper: "
                        f"{PAPER[(f, g)]['cot']} vs {PAPER[('proposed', g)]['cot']} "
                        f"({PAPER[(f, g)]['cot'] / PAPER[('proposed', g)]['cot'] - 1:+.1%})")
            elif not paper_higher and abs(rel) > 0.05:
                note(r, f"CoT ({src}) {mine:.3f} vs the proposed method's {base:.3f} ({rel:+.1%}); the paper: equal "
                        f"({PAPER[(f, g)]['cot']})")
    levels = [(r.cot if r.cot is not None else r.cot_plan) for r in rows]
    levels = [v for v in levels if v is not None]
    if levels and min(levels) > 1.25:
        notes.append(f"[{len(notes) + 1}] all: our CoT values ({min(levels):.2f}–{max(levels):.2f}) are well above the "
                     "paper's (1.09–1.36): cost 0 leaves the internal (squeeze) force and the duration free, and every "
                     "formulation's solution does negative joint work it must make up (docs/reproduce.md)")
    return notes


# --------------------------------------------------------------------------------------------
# output


def _fmt(x: Any, spec: str, none: str = "—") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return none
    return format(x, spec)


def format_table(run: Run) -> str:
    m = run.meta
    lines = [f"bezier_leap reproduce — paper §3.2 stand-up (Table 3), {m['nodes']} nodes, {m['solver']}, "
             f"tol {m['tol']:g}; median of {m['repeats']} interleaved solves; {m['date']}",
             f"re-simulation: full-body dynamics, {m['resim']}; paper: GPOPS + SNOPT on an i7-8550U", ""]
    head = (f"{'formulation':15s} {'GRF':6s} {'T[s]':>5s} {'solve[ms]':>9s} {'paper[s]':>8s} {'×prop':>6s} "
            f"{'paper×':>6s} {'iter':>4s} {'max|Δz_CoM|[m]':>14s} {'max|Δθ_tor|[rad]':>16s} {'CoT':>6s} "
            f"{'CoTplan':>7s} {'paper':>6s} {'foot drift[m]':>13s}  notes")
    lines += [head, "-" * len(head)]
    by = {(r.formulation, r.grf): r for r in run.rows}
    for r in run.rows:
        p = by.get(("proposed", r.grf))
        ratio = r.solve_s / p.solve_s if p else float("nan")
        pratio = r.paper_solve_s / PAPER[("proposed", r.grf)]["solve_s"]
        torso = _fmt(r.max_torso_err_rad, ".2e") + ("" if r.resim_completed else "*")
        lines.append(
            f"{r.formulation:15s} {r.grf:6s} {r.duration_s:5.2f} {r.solve_s * 1e3:9.1f} {r.paper_solve_s:8.4f} "
            f"{ratio:6.2f} {pratio:6.2f} {r.iterations:4d} {_fmt(r.max_com_height_err_m, '.2e'):>14s} {torso:>16s} "
            f"{_fmt(r.cot, '.3f'):>6s} {_fmt(r.cot_plan, '.3f'):>7s} {r.paper_cot:6.3f} {r.plan_foot_drift_m:13.1e}  "
            + " ".join(r.notes) + ("" if r.success else " (solve failed: " + r.status + ")"))
    lines.append("")
    diverged = [r for r in run.rows if not r.resim_completed]
    if diverged:
        lines.append("* full-body re-simulation diverged (GRF-driven dynamics singular: "
                     + ", ".join(f"{r.formulation} {r.grf} at {r.resim_diverged_at_s:.3f} s" for r in diverged)
                     + "); torso error over the part simulated; CoT — (not defined); the CoM error covers the "
                       "whole motion (the CoM rows of the EoM depend on the GRFs only)")
    else:
        lines.append("all re-simulations completed")
    lines.append("CoT: eq. 37 with the total mass; 'CoT' from the re-simulated torques, 'CoTplan' from the plan's node "
                 "inverse dynamics (self-check). ×prop: solve time / proposed's, same run.")
    if run.notes:
        lines.append("Where we disagree with the paper:")
        lines += ["  " + n for n in run.notes]
    for grf in dict.fromkeys(e["grf"] for e in run.sweep):
        lines += ["", f"mesh sensitivity ({GRF_TASKS[grf]}, {grf} GRF): nodes per phase × formulation "
                      "(* full-body re-simulation diverged)",
                  f"{'N':>4s} {'formulation':15s} {'T[s]':>5s} {'solve[ms]':>9s} {'iter':>4s} {'max|Δz_CoM|[m]':>14s} "
                  f"{'max|Δθ_tor|[rad]':>16s} {'CoT':>6s} {'foot drift[m]':>13s}"]
        for e in (e for e in run.sweep if e["grf"] == grf):
            torso = _fmt(e["max_torso_err_rad"], ".2e") + ("" if e["resim_completed"] else "*")
            lines.append(f"{e['nodes']:4d} {e['formulation']:15s} {e['duration_s']:5.2f} {e['solve_s'] * 1e3:9.1f} "
                         f"{e['iterations']:4d} {e['max_com_height_err_m']:14.2e} {torso:>16s} "
                         f"{_fmt(e['cot'], '.3f'):>6s} {e['plan_foot_drift_m']:13.1e}"
                         + ("" if e["success"] else "  (solve failed)"))
    return "\n".join(lines)


def _plan_grf_series(plan: Any, foot: str, per_phase: int = 60) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ts, fx, fz = [], [], []
    for ph in plan.phases:
        g = ph.grf.get(foot)
        n = per_phase if g is not None and len(g.fx) > 1 else 2
        s = np.linspace(0.0, ph.duration, n)
        ts.append(ph.t_start + s)
        if g is None:
            fx.append(np.full(n, np.nan))
            fz.append(np.full(n, np.nan))
        else:
            fx.append(bezier.evaluate(g.fx, s, ph.duration))
            fz.append(bezier.evaluate(g.fz, s, ph.duration))
    return np.concatenate(ts), np.concatenate(fx), np.concatenate(fz)


def write_figures(run: Run, out: Path) -> list[Path]:
    """Fig. 5/6 (GRFs; CoM height optimizer vs re-simulation), Fig. 7 (absolute errors) and, with a
    sweep, the mesh-sensitivity plot. Returns the files written."""
    import matplotlib  # heavy and only needed for the figures: imported on use

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []
    cols = ("cm_collocation", "full_body", "proposed")  # the paper's column order A, B, C
    for g, fname, title in (("coarse", "fig5_coarse.png", "Fig. 5 — cost 0 (coarse GRF)"),
                            ("smooth", "fig6_smooth.png", "Fig. 6 — GRF regularized (eq. 36)")):
        if not all((f, g) in run.results for f in cols):
            continue
        fig, axes = plt.subplots(2, 3, figsize=(15, 7.5), sharex="col")
        for c, f in enumerate(cols):
            plan = run.results[(f, g)].plan
            res = run.resims[(f, g)]
            ax = axes[0, c]
            for foot, ls in (("hind", "-"), ("front", "--")):
                t, fx, fz = _plan_grf_series(plan, foot)
                ax.plot(t, fz, ls, color="tab:green", label=f"F_z {foot}")
                ax.plot(t, fx, ls, color="tab:purple", label=f"F_x {foot}")
            ax.set_title(f"{'ABC'[c]}1  {LABELS[f]}")
            ax.set_ylabel("GRF [N]")
            ax.grid(alpha=0.3)
            if c == 0:
                ax.legend(fontsize=8, ncol=2)
            ax = axes[1, c]
            ax.plot(res.t, res.com_z_plan, ":", color="k", lw=2, label="optimizer")
            fb = res.sim.full_body
            ax.plot(res.t[fb], res.com_z_sim[fb], "-", color=COLORS[f], lw=1.2, label="re-simulation (full body)")
            if not res.completed:
                ax.plot(res.t[~fb], res.com_z_sim[~fb], "-", color=COLORS[f], lw=0.8, alpha=0.5,
                        label="re-simulation (CoM rows only)")
                ax.axvline(res.diverged_at_s, color="gray", ls="--", lw=0.8)
                ax.text(res.diverged_at_s, ax.get_ylim()[0], " full body diverges", fontsize=8, color="gray",
                        rotation=90, va="bottom")
            ax.set_title(f"{'ABC'[c]}2  CoM height: max |Δ| = {res.max_com_height_err_m:.1e} m")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("z_CoM [m]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle(f"{title} — {run.meta['nodes']} nodes; {run.meta['date']}")
        fig.tight_layout()
        p = out / fname
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)

    fig, axes = plt.subplots(2, 2, figsize=(13, 7.5), sharex="col")
    for c, g in enumerate(GRF_TASKS):
        for f in FORMULATIONS:
            res = run.resims.get((f, g))
            if res is None:
                continue
            lab = LABELS[f] + ("" if res.completed else f" (diverges at {res.diverged_at_s:.2f} s)")
            axes[0, c].semilogy(res.t, np.maximum(res.com_z_err, 1e-17), color=COLORS[f], lw=1, label=lab)
            axes[1, c].semilogy(res.t, np.maximum(res.torso_err, 1e-17), color=COLORS[f], lw=1, label=lab)
        axes[0, c].set_title(f"{g} GRF: |CoM height error| [m]")
        axes[1, c].set_title(f"{g} GRF: |torso angle error| [rad]")
        axes[1, c].set_xlabel("t [s]")
        for r in range(2):
            axes[r, c].grid(alpha=0.3, which="both")
            axes[r, c].legend(fontsize=8)
    fig.suptitle(f"Fig. 7 — absolute error of the optimizer's trajectory against the full-body re-simulation; "
                 f"{run.meta['date']}")
    fig.tight_layout()
    p = out / "fig7_errors.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    written.append(p)

    grfs = list(dict.fromkeys(e["grf"] for e in run.sweep))
    if grfs:
        fig, axes = plt.subplots(len(grfs), 3, figsize=(16, 4.6 * len(grfs)), squeeze=False)
        for row, grf in enumerate(grfs):
            for f in FORMULATIONS:
                es = [e for e in run.sweep if e["formulation"] == f and e["grf"] == grf]
                n = np.array([e["nodes"] for e in es])
                done = np.array([e["resim_completed"] for e in es], dtype=bool)
                for ax, key in zip(axes[row], ("max_com_height_err_m", "max_torso_err_rad", "solve_s")):
                    v = np.maximum(np.array([e[key] for e in es], dtype=float), 1e-17)
                    ax.loglog(n, v, "-", color=COLORS[f], label=LABELS[f])
                    ax.loglog(n[done], v[done], "o", color=COLORS[f])
                    if key != "solve_s":
                        ax.loglog(n[~done], v[~done], "o", mfc="none", color=COLORS[f])
            axes[row, 0].set_title(f"{grf}: max |CoM height error| [m]")
            axes[row, 1].set_title(f"{grf}: max |torso angle error| [rad]\n"
                                   "(hollow: full body diverged; max over the part simulated)")
            axes[row, 2].set_title(f"{grf}: solve time [s] (median)")
            for ax in axes[row]:
                ax.set_xlabel("nodes per phase")
                ax.grid(alpha=0.3, which="both")
            axes[row, 0].legend(fontsize=8)
        fig.suptitle(f"mesh sensitivity — stand-up; {run.meta['date']}")
        fig.tight_layout()
        p = out / "mesh_sensitivity.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written


__all__ = ["measure", "run_sweep", "format_table", "write_figures", "compare_with_paper", "PAPER", "Row", "Run"]
