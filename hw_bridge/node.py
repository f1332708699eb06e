"""hw_bridge ROS 2 node (the only hw_bridge module importing rclpy and the messages).

Publishes ``/joint_states`` (sensor_msgs/JointState, best effort, every step; torso base, names
``bezier_leap.topics.JOINT_STATE_NAMES``, effort = applied joint torque after safety, 0 for the
base entries; stamp = sim time for simulated drivers, wall time for a real one), ``/clock``
(simulated drivers, every step, best effort), ``/hw_bridge/ground_truth`` (MuJoCo: every
``ground_truth_every`` steps; udp with a simulated driver: every state the driver sends with
ground truth — ``bezier_leap_driver_sim --ground-truth-every N``; never for a real driver;
``ground_truth_every = 0`` disables it), ``/hw_bridge/status`` (BridgeStatus at ``status_rate_hz`` and on
every state change). Subscribes ``/joint_command`` (best effort) and ``/estop`` (std_msgs/Bool:
true latches the e-stop; false is ignored — release with the service). Services
``/hw_bridge/reset`` (Reset), ``/hw_bridge/pause`` (SetBool), ``/hw_bridge/step`` (Step, while
paused; 0 steps just reports the exact sim time of the current state, e.g. of a reset),
``/hw_bridge/estop`` (SetBool: true engage, false release).

Lockstep (simulation): publish state k; advance when a command whose ``header.stamp`` equals
state k's stamp arrives (an invalid one also advances, with damping, and is counted as
rejected); re-publish state k every ``lockstep_resend_s`` without an answer; after
``command_timeout_s`` (wall) declare a command timeout and keep stepping in damping at real-time
pace until a valid command answering a recent state arrives (then strict lockstep resumes). With
``hold_until_first_command`` the simulation waits (no timeout) for the first valid command after
start and after each reset.

Determinism (lockstep): the state after reset is a function of the reset q alone, and step k+1 is
a function of state k and the command answering it — nothing in this loop reads a wall clock
for the simulation's sake (wall time only paces re-publication and detects the command timeout).
Re-published states carry the same stamp and the controller answers them identically, so lost
messages do not change the trajectory. A run is therefore bit-for-bit repeatable as long as no
fault path fires (a command timeout and its damped free run at wall pace, a rejected command, a
driver fault: all reported in /hw_bridge/status) and the plan starts at a stated step (controller
parameter ``start_at_s``, the bridge paused across reset and start: what the demo does). The udp
driver and its simulator step exactly like the in-process MuJoCo driver (the command for state k
drives step k → k+1 in both), so the two give bit-identical trajectories. Real time: step at wall pace (the driver's pace for a self-paced
driver) applying the latest valid command; older than ``command_timeout_s`` → damping.

Loop: one thread, no executor in the hot path. A raw rclpy wait set holds the command and e-stop
subscriptions and the four services (taken and answered directly); an executor spins the node's
other entities (parameter services) at ~10 Hz. SIGINT/SIGTERM set a flag checked at least every
few ms; shutdown then closes the driver (damping command for udp) and the context, no
``destroy_node`` (DESIGN.md §5).

``python -m hw_bridge.node --echo`` runs :class:`EchoController` instead: a zero-torque lockstep
controller used by the benchmark and tests.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from dataclasses import replace
from typing import Optional

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import QoSProfile, QoSReliabilityPolicy, QoSHistoryPolicy, QoSDurabilityPolicy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from bezier_leap_msgs.msg import BridgeStatus, GroundTruth, JointCommand
from bezier_leap_msgs.srv import Reset, Step
from bezier_leap import topics
from bezier_leap.cdr import GroundTruthCodec, JointCommandCodec, JointStateCodec, encode_clock, stamp_of

from .config import PARAMS, BridgeConfigError, load_bridge_config, safety_overrides, validate_bridge_config
from .drivers import DriverError, RobotState, make_driver
from .drivers.base import MODE_DAMPING, MODE_TORQUE
from .drivers.base import GroundTruth as GroundTruthData
from .safety import STATE_OK, Command, SafetyConfig, Supervisor, validate_command

__all__ = ["BridgeNode", "EchoController", "main", "echo_main"]

SENSOR_QOS = QoSProfile(depth=5, reliability=QoSReliabilityPolicy.BEST_EFFORT,
                        history=QoSHistoryPolicy.KEEP_LAST, durability=QoSDurabilityPolicy.VOLATILE)
CLOCK_QOS = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.BEST_EFFORT)
STATUS_QOS = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE)
MAX_STEP_SERVICE = 1_000_000
RECOVERY_WINDOW_NS = 200_000_000   # after a timeout, a valid answer to any state of the last 0.2 s sim time resumes lockstep


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _set_stamp(stamp, ns: int) -> None:
    stamp.sec = ns // 1_000_000_000
    stamp.nanosec = ns % 1_000_000_000


def _descriptor(spec) -> ParameterDescriptor:
    d = ParameterDescriptor(description=spec.description, read_only=not spec.dynamic)
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    if spec.lo is not None:
        if isinstance(spec.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
        elif isinstance(spec.default, int) and not isinstance(spec.default, bool):
            d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    return d


def _guarded(fn):
    """Service callbacks never take the loop down: an unexpected error becomes a failed response."""
    def wrapper(self, req, resp):
        try:
            return fn(self, req, resp)
        except Exception as exc:  # noqa: BLE001 - reported to the caller and logged
            self.log.error(f"{fn.__name__}: {type(exc).__name__}: {exc}")
            resp.success = False
            resp.message = f"internal error: {type(exc).__name__}: {exc}"
            return resp
    wrapper.__name__ = fn.__name__
    return wrapper


class _FastWait:
    """A raw rclpy wait set over a fixed list of subscriptions and services (taken directly)."""

    def __init__(self, node, subs, srvs):
        self.subs = subs
        self.srvs = srvs
        self.ws = _rclpy.WaitSet(len(subs), 0, 0, 0, len(srvs), 0, node.context.handle)

    def wait(self, timeout_s: float) -> None:
        ws = self.ws
        ws.clear_entities()
        for s in self.subs:
            ws.add_subscription(s.handle)
        for s in self.srvs:
            ws.add_service(s.handle)
        ws.wait(max(0, int(timeout_s * 1e9)))
        ready = ws.get_ready_entities("subscription")
        if ready:
            for s in self.subs:
                if s.handle.pointer in ready:
                    while True:
                        r = s.handle.take_message(s.msg_type, s.raw)
                        if r is None:
                            break
                        s.callback(r[0])
        if self.srvs:
            ready = ws.get_ready_entities("service")
            if ready:
                for s in self.srvs:
                    if s.handle.pointer in ready:
                        r = s.handle.service_take_request(s.srv_type.Request)
                        if r is None or r[1] is None:
                            continue
                        req, header = r
                        s.send_response(s.callback(req, s.srv_type.Response()), header)


class BridgeNode:
    """The bridge: a driver, a Supervisor and the ROS interface (see the module docstring)."""

    def __init__(self, cfg: dict):
        self.stop = False
        self.node = rclpy.create_node("hw_bridge")
        node = self.node
        self.log = node.get_logger()
        # --- parameters: YAML values as defaults, --ros-args overrides win
        p = {}
        for spec in PARAMS:
            try:
                p[spec.name] = node.declare_parameter(spec.name, cfg[spec.name], _descriptor(spec)).value
            except Exception as exc:   # wrong type / out of range override
                raise BridgeConfigError(f"parameter {spec.name}: {exc}") from None
        self.p = validate_bridge_config(p)
        p = self.p
        node.add_on_set_parameters_callback(self._on_set_parameters)
        self.lockstep = p["mode"] == "lockstep"
        # --- driver
        if p["driver"] == "mujoco":
            self.driver = make_driver("mujoco", posture=p["initial_posture"])
        else:
            self.driver = make_driver("udp", host=p["udp_host"], port=p["udp_port"], local_port=p["udp_local_port"],
                                      lockstep=self.lockstep, driver_timeout_s=p["driver_timeout_s"],
                                      open_timeout_s=p["udp_connect_timeout_s"],
                                      resend_s=min(p["lockstep_resend_s"], p["driver_timeout_s"] / 4))
        self.driver.open()
        if p["driver"] == "udp" and self.driver.simulated:
            self.driver.reset(posture=p["initial_posture"])   # a simulator starts from the initial posture too
        params_robot = getattr(self.driver, "params", None)
        self.sup = Supervisor(SafetyConfig.from_params(params_robot, **safety_overrides(p)))
        self.simulated = self.driver.simulated
        self.dt = self.driver.timestep
        # --- state buffers and messages (reused every step)
        self.state = RobotState()
        self.driver.read_state(out=self.state)
        # /joint_states and /clock go out pre-serialized, /joint_command comes in raw (bezier_leap.cdr)
        self.js = JointStateCodec(topics.JOINT_STATE_NAMES)
        self.gt_codec = GroundTruthCodec()
        self._gt = GroundTruthData()
        self.status_msg = BridgeStatus()
        self.status_msg.driver = p["driver"]
        self.status_msg.lockstep = self.lockstep
        # --- ROS interface
        self.pub_js = node.create_publisher(JointState, topics.JOINT_STATES, SENSOR_QOS)
        self.pub_clock = node.create_publisher(Clock, topics.CLOCK, CLOCK_QOS) if (self.simulated and p["publish_clock"]) else None
        # ground truth: MuJoCo every ground_truth_every steps; udp: what a simulated driver sends
        self.pub_gt = (node.create_publisher(GroundTruth, topics.GROUND_TRUTH, SENSOR_QOS)
                       if (self.simulated and p["ground_truth_every"] > 0) else None)
        self.gt_from_driver = p["driver"] != "mujoco"
        self.pub_status = node.create_publisher(BridgeStatus, topics.BRIDGE_STATUS, STATUS_QOS)
        self.sub_cmd = node.create_subscription(JointCommand, topics.JOINT_COMMAND, self._on_command, SENSOR_QOS,
                                                raw=True)
        self.sub_estop = node.create_subscription(Bool, topics.ESTOP_TOPIC, self._on_estop_topic, 10)
        self.srv_reset = node.create_service(Reset, topics.RESET_SERVICE, self._srv_reset)
        self.srv_pause = node.create_service(SetBool, topics.PAUSE_SERVICE, self._srv_pause)
        self.srv_step = node.create_service(Step, topics.STEP_SERVICE, self._srv_step)
        self.srv_estop = node.create_service(SetBool, topics.ESTOP_SERVICE, self._srv_estop)
        self.fast = _FastWait(node, [self.sub_cmd, self.sub_estop],
                              [self.srv_reset, self.srv_pause, self.srv_step, self.srv_estop])
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        # --- loop state
        self.paused = False
        self.answer: Optional[Command] = None
        self.waiting_first = bool(p["hold_until_first_command"]) and self.lockstep
        self.free_running = False
        self.t_wait = time.monotonic()     # lockstep: since when we wait for the answer to the current state
        self.t_pub = 0.0
        self.t_status = 0.0
        self.t_slow = 0.0
        self.last_valid_wall: Optional[float] = None
        self.stale_commands = 0
        self.gt_every = p["ground_truth_every"]
        self.status_period = 1.0 / p["status_rate_hz"]
        self.pending_status = True

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params: list) -> SetParametersResult:
        new = dict(self.p)
        for prm in params:
            new[prm.name] = prm.value
        try:
            new = validate_bridge_config(new)
        except BridgeConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.p = new
        self.sup.cfg = replace(self.sup.cfg, **safety_overrides(new))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ callbacks
    @staticmethod
    def _to_command(data: bytes) -> Command:
        d = JointCommandCodec.decode(data)
        if d is None:   # unexpected layout: let rclpy deserialize it
            from rclpy.serialization import deserialize_message
            m = deserialize_message(data, JointCommand)
            return Command(m.effort.tolist(), m.position.tolist(), m.velocity.tolist(), m.kp.tolist(),
                           m.kd.tolist(), m.mode, _stamp_ns(m.header.stamp), m.sequence)
        stamp, seq, mode, v = d
        return Command(v[0:4], v[4:8], v[8:12], v[12:16], v[16:20], mode, stamp, seq)

    def _on_command(self, data: bytes) -> None:
        cmd = self._to_command(data)
        if not self.lockstep:
            why = self.sup.submit(cmd, time.monotonic())
            if why is None:
                self.last_valid_wall = time.monotonic()
            else:
                self._warn_reject(why)
            return
        stamp = cmd.stamp_ns
        cur = self.state.stamp_ns
        if stamp == cur or (self.free_running and cur - RECOVERY_WINDOW_NS <= stamp < cur):
            self.answer = cmd
        else:
            self.stale_commands += 1

    def _warn_reject(self, why: str) -> None:
        self.pending_status = True
        self.log.warning(f"command rejected: {why}", throttle_duration_sec=1.0)

    def _on_estop_topic(self, msg: Bool) -> None:
        if msg.data:
            if not self.sup.estop:
                self.log.warning("e-stop engaged (topic)")
            self.sup.engage_estop()
            self.pending_status = True

    @_guarded
    def _srv_estop(self, req, resp):
        if req.data:
            self.sup.engage_estop()
            resp.message = "e-stop engaged: damping until released"
        else:
            self.sup.release_estop()
            resp.message = "e-stop released"
        self.log.warning(resp.message)
        self.pending_status = True
        self.sup.update_state()
        resp.success = True
        return resp

    @_guarded
    def _srv_pause(self, req, resp):
        self.paused = bool(req.data)
        if not self.paused:
            self.t_wait = time.monotonic()
            self._next_deadline = None
        resp.success = True
        resp.message = "paused" if self.paused else "running"
        self.pending_status = True
        return resp

    @_guarded
    def _srv_step(self, req, resp):
        if not self.paused:
            resp.success, resp.message = False, "not paused: call /hw_bridge/pause with data=true first"
        elif req.steps > MAX_STEP_SERVICE:
            resp.success, resp.message = False, f"steps = {req.steps} > {MAX_STEP_SERVICE}"
        elif self.sup.fault:
            resp.success, resp.message = False, f"driver fault: {self.sup.fault} (reset first)"
        else:
            n = 0
            for _ in range(req.steps):
                if not self._advance(None):
                    break
                n += 1
            resp.success = n == req.steps
            resp.message = f"stepped {n} of {req.steps}"
        resp.sim_time = self.state.t if self.simulated else 0.0
        return resp

    @_guarded
    def _srv_reset(self, req, resp):
        try:
            if req.posture:
                self.driver.reset(posture=req.posture)
            elif len(req.q):
                self.driver.reset(q=list(req.q))
            else:
                raise DriverError("give a posture name or 7 values of q (x_com, z_com, q_tor, q_F1, q_F2, q_H1, q_H2)")
        except (DriverError, ValueError) as exc:
            resp.success, resp.message = False, f"reset failed: {exc}"
            return resp
        self.driver.read_state(out=self.state)
        self.sup.clear_fault()
        self.sup.drop_command("reset: waiting for a command")
        self.answer = None
        self.free_running = False
        self.waiting_first = bool(self.p["hold_until_first_command"]) and self.lockstep
        self.t_wait = time.monotonic()
        self._publish_state()
        self.pending_status = True
        resp.success = True
        resp.message = f"reset to {req.posture or 'q'} at t = {self.state.t:.6f} s"
        return resp

    # ------------------------------------------------------------------ publishing
    def _publish_state(self) -> None:
        st = self.state
        js = self.js
        js.position[:] = st.q_t
        js.velocity[:] = st.dq_t
        js.effort[3:] = st.tau
        self.pub_js.publish(js.encode(st.stamp_ns if self.simulated else time.time_ns()))
        self.t_pub = time.monotonic()

    def _publish_clock(self) -> None:
        if self.pub_clock is not None:
            self.pub_clock.publish(encode_clock(self.state.stamp_ns))

    def _publish_ground_truth(self) -> None:
        g = self.driver.ground_truth(self._gt)
        if g is None:           # udp: this state came without ground truth
            return
        self.pub_gt.publish(self.gt_codec.encode(self.state.stamp_ns, g.q, g.dq, g.torso_position, g.grf_front,
                                                 g.grf_hind, g.contact_front, g.contact_hind, g.body_contact))

    def _publish_status(self) -> None:
        sup = self.sup
        m = self.status_msg
        now = time.monotonic()
        _set_stamp(m.header.stamp, self.state.stamp_ns if self.simulated else time.time_ns())
        m.state = sup.state
        m.fault = sup.reason
        m.paused = self.paused
        m.steps = self.state.step
        m.sim_time = self.state.t if self.simulated else 0.0
        last = self.last_valid_wall
        m.command_age_ms = (now - last) * 1e3 if last is not None else -1.0
        c = sup.counters
        m.commands_rejected = c.commands_rejected
        m.torque_clamps = c.torque_clamps
        m.joint_limit_hits = c.joint_limit_hits
        self.pub_status.publish(m)
        self.t_status = now
        self.pending_status = False

    # ------------------------------------------------------------------ one step
    def _advance(self, now: Optional[float]) -> bool:
        """Compute the safe torque, step the driver, publish. ``now``: wall time for the command
        timeout (real-time mode) or None. False if the driver did not deliver a new state."""
        st = self.state
        drv = self.driver
        sup = self.sup
        tau = sup.torque(st.q_t[3:7].tolist(), st.dq_t[3:7].tolist(), now)
        drv.write_command(tau, MODE_TORQUE if sup.state == STATE_OK else MODE_DAMPING, sup.cfg.kd_safe)
        if not drv.step():
            faults = drv.faults()
            self._fault("; ".join(faults) if faults else "driver did not answer the command")
            return False
        drv.read_state(out=st)
        self._publish_state()
        self._publish_clock()
        if self.pub_gt is not None and (self.gt_from_driver or st.step % self.gt_every == 0):
            self._publish_ground_truth()
        if sup.changed():
            self._publish_status()
        return True

    def _fault(self, reason: str) -> None:
        if not self.sup.fault:
            self.log.error(f"driver fault: {reason}")
        self.sup.set_fault(reason)
        self.sup.update_state()
        self.pending_status = True

    # ------------------------------------------------------------------ housekeeping
    def _housekeeping(self, now: float) -> None:
        if now - self.t_slow > 0.1:
            self.t_slow = now
            self.executor.spin_once(timeout_sec=0)
            if not self.sup.fault:
                faults = self.driver.faults()
                if faults:
                    self._fault("; ".join(faults))
        if self.pending_status or now - self.t_status >= self.status_period:
            self.sup.update_state()
            self.sup.changed()
            self._publish_status()

    def _fault_loop_once(self) -> None:
        """Driver fault: keep sending damping (in case the driver comes back), report."""
        st = self.state
        sup = self.sup
        tau = sup.damping(st.dq_t[3:7].tolist())
        self.driver.write_command(tau, MODE_DAMPING, sup.cfg.kd_safe)
        if self.driver.step(timeout=0.01):
            self.driver.read_state(out=st)
            self._publish_state()
        self.fast.wait(0.0 if self.driver.self_paced or self.driver.name == "udp" else 0.01)

    # ------------------------------------------------------------------ loops
    def run(self) -> None:
        self._publish_state()
        self._publish_status()
        print("hw_bridge ready", flush=True)
        self.log.info(f"serving: driver={self.p['driver']} mode={self.p['mode']} dt={self.dt * 1e3:.3f} ms")
        if self.lockstep:
            self._run_lockstep()
        else:
            self._run_realtime()

    def _held(self, now: float, republish: bool) -> bool:
        """The part both loops share: housekeeping, then True if this iteration is taken by a
        driver fault or a pause (paused lockstep re-publishes the state so late joiners see it)."""
        self._housekeeping(now)
        if self.sup.fault:
            self._fault_loop_once()
            return True
        if self.paused:
            self.fast.wait(0.01)
            self.driver.idle()
            if republish and now - self.t_pub > 0.1:
                self._publish_state()
            return True
        return False

    def _run_lockstep(self) -> None:
        fast = self.fast
        sup = self.sup
        self._next_deadline = None
        while not self.stop:
            now = time.monotonic()
            if self._held(now, republish=True):
                continue
            if self.free_running:
                self._free_run_once()
                continue
            ans = self.answer
            resend = self.p["lockstep_resend_s"]
            if ans is None:
                wait = resend - (now - self.t_pub)
                fast.wait(wait if wait > 0.0 else 0.0)
                ans = self.answer
            if ans is not None:
                self.answer = None
                if ans.stamp_ns == self.state.stamp_ns:
                    self._step_with(ans)
                continue
            now = time.monotonic()
            if not self.waiting_first and now - self.t_wait > self.p["command_timeout_s"]:
                sup.declare_timeout(f"command timeout: no answer to the state at t = {self.state.t:.4f} s "
                                    f"within {self.p['command_timeout_s']} s; damping at real time")
                self.log.warning("command timeout: damping", throttle_duration_sec=1.0)
                self.free_running = True
                self._next_deadline = now
                self.pending_status = True
                continue
            if now - self.t_pub >= resend:
                self._publish_state()
                self.driver.idle()

    def _step_with(self, ans: Command) -> None:
        """Lockstep: ``ans`` answers the current state: validate, step, publish."""
        why = self.sup.submit(ans, None)
        if why is None:
            self.waiting_first = False
            self.last_valid_wall = time.monotonic()
        else:
            self._warn_reject(why)
        self._advance(None)
        self.t_wait = time.monotonic()

    def _free_run_once(self) -> None:
        """Lockstep after a command timeout: damping steps at wall pace; a valid answer to a
        recent state returns to strict lockstep."""
        ans = self.answer
        if ans is not None:
            self.answer = None
            if validate_command(ans, self.sup.cfg) is None:
                self.free_running = False
                if ans.stamp_ns == self.state.stamp_ns:
                    self._step_with(ans)
                else:                     # answers an older state: wait for an answer to this one
                    self.t_wait = time.monotonic()
                    self._publish_state()
                return
        now = time.monotonic()
        if self._next_deadline is None:
            self._next_deadline = now
        rem = self._next_deadline - now
        if rem > 0:
            self.fast.wait(rem)
            return
        self._next_deadline += self.dt
        if now - self._next_deadline > 0.05:
            self._next_deadline = now
        self._advance(None)

    def _run_realtime(self) -> None:
        fast = self.fast
        drv = self.driver
        self._next_deadline = None
        while not self.stop:
            now = time.monotonic()
            if self._held(now, republish=False):
                continue
            if drv.self_paced:
                fast.wait(0.0)
                self._advance(time.monotonic())
                continue
            if self._next_deadline is None:
                self._next_deadline = now
            rem = self._next_deadline - now
            if rem > 0:
                fast.wait(rem)
                continue
            self._next_deadline += self.dt
            if now - self._next_deadline > 0.05:
                self._next_deadline = now
            self._advance(now)

    def shutdown(self) -> None:
        try:
            self.driver.close()
        except Exception:
            pass


# ---------------------------------------------------------------------------------- echo controller

class EchoController:
    """A trivial lockstep controller: answers every new JointState with a command carrying its
    stamp (``effort``, default zero torque). For benchmarks and tests. ``spin(seconds)`` runs it;
    ``stats()`` reports the states seen and the sim-time rate."""

    def __init__(self, node, effort=(0.0, 0.0, 0.0, 0.0), mode: int = 0):
        self.node = node
        self.codec = JointCommandCodec()
        self.effort = list(map(float, effort))
        self.mode = mode
        self.seq = 0
        self.answering = True
        self.last_stamp = -1
        self.first = None      # (stamp_ns, wall) of the first new state
        self.latest = None
        self.n_states = 0
        self.mark = None       # (stamp_ns, wall) at mark_now()
        self.pub = node.create_publisher(JointCommand, topics.JOINT_COMMAND, SENSOR_QOS)
        self.sub = node.create_subscription(JointState, topics.JOINT_STATES, self.on_state, SENSOR_QOS, raw=True)
        self.fast = _FastWait(node, [self.sub], [])

    def on_state(self, data: bytes) -> None:
        stamp = stamp_of(data)
        now = time.monotonic()
        if stamp != self.last_stamp:
            self.n_states += 1
            self.last_stamp = stamp
            self.latest = (stamp, now)
            if self.first is None:
                self.first = (stamp, now)
        if self.answering:
            self.seq += 1
            sec, nsec = divmod(stamp, 1_000_000_000)
            self.pub.publish(self.codec.encode(sec, nsec, self.seq, self.mode, self.effort))

    def spin(self, seconds: float, stop=lambda: False) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not stop():
            self.fast.wait(0.05)

    def mark_now(self) -> None:
        self.mark = self.latest

    def rate(self) -> dict:
        """Sim seconds per wall second between mark_now() (or the first state) and the latest."""
        a = self.mark or self.first
        b = self.latest
        if a is None or b is None or b[1] <= a[1]:
            return {"sim_s": 0.0, "wall_s": 0.0, "rtf": 0.0, "states": self.n_states}
        sim = (b[0] - a[0]) * 1e-9
        wall = b[1] - a[1]
        return {"sim_s": sim, "wall_s": wall, "rtf": sim / wall, "states": self.n_states}


# ---------------------------------------------------------------------------------- entry points

def _install_stop(flag_owner) -> None:
    def _stop(*_):
        flag_owner.stop = True
        # a second signal while exiting is ignored: never interrupt a shutdown in progress
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--echo" in argv:
        argv.remove("--echo")
        return echo_main(argv)
    ros_args = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    ap = argparse.ArgumentParser(prog="hw_bridge", description="hw_bridge node (driver: mujoco | udp)")
    ap.add_argument("--config", default=None, help="bridge parameters YAML (default config/bridge.yaml)")
    args = ap.parse_args(argv)
    try:
        cfg = load_bridge_config(args.config)
    except (BridgeConfigError, OSError) as exc:
        print(f"hw_bridge: {exc}", file=sys.stderr, flush=True)
        return 2
    rclpy.init(args=["hw_bridge", *ros_args], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    bridge = None
    rc = 0
    holder = type("Stop", (), {"stop": False})()
    _install_stop(holder)              # a signal during start-up: stop right after it
    try:
        bridge = BridgeNode(cfg)
        bridge.stop = holder.stop
        _install_stop(bridge)
        if not bridge.stop:
            bridge.run()
    except (BridgeConfigError, DriverError) as exc:
        print(f"hw_bridge: {exc}", file=sys.stderr, flush=True)
        rc = 2
    except KeyboardInterrupt:
        pass
    finally:
        if bridge is not None:
            bridge.shutdown()
            c = bridge.sup.counters
            print(f"hw_bridge stopped: steps={bridge.state.step} t={bridge.state.t:.4f} s "
                  f"rejected={c.commands_rejected} clamps={c.torque_clamps} limit_hits={c.joint_limit_hits} "
                  f"timeouts={c.timeouts} stale={bridge.stale_commands}", flush=True)
        rclpy.try_shutdown()
    return rc


def echo_main(argv=None) -> int:
    """``python -m hw_bridge.node --echo [--seconds S] [--warmup W] [--measure M]``: answer states
    with zero torque; with ``--measure`` print one JSON line with the sim-time rate measured over M
    seconds after W seconds of warm-up, then exit."""
    ap = argparse.ArgumentParser(prog="hw_bridge --echo")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--warmup", type=float, default=0.5)
    ap.add_argument("--measure", type=float, default=0.0)
    args, ros_args = ap.parse_known_args(argv)
    rclpy.init(args=["echo", *ros_args], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("hw_bridge_echo")
    echo = EchoController(node)
    holder = type("Stop", (), {"stop": False})()
    _install_stop(holder)
    print("echo ready", flush=True)
    try:
        deadline = time.monotonic() + args.seconds
        if args.measure > 0:
            while echo.first is None and time.monotonic() < deadline and not holder.stop:
                echo.spin(0.05)
            echo.spin(args.warmup, lambda: holder.stop)
            echo.mark_now()
            echo.spin(args.measure, lambda: holder.stop)
            print(json.dumps(echo.rate()), flush=True)
        else:
            echo.spin(args.seconds, lambda: holder.stop)
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
