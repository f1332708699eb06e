"""Pictures of plans and runs (ROS-free PNGs): GRF per foot, CoM, torso/joint angles, controller timing.

``plot_plan(plan, out_dir)`` draws a plan file; ``plot_bag(path, out_dir)`` draws the plan
recorded in a bag against what was executed. Both return ``{figure name: PlotData}`` holding
exactly the arrays that were drawn, so tests can check the numbers. Time axes are plan time [s];
the figures, their data and the closed-form CoM are described in docs/recording.md ("Plots").
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bezier_leap import bezier, topics
from bezier_leap.bag import MAGIC, read_bag
from bezier_leap.plan import FEET, JOINT_NAMES, Plan, PlanError, plan_from_msg
from bezier_leap.robot_params import load_robot_params

__all__ = ["Series", "PlotData", "PlotError", "SAMPLES_PER_PHASE", "grf_curves", "com_closed_form",
           "swing_curves", "plot_plan", "plot_bag", "plot_path", "load_executed", "Executed"]

#: dense samples per phase for Bézier curves (phases are separated by one NaN in the arrays)
SAMPLES_PER_PHASE = 200
AXES = ("fx", "fz")
ANGLE_NAMES = ("q_tor",) + JOINT_NAMES
PHASE_LABEL = {"double_stance": "double stance", "hind_stance": "hind stance", "front_stance": "front stance",
               "aerial": "aerial"}


class PlotError(ValueError):
    """The input cannot be plotted (names the file and the reason)."""


@dataclass
class Series:
    """One drawn line/marker set: x [s or µs], y in the panel's unit."""

    x: np.ndarray
    y: np.ndarray
    label: str
    kind: str = "line"  # line | markers | hist (x = bin edges, y = counts)


@dataclass
class PlotData:
    """A written figure and the data drawn in it. ``series`` keys are ``"<panel>/<what>"``."""

    name: str
    path: Path
    title: str
    series: dict[str, Series] = field(default_factory=dict)
    boundaries: list[float] = field(default_factory=list)  # phase boundaries [s], incl. 0 and the end
    notes: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# plan quantities (pure numpy)


def _mass_gravity() -> tuple[float, float]:
    """Total mass [kg] and g [m/s²] from config/robot.yaml (the sum of the links, not m0)."""
    try:
        p = load_robot_params()
        return float(p.total_mass), float(p.gravity)
    except Exception:  # noqa: BLE001 - plotting must not fail on a config problem
        return 31.0 / 30.0 * 1.9, 9.81


def _phase_times(ph: Any, n: int = SAMPLES_PER_PHASE) -> tuple[np.ndarray, np.ndarray]:
    tau = np.linspace(0.0, ph.duration, n)
    return tau, ph.t_start + tau


def _join(chunks: list[np.ndarray]) -> np.ndarray:
    """Concatenate per-phase arrays with a NaN between phases (so lines break at boundaries)."""
    out: list[np.ndarray] = []
    for k, c in enumerate(chunks):
        if k:
            out.append(np.array([np.nan]))
        out.append(np.asarray(c, dtype=float))
    return np.concatenate(out) if out else np.zeros(0)


def grf_curves(plan: Plan, n: int = SAMPLES_PER_PHASE) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """Planned GRF per (foot, axis): (t [s], F [N]) densely sampled, zero where the foot is not
    in stance, one NaN between phases."""
    out = {}
    for foot in FEET:
        for axis in AXES:
            ts, fs = [], []
            for ph in plan.phases:
                tau, t = _phase_times(ph, n)
                g = ph.grf.get(foot)
                f = bezier.evaluate(getattr(g, axis), tau, ph.duration) if g is not None else np.zeros(n)
                ts.append(t)
                fs.append(f)
            out[(foot, axis)] = (_join(ts), _join(fs))
    return out


def _grf_nodes(plan: Plan, foot: str, axis: str) -> tuple[np.ndarray, np.ndarray]:
    ts, fs = [], []
    for ph in plan.phases:
        g = ph.grf.get(foot)
        if g is None or not len(ph.node_t):
            continue
        tau = np.clip(ph.node_t - ph.t_start, 0.0, ph.duration)
        ts.append(ph.node_t)
        fs.append(np.atleast_1d(bezier.evaluate(getattr(g, axis), tau, ph.duration)))
    return (np.concatenate(ts), np.concatenate(fs)) if ts else (np.zeros(0), np.zeros(0))


