"""The plan executor: the controller's mode machine (ROS-free). The node and the closed loop drive it.

Modes::

    idle     no plan                          -> damping command
    armed    plan accepted, not started       -> hold the plan's initial posture + initial GRFs
    running  executing the plan               -> TrackingLaw.tick(t - t0)
    hold     plan finished                    -> the law's hold/landing command
    damping  fault (bad/stale/non-finite state, time jump, stop) -> damping, latched until a new
             plan or a start; after an external stop (e-stop, bridge fault) only a new plan
             re-arms (a start of the old plan is refused), and while the bridge reports a
             blocking state (``set_blocked``) plans and starts are refused

Stale state: in real time, a state older than ``state_timeout_s`` at a tick; in lockstep (where
simulated time stands still while no state comes) the stamps themselves: a jump of more than
``max_time_gap_s`` between consecutive states while running means the bridge stepped without
our commands (its own command timeout), plus a wall-clock watchdog (``watchdog``).

Time jumps in real time: the time base advances by about one loop period per tick. A step
forward of more than ``realtime_max_gap_s`` from one update to the next while a plan is armed,
running or holding — state stamps that jumped, or a control loop that stalled — would silently
skip that much of the plan, so it is a fault instead. Steps back are not counted (a new state
that lags the extrapolated clock; a real step back of a running plan is the "time went
backwards" fault).

The plan's frame (``law.plan_frame``): the law and the re-plan requests see the measured state
translated by ``anchor`` (x, z) [m], the offset of the measured stance feet from the plan's contact
points, measured over the armed hold and fixed at the start, and moved onto the landed feet at the
first tick of each stance phase after a flight (``docs/controller.md``). The weight calibration
(``law.weight_calibration``): every torque of the run is scaled by ``torque_scale``, the vertical
force the stance legs' measured torques carried over the armed hold against the model's weight.

Building a plan's law: ``set_plan(..., background=True, on_built=cb)`` checks the plan at once
and builds its law in a worker thread; ``cb(ok, message)`` is called exactly once with the
outcome: the law armed (and started, if a start was asked for), the build failed, the build was
superseded by a newer plan, or dropped by an external stop. It runs in the thread that decided
the outcome (the build thread, or the caller of ``set_plan``/``external_stop``), never under the
executor's lock.

``update(now, q, dq, state_age, now_ns)`` is called once per control tick with a time base ``now``
[s] (lockstep: the state's sim stamp; real time: the loop's clock) and returns the command.
``now_ns``: the same time as integer nanoseconds (a state stamp); when given, the plan time is
computed from it exactly, ``t = (now_ns − t0_ns) · 1e-9``, so it does not depend on the absolute
value of the clock (a simulation reset at a different sim time gives bit-identical plan times).
The plan clock is anchored at the first update after ``start`` (``t0 = now``), or, with
``start(at_ns=T)``, at the first update with ``now_ns ≥ T`` (until then the armed hold runs; a
start whose time has already passed — an update at or after ``T`` was seen — is refused). So the
same state sequence always gives the same commands, and a start at a stated time makes the plan
start step independent of when the start request arrived. All public methods are thread-safe (the real-time
loop thread calls ``update``; services call ``set_plan``/``start`` from the executor thread); the
expensive part of ``set_plan`` (building the law) runs outside the lock.
"""
from __future__ import annotations

import math
import threading
from typing import Callable, Sequence

from bezier_leap.command import MODE_DAMPING, MODE_TORQUE, ActuatorCommand
from bezier_leap.kinematics import RobotGeometry, com_estimate
from bezier_leap.plan import Plan
from bezier_leap.robot_params import RobotParams, load_robot_params

from .contact import stance_vertical_forces
from .feet_frame import HoldMean, feet_offset
from .gains import ControllerGains
from .plan_checks import PlanLimits, check_plan, check_state, state_is_stale
from .replanning import ReplanAnswer, ReplanClient, ReplanPolicy, ReplanStats, measured_request
from .tracking_law import TrackingLaw

