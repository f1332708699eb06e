"""The bridge's loop, ROS-free: which command drives which step, pacing, faults, pause and reset.

:class:`BridgeLoop` holds the driver, the command guard and the state, and runs the lockstep or
real-time loop; the ROS node (:class:`hw_bridge.node.BridgeNode`) subclasses it and supplies the
I/O hooks (publishing, waiting for messages, logging). :func:`make_driver` builds a driver by
name. The loop's rules (lockstep answers, command timeout and free run, determinism):
``docs/bridge.md``.
"""
from __future__ import annotations

import threading
import logging
import time
from dataclasses import replace
from typing import Any, Optional

from bezier_leap.command import MODE_DAMPING, ActuatorCommand
from bezier_leap.robot_params import load_robot_params
from bezier_leap.sim.command_guard import CommandGuard, guard_overrides, validate_command
from bezier_leap.sim.driver import DRIVER_NAMES, Driver, DriverError, RobotState, nonfinite_state
from bezier_leap.sim.mujoco_driver import MujocoDriver
from bezier_leap.sim.perturbation import PerturbationError, load_perturbation

from .params import BridgeConfigError, guard_config, validate_bridge_config
from .state_check import StateEnvelope
from .udp_driver import UdpDriver

__all__ = ["BridgeLoop", "make_driver", "open_driver", "MAX_STEP_SIM_S", "RECOVERY_WINDOW_NS"]

MAX_STEP_SIM_S = 1.0               # [s] most simulated time one step request may ask for
# after a timeout, a valid answer to any state of the last 0.2 s of sim time resumes lockstep
RECOVERY_WINDOW_NS = 200_000_000
MAX_LAG_S = 0.05                   # pacing: a deadline loop this far behind restarts from now (no catching up)
SLOW_PERIOD_S = 0.1                # housekeeping period: other ROS entities, driver fault checks

_log = logging.getLogger("hw_bridge")


def make_driver(name: str, **kwargs: Any) -> Driver:
    """``make_driver("mujoco", params=None, posture=...)`` or ``make_driver("udp", host=..., port=..., ...)``:
    the keyword arguments go to the driver's constructor."""
    if name == "mujoco":
        return MujocoDriver(**kwargs)
    if name == "udp":
        return UdpDriver(**kwargs)
    raise ValueError(f"unknown driver {name!r}; expected one of {DRIVER_NAMES}")


def open_driver(p: dict) -> Driver:
    """The driver the validated bridge parameters ``p`` ask for, opened, in the initial posture
    (a udp driver that is a simulator is reset to it too; its session is armed later, by
    :meth:`BridgeLoop.run`, right before commands flow). Raises DriverError."""
    lockstep = p["mode"] == "lockstep"
    spec = None
    if p.get("perturbation_file"):
        if p["driver"] != "mujoco":
            raise DriverError(f"perturbation_file: only the mujoco driver simulates a perturbed world, not "
                              f"driver={p['driver']}")
        try:
            spec = load_perturbation(p["perturbation_file"])
        except PerturbationError as exc:
            raise DriverError(f"perturbation_file: {exc}") from None
    if p["driver"] == "mujoco":
        driver = make_driver("mujoco", posture=p["initial_posture"], perturbation=spec)
    else:
        params = load_robot_params()
        envelope = StateEnvelope.from_params(params, joint_margin=p["udp_joint_margin"],
                                             max_joint_velocity=p["udp_max_joint_velocity"],
                                             max_base_speed=p["udp_max_base_speed"])
        driver = make_driver("udp", host=p["udp_host"], port=p["udp_port"], local_port=p["udp_local_port"],
                             lockstep=lockstep, driver_timeout_s=p["driver_timeout_s"],
                             open_timeout_s=p["udp_connect_timeout_s"],
                             resend_s=min(p["lockstep_resend_s"], p["driver_timeout_s"] / 4),
                             timestep=float(params.mujoco.timestep), key_file=p["udp_key_file"],
                             envelope=envelope, clock_tolerance_s=p["udp_clock_tolerance_s"],
                             idle_kd=p["kd_safe"])
    driver.open()
    if p["driver"] == "udp" and driver.simulated:
        driver.reset(posture=p["initial_posture"])   # a simulator starts from the initial posture too
    return driver