def com_closed_form(plan: Plan, mass: float | None = None, gravity: float | None = None,
                    n: int = SAMPLES_PER_PHASE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form CoM from the GRFs (:meth:`bezier_leap.plan.Plan.com_curves`, each phase from its
    first node): (t [s], x [m], z [m]), ``n`` samples per phase including both ends, one NaN
    between phases."""
    m, g = _mass_gravity() if mass is None or gravity is None else (mass, gravity)
    ts, xs, zs = [], [], []
    for k, ph in enumerate(plan.phases):
        c = plan.com_curves(k, m, g, from_grfs=True)
        tau, t = _phase_times(ph, n)
        ts.append(t)
        xs.append(bezier.evaluate(c["rx"], tau, ph.duration))
        zs.append(bezier.evaluate(c["rz"], tau, ph.duration))
    return _join(ts), _join(xs), _join(zs)


def swing_curves(plan: Plan, n: int = SAMPLES_PER_PHASE) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Swing-joint Bézier curves: joint -> (t [s], q [rad]) over the phases where it swings,
    NaN elsewhere (one NaN between phases)."""
    out = {}
    for j in JOINT_NAMES:
        ts, qs, any_swing = [], [], False
        for ph in plan.phases:
            tau, t = _phase_times(ph, n)
            c = ph.swing.get(j)
            ts.append(t)
            if c is None:
                qs.append(np.full(n, np.nan))
            else:
                any_swing = True
                qs.append(bezier.evaluate(c, tau, ph.duration))
        if any_swing:
            out[j] = (_join(ts), _join(qs))
    return out


def _nodes(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """All node times [s] and states (N, 7)."""
    ts = [ph.node_t for ph in plan.phases if len(ph.node_t)]
    qs = [ph.node_q for ph in plan.phases if len(ph.node_t)]
    return (np.concatenate(ts), np.concatenate(qs)) if ts else (np.zeros(0), np.zeros((0, 7)))


def _boundaries(plan: Plan) -> list[float]:
    return [float(ph.t_start) for ph in plan.phases] + [float(plan.duration)]


# --------------------------------------------------------------------------------------------
# executed data from a bag


@dataclass
class Executed:
    """Executed data from a bag, on plan time [s] (0 = plan start)."""

    plan: Plan | None = None
    time_source: str = ""             # "header stamps" or "receive times"
    t0_ns: int | None = None          # plan start [ns] in that time source
    gt_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gt_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    gt_grf: dict[str, np.ndarray] = field(default_factory=dict)   # foot -> (N, 2) [N]
    gt_contact: dict[str, np.ndarray] = field(default_factory=dict)
    js_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    js_q: dict[str, np.ndarray] = field(default_factory=dict)     # angle name -> [rad]
    cmd_t_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    cs_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cs_p99_us: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cs_max_us: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cs_rate_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))
    notes: list[str] = field(default_factory=list)


def _stamp(msg: Any) -> int:
    h = getattr(msg, "header", None)
    if h is None:
        return 0
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


#: executed data drawn around the plan [s]
WINDOW_BEFORE_S = 0.2
WINDOW_AFTER_S = 1.5


