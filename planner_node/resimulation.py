"""High-accuracy full-body re-simulation of a plan (paper §3.2, Fig. 5–7, Table 4).

The plan's own controls — each stance foot's GRF and the swing joints' accelerations (GRF drive,
every formulation), or joint torques (torque drive, :class:`Segment` with ``tau``) — drive the
constrained full-body dynamics from the plan's initial state, integrated with scipy's DOP853 at
``rtol`` 1e-10 or tighter, one integration per plan phase, with the inelastic impact map at a
touchdown. :func:`resimulate` compares the result with the plan (CoM height, torso angle) and
computes the cost of transport (eq. 37). The system solved, what drives each formulation and how
the errors are measured: ``docs/reproduce.md`` ("The re-simulation").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from bezier_leap import bezier
from bezier_leap.model import LEG_JOINTS, PlanarModel, default_model
from bezier_leap.plan import Plan
from planner_node.formulation.transcription import JOINT_INDEX
from planner_node.selfcheck import cost_of_transport

RTOL = 1e-10
ATOL = 1e-12
_FOOT_SLOT = {"hind": 0, "front": 2}  # position of a foot's (F_x, F_z) in the 4-vector of forces


@dataclass
class Segment:
    """One interval of constant contact set. Local time ``s ∈ [0, duration]``.

    GRF drive: ``grf(s) -> {foot: (F_x, F_z)}`` for the feet in contact and
    ``swing_ddq(s) -> {q index: q̈}`` for the joints not in contact. Torque drive:
    ``tau(s) -> (4,)`` instead (contact forces then follow from the dynamics).
    ``impact``: apply the inelastic impact map of ``feet`` at the segment start.
    """

    duration: float
    feet: tuple[str, ...]
    grf: Callable[[float], dict[str, Sequence[float]]] | None = None
    swing_ddq: Callable[[float], dict[int, float]] | None = None
    tau: Callable[[float], np.ndarray] | None = None
    impact: bool = False
    n_eval: int = 50
    com_impulse: Sequence[float] | None = None  # Σ impulse [N s] for the CoM-only continuation


@dataclass
class SimResult:
    """Samples of a re-simulation. After a divergence (``diverged_at_s``) the full-body state is
    NaN and only the CoM (``q[:, 0:2]``, ``dq[:, 0:2]``) continues, by the CoM rows of the EoM
    (``m r̈ = ΣF − m g``, exact for any internal motion while the feet hold); ``full_body`` marks
    the samples of the full-body integration."""

    t: np.ndarray  # (n,) absolute [s]
    q: np.ndarray  # (n, 7)
    dq: np.ndarray  # (n, 7)
    tau: np.ndarray  # (n, 4) joint torques [N m]
    forces: np.ndarray  # (n, 4) GRFs (hind fx, fz, front fx, fz) [N] (prescribed or resulting)
    positive_work: np.ndarray  # (n,) cumulative ∫ Σ max(τ q̇, 0) dt [J]
    segment: np.ndarray  # (n,) index of the segment each sample belongs to
    full_body: np.ndarray  # (n,) bool: sample from the full-body integration
    max_foot_drift_m: float = 0.0  # stance feet away from their contact points
    max_contact_velocity: float = 0.0
    min_dynamics_sv: float = float("inf")  # smallest singular value of [A_G; J_stance; E_swing]
    max_joint_velocity: float = 0.0  # [rad/s] over the full-body samples
    n_rhs: int = 0
    diverged_at_s: float | None = None  # the full-body integration stopped here (singular dynamics)
    left_joint_range_at_s: float | None = None  # first sample with a joint outside its range
    message: str = ""


class _Dynamics:
    """CasADi functions ``[q; q̇; F(4); a(4)] -> [q̈; τ]`` per contact set (the 11×11 system of
    ``docs/reproduce.md``, solved symbolically once per set)."""

    def __init__(self, model: PlanarModel):
        self.model = model
        self._fns: dict[tuple[str, ...], ca.Function] = {}
        q, dq = ca.SX.sym("q", 7), ca.SX.sym("dq", 7)
        outs = []
        for f in ("hind", "front"):
            outs += [model.foot_position(q, f), ca.mtimes(model.foot_jacobian(q, f), dq)]
        outs.append(ca.vertcat(model.centroidal_matrix(q), model.foot_jacobian(q, "hind"),
                               model.foot_jacobian(q, "front")))
        #: (q, dq) -> hind foot, hind foot velocity, front foot, front foot velocity, [A_G; J_h; J_f]
        self.diag = ca.Function("resim_diag", [q, dq], outs)

    def fn(self, feet: tuple[str, ...]) -> ca.Function:
        feet = tuple(f for f in ("hind", "front") if f in feet)
        if feet not in self._fns:
            model = self.model
            x = ca.SX.sym("x", 22)
            q, dq, F, a = x[0:7], x[7:14], x[14:18], x[18:22]
            D, h, Jf, Jh, Jdf, Jdh = model.functions["dynamics_terms"](q, dq)
            J = {"front": Jf, "hind": Jh}
            Jd = {"front": Jdf, "hind": Jdh}
            gen = -h
            for f in feet:
                gen = gen + ca.mtimes(J[f].T, F[_FOOT_SLOT[f]:_FOOT_SLOT[f] + 2])
            rows, rhs = [ca.horzcat(D, -ca.DM(model.S.T))], [gen]
            for f in feet:
                rows.append(ca.horzcat(J[f], ca.SX.zeros(2, 4)))
                rhs.append(-Jd[f])
            swing = [i for i in range(3, 7) if not any(i in LEG_JOINTS[f] for f in feet)]
            for i in swing:
                e = ca.SX.zeros(1, 11)
                e[0, i] = 1.0
                rows.append(e)
                rhs.append(a[i - 3])
            K = ca.vertcat(*rows)
            sol = ca.solve(K, ca.vertcat(*rhs))
            self._fns[feet] = ca.Function("resim_" + "_".join(feet or ("aerial",)), [x], [sol])
        return self._fns[feet]


_DYN: dict[int, _Dynamics] = {}


def _dynamics(model: PlanarModel) -> _Dynamics:
    d = _DYN.get(id(model))
    if d is None or d.model is not model:
        d = _DYN[id(model)] = _Dynamics(model)
    return d


def dynamics_sv(model: PlanarModel, q: np.ndarray, feet: Sequence[str]) -> float:
    """Smallest singular value of ``W = [A_G; J_stance; E_swing]`` (7×7). The GRF-driven system is
    solvable iff W is regular (the joint rows of the EoM only define τ); near σ_min = 0 the
    prescribed GRFs need unbounded joint accelerations."""
    rows = [model.centroidal_matrix_np(q)]
    for f in feet:
        rows.append(model.foot_jacobian_np(q, f))
    return _sigma_min_with_swing_rows(rows, feet)


def _sigma_min_with_swing_rows(rows: list[np.ndarray], feet: Sequence[str]) -> float:
    """σ_min of ``rows`` (A_G and the stance Jacobians) stacked with ``E_swing``: a unit row per
    joint of a leg not in ``feet``."""
    for i in range(3, 7):
        if not any(i in LEG_JOINTS[f] for f in feet):
            e = np.zeros((1, 7))
            e[0, i] = 1.0
            rows.append(e)
    return float(np.linalg.svd(np.vstack(rows), compute_uv=False)[-1])


def simulate(model: PlanarModel, q0: np.ndarray, dq0: np.ndarray, segments: Sequence[Segment],
             rtol: float = RTOL, atol: float = ATOL) -> SimResult:
    """Integrate the constrained full-body dynamics through ``segments`` from ``(q0, dq0)``.

    If the integration fails (the GRF-driven dynamics become singular: the step size collapses),
    the result records ``diverged_at_s`` and, for GRF-driven segments, continues the CoM alone
    (see :class:`SimResult`); a touchdown after that applies ``Segment.com_impulse``."""
    if rtol > 1e-10:
        raise ValueError(f"rtol {rtol} is not high accuracy (need <= 1e-10)")
    dyn = _dynamics(model)
    m, g = model.mass, model.gravity
    y = np.r_[np.asarray(q0, float), np.asarray(dq0, float), 0.0]
    t0 = 0.0
    ts, qs, dqs, taus, forces, works, segs, fb = [], [], [], [], [], [], [], []
    drift = cvel = vmax = 0.0
    sv = float("inf")
    n_rhs = 0
    diverged: float | None = None
    message = ""
    com_state: np.ndarray | None = None  # (r, v) once the full-body integration has stopped
    left_range: float | None = None
    p = model.params
    lo = np.array([p.hip_range[0], p.knee_range[0], p.hip_range[0], p.knee_range[0]])
    hi = np.array([p.hip_range[1], p.knee_range[1], p.hip_range[1], p.knee_range[1]])
    for si, seg in enumerate(segments):
        feet = tuple(seg.feet)
        s_eval = np.linspace(0.0, seg.duration, max(2, seg.n_eval))
        grf_forces = _force_vector(seg)
        if com_state is not None:
            if seg.tau is not None:
                break  # torque drive: nothing is known after a divergence
            if seg.impact and seg.com_impulse is not None:
                com_state[2:4] += np.asarray(seg.com_impulse, float) / m
            com_state = _com_only(seg, grf_forces, com_state, s_eval, t0, si, m, g, ts, qs, dqs, taus, forces,
                                  works, segs, fb, rtol, atol)
            t0 += seg.duration
            continue
        if seg.impact and feet:
            dq_plus, _ = model.impact_map_np(y[0:7], y[7:14], feet)
            y = np.r_[y[0:7], dq_plus, y[14]]
        anchors = {f: model.foot_position_np(y[0:7], f) for f in feet}
        counter = [0]
        if seg.tau is None:
            fn = dyn.fn(feet)

            def accel(s, yy, fn=fn, grf_forces=grf_forces, seg=seg, counter=counter):
                counter[0] += 1
                F = grf_forces(s)
                a = np.zeros(4)
                if seg.swing_ddq is not None:
                    for i, v in seg.swing_ddq(s).items():
                        a[i - 3] = v
                out = np.asarray(fn(np.r_[yy[0:14], F, a])).ravel()
                return out[0:7], out[7:11], F
        else:
            tau_fn = seg.tau

            def accel(s, yy, tau_fn=tau_fn, feet=feet, counter=counter):
                counter[0] += 1
                tau = np.asarray(tau_fn(s), float)
                ddq, fc = model.forward_dynamics_np(yy[0:7], yy[7:14], tau, feet)
                F = np.zeros(4)
                for f, v in fc.items():
                    F[_FOOT_SLOT[f]:_FOOT_SLOT[f] + 2] = v
                return ddq, tau, F

        def rhs(s, yy, accel=accel):
            ddq, tau, _ = accel(s, yy)
            power = float(np.sum(np.maximum(tau * yy[10:14], 0.0)))
            return np.r_[yy[7:14], ddq, power]

        with np.errstate(all="ignore"):
            sol = solve_ivp(rhs, (0.0, seg.duration), y, method="DOP853", t_eval=s_eval, rtol=rtol, atol=atol)
        n_rhs += counter[0]
        good = [j for j in range(len(sol.t)) if np.all(np.isfinite(sol.y[:, j]))]
        for j in good:
            s, yy = sol.t[j], sol.y[:, j]
            _, tau, F = accel(s, yy)
            ts.append(t0 + s)
            qs.append(yy[0:7])
            dqs.append(yy[7:14])
            taus.append(tau)
            forces.append(F)
            works.append(yy[14])
            segs.append(si)
            fb.append(True)
            vmax = max(vmax, float(np.abs(yy[10:14]).max()))
            ph_, vh_, pf_, vf_, W = (np.asarray(v) for v in dyn.diag(yy[0:7], yy[7:14]))
            pos = {"hind": ph_.ravel(), "front": pf_.ravel()}
            vel = {"hind": vh_.ravel(), "front": vf_.ravel()}
            sv = min(sv, _w_sv(W, feet))
            for f in feet:
                drift = max(drift, float(np.linalg.norm(pos[f] - anchors[f])))
                cvel = max(cvel, float(np.abs(vel[f]).max()))
            if left_range is None and (np.any(yy[3:7] < lo - 1e-6) or np.any(yy[3:7] > hi + 1e-6)):
                left_range = t0 + s
        if not sol.success or len(good) < len(s_eval):
            # the last accepted state before the failure (DOP853 stops where the step collapses)
            last = sol.y[:, good[-1]] if good else y
            s_last = sol.t[good[-1]] if good else 0.0
            diverged = t0 + s_last
            message = (f"full-body re-simulation diverged in segment {si} after t = {t0 + s_last:.4f} s "
                       f"({sol.message.strip()})")
            if seg.tau is not None:
                break
            com_state = np.r_[last[0:2], last[7:9]]
            rest = s_eval[s_eval > s_last + 1e-12]
            if rest.size:
                com_state = _com_only(seg, grf_forces, com_state, np.r_[s_last, rest], t0, si, m, g, ts, qs, dqs,
                                      taus, forces, works, segs, fb, rtol, atol, skip_first=True)
            t0 += seg.duration
            continue
        y = sol.y[:, -1].copy()
        t0 += seg.duration
    return SimResult(t=np.array(ts), q=np.array(qs), dq=np.array(dqs), tau=np.array(taus),
                     forces=np.array(forces), positive_work=np.array(works), segment=np.array(segs),
                     full_body=np.array(fb, dtype=bool), max_foot_drift_m=drift, max_contact_velocity=cvel,
                     min_dynamics_sv=sv, max_joint_velocity=vmax, n_rhs=n_rhs, diverged_at_s=diverged,
                     left_joint_range_at_s=left_range, message=message)


def _w_sv(W: np.ndarray, feet: Sequence[str]) -> float:
    """σ_min of [A_G; J_stance; E_swing] from the stacked [A_G; J_hind; J_front] (see dynamics_sv)."""
    rows = [W[0:3]]
    if "hind" in feet:
        rows.append(W[3:5])
    if "front" in feet:
        rows.append(W[5:7])
    return _sigma_min_with_swing_rows(rows, feet)


def _force_vector(seg: Segment) -> Callable[[float], np.ndarray]:
    def F(s):
        out = np.zeros(4)
        if seg.grf is not None:
            for f, v in seg.grf(s).items():
                out[_FOOT_SLOT[f]:_FOOT_SLOT[f] + 2] = v
        return out
    return F


def _com_only(seg, grf_forces, state, s_eval, t0, si, m, g, ts, qs, dqs, taus, forces, works, segs, fb,
              rtol, atol, skip_first=False):
    """Continue the CoM alone (r̈ = ΣF/m − g) through a segment; append NaN body samples."""
    def rhs(s, y):
        F = grf_forces(s)
        return [y[2], y[3], (F[0] + F[2]) / m, (F[1] + F[3]) / m - g]

    s0 = float(s_eval[0])
    sol = solve_ivp(rhs, (s0, seg.duration), state, method="DOP853", t_eval=s_eval, rtol=rtol, atol=atol)
    for j in range(1 if skip_first else 0, len(sol.t)):
        q = np.full(7, np.nan)
        dq = np.full(7, np.nan)
        q[0:2], dq[0:2] = sol.y[0:2, j], sol.y[2:4, j]
        ts.append(t0 + sol.t[j])
        qs.append(q)
        dqs.append(dq)
        taus.append(np.full(4, np.nan))
        forces.append(grf_forces(sol.t[j]))
        works.append(np.nan)
        segs.append(si)
        fb.append(False)
    # integrate to the segment end even if the last t_eval point is earlier
    end = solve_ivp(rhs, (s0, seg.duration), state, method="DOP853", rtol=rtol, atol=atol)
    return end.y[:, -1].copy()


# --------------------------------------------------------------------------------------------
# plans


def plan_formulation(plan: Plan) -> str:
    """The formulation that produced a plan (report extra, else the task spec; default proposed)."""
    f = plan.report.extra.get("formulation") if plan.report else None
    if not f:
        f = plan.extra.get("task_spec", {}).get("formulation", "proposed")
    return f


def plan_segments(plan: Plan, grf_interpolation: str = "plan", points: int = 2000) -> list[Segment]:
    """The plan's phases as re-simulation segments, driven by the plan's own controls (module
    docstring). ``points``: approximate number of output samples over the whole plan."""
    if grf_interpolation not in ("plan", "linear"):
        raise ValueError(f"grf_interpolation: expected 'plan' or 'linear', got {grf_interpolation!r}")
    segs = []
    prev_feet: tuple[str, ...] | None = None
    total = plan.duration
    for ph in plan.phases:
        feet = ph.stance_feet
        impact = prev_feet is not None and any(f not in prev_feet for f in feet)
        T = ph.duration
        n_eval = max(3, int(math.ceil(points * T / total)) + 1)
        curves = {f: (bezier.BezierCurve(g.fx, T), bezier.BezierCurve(g.fz, T)) for f, g in ph.grf.items()}
        nxt = ph.extra.get("grf_next")
        if grf_interpolation == "linear" and nxt is not None:
            F0 = {f: (g.fx[0], g.fz[0]) for f, g in ph.grf.items()}

            def grf(s, F0=F0, nxt=nxt, T=T):
                w = s / T
                return {f: ((1 - w) * F0[f][0] + w * nxt[f][0], (1 - w) * F0[f][1] + w * nxt[f][1]) for f in F0}
        else:
            def grf(s, curves=curves):
                return {f: (cx(s), cz(s)) for f, (cx, cz) in curves.items()}
        if "swing_ddq" in ph.extra:  # a reference: constant accelerations of the node interval
            const = {JOINT_INDEX[j]: float(v) for j, v in ph.extra["swing_ddq"].items()}

            def swing_ddq(s, const=const):
                return const
        else:
            dd = {JOINT_INDEX[j]: bezier.BezierCurve(bezier.derivative(bezier.derivative(c, T), T), T)
                  for j, c in ph.swing.items()}

            def swing_ddq(s, dd=dd):
                return {i: c(s) for i, c in dd.items()}
        imp = ph.extra.get("impulse")
        com_impulse = np.sum([np.asarray(v, float) for v in imp.values()], axis=0) if imp else None
        segs.append(Segment(duration=T, feet=feet, grf=grf, swing_ddq=swing_ddq, impact=impact, n_eval=n_eval,
                            com_impulse=com_impulse))
        prev_feet = feet
    return segs


@dataclass
class Resimulation:
    """A plan re-simulated: time series, errors against the plan, cost of transport.

    ``com_z_err`` covers the whole plan (after a divergence the CoM continues by its own rows,
    :class:`SimResult`); ``torso_err`` is NaN after a divergence and the maxima are over the
    finite samples; ``cot`` is NaN if the full-body integration did not complete (the work of the
    part simulated is in ``positive_work_j``)."""

    formulation: str
    t: np.ndarray
    com_z_sim: np.ndarray
    com_z_plan: np.ndarray
    torso_sim: np.ndarray
    torso_plan: np.ndarray
    com_z_err: np.ndarray  # |sim − plan| [m]
    torso_err: np.ndarray  # [rad]
    cot: float
    cot_definition: str
    positive_work_j: float
    sim: SimResult
    duration: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        return self.sim.diverged_at_s is None

    @property
    def diverged_at_s(self) -> float | None:
        return self.sim.diverged_at_s

    @property
    def max_com_height_err_m(self) -> float:
        return float(np.nanmax(self.com_z_err))

    @property
    def max_torso_err_rad(self) -> float:
        return float(np.nanmax(self.torso_err))

    def summary(self) -> dict[str, Any]:
        return {"max_com_height_err_m": self.max_com_height_err_m, "max_torso_err_rad": self.max_torso_err_rad,
                "cot": self.cot, "positive_work_j": self.positive_work_j,
                "final_com_height_err_m": float(self.com_z_err[-1]),
                "resim_completed": self.completed, "resim_diverged_at_s": self.diverged_at_s,
                "resim_foot_drift_m": self.sim.max_foot_drift_m, "resim_min_dynamics_sv": self.sim.min_dynamics_sv,
                "resim_max_joint_velocity": self.sim.max_joint_velocity,
                "resim_left_joint_range_at_s": self.sim.left_joint_range_at_s}


def plan_torso(plan: Plan, t: np.ndarray, seg_index: np.ndarray) -> np.ndarray:
    """The plan's torso angle at times t: node values linearly interpolated inside each phase."""
    out = np.empty(len(t))
    for i, (ti, k) in enumerate(zip(t, seg_index)):
        ph = plan.phases[k]
        out[i] = np.interp(ti, ph.node_t, ph.node_q[:, 2])
    return out


