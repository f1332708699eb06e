"""hw_bridge ROS 2 node: the ROS interface of :class:`hw_bridge.loop.BridgeLoop`.

A managed (lifecycle) node: *configure* opens the driver (states flow, damping), *activate* arms
(commands are applied; ``/hw_bridge/arm`` is the same transition), *deactivate* damps, *cleanup*
closes the driver. An e-stop or a driver fault leaves *active*. ``autostart`` (default ``active``)
is the state the node drives itself to at start-up. ``/diagnostics`` every ``diagnostics_period_s``.

Publishes ``/joint_states`` (every step), ``/clock`` (simulated drivers), ``/hw_bridge/ground_truth``
(simulated drivers, every ``ground_truth_every`` steps) and ``/hw_bridge/status``; subscribes
``/joint_command`` and ``/estop`` (best effort: reliable and best-effort publishers both match);
serves ``/hw_bridge/reset``, ``/hw_bridge/pause``, ``/hw_bridge/step``, ``/hw_bridge/estop`` and
``/hw_bridge/arm``. The interface and the loop: ``docs/bridge.md``.
The only hw_bridge module importing rclpy and the messages (with the benchmark peer).
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Optional

from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.serialization import deserialize_message
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

from bezier_leap_msgs.msg import BridgeStatus, GroundTruth, JointCommand
from bezier_leap_msgs.srv import Reset, Step
from bezier_leap import topics
from bezier_leap.cdr import GroundTruthCodec, JointCommandCodec, JointStateCodec, encode_clock
from bezier_leap.command import ActuatorCommand
from bezier_leap.sim.driver import DriverError, SimTruth

from node_kit.managed import ERROR, OK, WARN, DiagnosticReport
from node_kit.node import (DiagnosticsPublisher, autostart, declare_parameters, lifecycle_state, logged_transition,
                           qos_profile, ros_session)
from node_kit.params import ParamError

from .loop import BridgeLoop
from .params import PARAMS, BridgeConfigError, load_bridge_config, validate_bridge_config

__all__ = ["BridgeNode", "FastWait", "main", "SENSOR_QOS"]

SENSOR_QOS = qos_profile(topics.SENSOR_DATA)
CLOCK_QOS = qos_profile(topics.CLOCK_QOS)
STATUS_QOS = qos_profile(topics.RELIABLE)
ESTOP_QOS = qos_profile(topics.ESTOP_SUBSCRIPTION)
THROTTLE_S = 1.0   # [s] repeated warnings (rejected commands, timeouts) at most this often
INACTIVE_REASON = "inactive: commands are not applied until activate (/hw_bridge/arm)"
UNCONFIGURED = "not configured: no driver is open (lifecycle configure first)"


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _set_stamp(stamp, ns: int) -> None:
    stamp.sec = ns // 1_000_000_000
    stamp.nanosec = ns % 1_000_000_000


def _guarded(fn):
    """Service callbacks never take the loop down: an unexpected error becomes a failed response."""
    def wrapper(self, req, resp):
        if self.driver is None and fn.__name__ not in ("_srv_estop", "_srv_arm"):
            resp.success = False
            resp.message = UNCONFIGURED
            return resp
        try:
            return fn(self, req, resp)
        except Exception as exc:  # noqa: BLE001 - reported to the caller and logged
            self.log.error(f"{fn.__name__}: {type(exc).__name__}: {exc}")
            resp.success = False
            resp.message = f"internal error: {type(exc).__name__}: {exc}"
            return resp
    wrapper.__name__ = fn.__name__
    return wrapper


class FastWait:
    """A raw rclpy wait set over a fixed list of subscriptions and services, taken and answered
    directly (no executor in the hot path)."""

    def __init__(self, node, subs, srvs):
        self.subs = subs
        self.srvs = srvs
        self.ws = _rclpy.WaitSet(len(subs), 0, 0, 0, len(srvs), 0, node.context.handle)

    def wait(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` [s]; run the callbacks of everything that is ready."""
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