def load_executed(path: str | os.PathLike[str]) -> Executed:
    """Read the plan and the executed data from a bag. Raises BagError for unreadable bags."""
    wanted = [topics.PLAN_TOPIC, topics.GROUND_TRUTH, topics.JOINT_STATES, topics.CONTROLLER_STATE,
              topics.JOINT_COMMAND]
    raw: dict[str, list[tuple[int, int, Any]]] = {t: [] for t in wanted}  # topic -> (log ns, header ns, msg)
    for m in read_bag(path, topics=wanted):
        raw[m.topic].append((m.stamp_ns, _stamp(m.msg), m.msg))
    ex = Executed()
    # one clock for everything: header stamps if every topic with data carries them, else receive
    # times. Simulated time starts at 0, so a zero stamp is valid; a topic whose stamps are all
    # zero has none.
    data_topics = [t for t in wanted[1:] if raw[t]]
    use_header = bool(data_topics) and all(any(h > 0 for _, h, _ in raw[t]) for t in data_topics)
    ex.time_source = "header stamps" if use_header else "receive times"

    def when(item: tuple[int, int, Any]) -> int:
        return item[1] if use_header else item[0]

    # plan start: the first ControllerState in mode "running" says how far into the plan it is
    running = [it for it in raw[topics.CONTROLLER_STATE] if str(it[2].mode) == "running"]
    run_start_log: int | None = None
    if running:
        first = running[0]
        run_start_log = first[0]
        ex.t0_ns = when(first) - int(round(float(first[2].plan_time) * 1e9))
    else:
        starts = [when(raw[t][0]) for t in (topics.GROUND_TRUTH, topics.JOINT_STATES) if raw[t]]
        if starts:
            ex.t0_ns = min(starts)
            ex.notes.append("no ControllerState in mode 'running': time 0 is the first executed sample")
    # the plan: the last one received before the run started (else the last one); receive times
    # are comparable across topics whatever the time base
    trajs = raw[topics.PLAN_TOPIC]
    if trajs:
        before = [it for it in trajs if run_start_log is None or it[0] <= run_start_log]
        chosen = (before or trajs)[-1]
        try:
            ex.plan = plan_from_msg(chosen[2])
        except PlanError as exc:
            ex.notes.append(f"the recorded plan is invalid ({exc}); drawing executed data only")
        if len(trajs) > 1:
            ex.notes.append(f"{len(trajs)} plans in the bag; drawing the last one received before the run")
    else:
        ex.notes.append(f"no {topics.PLAN_TOPIC} message in the bag: executed data only")
    t0 = ex.t0_ns or 0
    if ex.plan is not None and ex.t0_ns is not None:
        # draw the run around the plan: from just before its start to a while after its end
        lo, hi = t0 - int(WINDOW_BEFORE_S * 1e9), t0 + int((ex.plan.duration + WINDOW_AFTER_S) * 1e9)
        for t in wanted[1:]:
            raw[t] = [it for it in raw[t] if lo <= when(it) <= hi]

    def rel(items: list) -> np.ndarray:
        return (np.array([when(it) for it in items], dtype=np.int64) - t0) * 1e-9

    gt = raw[topics.GROUND_TRUTH]
    if gt:
        ex.gt_t = rel(gt)
        ex.gt_q = np.array([list(it[2].q) for it in gt], dtype=float).reshape(len(gt), 7)
        ex.gt_grf = {"front": np.array([list(it[2].grf_front) for it in gt], float).reshape(-1, 2),
                     "hind": np.array([list(it[2].grf_hind) for it in gt], float).reshape(-1, 2)}
        ex.gt_contact = {"front": np.array([bool(it[2].contact_front) for it in gt]),
                         "hind": np.array([bool(it[2].contact_hind) for it in gt])}
    js = raw[topics.JOINT_STATES]
    if js:
        ex.js_t = rel(js)
        # JointState names -> plan angle names, by the documented order of topics.JOINT_STATE_NAMES
        # (torso x, z, pitch, then q_F1, q_F2, q_H1, q_H2); plain q_* names are accepted too
        names = {topics.JOINT_STATE_NAMES[2]: "q_tor", **dict(zip(topics.JOINT_STATE_NAMES[3:], JOINT_NAMES)),
                 "q_tor": "q_tor", **{j: j for j in JOINT_NAMES}}
        cols: dict[str, list[float]] = {v: [] for v in ANGLE_NAMES}
        for _, _, msg in js:
            row = dict.fromkeys(ANGLE_NAMES, np.nan)
            for i, n in enumerate(msg.name):
                dst = names.get(n)
                if dst is not None and i < len(msg.position):
                    row[dst] = float(msg.position[i])
            for k, v in row.items():
                cols[k].append(v)
        ex.js_q = {k: np.array(v) for k, v in cols.items()}
    cmd = raw[topics.JOINT_COMMAND]
    if cmd:
        ex.cmd_t_ns = np.array([when(it) for it in cmd], dtype=np.int64)
    cs = raw[topics.CONTROLLER_STATE]
    if cs:
        ex.cs_t = rel(cs)
        ex.cs_p99_us = np.array([float(it[2].period_p99_us) for it in cs])
        ex.cs_max_us = np.array([float(it[2].period_max_us) for it in cs])
        ex.cs_rate_hz = np.array([float(it[2].rate_hz_mean) for it in cs])
    return ex


