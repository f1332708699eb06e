"""controller_node: the ROS 2 node ``controller`` (the only controller module that imports rclpy).

A managed (lifecycle) node: only *active* arms and runs plans; *inactive* and *unconfigured*
answer states with damping and refuse plans (deactivate stops a running plan); an e-stop or a
bridge fault leaves *active* (:mod:`controller_node.gate`). ``autostart`` (default ``active``) is
the state it drives itself to at start-up. ``/diagnostics`` every ``diagnostics_period_s``.
Interfaces, the ``lockstep`` and ``realtime`` modes and the plan clock: ``docs/controller.md``,
"The ROS node". Prints ``controller ready`` once serving.
"""
from __future__ import annotations

import faulthandler
import gc
import math
import signal
import sys
import threading
import time
from typing import Any, Callable

import rclpy
from bezier_leap_msgs.msg import BridgeStatus, ControllerState, JointCommand, Trajectory
from bezier_leap_msgs.srv import Replan, SetPlan
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from bezier_leap import topics
from bezier_leap.plan import PlanError, plan_from_msg
from node_kit.node import (DiagnosticsPublisher, autostart, declare_parameters, lifecycle_state, logged_transition,
                           qos_profile, ros_session)
from node_kit.params import ParamError

from .executor import ARMED, DAMPING, HOLD, IDLE, RUNNING, PlanExecutor
from .gate import ControllerGate, controller_report
from .replanning import ReplanAnswer, ReplanPolicy, ReplanRequest
from .gains import ControllerGains, gains_from_dict, load_config
from .loop import DeadlineLoop, LoopStats
from .params import NODE_NAME, PARAMS, gain_params, gains_from_parameters
from .plan_checks import PlanLimits