def decode_command(data: bytes) -> ActuatorCommand:
    """A serialized JointCommand as an ActuatorCommand (the CDR fast path, else rclpy)."""
    d = JointCommandCodec.decode(data)
    if d is None:   # unexpected layout: let rclpy deserialize it
        m = deserialize_message(data, JointCommand)
        return ActuatorCommand(m.effort.tolist(), m.position.tolist(), m.velocity.tolist(), m.kp.tolist(),
                               m.kd.tolist(), m.mode, _stamp_ns(m.header.stamp), m.sequence)
    stamp, seq, mode, v = d
    return ActuatorCommand(v[0:4], v[4:8], v[8:12], v[12:16], v[16:20], mode, stamp, seq)


class _ManagedNode(LifecycleNode):
    """The rclpy lifecycle node of a :class:`BridgeNode`: its transitions call the bridge."""

    def __init__(self, bridge: "BridgeNode", context: Optional[Context] = None):
        super().__init__("hw_bridge", context=context)
        self.bridge = bridge

    @logged_transition
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self.bridge.on_configure()

    @logged_transition
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self.bridge.on_activate()

    @logged_transition
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.bridge.disarm(INACTIVE_REASON)
        return TransitionCallbackReturn.SUCCESS

    @logged_transition
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.bridge.request_cleanup()
        return TransitionCallbackReturn.SUCCESS

    @logged_transition
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.bridge.closing = True
        self.bridge.stop_event.set()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        # a transition raised: the node ends unconfigured, so the driver is closed (damping first)
        self.get_logger().error(f"a transition from {state.label} failed with an error: closing the driver")
        if self.bridge.driver is not None:
            self.bridge.disarm("error processing: damping")
            self.bridge.request_cleanup()
        return TransitionCallbackReturn.SUCCESS