def plan_com(plan: Plan, t: np.ndarray, seg_index: np.ndarray) -> np.ndarray:
    """The plan's CoM (x, z) at times t from its ``closed_form`` curves (per phase)."""
    out = np.empty((len(t), 2))
    for i, (ti, k) in enumerate(zip(t, seg_index)):
        ph = plan.phases[k]
        cf = ph.extra.get("closed_form")
        s = min(max(ti - ph.t_start, 0.0), ph.duration)
        if cf is None:
            out[i] = [np.interp(ti, ph.node_t, ph.node_q[:, 0]), np.interp(ti, ph.node_t, ph.node_q[:, 1])]
        else:
            out[i] = [bezier.evaluate(np.asarray(cf["rx"]), s, ph.duration),
                      bezier.evaluate(np.asarray(cf["rz"]), s, ph.duration)]
    return out


def resimulate(plan: Plan, model: PlanarModel | None = None, grf_interpolation: str = "plan",
               points: int = 2000, rtol: float = RTOL, atol: float = ATOL) -> Resimulation:
    """Re-simulate ``plan`` driven by its own GRFs (``grf_interpolation``: ``"plan"``, or
    ``"linear"`` between a reference's node GRFs) on about ``points`` samples and compare with
    the plan."""
    model = model or default_model()
    segs = plan_segments(plan, grf_interpolation, points)
    sim = simulate(model, plan.initial_q, plan.initial_dq, segs, rtol=rtol, atol=atol)
    # samples at a segment's start carry that segment's index (the plan value of the new phase)
    com_plan = plan_com(plan, sim.t, sim.segment)
    torso_plan = plan_torso(plan, sim.t, sim.segment)
    fb = sim.full_body
    work = float(sim.positive_work[fb][-1]) if fb.any() else 0.0
    if sim.diverged_at_s is None:
        cot, definition = cost_of_transport(plan, model, work)
    else:
        cot, definition = float("nan"), "diverged"
    res = Resimulation(formulation=plan_formulation(plan), t=sim.t, com_z_sim=sim.q[:, 1], com_z_plan=com_plan[:, 1],
                torso_sim=sim.q[:, 2], torso_plan=torso_plan, com_z_err=np.abs(sim.q[:, 1] - com_plan[:, 1]),
                torso_err=np.abs(sim.q[:, 2] - torso_plan), cot=float(cot), cot_definition=definition,
                positive_work_j=work, sim=sim, duration=plan.duration)
    res.extra["com_x_err_max_m"] = float(np.max(np.abs(sim.q[:, 0] - com_plan[:, 0])))
    res.extra["grf_interpolation"] = grf_interpolation
    res.extra["message"] = sim.message
    return res


__all__ = ["Segment", "SimResult", "Resimulation", "simulate", "resimulate", "plan_segments", "plan_formulation",
           "dynamics_sv"]