class ControllerNode(LifecycleNode):
    """The controller's ROS interface around a :class:`~controller_node.executor.PlanExecutor`."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self._JointCommand = JointCommand
        self._ControllerState = ControllerState
        self._mode_msg = {IDLE: ControllerState.MODE_IDLE, ARMED: ControllerState.MODE_ARMED,
                          RUNNING: ControllerState.MODE_RUNNING, HOLD: ControllerState.MODE_HOLD,
                          DAMPING: ControllerState.MODE_DAMPING}
        try:
            defaults = load_config()
        except (OSError, ValueError) as exc:
            self.get_logger().warning(f"config/controller.yaml not loaded ({exc}); using built-in defaults")
            defaults = {}
        p = declare_parameters(self, PARAMS, defaults)
        if p["mode"] == "realtime" and p["realtime_max_gap_s"] <= 2.0 / p["rate_hz"]:
            # one loop period is every tick's normal step, two a single late tick
            raise ParamError(f"realtime_max_gap_s: {p['realtime_max_gap_s']} s must exceed two loop periods "
                             f"(2 / rate_hz = {2.0 / p['rate_hz']:g} s)")
        self.p = p
        gains = self._gains(defaults, p["gains_file"])
        limits = PlanLimits(max_duration_s=p["max_plan_duration_s"], max_grf_n=p["max_grf_n"],
                            require_success=p["require_plan_success"])
        lockstep = p["mode"] == "lockstep"
        self.replan_client = _ReplanService(self, p["replan_timeout_s"]) if p["replan"] else None
        self.sup = PlanExecutor(gains, replanner=self.replan_client,
                                replan_policy=ReplanPolicy(rate_hz=p["replan_rate_hz"]),
                                state_timeout_s=p["state_timeout_s"] if not lockstep else p["lockstep_watchdog_s"],
                                limits=limits, max_time_gap_s=p["lockstep_max_gap_s"] if lockstep else None,
                                realtime_max_gap_s=None if lockstep else p["realtime_max_gap_s"])
        self._n_events = 0
        self.gate = ControllerGate()
        self.sup.set_blocked(self.gate.reason())
        self.stop_event = threading.Event()     # set by the shutdown transition

        self.pub_cmd = self.create_publisher(JointCommand, topics.JOINT_COMMAND, qos_profile(topics.COMMAND))
        self.pub_state = self.create_publisher(ControllerState, topics.CONTROLLER_STATE,
                                               qos_profile(topics.RELIABLE))
        self.lockstep = p["mode"] == "lockstep"
        self._cmd_msg = JointCommand()
        self._seq = 0
        self._last_key: tuple | None = None
        self._names: tuple | None = None
        self._index: tuple | None = None
        self._latest: tuple | None = None       # (q, dq, stamp msg, rx perf_counter_ns, joint efforts)
        self._last_rx_ns = 0
        self._last_stamp = None                 # stamp of the last state answered
        self._rt_clock = -math.inf              # realtime plan clock (monotone)
        self._ls_stats = LoopStats(4096)        # lockstep: state period / callback compute
        self._ls_last = 0
        self._peak_tau = 0.0
        self.fast = bool(p["fast_cdr"])
        self.io_node = None
        if self.fast:
            from bezier_leap.cdr import JointCommandCodec, JointStateCodec

            self._reader = JointStateCodec(topics.JOINT_STATE_NAMES)
            self._writer = JointCommandCodec()
            self._cached_bytes: bytes | None = None
            if p["mode"] == "realtime":
                # real time: the loop thread takes the states itself (non-blocking, every tick) from
                # a subscription on a hidden helper node that no executor spins, so nothing in the
                # main thread runs at 4 kHz (no GIL contention with the loop)
                self.io_node = rclpy.create_node("_controller_io", context=self.context)
                self.sub_js = self.io_node.create_subscription(JointState, topics.JOINT_STATES, self._on_state_raw,
                                                               qos_profile(topics.SENSOR_DATA), raw=True)
            else:
                self.sub_js = self.create_subscription(JointState, topics.JOINT_STATES, self._on_state_raw,
                                                       qos_profile(topics.SENSOR_DATA), raw=True)
        else:
            self.sub_js = self.create_subscription(JointState, topics.JOINT_STATES, self._on_state,
                                                   qos_profile(topics.SENSOR_DATA))
        if p["plan_source"] in ("topic", "both"):
            self.create_subscription(Trajectory, topics.PLAN_TOPIC, self._on_plan_topic, qos_profile(topics.LATCHED))
        if p["plan_source"] in ("service", "both"):
            # its own reentrant group: while a request waits for its law to be built, the rest of
            # the node's callbacks (e-stop, status, start, diagnostics) run, and a newer request
            # can supersede it
            self.create_service(SetPlan, topics.CONTROLLER_SET_PLAN, self._on_set_plan,
                                callback_group=ReentrantCallbackGroup())
        self.create_service(Trigger, topics.CONTROLLER_START, self._on_start)
        # the e-stop and the bridge's state: a stop never resumes the plan (see the module docstring)
        self.create_subscription(Bool, topics.ESTOP_TOPIC, self._on_estop, qos_profile(topics.ESTOP_SUBSCRIPTION))
        self.create_subscription(BridgeStatus, topics.BRIDGE_STATUS, self._on_bridge_status,
                                 qos_profile(topics.RELIABLE))
        # the one dynamic parameter: when a start begins the plan (see the module docstring)
        self.start_at_s = p["start_at_s"]
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(1.0 / p["diagnostics_rate_hz"], self._on_diagnostics)
        self.diagnostics = DiagnosticsPublisher(self, p["diagnostics_period_s"])

        self.loop: DeadlineLoop | None = None
        # a short GIL switch interval: the state callbacks (lockstep) / the loop thread (real
        # time) get the GIL back quickly from a plan build or the executor
        sys.setswitchinterval(p["switch_interval_us"] * 1e-6)
        if not self.lockstep:
            self.loop = DeadlineLoop(self._rt_tick, p["rate_hz"], p["spin_margin_us"], LoopStats(8192),
                                     max_catch_up=p["max_catch_up"], rt_priority=p["rt_priority"])

    # -- parameters -----------------------------------------------------------------------------
    def _on_set_parameters(self, params):
        for prm in params:
            if prm.name == "start_at_s":
                v = prm.value
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                    return SetParametersResult(successful=False, reason=f"start_at_s: expected a finite number "
                                                                       f">= 0, got {v!r}")
        for prm in params:
            if prm.name == "start_at_s":
                self.start_at_s = float(prm.value)
        return SetParametersResult(successful=True)

    def _start_at_ns(self) -> int | None:
        return int(round(self.start_at_s * 1e9)) if self.start_at_s > 0.0 else None

    def _gains(self, defaults: dict, gains_file: str) -> ControllerGains:
        src = defaults
        if gains_file:
            src = load_config(gains_file)
        base = gains_from_dict(src)       # validates the file
        # every gain and law option is also a (read-only) parameter: --ros-args -p gains.aerial.front.kp:=600
        return gains_from_dict(gains_from_parameters(declare_parameters(self, gain_params(base))))

    # -- state in -------------------------------------------------------------------------------
    def _map_state(self, msg) -> tuple[tuple, tuple, tuple | None] | None:
        """``(q, dq, joint efforts)`` of a JointState in the controller's joint order (q, dq: 7;
        efforts: the 4 actuated joints' [N m], None when the message has no effort per joint), or
        None for a message without every joint's position and velocity."""
        names = msg.name
        if self._names is None or len(names) != len(self._names) or tuple(names) != self._names:
            self._names = tuple(names)
            if self._names == topics.JOINT_STATE_NAMES:
                self._index = None
            else:
                missing = [n for n in topics.JOINT_STATE_NAMES if n not in self._names]
                if missing:
                    self._index = ()
                    self.get_logger().error(f"/joint_states lacks joints {missing}: damping")
                else:
                    self._index = tuple(self._names.index(n) for n in topics.JOINT_STATE_NAMES)
        pos, vel, eff = msg.position, msg.velocity, msg.effort
        if self._index is None:
            if len(pos) != 7 or len(vel) != 7:
                return None
            return tuple(pos), tuple(vel), (tuple(eff[3:]) if len(eff) == 7 else None)
        if self._index == () or len(pos) != len(self._names) or len(vel) != len(self._names):
            return None
        ix = self._index
        return (tuple(pos[i] for i in ix), tuple(vel[i] for i in ix),
                tuple(eff[i] for i in ix[3:]) if len(eff) == len(self._names) else None)

    def _on_state_raw(self, data: bytes) -> None:
        t_rx = time.perf_counter_ns()
        r = self._reader.read(data)
        if r is None:
            self.sup.set_fault("unreadable /joint_states message")
            return
        sec, nsec, names, pos, vel, eff = r
        if names != topics.JOINT_STATE_NAMES:
            if names != self._names:
                self._names = names
                missing = [n for n in topics.JOINT_STATE_NAMES if n not in names]
                self._index = () if missing else tuple(names.index(n) for n in topics.JOINT_STATE_NAMES)
                if missing:
                    self.get_logger().error(f"/joint_states lacks joints {missing}: damping")
            if not self._index:
                self.sup.set_fault("malformed /joint_states (names)")
                return
            pos = tuple(pos[i] for i in self._index)
            vel = tuple(vel[i] for i in self._index)
            eff = None if eff is None else tuple(eff[i] for i in self._index[3:])
        else:
            eff = None if eff is None else eff[3:]
        self._handle(sec, nsec, pos, vel, eff, t_rx)

    def _handle(self, sec: int, nsec: int, q: tuple, dq: tuple, effort: tuple | None, t_rx: int) -> None:
        """One state (fast path): lockstep answer, or the latest state for the real-time loop.
        ``effort``: the measured torques of the 4 actuated joints [N m] (the contact estimate's and
        the weight calibration's input), or None."""
        if not self.lockstep:
            self._latest = (q, dq, (sec, nsec), t_rx, effort)
            self._last_rx_ns = t_rx
            return
        key = (sec, nsec, q)
        if key == self._last_key:
            self._last_rx_ns = t_rx                      # a re-published state: the bridge is alive
            self.pub_cmd.publish(self._cached_bytes)     # the identical answer again
            return
        self._last_rx_ns = t_rx
        cmd = self.sup.update(sec + nsec * 1e-9, q, dq, 0.0, sec * 1_000_000_000 + nsec, effort)
        self._seq += 1
        data = self._writer.encode(sec, nsec, self._seq, cmd.mode, cmd.effort, cmd.position,
                                   cmd.velocity, cmd.kp, cmd.kd)
        try:
            self.pub_cmd.publish(data)
        except Exception:   # the context is shutting down (SIGINT): nothing to answer any more
            return
        self._cached_bytes = data
        self._last_key = key
        self._last_stamp = (sec, nsec)
        self._record_lockstep(t_rx)

    def _on_state(self, msg) -> None:
        t_rx = time.perf_counter_ns()
        mapped = self._map_state(msg)
        if mapped is None:
            self.sup.set_fault("malformed /joint_states (names/lengths)")
            mapped = ((math.nan,) * 7, (math.nan,) * 7, None)
        q, dq, effort = mapped
        if not self.lockstep:
            self._latest = (q, dq, msg.header.stamp, t_rx, effort)
            self._last_rx_ns = t_rx
            return
        stamp = msg.header.stamp
        key = (stamp.sec, stamp.nanosec, q)
        if key == self._last_key:
            # the bridge re-published state k: the identical answer again (deterministic)
            self._last_rx_ns = t_rx
            self.pub_cmd.publish(self._cmd_msg)
            return
        self._last_rx_ns = t_rx
        now = stamp.sec + stamp.nanosec * 1e-9
        cmd = self.sup.update(now, q, dq, 0.0, stamp.sec * 1_000_000_000 + stamp.nanosec, effort)
        self._publish(cmd, stamp)
        self._last_stamp = stamp
        self._last_key = key
        self._record_lockstep(t_rx)

    def _record_lockstep(self, t_rx: int) -> None:
        """Lockstep statistics of one answered state received at ``t_rx`` (perf_counter ns): the
        state period and the compute time up to now [us]."""
        st = self._ls_stats
        if self._ls_last:
            st.record((t_rx - self._ls_last) * 1e-3, (time.perf_counter_ns() - t_rx) * 1e-3)
        else:
            st.t_first_ns = t_rx
        st.ticks += 1
        st.t_last_ns = t_rx
        self._ls_last = t_rx

    def _publish(self, cmd, stamp) -> None:
        m = self._cmd_msg
        m.header.stamp = stamp
        self._seq += 1
        m.sequence = self._seq
        m.mode = cmd.mode
        e, po, ve, kp, kd = m.effort, m.position, m.velocity, m.kp, m.kd
        for i in range(4):
            e[i] = cmd.effort[i]
            po[i] = cmd.position[i]
            ve[i] = cmd.velocity[i]
            kp[i] = cmd.kp[i]
            kd[i] = cmd.kd[i]
        self.pub_cmd.publish(m)

    # -- realtime loop tick (loop thread) -----------------------------------------------------------
    def _rt_tick(self, now_ns: int) -> None:
        if self.io_node is not None:
            h, typ = self.sub_js.handle, self.sub_js.msg_type
            while True:                       # take every pending state, keep the newest
                r = h.take_message(typ, True)
                if r is None:
                    break
                self._on_state_raw(r[0])
        latest = self._latest
        if latest is None:
            return
        q, dq, stamp, t_rx, effort = latest
        age = (now_ns - t_rx) * 1e-9
        # plan clock: the latest state's stamp, extrapolated by its age — wall time for a real
        # robot, and in step with a simulation that lags the wall clock under load
        st_s = stamp[0] + stamp[1] * 1e-9 if isinstance(stamp, tuple) else stamp.sec + stamp.nanosec * 1e-9
        t_plan = st_s + age
        if self._rt_clock - 0.05 < t_plan < self._rt_clock:
            t_plan = self._rt_clock        # monotone across a new (lagging) state; a real jump back
        self._rt_clock = t_plan            # of more than 50 ms still reaches the executor
        cmd = self.sup.update(t_plan, q, dq, age, effort=effort)
        if self.fast:
            self._seq += 1
            self.pub_cmd.publish(self._writer.encode(stamp[0], stamp[1], self._seq, cmd.mode, cmd.effort,
                                                     cmd.position, cmd.velocity, cmd.kp, cmd.kd))
        else:
            self._publish(cmd, stamp)
        self._last_stamp = stamp

    # -- e-stop and bridge state ---------------------------------------------------------------------
    def _on_estop(self, msg) -> None:
        if msg.data:
            if self.sup.needs_plan == "" and (self.sup.law is not None or self.sup.building):
                self.get_logger().warning("e-stop (/estop): plan stopped, damping; a new plan is needed")
            self.sup.external_stop("e-stop (/estop)")
            self._leave_active("e-stop (/estop)")

    def _on_bridge_status(self, msg) -> None:
        was = self.gate.bridge_why
        if self.gate.bridge_status(msg.state, msg.fault):
            self._leave_active(f"the bridge reports {msg.state}")
        if self.gate.bridge_why and not was:
            self.get_logger().warning(f"plan stopped, damping; plans refused: {self.gate.bridge_why}")
        self.sup.set_blocked(self.gate.reason())

    # -- lifecycle ------------------------------------------------------------------------------
    def _lifecycle_changed(self, label: str) -> TransitionCallbackReturn:
        self.gate.lifecycle = label
        self.sup.set_blocked(self.gate.reason())
        return TransitionCallbackReturn.SUCCESS

    def _leave_active(self, why: str) -> None:
        if lifecycle_state(self) == "active":
            self.get_logger().warning(f"{why}: leaving the active state (activate again, then a new plan)")
            self.trigger_deactivate()

    @logged_transition
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._lifecycle_changed("inactive")

    @logged_transition
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        why = self.gate.activation_refused()
        if why:
            self.get_logger().error(f"activate refused: {why}")
            return TransitionCallbackReturn.FAILURE
        return self._lifecycle_changed("active")

    @logged_transition
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._lifecycle_changed("inactive")

    @logged_transition
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._lifecycle_changed("unconfigured")

    @logged_transition
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.stop_event.set()
        return self._lifecycle_changed("finalized")

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().error(f"a transition from {state.label} failed with an error: unconfigured, damping")
        return self._lifecycle_changed("unconfigured")

    # -- plans ----------------------------------------------------------------------------------------
    def _accept(self, msg, start: bool, source: str,
                on_built: Callable[[bool, str], None] | None = None) -> tuple[bool, str]:
        """Check a plan message and start building its law (``on_built``: as in
        :meth:`PlanExecutor.set_plan`, called only if this returns success)."""
        try:
            plan = plan_from_msg(msg)
        except PlanError as exc:
            text = f"plan rejected ({source}): {exc}"
            self.get_logger().error(text)
            return False, text
        except Exception as exc:  # malformed message contents
            text = f"plan rejected ({source}): malformed trajectory ({type(exc).__name__}: {exc})"
            self.get_logger().error(text)
            return False, text
        if self.sup.mode == RUNNING and not self.sup.building:
            text = (f"plan rejected ({source}): a plan is running (plan time {self.sup.plan_time:.3f} s); "
                    "it is never replaced mid-motion")
            self.get_logger().warning(text)
            return False, text
        # checked here (the answer names any reason); built in a worker thread, so states keep
        # being answered while a long plan's tables are computed
        return self.sup.set_plan(plan, start=start, background=True,
                                 start_at_ns=self._start_at_ns() if start else None, on_built=on_built)

    def _on_plan_topic(self, msg) -> None:
        # no one to answer: the outcome of the build is only logged (the executor's events)
        self._accept(msg, self.p["auto_start"], "topic " + topics.PLAN_TOPIC)

    async def _on_set_plan(self, request: SetPlan.Request, response: SetPlan.Response) -> SetPlan.Response:
        """SetPlan, answered once the plan's control law is built and armed (and started, with
        ``start``), or with why not: refused by the checks, the build failed, superseded by a
        newer plan or dropped by an e-stop. A coroutine: while it waits the executor serves
        everything else — and in lockstep the states are answered in this same thread."""
        built = Future()
        executor = self.executor

        def on_built(ok: bool, text: str) -> None:
            # from the build thread (or a superseding callback): hand the outcome over and wake
            # the executor, which resumes this coroutine at its next pass over its tasks
            built.set_result((ok, text))
            if executor is not None:
                executor.wake()

        ok, text = self._accept(request.trajectory, bool(request.start) or self.p["auto_start"], "service",
                                on_built)
        if ok:
            ok, text = await built
        response.success = ok
        response.message = text
        return response

    def _on_start(self, request, response):
        ok, text = self.sup.start(self._start_at_ns())
        if not ok:
            self.get_logger().warning(f"start refused: {text}")
        response.success = ok
        response.message = text
        return response

    # -- diagnostics ------------------------------------------------------------------------------------
    def _on_diagnostics(self) -> None:
        now_ns = time.perf_counter_ns()
        if self.lockstep and self._last_rx_ns:
            self.sup.watchdog((now_ns - self._last_rx_ns) * 1e-9)
        sup = self.sup
        for seq, text in sup.events_since(self._n_events):
            self.get_logger().info(text)
            self._n_events = seq
        m = self._ControllerState()
        # stamp: the stamp of the last state answered (sim time in simulation), so that
        # stamp - plan_time is the plan's start on the state clock
        st_stamp = self._last_stamp
        if isinstance(st_stamp, tuple):
            m.header.stamp.sec, m.header.stamp.nanosec = int(st_stamp[0]), int(st_stamp[1])
        elif st_stamp is not None:
            m.header.stamp = st_stamp
        else:
            m.header.stamp = self.get_clock().now().to_msg()
        m.mode = self._mode_msg[sup.mode]
        m.fault = sup.fault
        m.task = sup.law.plan.task if sup.law is not None else ""
        phase, k = sup.phase_name()
        m.phase = phase
        m.phase_index = k
        m.plan_time = float(sup.plan_time)
        stats = self._ls_stats if self.lockstep else self.loop.stats
        s = stats.snapshot()
        m.ticks = int(sup.ticks)
        m.overruns = int(s["overruns"])
        m.rate_hz_mean = _f(s["rate_hz_window"])
        m.period_p99_us = _f(s["period_p99_us"])
        m.period_max_us = _f(s["period_max_us"])
        m.tick_p99_us = _f(s["tick_p99_us"])
        if self._last_rx_ns:
            m.state_age_ms = (now_ns - self._last_rx_ns) * 1e-6 if self.lockstep else _f(sup.last_state_age * 1e3)
        else:
            m.state_age_ms = math.nan
        cmd = sup.last_command
        if cmd is not None:
            m.tau = [float(x) for x in cmd.tau]
        ex, ez = sup.com_error()
        m.com_error = [float(ex), float(ez)]
        rs = sup.replan_stats
        m.replans_requested, m.replans_adopted = int(rs.requested), int(rs.adopted)
        m.replans_failed = int(rs.failed + rs.late)
        m.replan_latency_median_ms = float(rs.latency_median_s() * 1e3)
        self.pub_state.publish(m)
        self.diagnostics.publish_if_due(lambda: [controller_report(
            lifecycle_state(self), sup.mode, sup.fault, m.task, phase, float(sup.plan_time), s,
            {"replans_requested": m.replans_requested, "replans_adopted": m.replans_adopted,
             "replans_failed": m.replans_failed, "replan_latency_median_ms": m.replan_latency_median_ms,
             "state_age_ms": m.state_age_ms}, self.lockstep)])

    def start_loop(self) -> None:
        if self.loop is not None:
            self.loop.start_thread()
            if self.loop.rt_note:
                self.get_logger().warning(self.loop.rt_note)

    def stop_loop(self) -> None:
        if self.loop is not None:
            self.loop.stop()
            self.loop.join(1.0)