class BridgeNode(BridgeLoop):
    """The bridge loop with its ROS interface (see the module docstring)."""

    def __init__(self, cfg: dict, context: Optional[Context] = None):
        self.node = _ManagedNode(self, context)
        node = self.node
        self.log = node.get_logger()
        # parameters: YAML values as defaults, --ros-args overrides win
        p = validate_bridge_config(declare_parameters(node, PARAMS, cfg))
        node.add_on_set_parameters_callback(self._on_set_parameters)
        super().__init__(p, configure=False)
        self.configure_error = ""
        self._estop_pending = False        # an e-stop engaged while no driver was open
        self.js = JointStateCodec(topics.JOINT_STATE_NAMES)
        self.gt_codec = GroundTruthCodec()
        self._gt = SimTruth()
        self.status_msg = BridgeStatus()
        self.status_msg.driver = p["driver"]
        self.status_msg.lockstep = self.lockstep
        # /joint_states and /clock go out pre-serialized, /joint_command comes in raw (bezier_leap.cdr)
        self.pub_js = node.create_publisher(JointState, topics.JOINT_STATES, SENSOR_QOS)
        self.pub_clock = None              # /clock and ground truth: created at configure, for simulated drivers
        self.pub_gt = None
        self.pub_status = node.create_publisher(BridgeStatus, topics.BRIDGE_STATUS, STATUS_QOS)
        self.diagnostics = DiagnosticsPublisher(node, p["diagnostics_period_s"])
        self._diag_steps = (0, time.monotonic())
        self.sub_cmd = node.create_subscription(JointCommand, topics.JOINT_COMMAND, self._on_command, SENSOR_QOS,
                                                raw=True)
        self.sub_estop = node.create_subscription(Bool, topics.ESTOP_TOPIC, self._on_estop_topic, ESTOP_QOS)
        self.srv_reset = node.create_service(Reset, topics.RESET_SERVICE, self._srv_reset)
        self.srv_pause = node.create_service(SetBool, topics.PAUSE_SERVICE, self._srv_pause)
        self.srv_step = node.create_service(Step, topics.STEP_SERVICE, self._srv_step)
        self.srv_estop = node.create_service(SetBool, topics.ESTOP_SERVICE, self._srv_estop)
        self.srv_arm = node.create_service(Trigger, topics.ARM_SERVICE, self._srv_arm)
        self.fast = FastWait(node, [self.sub_cmd, self.sub_estop],
                             [self.srv_reset, self.srv_pause, self.srv_step, self.srv_estop, self.srv_arm])
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)

    # ------------------------------------------------------------------ lifecycle
    @property
    def lifecycle(self) -> str:
        """The node's lifecycle state label."""
        return lifecycle_state(self.node)

    def on_configure(self) -> TransitionCallbackReturn:
        """Open the driver; the bridge is inactive (damping) until activated."""
        try:
            self.configure()
        except DriverError as exc:
            self.configure_error = str(exc)
            self.log.error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.configure_error = ""
        self.guard.disarm(INACTIVE_REASON)
        if self._estop_pending:
            self.guard.engage_estop()
        # what a driver simulates is known once it is open
        if self.gt_enabled and self.pub_gt is None:
            self.pub_gt = self.node.create_publisher(GroundTruth, topics.GROUND_TRUTH, SENSOR_QOS)
        if self.simulated and self.p["publish_clock"] and self.pub_clock is None:
            self.pub_clock = self.node.create_publisher(Clock, topics.CLOCK, CLOCK_QOS)
        self.guard.update_state()
        self.log.info(f"configured: driver {self.p['driver']} open, inactive (damping)")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self) -> TransitionCallbackReturn:
        ok, msg = BridgeLoop.arm(self)
        if not ok:          # (one rclpy logging call site per severity)
            self.log.error(f"activate: {msg}")
            return TransitionCallbackReturn.FAILURE
        self.log.info(f"activate: {msg}")
        return TransitionCallbackReturn.SUCCESS

    def arm(self) -> tuple[bool, str]:
        """``/hw_bridge/arm``: the activate transition (refused while unconfigured, during an
        e-stop or a driver fault)."""
        state = self.lifecycle
        if self.driver is None:
            return False, f"arm refused: {UNCONFIGURED}"
        if state == "active":
            return BridgeLoop.arm(self)
        if state != "inactive":
            return False, f"arm refused: the node is {state}"
        if self.node.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            return False, f"arm refused: {self.guard.arm_refused() or 'activate failed (see the log)'}"
        return True, "armed (active): damping until the first valid command, then commands are applied"

    def on_disarmed(self, reason: str) -> None:
        if self.lifecycle == "active":
            self.node.trigger_deactivate()

    def estop_topic(self, on: bool) -> None:
        if self.driver is None:            # nothing to stop yet: the next configure comes up e-stopped
            self.t_estop_msg = time.monotonic()
            self._estop_pending = self._estop_pending or on
            return
        super().estop_topic(on)

    def set_estop(self, on: bool) -> tuple[bool, str]:
        if self.driver is None:
            self._estop_pending = on
            return True, (f"e-stop {'engaged' if on else 'released'} ({UNCONFIGURED}); a configure comes up "
                          f"{'e-stopped' if on else 'inactive'}")
        return super().set_estop(on)

    def request_cleanup(self) -> None:
        """The cleanup transition: leave the loop, close the driver outside it; an engaged e-stop
        carries over to the next configure."""
        self._estop_pending = self.guard.estop
        self.closing = True

    # ------------------------------------------------------------------ diagnostics
    def diagnostic_reports(self) -> list[DiagnosticReport]:
        """The bridge's ``/diagnostics``: its lifecycle and guard state, step rate, command age,
        the guard's counters and (udp) the link's datagram counters."""
        hw = self.p["driver"] if self.p["driver"] != "udp" else f"udp {self.p['udp_host']}:{self.p['udp_port']}"
        state = self.lifecycle
        if self.driver is None:
            msg = self.configure_error or UNCONFIGURED
            return [DiagnosticReport("hw_bridge: driver", ERROR if self.configure_error else WARN, msg, hw,
                                     {"lifecycle": state, "estop_pending": self._estop_pending})]
        guard = self.guard
        now = time.monotonic()
        steps0, t0 = self._diag_steps
        rate = (self.state.step - steps0) / (now - t0) if now > t0 else 0.0
        self._diag_steps = (self.state.step, now)
        level = ERROR if guard.fault or guard.estop else OK if state == "active" and guard.state == "ok" else WARN
        last = self.last_valid_wall
        c = guard.counters
        values = {"lifecycle": state, "state": guard.state, "reason": guard.reason, "mode": self.p["mode"],
                  "paused": self.paused, "steps": self.state.step, "step_rate_hz": rate, "sim_time_s": self.sim_time,
                  "command_age_ms": (now - last) * 1e3 if last is not None else -1.0,
                  "commands_accepted": c.commands_accepted, "commands_rejected": c.commands_rejected,
                  "commands_ignored": c.commands_ignored, "torque_clamps": c.torque_clamps,
                  "joint_limit_hits": c.joint_limit_hits, "timeouts": c.timeouts,
                  "stale_commands": self.stale_commands, **{f"refused_{k}": v for k, v in self.refused.items()}}
        stats = getattr(self.driver, "stats", None)
        if stats is not None:
            link = stats()
            values.update({"link_rx_accepted": link["rx_accepted"], "link_tx_packets": link["tx_packets"],
                           "link_resends": link["resends"], "link_handshakes": link["handshakes"],
                           "link_implausible_states": link["implausible_states"],
                           **{f"link_rejected_{k}": v for k, v in link["rx_rejected"].items()}})
        return [DiagnosticReport("hw_bridge: driver", level, f"{state}, {guard.state}: {guard.reason}", hw, values)]

    def serve(self) -> None:
        """Run until stopped: the loop while a driver is open, else only the lifecycle services
        (and the e-stop) until a configure transition opens one."""
        announced = False
        while not self.stop_event.is_set():
            if self.driver is None:
                if not announced:
                    print("hw_bridge unconfigured: waiting for a configure transition", flush=True)
                    announced = True
                self.executor.spin_once(timeout_sec=0.05)
                self.diagnostics.publish_if_due(self.diagnostic_reports)
                continue
            announced = False
            self.run()
            if self.closing:
                BridgeLoop.shutdown(self)
                self.closing = False
                self.log.info("cleaned up: driver closed, unconfigured")

    # ------------------------------------------------------------------ I/O hooks of the loop
    def wait(self, timeout_s: float) -> None:
        self.fast.wait(timeout_s)

    def spin_slow(self) -> None:
        self.executor.spin_once(timeout_sec=0)
        self.diagnostics.publish_if_due(self.diagnostic_reports)

    def poll_estop(self) -> None:
        sub = self.sub_estop
        while True:
            r = sub.handle.take_message(sub.msg_type, sub.raw)
            if r is None:
                break
            sub.callback(r[0])
        srv = self.srv_estop
        while True:
            r = srv.handle.service_take_request(srv.srv_type.Request)
            if r is None or r[1] is None:
                break
            req, header = r
            srv.send_response(srv.callback(req, srv.srv_type.Response()), header)

    def log_info(self, msg: str) -> None:
        self.log.info(msg)

    def log_warning(self, msg: str, throttle: bool = False) -> None:
        if throttle:
            self.log.warning(msg, throttle_duration_sec=THROTTLE_S)
        else:
            self.log.warning(msg)

    def log_error(self, msg: str) -> None:
        self.log.error(msg)

    def publish_state(self) -> None:
        st = self.state
        js = self.js
        js.position[:] = st.q_t
        js.velocity[:] = st.dq_t
        js.effort[3:] = st.tau
        self.pub_js.publish(js.encode(self.pub_stamp_ns))

    def publish_clock(self) -> None:
        if self.pub_clock is not None:
            self.pub_clock.publish(encode_clock(self.state.stamp_ns))

    def publish_ground_truth(self) -> None:
        g = self.driver.ground_truth(self._gt)
        if g is None:           # udp: this state came without ground truth
            return
        self.pub_gt.publish(self.gt_codec.encode(self.state.stamp_ns, g.q, g.dq, g.torso_position, g.grf_front,
                                                 g.grf_hind, g.contact_front, g.contact_hind, g.body_contact))

    def publish_status(self, now: float) -> None:
        guard = self.guard
        m = self.status_msg
        _set_stamp(m.header.stamp, self.state.stamp_ns if self.simulated else time.time_ns())
        m.state = guard.state
        m.fault = guard.reason
        m.paused = self.paused
        m.steps = self.state.step
        m.sim_time = self.sim_time
        last = self.last_valid_wall
        m.command_age_ms = (now - last) * 1e3 if last is not None else -1.0
        c = guard.counters
        m.commands_rejected = c.commands_rejected
        m.torque_clamps = c.torque_clamps
        m.joint_limit_hits = c.joint_limit_hits
        self.pub_status.publish(m)

    # ------------------------------------------------------------------ callbacks
    def _on_set_parameters(self, params: list) -> SetParametersResult:
        new = dict(self.p)
        for prm in params:
            new[prm.name] = prm.value
        why = self.update_parameters(new)
        return SetParametersResult(successful=why is None, reason=why or "")

    def _on_command(self, data: bytes) -> None:
        self.on_command(decode_command(data))

    def _on_estop_topic(self, msg: Bool) -> None:
        self.estop_topic(msg.data)

    @_guarded
    def _srv_estop(self, req, resp):
        resp.success, resp.message = self.set_estop(bool(req.data))
        return resp

    @_guarded
    def _srv_arm(self, req, resp):
        resp.success, resp.message = self.arm()
        return resp

    @_guarded
    def _srv_pause(self, req, resp):
        resp.message = self.set_paused(bool(req.data))
        resp.success = True
        return resp

    @_guarded
    def _srv_step(self, req, resp):
        resp.success, resp.message = self.step_paused(req.steps)
        resp.sim_time = self.sim_time
        return resp

    @_guarded
    def _srv_reset(self, req, resp):
        resp.success, resp.message = self.reset_to(req.posture, req.q)
        return resp