# --------------------------------------------------------------------------------------------
# drawing


def _figure(rows: int, cols: int, size: tuple[float, float], sharex: bool = True) -> tuple[Any, Any]:
    # matplotlib is heavy: imported when a figure is drawn, not when the plan/bag data is loaded
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=sharex)
    return fig, axes


def _mark_phases(ax: Any, plan: Plan | None, label: bool) -> None:
    if plan is None:
        return
    for b in _boundaries(plan):
        ax.axvline(b, color="0.5", linestyle=":", linewidth=0.9, zorder=0)
    if label:
        for ph in plan.phases:
            ax.text(ph.t_start + ph.duration / 2, 1.01, PHASE_LABEL.get(ph.type, ph.type), ha="center",
                    va="bottom", fontsize=7.5, color="0.35", transform=ax.get_xaxis_transform())


def _draw(ax: Any, data: PlotData, key: str, s: Series, **style: Any) -> None:
    data.series[key] = s
    if s.kind == "markers":
        ax.plot(s.x, s.y, linestyle="none", marker=style.pop("marker", "o"), markersize=style.pop("ms", 4),
                label=s.label, **style)
    else:
        ax.plot(s.x, s.y, label=s.label, **style)


def _save(fig: Any, out_dir: Path, name: str) -> Path:
    path = out_dir / f"{name}.png"
    fig.savefig(path)
    return path


PLANNED = dict(color="tab:blue", linewidth=1.8)
EXECUTED = dict(color="tab:orange", linewidth=1.1, alpha=0.9)
NODE = dict(color="tab:blue", marker="o", ms=4, markerfacecolor="white")


def _grf_figure(plan: Plan | None, ex: Executed | None, out_dir: Path, title: str) -> PlotData:
    fig, axes = _figure(2, 2, (11.0, 6.5))
    data = PlotData("grf", out_dir / "grf.png", title, boundaries=_boundaries(plan) if plan else [])
    curves = grf_curves(plan) if plan else {}
    for c, foot in enumerate(FEET):
        for r, axis in enumerate(AXES):
            ax = axes[r][c]
            panel = f"{foot} {axis}"
            if plan is not None:
                t, f = curves[(foot, axis)]
                _draw(ax, data, f"{panel}/planned", Series(t, f, "planned (Bézier)"), **PLANNED)
                nt, nf = _grf_nodes(plan, foot, axis)
                if len(nt):
                    _draw(ax, data, f"{panel}/nodes", Series(nt, nf, "plan nodes", "markers"), **NODE)
            if ex is not None and len(ex.gt_t):
                f_ex = ex.gt_grf[foot][:, r]
                _draw(ax, data, f"{panel}/executed", Series(ex.gt_t, f_ex, "simulated contact force"), **EXECUTED)
            _mark_phases(ax, plan, label=(r == 0))
            ax.set_title(f"{foot} foot, {'horizontal' if axis == 'fx' else 'vertical'} GRF {axis}", fontsize=10,
                         pad=14 if r == 0 else 4)
            ax.set_ylabel(f"{axis} [N]")
            ax.grid(True, alpha=0.3)
            if r == 1:
                ax.set_xlabel("plan time t [s]")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=12)
    data.path = _save(fig, out_dir, "grf")
    return data


def _com_figure(plan: Plan | None, ex: Executed | None, out_dir: Path, title: str) -> PlotData:
    fig, axes = _figure(2, 1, (10.0, 6.5))
    data = PlotData("com", out_dir / "com.png", title, boundaries=_boundaries(plan) if plan else [])
    if plan is not None:
        t, x, z = com_closed_form(plan)
        nt, nq = _nodes(plan)
    for r, (_name, unit_name) in enumerate((("x", "x_com"), ("z", "z_com"))):
        ax = axes[r][0]
        if plan is not None:
            _draw(ax, data, f"{unit_name}/closed_form", Series(t, x if r == 0 else z, "planned, closed form from GRFs"),
                  **PLANNED)
            if len(nt):
                _draw(ax, data, f"{unit_name}/nodes", Series(nt, nq[:, r], "plan nodes", "markers"), **NODE)
        if ex is not None and len(ex.gt_t):
            _draw(ax, data, f"{unit_name}/executed", Series(ex.gt_t, ex.gt_q[:, r], "executed (ground truth)"),
                  **EXECUTED)
        _mark_phases(ax, plan, label=(r == 0))
        ax.set_ylabel(f"{unit_name} [m]")
        ax.set_title(f"CoM {'forward position' if r == 0 else 'height'} {unit_name}", fontsize=10,
                     pad=14 if r == 0 else 4)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    axes[1][0].set_xlabel("plan time t [s]")
    fig.suptitle(title, fontsize=12)
    data.path = _save(fig, out_dir, "com")
    return data