IDLE, ARMED, RUNNING, HOLD, DAMPING = "idle", "armed", "running", "hold", "damping"
MODES = (IDLE, ARMED, RUNNING, HOLD, DAMPING)
_ZERO4 = (0.0, 0.0, 0.0, 0.0)
#: states of the armed hold the plan's frame is measured over (see HoldMean)
ANCHOR_STATES = 400
#: states the weight is measured over: the latest 25 ms of the hold (the robot settles under a
#: weight that is not the model's during the first ones)
WEIGHT_STATES = 100
#: bounds of the weight calibration (measured weight / the model's); a measurement outside them is
#: clamped: the robot was not standing freely on its feet
WEIGHT_SCALE_BOUNDS = (0.75, 4.0 / 3.0)

#: ``on_built(ok, message)``: the outcome of a background build (see the module docstring)
BuildCallback = Callable[[bool, str], None]
#: what :meth:`PlanExecutor._build` returns for a build that is no longer the current one
SUPERSEDED = "plan superseded before its control law was built: it was not armed"


def _scaled(cmd: ActuatorCommand, scale: float) -> ActuatorCommand:
    """``cmd`` with every torque it asks of the motors (feed-forward and the bridge's PD gains)
    times ``scale``."""
    return ActuatorCommand(tuple(scale * v for v in cmd.effort), cmd.position, cmd.velocity,
                           tuple(scale * v for v in cmd.kp), tuple(scale * v for v in cmd.kd), mode=cmd.mode,
                           tau=tuple(scale * v for v in cmd.tau), phase=cmd.phase, t=cmd.t)


def damping_command(dq: Sequence[float] | None, kd: float) -> ActuatorCommand:
    """Damping mode: the bridge applies ``τ = −kd q̇`` (``kd`` [N m s/rad]); ``tau`` reports it
    for the joint velocities of the torso-base state ``dq`` (7 values; zeros without one)."""
    kds = (kd, kd, kd, kd)
    tau = _ZERO4 if dq is None else tuple(-kd * float(dq[i]) for i in range(3, 7))
    return ActuatorCommand(_ZERO4, _ZERO4, _ZERO4, _ZERO4, kds, mode=MODE_DAMPING, tau=tau)