# ---------------------------------------------------------------------------------- entry point

def main(argv: Optional[list] = None) -> int:
    """``hw_bridge [--config FILE] [--ros-args ...]``: run the node until SIGINT/SIGTERM."""
    argv = list(sys.argv[1:] if argv is None else argv)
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
    rc = 0
    bridge = None
    with ros_session(["hw_bridge", *ros_args]) as stop:
        try:
            bridge = BridgeNode(cfg)
            bridge.stop_event = stop          # a signal (also one during start-up) ends serve()
            try:
                autostart(bridge.node, bridge.p["autostart"])
            except RuntimeError as exc:
                if bridge.driver is None:     # configure failed: nothing to serve with
                    raise DriverError(bridge.configure_error or str(exc)) from None
                bridge.log.error(f"{exc}: serving inactive (damping)")
            bridge.serve()
        except (BridgeConfigError, ParamError, DriverError) as exc:
            print(f"hw_bridge: {exc}", file=sys.stderr, flush=True)
            rc = 2
        except KeyboardInterrupt:
            pass
        finally:
            if bridge is not None:
                configured = bridge.driver is not None
                bridge.shutdown()
                if configured:
                    print(f"hw_bridge stopped: {bridge.summary()}", flush=True)
    return rc

if __name__ == "__main__":
    sys.exit(main())