class _ReplanService:
    """:class:`~controller_node.replanning.ReplanClient` over the planner's ``/planner/replan``.

    ``submit`` sends the request and returns; the answer is received by the executor thread, its law
    built in a worker thread, and it is in force from the request's plan time plus the wall time
    that all took (so a simulation that runs slower than real time still sees it when a robot
    would). The plan id to re-plan is the executed plan's (``extra.plan_id``), then the last answer's.
    """

    def __init__(self, node: Node, timeout_s: float):
        self.client = node.create_client(Replan, topics.REPLAN_SERVICE)
        self.timeout_s = timeout_s
        self.busy = False
        self.phase_latency_s: dict = {}
        self.plan_id = ""
        self._make_law = None
        self._lock = threading.Lock()
        self._answer: ReplanAnswer | None = None
        self._sent: tuple[ReplanRequest, float, Any] | None = None

    def bind(self, make_law) -> None:
        self._make_law = make_law

    def set_plan(self, plan) -> None:
        """A run of ``plan`` starts: its id is the one to re-plan, and what was in flight is dropped."""
        with self._lock:
            self.plan_id = str(plan.extra.get("plan_id", ""))
            self._answer, self._sent, self.busy = None, None, False

    def submit(self, request: ReplanRequest) -> None:
        if not self.plan_id or not self.client.service_is_ready():
            return
        r = Replan.Request()
        r.plan_id, r.plan_time = self.plan_id, float(request.t_s)
        r.phase_index, r.phase_elapsed = int(request.phase_index), float(request.phase_elapsed_s)
        r.q, r.dq = [float(v) for v in request.q], [float(v) for v in request.dq]
        r.contact_feet = list(request.contacts)
        r.contacts = [float(v) for f in request.contacts for v in request.contacts[f]]
        r.adopt = True
        t0 = time.perf_counter()
        with self._lock:
            self.busy = True
            future = self.client.call_async(r)
            self._sent = (request, t0, future)
        future.add_done_callback(lambda fut: self._on_answer(fut, request, t0))

    def _on_answer(self, future, request: ReplanRequest, t0: float) -> None:
        threading.Thread(target=self._build, args=(future, request, t0), name="replan-build", daemon=True).start()

    def _build(self, future, request: ReplanRequest, t0: float) -> None:
        plan = law = None
        solve = math.nan
        try:
            resp = future.result()
            message, solve = resp.message, float(resp.solve_time)
            if resp.success:
                plan = plan_from_msg(resp.trajectory)
                law = self._make_law(plan)
        except Exception as exc:  # noqa: BLE001 - a broken answer is a failed re-plan
            message, plan, law = f"re-plan answer unusable: {type(exc).__name__}: {exc}", None, None
        wall = time.perf_counter() - t0
        with self._lock:
            if self._sent is None or self._sent[0] is not request:
                return                                    # superseded by a new plan
            if plan is not None and resp.plan_id:
                self.plan_id = resp.plan_id
            self._answer = ReplanAnswer(request, plan if law is not None else None, law, message,
                                        request.t_s + wall, wall, solve)

    def poll(self, t_s: float) -> ReplanAnswer | None:
        with self._lock:
            ans = self._answer
            if ans is None:
                if self._sent is not None and time.perf_counter() - self._sent[1] > self.timeout_s:
                    req = self._sent[0]
                    self._sent, self.busy = None, False
                    return ReplanAnswer(req, None, None, f"re-plan not answered within {self.timeout_s} s",
                                        t_s, self.timeout_s)
                return None
            if t_s < ans.ready_at_s:
                return None
            self._answer, self._sent, self.busy = None, None, False
            return ans