class BridgeLoop:
    """The bridge without ROS: a driver, a :class:`CommandGuard` and the loop (see ``docs/bridge.md``).

    ``p``: validated bridge parameters (:func:`hw_bridge.params.load_bridge_config`). A subclass
    supplies the I/O: :meth:`wait`, :meth:`spin_slow`, the ``publish_*`` hooks and the ``log_*``
    hooks; the inputs arrive through :meth:`on_command`, :meth:`estop_topic` and the request
    methods (:meth:`set_estop`, :meth:`arm`, :meth:`set_paused`, :meth:`step_paused`,
    :meth:`reset_to`).

    ``configure=False``: the driver is opened later, by :meth:`configure` (a managed node's
    configure transition); :meth:`shutdown` closes it again.

    The e-stop: engaging drops the held command and damps (latched); a release leaves the bridge
    *idle* (damping, commands not applied) until :meth:`arm`; :meth:`disarm` goes idle too.
    Both an e-stop and a driver fault call :meth:`on_disarmed`. With ``estop_heartbeat_timeout_s``
    > 0 the e-stop topic is a dead-man heartbeat: no message for that long engages the e-stop.
    """

    def __init__(self, p: dict, configure: bool = True):
        self.stop_event = threading.Event()   # set: leave run() (a signal, or the owner)
        self.closing = False                  # set: leave run() and close the driver (a cleanup)
        self.p = p
        self.lockstep = p["mode"] == "lockstep"
        self.driver: Optional[Driver] = None
        if configure:
            self.configure()

    def configure(self) -> None:
        """Open the driver and set up the loop's state around it (the guard armed). Raises
        DriverError."""
        p = self.p
        self.closing = False
        self.driver = open_driver(p)
        self.driver_armed = False
        self.guard = CommandGuard(guard_config(p, getattr(self.driver, "params", None)),
                                  self.driver.command_delay_steps)
        self.simulated = self.driver.simulated
        self.dt = self.driver.timestep
        self.state = RobotState()           # reused every step
        self.driver.read_state(out=self.state)
        # ground truth: MuJoCo every ground_truth_every steps; udp: what a simulated driver sends
        self.gt_enabled = self.simulated and p["ground_truth_every"] > 0
        self.gt_from_driver = p["driver"] != "mujoco"
        self.gt_every = p["ground_truth_every"]
        self.status_period = 1.0 / p["status_rate_hz"]
        # loop state
        self.paused = False
        self.answer: Optional[ActuatorCommand] = None   # lockstep: the command answering the current state
        self.waiting_first = bool(p["hold_until_first_command"]) and self.lockstep
        self.free_running = False
        self.t_wait = time.monotonic()     # lockstep: since when we wait for the answer to the current state
        self.t_pub = 0.0
        self.t_status = 0.0
        self.t_slow = 0.0
        self.last_valid_wall: Optional[float] = None
        self.stale_commands = 0
        # real time: the sequence of the last accepted command, and refusals by reason
        self.last_sequence: Optional[int] = None
        self.refused = {"stale": 0, "ahead": 0, "sequence": 0}
        self.pub_stamp_ns = 0              # stamp of the newest published state (sim or wall time)
        self.t_estop_msg = time.monotonic()   # last e-stop topic message (the heartbeat)
        self.pending_status = True
        self._next_deadline: Optional[float] = None

    # ------------------------------------------------------------------ I/O hooks (the node)
    def wait(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for incoming messages and requests and handle them."""
        time.sleep(max(0.0, timeout_s))

    def spin_slow(self) -> None:
        """Serve the entities outside the hot path (called every ``SLOW_PERIOD_S``)."""

    def poll_estop(self) -> None:
        """Take pending e-stop inputs (topic and service) without blocking; called between the
        steps of a step request, where nothing else is served."""

    def publish_state(self) -> None:
        """Publish ``self.state`` with the stamp ``self.pub_stamp_ns``."""

    def publish_clock(self) -> None:
        """Publish the sim time of ``self.state`` (simulated drivers)."""

    def publish_ground_truth(self) -> None:
        """Publish the driver's ground truth of ``self.state`` (if the driver has it)."""

    def publish_status(self, now: float) -> None:
        """Publish the status (``self.guard``, ``self.paused``, ``self.state``; ``now``: monotonic time)."""

    def on_disarmed(self, reason: str) -> None:
        """An e-stop was engaged or a driver fault latched (``reason``): commands are no longer
        applied. A managed node leaves its active state here."""

    def log_info(self, msg: str) -> None:
        _log.info(msg)

    def log_warning(self, msg: str, throttle: bool = False) -> None:
        """``throttle``: a message that may repeat at the loop rate (the node logs it at most once a second)."""
        _log.warning(msg)

    def log_error(self, msg: str) -> None:
        _log.error(msg)

    # ------------------------------------------------------------------ inputs
    @property
    def sim_time(self) -> float:
        """Sim time of the current state [s] (0 for a real driver)."""
        return self.state.t if self.simulated else 0.0

    def update_parameters(self, new: dict) -> Optional[str]:
        """Apply changed parameter values ``new`` (all parameters): None, or why they are refused."""
        try:
            new = validate_bridge_config(new)
        except BridgeConfigError as exc:
            return str(exc)
        self.p = new
        self.guard.cfg = replace(self.guard.cfg, **guard_overrides(new))
        return None

    def on_command(self, cmd: ActuatorCommand) -> None:
        """A command arrived. Real time: its stamp and sequence checked (:meth:`order_check`),
        then validated and held at once. Lockstep: kept if it answers the current state (or,
        while free running after a timeout, a recent one)."""
        if not self.lockstep:
            guard = self.guard
            why = self.order_check(cmd)
            if why is not None:
                guard.refuse()
                self._warn_reject(why)
                return
            why = guard.submit(cmd, time.monotonic())
            if why is None:
                self.last_valid_wall = time.monotonic()
                self.last_sequence = cmd.sequence
            elif not (guard.estop or guard.idle):     # not a bad command: the e-stop or idle state
                self._warn_reject(why)
            return
        stamp = cmd.stamp_ns
        cur = self.state.stamp_ns
        if stamp == cur or (self.free_running and cur - RECOVERY_WINDOW_NS <= stamp < cur):
            self.answer = cmd
        else:
            self.stale_commands += 1

    def order_check(self, cmd: ActuatorCommand) -> Optional[str]:
        """Real time: None if ``cmd`` may be applied as far as its stamp and sequence go, else why
        not (counted in ``refused``). Refused: a stamp ahead of the newest published state, a
        stamp older than it by more than ``command_timeout_s`` (stale), a sequence number not
        above the last accepted one (old or replayed; a reset or an arm starts a new sequence)."""
        ref = self.pub_stamp_ns
        stamp = cmd.stamp_ns
        if stamp > ref:
            self.refused["ahead"] += 1
            return (f"stamp {stamp * 1e-9:.6f} s is ahead of the newest state ({ref * 1e-9:.6f} s): "
                    "a command answers a published state")
        limit = self.p["command_timeout_s"]
        if ref - stamp > limit * 1e9:
            self.refused["stale"] += 1
            return (f"stale command: stamp {stamp * 1e-9:.6f} s is {(ref - stamp) * 1e-9:.3f} s older than the "
                    f"newest state (> command_timeout_s = {limit} s)")
        last = self.last_sequence
        if last is not None and cmd.sequence <= last:
            self.refused["sequence"] += 1
            return (f"sequence {cmd.sequence} not above the last accepted {last} (old or repeated command; "
                    "a reset or /hw_bridge/arm starts a new sequence)")
        return None

    def _warn_reject(self, why: str) -> None:
        self.pending_status = True
        self.log_warning(f"command rejected: {why}", throttle=True)

    def estop_topic(self, on: bool) -> None:
        """The e-stop topic: true latches the e-stop; false is only a heartbeat (release with
        :meth:`set_estop`). Every message counts as the heartbeat."""
        self.t_estop_msg = time.monotonic()
        if on:
            self._engage("e-stop engaged (topic): damping; release, then arm")

    def _engage(self, msg: str) -> None:
        if self.guard.estop:
            return
        self.log_warning(msg)
        self.guard.engage_estop()
        self.guard.update_state()
        self.pending_status = True
        self.on_disarmed(msg)

    def heartbeat_lost(self, now: float) -> Optional[str]:
        """With ``estop_heartbeat_timeout_s`` > 0: why the heartbeat counts as lost at monotonic
        time ``now`` (no e-stop topic message for that long), else None."""
        limit = self.p["estop_heartbeat_timeout_s"]
        if limit > 0.0 and now - self.t_estop_msg > limit:
            return (f"no /estop heartbeat for {now - self.t_estop_msg:.3f} s "
                    f"(> estop_heartbeat_timeout_s = {limit} s)")
        return None

    def _check_heartbeat(self, now: float) -> None:
        if not self.guard.estop:
            why = self.heartbeat_lost(now)
            if why is not None:
                self._engage(f"e-stop engaged: {why}")

    def set_estop(self, on: bool) -> tuple[bool, str]:
        """Engage or release the e-stop; returns (success, message). A release leaves the bridge
        idle until :meth:`arm`; it is refused while the heartbeat is lost."""
        if on:
            self._engage("e-stop engaged (service)")
            return True, "e-stop engaged: damping until released and re-armed"
        if not self.guard.estop:
            return True, ("e-stop not engaged" + (": idle, call /hw_bridge/arm to apply commands"
                                                  if self.guard.idle else ""))
        why = self.heartbeat_lost(time.monotonic())
        if why is not None:
            return False, f"release refused: {why}"
        self.guard.release_estop()
        msg = "e-stop released: idle (damping, commands not applied) until /hw_bridge/arm"
        self.log_warning(msg)
        self.pending_status = True
        self.guard.update_state()
        return True, msg

    def arm(self) -> tuple[bool, str]:
        """Re-arm after an e-stop release: commands are applied again (damping until the first
        valid one); a remote driver is re-armed too. Returns (success, message); refused while
        the e-stop is engaged or a driver fault is latched."""
        guard = self.guard
        if not guard.idle and not guard.estop and not guard.fault:
            return True, "already armed"
        why = guard.arm()
        if why is not None:
            return False, f"arm refused: {why}"
        why = self._arm_driver()
        if why is not None:
            return False, f"arm failed: {why}"
        self.last_sequence = None
        self.waiting_first = bool(self.p["hold_until_first_command"]) and self.lockstep
        self.t_wait = time.monotonic()
        self.pending_status = True
        guard.update_state()
        self.log_warning("armed: commands are applied again")
        return True, "armed: damping until the first valid command, then commands are applied"

    def disarm(self, reason: str) -> None:
        """Stop applying commands (the held one is dropped; damping) until :meth:`arm`."""
        self.guard.disarm(reason)
        self.guard.update_state()
        self.pending_status = True

    def set_paused(self, on: bool) -> str:
        """Pause or resume; returns the message."""
        self.paused = bool(on)
        if not self.paused:
            self.t_wait = time.monotonic()
            self._next_deadline = None
        self.pending_status = True
        return "paused" if self.paused else "running"

    @property
    def max_step_request(self) -> int:
        """Most steps one step request may ask for: ``MAX_STEP_SIM_S`` of simulated time."""
        return int(MAX_STEP_SIM_S / self.dt + 1e-6)

    def step_paused(self, steps: int) -> tuple[bool, str]:
        """While paused: advance ``steps`` steps (0: none, e.g. to read the sim time of a reset),
        at most ``MAX_STEP_SIM_S`` of simulated time. The e-stop is checked between the steps:
        an engaged one ends the request (damping). Returns (success, message)."""
        if not self.paused:
            return False, "not paused: call /hw_bridge/pause with data=true first"
        limit = self.max_step_request
        if steps < 0 or steps > limit:
            return False, (f"steps = {steps} refused: one step request is at most {MAX_STEP_SIM_S:g} s of "
                           f"simulated time ({limit} steps of {self.dt * 1e3:g} ms)")
        if self.guard.fault:
            return False, f"driver fault: {self.guard.fault} (reset first)"
        if self.guard.estop and steps > 0:
            return False, "e-stop engaged: no stepping (release, then /hw_bridge/arm)"
        n = 0
        for _ in range(steps):
            self.poll_estop()
            self._check_heartbeat(time.monotonic())
            if self.guard.estop:
                self.guard.update_state()
                self._publish_status()
                return False, f"e-stop engaged after {n} of {steps} steps: stopped, damping"
            if not self._advance(None):
                break
            n += 1
        return n == steps, f"stepped {n} of {steps}"

    def reset_to(self, posture: str, q: list) -> tuple[bool, str]:
        """Reset the driver to a named posture, or to a CoM-base ``q`` (7) at rest; clears a fault
        and drops the held command. Returns (success, message)."""
        try:
            if posture:
                self.driver.reset(posture=posture)
            elif len(q):
                self.driver.reset(q=list(q))
            else:
                raise DriverError("give a posture name or 7 values of q "
                                  "(x_com, z_com, q_tor, q_F1, q_F2, q_H1, q_H2)")
        except (DriverError, ValueError) as exc:
            return False, f"reset failed: {exc}"
        why = self._arm_driver()     # a reset is the operator's explicit act: it re-arms a remote driver
        if why is not None:
            return False, f"reset done, but {why}"
        self.driver.read_state(out=self.state)
        bad = nonfinite_state(self.state)
        if bad is not None:
            self._fault(bad)
            return False, f"reset done, but the driver reports a {bad}"
        self.guard.clear_fault()
        self.last_sequence = None
        self.guard.drop_command("reset: waiting for a command")
        self.answer = None
        self.free_running = False
        self.waiting_first = bool(self.p["hold_until_first_command"]) and self.lockstep
        self.t_wait = time.monotonic()
        self._publish_state()
        self.guard.update_state()
        self.pending_status = True
        return True, f"reset to {posture or 'q'} at t = {self.state.t:.6f} s"

    # ------------------------------------------------------------------ one step
    def _state_stamp_ns(self) -> int:
        """The current state's stamp on the clock its JointState carries and commands echo [ns]:
        the simulation's time, or this host's wall clock for a real driver."""
        return self.state.stamp_ns if self.simulated else time.time_ns()

    def _publish_state(self) -> None:
        self.pub_stamp_ns = self._state_stamp_ns()
        self.publish_state()
        self.t_pub = time.monotonic()

    def _publish_status(self) -> None:
        now = time.monotonic()
        self.publish_status(now)
        self.t_status = now
        self.pending_status = False

    def _advance(self, now: Optional[float]) -> bool:
        """Compute the safe torque, step the driver, publish. ``now``: wall time for the command
        timeout (real-time mode) or None. False if the driver did not deliver a new state."""
        st = self.state
        drv = self.driver
        guard = self.guard
        guard.command_driver(drv, st.q_t[3:7].tolist(), st.dq_t[3:7].tolist(), now, self._state_stamp_ns())
        if not drv.step():
            faults = drv.faults()
            self._fault("; ".join(faults) if faults else "driver did not answer the command")
            return False
        drv.read_state(out=st)
        bad = nonfinite_state(st)
        if bad is not None:               # never published; damping from the next step on
            self._fault(bad)
            return False
        self._publish_state()
        self.publish_clock()
        if self.gt_enabled and (self.gt_from_driver or st.step % self.gt_every == 0):
            self.publish_ground_truth()
        if guard.changed():
            self._publish_status()
        return True

    def _fault(self, reason: str) -> None:
        new = not self.guard.fault
        if new:
            self.log_error(f"driver fault: {reason}")
        self.guard.set_fault(reason)
        self.guard.update_state()
        self.pending_status = True
        if new:
            self.on_disarmed(f"driver fault: {reason}")

    def _pace(self, now: float) -> bool:
        """Deadline pacing at the step period: True when a step is due (the deadline moves on;
        the messages that arrived meanwhile are taken first), else wait for messages until it
        and return False."""
        if self._next_deadline is None:
            self._next_deadline = now
        rem = self._next_deadline - now
        if rem > 0:
            self.wait(rem)
            return False
        # a loop that runs behind its deadlines never waits: take the commands (and requests)
        # now, or the step would apply a command many steps old
        self.wait(0.0)
        self._next_deadline += self.dt
        if now - self._next_deadline > MAX_LAG_S:
            self._next_deadline = now
        return True

    # ------------------------------------------------------------------ housekeeping
    def _housekeeping(self, now: float) -> None:
        self._check_heartbeat(now)
        if now - self.t_slow > SLOW_PERIOD_S:
            self.t_slow = now
            self.spin_slow()
            if not self.guard.fault:
                faults = self.driver.faults()
                if faults:
                    self._fault("; ".join(faults))
        if self.pending_status or now - self.t_status >= self.status_period:
            self.guard.update_state()
            self.guard.changed()
            self._publish_status()

    def _fault_loop_once(self) -> None:
        """Driver fault: keep sending damping (in case the driver comes back), report."""
        st = self.state
        guard = self.guard
        tau = guard.damping(st.dq_t[3:7].tolist())
        self.driver.write_command(tau, MODE_DAMPING, guard.cfg.kd_safe)
        if self.driver.step(timeout=0.01):
            self.driver.read_state(out=st)
            if nonfinite_state(st) is None:
                self._publish_state()
        self.wait(0.0 if self.driver.self_paced or self.driver.name == "udp" else 0.01)

    # ------------------------------------------------------------------ loops
    def _arm_driver(self) -> Optional[str]:
        """Arm a driver that needs it (udp: the driver applies torque only in an armed session,
        and a tripped watchdog stays tripped until this). None, or why it failed (then a fault)."""
        arm = getattr(self.driver, "arm", None)
        if arm is None:
            return None
        try:
            arm()
        except DriverError as exc:
            self._fault(f"arming the driver failed: {exc}")
            return f"arming the driver failed: {exc}"
        self.driver_armed = True
        return None

    def run(self) -> None:
        """Serve until ``stop_event`` or ``closing`` is set: the lockstep or the real-time loop (a
        remote driver is armed first unless the bridge is idle or has armed it already)."""
        if not (self.guard.idle or self.driver_armed):
            self._arm_driver()
        bad = nonfinite_state(self.state)
        if bad is not None:
            self._fault(bad)
        else:
            self._publish_state()
        self.t_estop_msg = time.monotonic()     # the heartbeat is timed from the start of serving
        self._publish_status()
        print("hw_bridge ready", flush=True)
        self.log_info(f"serving: driver={self.p['driver']} mode={self.p['mode']} dt={self.dt * 1e3:.3f} ms")
        if self.lockstep:
            self._run_lockstep()
        else:
            self._run_realtime()

    def _held(self, now: float, republish: bool) -> bool:
        """The part both loops share: housekeeping, then True if this iteration is taken by a
        driver fault or a pause (paused lockstep re-publishes the state so late joiners see it)."""
        self._housekeeping(now)
        if self.guard.fault:
            self._fault_loop_once()
            return True
        if self.paused:
            self.wait(0.01)
            self.driver.idle()
            if republish and now - self.t_pub > 0.1:
                self._publish_state()
            return True
        return False

    def _run_lockstep(self) -> None:
        guard = self.guard
        self._next_deadline = None
        while not (self.stop_event.is_set() or self.closing):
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
                self.wait(wait if wait > 0.0 else 0.0)
                ans = self.answer
            if ans is not None:
                self.answer = None
                if ans.stamp_ns == self.state.stamp_ns:
                    self._step_with(ans)
                continue
            now = time.monotonic()
            if not self.waiting_first and now - self.t_wait > self.p["command_timeout_s"]:
                guard.declare_timeout(f"command timeout: no answer to the state at t = {self.state.t:.4f} s "
                                      f"within {self.p['command_timeout_s']} s; damping at real time")
                self.log_warning("command timeout: damping", throttle=True)
                self.free_running = True
                self._next_deadline = now
                self.pending_status = True
                continue
            if now - self.t_pub >= resend:
                self._publish_state()
                self.driver.idle()

    def _step_with(self, ans: ActuatorCommand) -> None:
        """Lockstep: ``ans`` answers the current state: validate, step, publish."""
        why = self.guard.submit(ans, None)
        if why is None:
            self.waiting_first = False
            self.last_valid_wall = time.monotonic()
        elif not (self.guard.estop or self.guard.idle):   # not a bad command: the e-stop or idle state
            self._warn_reject(why)
        self._advance(None)
        self.t_wait = time.monotonic()

    def _free_run_once(self) -> None:
        """Lockstep after a command timeout: damping steps at wall pace; a valid answer to a
        recent state returns to strict lockstep."""
        ans = self.answer
        if ans is not None:
            self.answer = None
            if validate_command(ans, self.guard.cfg) is None:
                self.free_running = False
                if ans.stamp_ns == self.state.stamp_ns:
                    self._step_with(ans)
                else:                     # answers an older state: wait for an answer to this one
                    self.t_wait = time.monotonic()
                    self._publish_state()
                return
        if self._pace(time.monotonic()):
            self._advance(None)

    def _run_realtime(self) -> None:
        drv = self.driver
        self._next_deadline = None
        while not (self.stop_event.is_set() or self.closing):
            now = time.monotonic()
            if self._held(now, republish=False):
                continue
            if drv.self_paced:
                self.wait(0.0)
                self._advance(time.monotonic())
                continue
            if self._pace(now):
                self._advance(now)

    def shutdown(self) -> None:
        """Close the driver (a remote driver gets a damping command first); the bridge is then
        unconfigured (:meth:`configure` opens a driver again)."""
        driver, self.driver = self.driver, None
        if driver is None:
            return
        try:
            driver.close()
        except Exception:
            pass

    def summary(self) -> str:
        """One line: steps, sim time and the guard's counters."""
        c = self.guard.counters
        r = self.refused
        return (f"steps={self.state.step} t={self.state.t:.4f} s rejected={c.commands_rejected} "
                f"clamps={c.torque_clamps} limit_hits={c.joint_limit_hits} timeouts={c.timeouts} "
                f"stale={self.stale_commands} ignored={c.commands_ignored} refused_stale={r['stale']} "
                f"refused_ahead={r['ahead']} refused_sequence={r['sequence']}")