def _angles_figure(plan: Plan | None, ex: Executed | None, out_dir: Path, title: str) -> PlotData:
    fig, axes = _figure(len(ANGLE_NAMES), 1, (10.0, 11.0))
    data = PlotData("angles", out_dir / "angles.png", title, boundaries=_boundaries(plan) if plan else [])
    swing = swing_curves(plan) if plan else {}
    nt, nq = _nodes(plan) if plan else (np.zeros(0), np.zeros((0, 7)))
    desc = {"q_tor": "torso angle", "q_F1": "front hip", "q_F2": "front knee", "q_H1": "hind hip",
            "q_H2": "hind knee"}
    for r, name in enumerate(ANGLE_NAMES):
        ax = axes[r][0]
        col = 2 + r
        if len(nt):
            _draw(ax, data, f"{name}/nodes", Series(nt, nq[:, col], "plan nodes", "markers"), **NODE)
            for ph in plan.phases:  # thin guide through each phase's nodes (not across boundaries)
                if len(ph.node_t) > 1:
                    ax.plot(ph.node_t, ph.node_q[:, col], color="tab:blue", linewidth=0.7, linestyle="--",
                            alpha=0.6)
        if name in swing:
            st, sq = swing[name]
            _draw(ax, data, f"{name}/swing", Series(st, sq, "planned swing (Bézier)"), color="tab:green",
                  linewidth=1.8)
        if ex is not None:
            if name in ex.js_q and len(ex.js_t):
                _draw(ax, data, f"{name}/executed", Series(ex.js_t, ex.js_q[name], "executed (joint_states)"),
                      **EXECUTED)
            elif len(ex.gt_t):
                _draw(ax, data, f"{name}/executed", Series(ex.gt_t, ex.gt_q[:, col], "executed (ground truth)"),
                      **EXECUTED)
        _mark_phases(ax, plan, label=(r == 0))
        ax.set_ylabel(f"{name} [rad]")
        ax.set_title(desc[name], fontsize=9.5, pad=14 if r == 0 else 3)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7.5, loc="best")
    axes[-1][0].set_xlabel("plan time t [s]")
    fig.suptitle(title, fontsize=12)
    data.path = _save(fig, out_dir, "angles")
    return data