def _f(x: float) -> float:
    return float(x) if x is not None else math.nan


class _StateWait:
    """A raw rclpy wait set on the /joint_states subscription (lockstep hot path): the state is
    taken and handled directly, without the Python executor's per-callback overhead."""

    def __init__(self, node: ControllerNode):
        self.sub = node.sub_js
        self.ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)

    def wait(self, timeout_s: float) -> int:
        ws, sub = self.ws, self.sub
        ws.clear_entities()
        ws.add_subscription(sub.handle)
        ws.wait(max(0, int(timeout_s * 1e9)))
        n = 0
        if ws.get_ready_entities("subscription"):
            while True:
                r = sub.handle.take_message(sub.msg_type, sub.raw)
                if r is None:
                    break
                sub.callback(r[0])
                n += 1
        return n


def main(args: list[str] | None = None) -> int:
    faulthandler.register(signal.SIGUSR1, all_threads=True)   # kill -USR1 <pid>: dump stacks
    with ros_session(args) as stop:
        node = None
        try:
            node = ControllerNode()
            try:
                autostart(node, node.p["autostart"])
            except RuntimeError as exc:        # the node's log says why; it serves in the state it reached
                node.get_logger().error(str(exc))
            executor = SingleThreadedExecutor(context=node.context)
            executor.add_node(node)
            node.start_loop()
            gc.collect()
            gc.freeze()   # long-lived objects out of the collector's way (shorter GC pauses)
            mode = node.p["mode"]
            print(f"controller ready (mode {mode}, plan source {node.p['plan_source']})", flush=True)
            if node.fast and node.lockstep:
                # states from a raw wait set (lockstep: answered here; real time: handed to the loop
                # thread); the executor (services, plan topic, diagnostics timer) every few ms
                fast = _StateWait(node)
                next_exec = 0.0
                while not (stop.is_set() or node.stop_event.is_set()):
                    fast.wait(0.002)
                    now = time.monotonic()
                    if now >= next_exec:
                        for _ in range(4):
                            executor.spin_once(timeout_sec=0)
                        next_exec = now + 0.004
            else:
                while not (stop.is_set() or node.stop_event.is_set()):
                    executor.spin_once(timeout_sec=0.05)
        except ParamError as exc:   # a parameter out of range or inconsistent: one line, exit 2
            print(f"controller_node: {exc}", file=sys.stderr, flush=True)
            return 2
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if node is not None:
                node.stop_loop()
                try:
                    st = (node._ls_stats if node.lockstep else node.loop.stats).snapshot()
                    print(f"controller stopped: mode {node.p['mode']}, ticks {node.sup.ticks}, "
                          f"tick p50 {st['tick_p50_us']:.1f} us p99 {st['tick_p99_us']:.1f} us, period p50 "
                          f"{st['period_p50_us']:.0f} us p99 {st['period_p99_us']:.0f} us, overruns {st['overruns']}, "
                          f"final mode {node.sup.mode}{' (' + node.sup.fault + ')' if node.sup.fault else ''}",
                          flush=True)
                except Exception:   # pragma: no cover - reporting only
                    pass
        return 0


if __name__ == "__main__":
    sys.exit(main())