class PlanExecutor:
    """Accepts plans, arms, starts and runs them, and falls back to damping on faults (see the
    module docstring). ``update`` is the 4 kHz entry point."""

    def __init__(self, gains: ControllerGains, params: RobotParams | None = None,
                 state_timeout_s: float = 0.05, limits: PlanLimits | None = None,
                 max_time_gap_s: float | None = None, replanner: ReplanClient | None = None,
                 replan_policy: ReplanPolicy | None = None, realtime_max_gap_s: float | None = None):
        """``state_timeout_s`` [s]: a state older than this at an update while active is a fault;
        ``max_time_gap_s`` [s] (lockstep): the largest step of the state stamps while running;
        ``realtime_max_gap_s`` [s] (real time): the largest step of the time base from one update
        to the next while armed, running or holding; None: not checked."""
        self.gains = gains
        self.params = params if params is not None else load_robot_params()
        self.robot = RobotGeometry(self.params)
        self.state_timeout_s = float(state_timeout_s)
        # lockstep: consecutive state stamps further apart than this (while active) mean the
        # bridge stepped without our commands (its own timeout) -> damping
        self.max_time_gap_s = max_time_gap_s
        # real time: a forward step of the time base beyond this would skip that much plan
        self.realtime_max_gap_s = realtime_max_gap_s
        self.limits = limits or PlanLimits()
        self._lock = threading.Lock()
        self.law: TrackingLaw | None = None
        self.mode = IDLE
        self.fault = ""
        self.t0: float | None = None
        self.t0_ns: int | None = None
        self.start_at_ns: int | None = None     # scheduled start (armed until then)
        self.plan_time = 0.0
        self.last_now: float | None = None
        self.last_now_ns: int | None = None
        self.ticks = 0
        self.last_command: ActuatorCommand | None = None
        self.last_q: Sequence[float] | None = None
        self.last_state_age = math.nan
        self.start_pending = False
        self.building = False
        self.build_error = ""
        self.needs_plan = ""                    # why a new plan is needed (external stop), "" if not
        self.blocked = ""                       # why plans and starts are refused now, "" if not
        self._build_id = 0
        self._build_done: tuple[int, BuildCallback] | None = None   # (build id, its on_built)
        self._start_after_build = False
        self._start_at_after_build: int | None = None
        self.events: list[tuple[int, str]] = []   # (sequence, text) of transitions (node logs them)
        self._n_events = 0
        # feedback re-planning (see controller_node/replanning.py)
        self.replanner = replanner
        self.replan_policy = replan_policy or ReplanPolicy()
        self.replan_stats = ReplanStats()
        if replanner is not None:
            replanner.bind(lambda plan: TrackingLaw(plan, self.gains.for_task(plan.task), self.params))
        self._blend_from: TrackingLaw | None = None   # the law being blended out after a swap
        self._blend_t0 = 0.0
        self._replan_marks: dict = {}                 # trigger bookkeeping of the current run
        self._armed_law: TrackingLaw | None = None    # the law built for the loaded plan
        # the plan's frame on the measured ground (see _anchor_tick): the (x, z) offset [m] of the
        # running plan, and the running mean (dx, dz, states) over the armed hold before it
        self.anchor = (0.0, 0.0)
        self._anchor_mean = HoldMean(2, ANCHOR_STATES)
        self._frame_phase = -1                        # task phase the frame was last set in
        # the weight calibration (see _weight_set): the scale of the running plan's torques, and
        # the running mean of the measured weight over the model's over the armed hold
        self.torque_scale = 1.0
        self._weight_mean = HoldMean(1, WEIGHT_STATES)

    # -- plan and start ---------------------------------------------------------------------
    def set_plan(self, plan: Plan, start: bool = False, background: bool = False,
                 start_at_ns: int | None = None, on_built: BuildCallback | None = None) -> tuple[bool, str]:
        """Check the plan (synchronously: the answer names any reason for rejection), build its
        control law and arm it. ``background``: build in a worker thread (the caller — the
        node's executor — keeps answering states meanwhile); the law is installed when built and
        a ``start`` requested before that is queued; ``on_built`` then gets the outcome (see the
        module docstring; not called when the plan is rejected here — the return value says so).
        A newer plan supersedes a build in progress. ``start_at_ns``: with ``start``, as in
        :meth:`start`."""
        reason = check_plan(plan, self.limits, self.params)
        if reason is None and self.blocked:
            reason = self.blocked
        if reason is not None:
            self._event(f"plan rejected: {reason}")
            return False, f"plan rejected: {reason}"
        msg = (f"plan accepted: task '{plan.task}', {len(plan.phases)} phases "
               f"({', '.join(p.type for p in plan.phases)}), {plan.duration:.3f} s")
        with self._lock:
            self._build_id += 1
            build_id = self._build_id
            self.building = True
            self._start_after_build = bool(start)
            self._start_at_after_build = start_at_ns
            superseded = self._build_done
            self._build_done = (build_id, on_built) if (background and on_built is not None) else None
        if superseded is not None:
            text = "plan superseded: a newer plan arrived while its control law was being built; it was not armed"
            self._event(text)
            superseded[1](False, text)
        if background:
            threading.Thread(target=self._build, args=(plan, build_id, msg, bool(start)), name="plan-build",
                             daemon=True).start()
            return True, msg + (" (building; starts when built)" if start else " (building)")
        return self._build(plan, build_id, msg, bool(start))

    def _build(self, plan: Plan, build_id: int, msg: str, start_requested: bool) -> tuple[bool, str]:
        """Build the law of the plan of ``build_id`` and arm it (then start it if a start was
        queued); answer its ``on_built``, if it is still the current build. Returns the outcome."""
        try:
            law = TrackingLaw(plan, self.gains.for_task(plan.task), self.params)
        except Exception as exc:  # check_plan should have caught it; still a clear answer
            error = f"plan rejected: cannot build the control law: {type(exc).__name__}: {exc}"
            with self._lock:
                if build_id != self._build_id:
                    return False, SUPERSEDED
                self.building = False
                self.build_error = error
                done = self._take_build_done_locked(build_id)
            self._event(error)
            if done is not None:
                done(False, error)
            return False, error
        with self._lock:
            if build_id != self._build_id:     # superseded by a newer plan or dropped by a stop
                return False, SUPERSEDED
            self.law = law
            self._armed_law = law     # the plan's own law: every run starts from it
            self._anchor_mean.reset()
            self._weight_mean.reset()
            self.mode = ARMED
            self.fault = ""
            self.needs_plan = ""
            self.t0 = None
            self.t0_ns = None
            self.start_at_ns = None
            self.plan_time = 0.0
            self.start_pending = False
            self.building = False
            start = self._start_after_build
            start_at = self._start_at_after_build
            self._start_after_build = False
            self._start_at_after_build = None
            done = self._take_build_done_locked(build_id)
        self._event(msg)
        ok, text = True, msg
        if start:
            # a start asked for with the plan decides the answer; one queued by a separate
            # start request is only reported
            s_ok, s_msg = self.start(start_at)
            ok, text = (s_ok if start_requested else True), msg + "; " + s_msg
        if done is not None:
            done(ok, text)
        return ok, text

    def _take_build_done_locked(self, build_id: int | None = None) -> BuildCallback | None:
        """The pending ``on_built`` (of ``build_id``, or any), removed so it is answered once."""
        pending = self._build_done
        if pending is None or (build_id is not None and pending[0] != build_id):
            return None
        self._build_done = None
        return pending[1]

    def start(self, at_ns: int | None = None) -> tuple[bool, str]:
        """Start the loaded plan: its t = 0 is the next update, or with ``at_ns`` the first
        update with ``now_ns ≥ at_ns`` (the controller stays armed until then). Refused if no
        plan is loaded, a plan is running, or ``at_ns`` has already passed. A start replaces a
        scheduled one (a retried request is harmless)."""
        with self._lock:
            if self.building:
                self._start_after_build = True
                self._start_at_after_build = at_ns
                return True, "start queued: the plan is being built"
            if self.blocked:
                return False, f"start refused: {self.blocked}"
            if self.needs_plan:
                return False, (f"start refused: stopped by {self.needs_plan}; load a new plan "
                               "(/controller/set_plan) to re-arm")
            if self.law is None:
                return False, "no plan loaded: call /controller/set_plan or publish /planner/trajectory first"
            if self.mode == RUNNING:
                return False, f"already running (plan time {self.plan_time:.3f} s)"
            if at_ns is not None:
                at_ns = int(at_ns)
                last = self.last_now_ns
                if last is not None and last >= at_ns:
                    return False, (f"start at t = {at_ns * 1e-9:.6f} s refused: that time has passed "
                                   f"(state at t = {last * 1e-9:.6f} s already answered)")
            # a new run of the loaded plan: from its own law, not from a re-plan adopted in the
            # last run (which starts at that run's re-plan time), and before any of its events
            if self.mode != ARMED:
                self._anchor_mean.reset()   # states from before the last run are stale
                self._weight_mean.reset()
            self.law = self._armed_law
            self.law.reset()
            self._replan_marks = {}
            self.anchor = (0.0, 0.0)
            self._frame_phase = -1
            self.torque_scale = 1.0
            self.fault = ""
            self.t0 = None          # anchored at the next update (at_ns: the first one at or after it)
            self.t0_ns = None
            self.plan_time = 0.0
            self.start_pending = True
            if at_ns is None:
                self.mode = RUNNING
                self.start_at_ns = None
            else:
                self.mode = ARMED   # holds the initial posture until the start time
                self.start_at_ns = at_ns
        if self.replanner is not None:
            # re-plans continue the plan again; an answer still pending from the last run (held
            # while the plan was finished) starts from that run's state and is discarded
            self.replanner.set_plan(self.law.plan)
        task, dur = self.law.plan.task, self.law.plan.duration
        if at_ns is None:
            self._event(f"started plan '{task}'")
            return True, f"started plan '{task}' ({dur:.3f} s)"
        self._event(f"start of plan '{task}' scheduled at t = {at_ns * 1e-9:.6f} s")
        return True, f"start of plan '{task}' ({dur:.3f} s) scheduled at t = {at_ns * 1e-9:.6f} s ({at_ns} ns)"

    def stop(self, reason: str = "stopped") -> None:
        self.set_fault(reason)

    def external_stop(self, reason: str) -> None:
        """An e-stop or a bridge fault: damping, the plan clock stops, a plan being built is
        dropped (its queued start with it), and only a new plan re-arms."""
        with self._lock:
            self._build_id += 1          # an in-flight build is superseded
            self.building = False
            self._start_after_build = False
            self._start_at_after_build = None
            if not self.needs_plan:
                self.needs_plan = reason
            self._fault_locked(reason)
            done = self._take_build_done_locked()
        if done is not None:
            text = (f"plan dropped while its control law was being built: {reason}; it was not armed "
                    "(a new plan is needed)")
            self._event(text)
            done(False, text)

    def set_blocked(self, reason: str) -> None:
        """``reason`` non-empty: the bridge is in a state in which no plan may be armed or started
        (e-stop, idle, fault); plans and starts are refused with it, and a loaded plan is stopped
        (:meth:`external_stop`). Empty: allowed again."""
        if reason and not self.needs_plan and (self.law is not None or self.building):
            self.external_stop(reason)
        self.blocked = reason

    def set_fault(self, reason: str) -> None:
        with self._lock:
            self._fault_locked(reason)

    def _fault_locked(self, reason: str) -> None:
        self.start_at_ns = None
        if self.mode != DAMPING:
            self.mode = DAMPING
            self.fault = reason
            self._event(f"damping: {reason}")

    def _event(self, text: str) -> None:
        self._n_events += 1
        self.events.append((self._n_events, text))
        if len(self.events) > 100:
            del self.events[:50]

    def events_since(self, seq: int) -> list[tuple[int, str]]:
        """Transitions with a sequence number > seq (oldest first)."""
        return [e for e in list(self.events) if e[0] > seq]

    # -- watchdog (lockstep: called from a timer with the age of the last state) ------------------
    def watchdog(self, state_age_s: float) -> None:
        with self._lock:
            if self.mode in (ARMED, RUNNING, HOLD) and state_is_stale(state_age_s, self.state_timeout_s):
                self._fault_locked(f"stale state: {state_age_s * 1e3:.1f} ms old > state_timeout_s = "
                                   f"{self.state_timeout_s * 1e3:.1f} ms")

    # -- the tick ------------------------------------------------------------------------------
    def update(self, now: float, q: Sequence[float], dq: Sequence[float], state_age_s: float = 0.0,
               now_ns: int | None = None, effort: Sequence[float] | None = None) -> ActuatorCommand:
        with self._lock:
            self.ticks += 1
            self.last_q = q
            self.last_state_age = state_age_s
            # fast path: a sum is finite iff every term is (NaN/inf propagate; an overflow to inf
            # only sends us to the exact check)
            sm = sum(q) + sum(dq)
            bad = None if (math.isfinite(sm) and len(q) == 7 and len(dq) == 7) else check_state(q, dq)
            active = self.mode in (ARMED, RUNNING, HOLD)
            if bad is not None:
                if active:
                    self._fault_locked(bad)
                cmd = damping_command(None, self.gains.damping_kd)
                self.last_command = cmd
                return cmd
            if active and state_is_stale(state_age_s, self.state_timeout_s):
                self._fault_locked(f"stale state: {state_age_s * 1e3:.1f} ms old > state_timeout_s = "
                                   f"{self.state_timeout_s * 1e3:.1f} ms")
            gap = self.realtime_max_gap_s
            if gap is not None and active and self.last_now is not None and now - self.last_now > gap:
                self._fault_locked(f"time base jumped forward {1e3 * (now - self.last_now):.1f} ms in one tick "
                                   f"(> realtime_max_gap_s = {1e3 * gap:.1f} ms): state stamps that jumped or a "
                                   "stalled control loop would skip that much of the plan")
            if self.mode in (RUNNING, HOLD) and self.last_now is not None and self.t0 is not None:
                if now < self.last_now - 1e-9:
                    self._fault_locked(f"time went backwards ({self.last_now:.6f} -> {now:.6f} s; bridge reset?)")
                elif self.max_time_gap_s is not None and now - self.last_now > self.max_time_gap_s:
                    self._fault_locked(f"state time jumped {1e3 * (now - self.last_now):.2f} ms "
                                       f"(> {1e3 * self.max_time_gap_s:.2f} ms): the bridge stepped without "
                                       "our commands")
            self.last_now = now
            if now_ns is None:
                now_ns = int(round(now * 1e9))
            self.last_now_ns = now_ns
            mode = self.mode
            if mode == ARMED and self.start_at_ns is not None and now_ns >= self.start_at_ns:
                self.mode = mode = RUNNING      # the scheduled start
                self.start_at_ns = None
                self._event(f"started plan '{self.law.plan.task}' at t = {now_ns * 1e-9:.6f} s")
            if mode == RUNNING or mode == HOLD:
                if self.t0 is None:
                    self.t0 = now
                    self.t0_ns = now_ns
                    self.start_pending = False
                    self._anchor_tick(q)
                    self._anchor_set()
                    self._weight_set()
                q_measured = q
                ax, az = self.anchor
                if ax != 0.0 or az != 0.0:
                    # the state in the plan's frame: the law and the re-plans see the plan's
                    # ground where the measured one is
                    q = [q[0] - ax, q[1] - az, q[2], q[3], q[4], q[5], q[6]]
                    self.last_q = q
                t = (now_ns - self.t0_ns) * 1e-9
                self.plan_time = t
                if self.replanner is not None and mode == RUNNING:
                    ans = self.replanner.poll(t)
                    if ans is not None:
                        self._adopt(ans, t)
                cmd = self.law.tick(t, q, dq, effort)
                if self._blend_from is not None:
                    cmd = self._blend(cmd, t, q, dq, effort)
                if mode == RUNNING and self.law.last_phase >= 0:
                    self._reanchor_at_landing(q_measured)
                if self.replanner is not None and mode == RUNNING and not self.law.finished:
                    self._maybe_replan(t, q, dq)
                if self.law.finished and mode == RUNNING:
                    self.mode = HOLD
                    self._event(f"plan finished at {t:.4f} s: {self.law.hold.kind}")
                sc = self.torque_scale
                if sc != 1.0 and cmd.mode == MODE_TORQUE:
                    cmd = _scaled(cmd, sc)
            elif mode == ARMED:
                self._anchor_tick(q)
                if effort is not None:
                    self._weight_tick(q, effort)
                cmd = self.law.armed_tick(q, dq)
            else:
                cmd = damping_command(dq, self.gains.damping_kd)
            self.last_command = cmd
            return cmd

    # -- the plan's frame ----------------------------------------------------------------------------
    def _anchor_tick(self, q: Sequence[float]) -> None:
        """Fold one state of the armed hold (or the start's own state) into the running mean of the
        measured stance feet's offset from the plan's first contact points."""
        if self.law.gains.plan_frame == "absolute":
            return
        off = feet_offset(q, self.robot, self.law.plan.phases[0].contacts)
        if off is not None:
            self._anchor_mean.add(*off)

    def _weight_tick(self, q: Sequence[float], effort: Sequence[float]) -> None:
        """Fold one state of the armed hold into the running mean of the vertical force the stance
        legs' measured torques imply, over the model's weight."""
        law = self.law
        stance = law.tracks[0].stance
        if not law.gains.weight_calibration or not stance:
            return
        front, hind = stance_vertical_forces(q, effort, self.robot)
        fz = (front if "front" in stance else 0.0) + (hind if "hind" in stance else 0.0)
        self._weight_mean.add(fz / (self.robot.m * self.robot.g))

    def _weight_set(self) -> None:
        """Fix the running plan's torque scale (``law.weight_calibration``): the weight the armed
        hold measured over the model's. The torques the motors must give scale with it whether
        the robot is heavier than its model or its motors weaker than their nominal constant
        (a driver reports the torque it commands, the joint gets the constant's share of it): so
        the plan's forces, the law's feedback and the bridge-side PD are all scaled."""
        (ratio,), n = self._weight_mean.value, self._weight_mean.n
        if n == 0:
            self.torque_scale = 1.0
            return
        lo, hi = WEIGHT_SCALE_BOUNDS
        self.torque_scale = min(max(ratio, lo), hi)
        self._event(f"weight calibration: the armed hold carried {ratio:.3f} x the model's weight "
                    f"({min(n, WEIGHT_STATES)} states); torques scaled by {self.torque_scale:.3f}")

    def _reanchor_at_landing(self, q: Sequence[float]) -> None:
        """At the first tick of a stance phase that follows a flight (``law.plan_frame: landing``),
        move the plan's frame onto the feet that landed, as measured now (``q`` the measured
        state): the landing's CoM targets are then relative to those feet (a landing short of the
        plan, a floor higher or lower there), not to where the plan put them. A foot that joins
        a stance later does not move it: the contact estimate reports such a foot down within a
        few millimetres of the ground reference, before it is."""
        law = self.law
        k = law.last_phase
        task_k = law.task_phase0 + k
        if task_k == self._frame_phase:
            return
        self._frame_phase = task_k
        if law.gains.plan_frame != "landing" or k == 0:
            return
        tr = law.tracks[k]
        if not tr.stance or law.tracks[k - 1].type != "aerial":
            return
        off = feet_offset(q, self.robot, law.plan.phases[k].contacts)
        if off is None:
            return
        self.anchor = off
        self._event(f"plan frame at the landing of phase {task_k}: offset ({self.anchor[0] * 1e3:+.2f}, "
                    f"{self.anchor[1] * 1e3:+.2f}) mm from the measured stance feet")

    def _anchor_set(self) -> None:
        """Fix the running plan's frame at its start (``law.plan_frame`` start or landing): translated
        by the mean offset of the measured stance feet from its first contact points, so that its
        CoM and foot targets are relative to the ground the robot stands on (a floor that is not at
        the plan's height, a robot not where the plan put it), not to the plan's absolute origin.
        Gravity stays along −z: a slope is not taken out (the plan's dynamics are those of a level
        world)."""
        (mx, mz), n = self._anchor_mean.value, self._anchor_mean.n
        self.anchor = (mx, mz) if n else (0.0, 0.0)
        if n:
            self._event(f"plan frame: offset ({mx * 1e3:+.2f}, {mz * 1e3:+.2f}) mm from the measured stance "
                        f"feet ({min(n, ANCHOR_STATES)} states)")

    # -- re-planning ------------------------------------------------------------------------------
    @property
    def replans(self) -> int:
        """Re-planned plans adopted in this run."""
        return self.replan_stats.adopted

    @property
    def replan_latencies_s(self) -> list[float]:
        """Wall time of every answered re-plan [s] (solve, law build, transport)."""
        return list(self.replan_stats.latencies_s)

    def _maybe_replan(self, t: float, q: Sequence[float], dq: Sequence[float]) -> None:
        """Ask for a re-plan when the policy says so (one request in flight at a time)."""
        law, pol, marks = self.law, self.replan_policy, self._replan_marks
        k = law.last_phase
        if k < 0 or self.replanner.busy or not law.gains.feedback_replan:
            return
        tr = law.tracks[k]
        elapsed = law.last_phase_time
        reason = None
        front, hind = law.contacts.contact
        # the events are marked by the task's phase, not the law's: an adopted re-plan is a new
        # law whose phase 0 is the phase the event already happened in
        task_k = law.task_phase0 + k
        if tr.type == "aerial":
            if pol.on_liftoff and not front and not hind and marks.get("liftoff") != task_k:
                marks["liftoff"] = task_k
                reason = "liftoff"
        elif tr.stance:
            if ("front" in tr.stance and not front) or ("hind" in tr.stance and not hind):
                # a stance foot the contact estimate has in the air (bouncing, or rocked off the
                # ground) is no contact point: a plan that fixed it there would push on air
                return
            new_feet = k > 0 and any(f not in law.tracks[k - 1].stance for f in tr.stance)
            if (pol.on_touchdown and new_feet and elapsed >= pol.touchdown_delay_s
                    and marks.get("touchdown") != task_k):
                marks["touchdown"] = task_k
                reason = "touchdown"
            elif (pol.rate_hz > 0.0 and t - marks.get("last_t", -math.inf) >= 1.0 / pol.rate_hz
                  and tr.duration - elapsed >= max(pol.min_remaining_s, self._expected_latency(law, k))):
                # a periodic re-plan that would arrive after its phase is dropped, and meanwhile
                # holds the one request slot the next lift-off or touchdown needs: not sent
                reason = "periodic"
        if reason is None:
            return
        if reason != "periodic" and tr.duration - elapsed < self._expected_latency(law, k) + pol.min_remaining_s:
            return  # it would come into force just before the phase ends (a touchdown): worse than none
        marks["last_t"] = t
        req = measured_request(t, q, dq, self.robot, law.task_phase0 + k, elapsed, tr.stance, reason)
        self.replan_stats.requested += 1
        self.replanner.submit(req)

    def _expected_latency(self, law: TrackingLaw, k: int) -> float:
        """How long a re-plan from the task phase of ``law``'s phase k takes [s] (0: none asked yet):
        the fastest answer seen from that phase (see :meth:`_adopt`)."""
        return self.replanner.phase_latency_s.get((law.plan.task, law.task_phase0 + k), 0.0)

    def _adopt(self, ans: ReplanAnswer, t: float) -> None:
        """Swap to a re-planned law at this tick (blending the commands over ``replan_blend_s``), or
        count why not."""
        st = self.replan_stats
        st.latencies_s.append(ans.latency_s)
        # the fastest answer is the phase's compute floor: the answers of hard states (infeasible,
        # or at the solver's limits) take longer, and must not stop the requests from a phase
        # whose ordinary re-plans arrive in time; a phase whose every answer is slow (a problem
        # on the virtual machine) is not asked once it would answer after its phase. A refused
        # request (bad input, no solve) says nothing about the phase's solve time.
        if ans.solve_s > 0.0:
            key = (self.law.plan.task, ans.request.phase_index)
            seen = self.replanner.phase_latency_s.get(key, math.inf)
            self.replanner.phase_latency_s[key] = min(seen, ans.latency_s)
        if ans.plan is None or ans.law is None:
            st.failed += 1
            st.messages.append(ans.message)
            self._event(f"re-plan ({ans.request.reason}, t = {ans.request.t_s:.4f} s) failed: {ans.message}")
            return
        old = self.law
        # an answer for a phase that is over by now starts from a state that no longer exists:
        # it is dropped (the robot is in the next phase, whose own re-plan comes at its event)
        now_phase = old.task_phase0 + old.last_phase if old.last_phase >= 0 else -1
        if old.finished or ans.plan.duration <= t or now_phase != ans.request.phase_index:
            st.late += 1
            st.messages.append(f"re-plan from t = {ans.request.t_s:.4f} s (phase {ans.request.phase_index}) "
                               f"arrived at {t:.4f} s, in phase {now_phase}: dropped")
            self._event(st.messages[-1])
            return
        new = ans.law
        new.adopt_state_from(old)
        self.law = new
        self._blend_from = old if self.gains.replan_blend_s > 0.0 else None
        self._blend_t0 = t
        st.adopted += 1
        self._event(f"re-plan ({ans.request.reason}, t = {ans.request.t_s:.4f} s) in force at t = {t:.4f} s "
                    f"({ans.latency_s * 1e3:.1f} ms)")

    def _blend(self, cmd: ActuatorCommand, t: float, q: Sequence[float], dq: Sequence[float],
               effort: Sequence[float] | None) -> ActuatorCommand:
        """The swap's command: the old law's effort and gains blended linearly into the new law's."""
        w = (t - self._blend_t0) / self.gains.replan_blend_s
        old = self._blend_from
        if w >= 1.0 or old.finished:
            self._blend_from = None
            return cmd
        prev = old.tick(t, q, dq, effort)
        if prev.mode != cmd.mode:
            return cmd
        v = 1.0 - w
        eff = [w * a + v * b for a, b in zip(cmd.effort, prev.effort)]
        # both laws' gains are about the same measured state (their targets): blended likewise
        kp = [w * a + v * b for a, b in zip(cmd.kp, prev.kp)]
        kd = [w * a + v * b for a, b in zip(cmd.kd, prev.kd)]
        return ActuatorCommand(eff, cmd.position, cmd.velocity, kp, kd, mode=cmd.mode, phase=cmd.phase, t=t)

    # -- reporting --------------------------------------------------------------------------------
    def phase_name(self) -> tuple[str, int]:
        law = self.law
        if law is None or self.mode not in (RUNNING, HOLD):
            return "", -1
        k = law.last_phase
        return (law.phase_type(k), k) if k >= 0 else ("", -1)

    def com_error(self) -> tuple[float, float]:
        """Planned − estimated CoM (x, z) at the last tick while running (NaN otherwise)."""
        law, q = self.law, self.last_q
        if law is None or q is None or self.mode != RUNNING or law.last_phase < 0:
            return math.nan, math.nan
        px, pz = law.last_com_planned
        ex, ez = com_estimate(q, self.robot)
        return px - ex, pz - ez