def _controller_figure(ex: Executed, out_dir: Path, title: str) -> PlotData | None:
    have_ticks = len(ex.cmd_t_ns) >= 10
    have_windows = len(ex.cs_t) >= 1
    if not (have_ticks or have_windows):
        return None
    fig, axes = _figure(1, 2 if have_ticks and have_windows else 1, (11.0, 4.2), sharex=False)
    fig_axes = list(axes[0])
    data = PlotData("controller", out_dir / "controller.png", title)
    if have_ticks:
        ax = fig_axes.pop(0)
        periods = np.diff(np.sort(ex.cmd_t_ns)) * 1e-3  # [µs]
        edges = np.linspace(0.0, max(float(np.percentile(periods, 99.9)) * 1.2, 1.0), 80)
        clipped = np.clip(periods, edges[0], edges[-1])
        counts, edges = np.histogram(clipped, bins=edges)
        data.series["period/hist"] = Series(edges, counts.astype(float), "tick periods", "hist")
        data.series["period/values"] = Series(np.arange(len(periods), dtype=float), periods, "tick period [µs]")
        ax.stairs(counts, edges, fill=True, color="tab:blue", alpha=0.7,
                  label=f"p50 {np.percentile(periods, 50):.0f} µs, p99 {np.percentile(periods, 99):.0f} µs, "
                        f"max {periods.max():.0f} µs (last bin: ≥)")
        ax.set_yscale("log")
        ax.set_xlabel(f"period between joint commands [µs] ({ex.time_source})")
        ax.set_ylabel("ticks")
        ax.set_title(f"controller tick period, {len(periods) + 1} commands", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    if have_windows:
        ax = fig_axes.pop(0)
        _draw(ax, data, "window/p99", Series(ex.cs_t, ex.cs_p99_us, "p99 period per window"), color="tab:blue")
        _draw(ax, data, "window/max", Series(ex.cs_t, ex.cs_max_us, "max period per window"), color="tab:red",
              linewidth=0.9)
        ax.set_xlabel("plan time t [s]")
        ax.set_ylabel("period [µs]")
        ax.set_title("controller period statistics (/controller/state windows)", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=12)
    data.path = _save(fig, out_dir, "controller")
    return data


def _prepare_out(out_dir: str | os.PathLike[str]) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PlotError(f"cannot create output directory {out}: {exc.strerror}") from None
    if not os.access(out, os.W_OK):
        raise PlotError(f"output directory {out} is not writable")
    return out


def plot_plan(plan: Plan, out_dir: str | os.PathLike[str]) -> dict[str, PlotData]:
    """Write grf.png, com.png, angles.png for a plan; return the plotted data."""
    plan.validate()
    out = _prepare_out(out_dir)
    title = f"plan '{plan.task}' ({plan.duration:.3f} s, {len(plan.phases)} phases)"
    figs = {"grf": _grf_figure(plan, None, out, f"{title}: ground reaction forces"),
            "com": _com_figure(plan, None, out, f"{title}: centre of mass"),
            "angles": _angles_figure(plan, None, out, f"{title}: torso and joint angles")}
    m, g = _mass_gravity()
    figs["com"].notes.append(f"closed-form CoM with m = {m:.6f} kg, g = {g} m/s²")
    return figs


def plot_bag(path: str | os.PathLike[str], out_dir: str | os.PathLike[str]) -> dict[str, PlotData]:
    """Write plan-vs-executed figures (grf, com, angles, controller) for a bag."""
    ex = load_executed(path)
    have_exec = len(ex.gt_t) or len(ex.js_t) or len(ex.cs_t) or len(ex.cmd_t_ns)
    if ex.plan is None and not have_exec:
        raise PlotError(f"{path}: the bag has none of {topics.PLAN_TOPIC}, {topics.GROUND_TRUTH}, "
                        f"{topics.JOINT_STATES}, {topics.CONTROLLER_STATE}, {topics.JOINT_COMMAND}: nothing to plot")
    out = _prepare_out(out_dir)
    name = Path(path).name
    task = f"'{ex.plan.task}'" if ex.plan else "(no plan)"
    base = f"run {name}, plan {task}: planned vs executed"
    figs = {"grf": _grf_figure(ex.plan, ex, out, f"{base} GRF"),
            "com": _com_figure(ex.plan, ex, out, f"{base} CoM"),
            "angles": _angles_figure(ex.plan, ex, out, f"{base} angles")}
    ctl = _controller_figure(ex, out, f"run {name}: controller timing")
    if ctl is not None:
        figs["controller"] = ctl
    for d in figs.values():
        d.notes += ex.notes + [f"time base: {ex.time_source}"]
    return figs


def plot_path(path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None) -> dict[str, PlotData]:
    """Plot a plan file (JSON) or a bag (directory or .mcap), deciding by content.

    Raises PlotError / BagError / PlanError with a message naming the file."""
    p = Path(path)
    if not p.exists():
        raise PlotError(f"no such file or directory: {p}")
    default_out = (p if p.is_dir() else p.with_suffix("")).with_name(
        (p.name if p.is_dir() else p.stem) + "_plots")
    out = Path(out_dir) if out_dir is not None else default_out
    if p.is_dir():
        return plot_bag(p, out)
    try:
        with open(p, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise PlotError(f"cannot read {p}: {exc.strerror}") from None
    if head == MAGIC or p.suffix == ".mcap":
        return plot_bag(p, out)
    try:
        plan = Plan.load(p)
    except PlanError as exc:
        raise PlotError(f"{p} is neither a bag nor a valid plan file: {exc}") from None
    return plot_plan(plan, out)
