"""``bezier_leap_driver_sim``: a motor-driver simulator serving the wire protocol, backed by MuJoCo.

It plays the role of the robot's motor driver for the ``udp`` driver of hw_bridge, on the
loopback interface only, and is the reference peer of wire protocol v3 (docs/wire_protocol.md):
the handshake and session rules are :class:`hw_bridge.driver_link.DriverLink`'s, plus arming and
the latching watchdog here. ``bezier_leap_driver_sim --key-file KEY --port 47100 --mode lockstep``,
then ``hw_bridge -p driver:=udp -p udp_key_file:=KEY``. How it steps in lockstep and real time,
resets, and sends ground truth: ``docs/bridge.md``. Prints ``driver_sim ready port=<port>
mode=<mode>`` when serving (``--port 0`` picks a free port) and a stats line on exit
(SIGINT/SIGTERM or ``--seconds``).
"""
from __future__ import annotations

import argparse
import ipaddress
import math
import signal
import socket
import sys
import time
from typing import Callable, Optional

from bezier_leap.command import NO_GAINS, JointGains, joint_law
from bezier_leap.sim.mujoco_driver import MujocoDriver

from . import protocol
from .driver_link import DriverLink, Session
from .link_key import KeyFileError, load_key
from .protocol import SessionExhausted

__all__ = ["DriverSim", "main", "REALTIME_WATCHDOG_S", "LOCKSTEP_WATCHDOG_S"]

REALTIME_WATCHDOG_S = 0.1   # [s] real time: no valid COMMAND for this long trips the watchdog
# [s] lockstep: no valid datagram for this long trips it. The simulation moves only on commands,
# so this guards against a vanished host; long enough that a host process stalled by a loaded
# machine does not trip it
LOCKSTEP_WATCHDOG_S = 1.0


def _print(msg: str) -> None:
    print(f"driver_sim: {msg}", flush=True)


class DriverSim:
    """The simulator: a MuJoCo driver behind a UDP socket on ``host``:``port`` (loopback only).

    ``lockstep``: step once per command answering the latest state (else step at wall pace);
    ``posture``: initial posture; ``watchdog_s``: trip the latching watchdog after this long
    without a command (lockstep: without any datagram of the session; None: the mode's default);
    ``kd_damping``: driver-side damping gain [N m s/rad]; ``ground_truth_every``: send STATE_TRUTH
    for every N-th step (0 = never); ``key_file``: the pre-shared key file (mode 0600), or ``psk``
    the key itself; ``log``: where events go. Raises KeyFileError for an unusable key file.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, lockstep: bool = True,
                 posture: str = "crouch", watchdog_s: Optional[float] = None, kd_damping: float = 0.5,
                 ground_truth_every: int = 10, key_file: str = "", psk: Optional[bytes] = None,
                 log: Callable[[str], None] = _print):
        try:
            if not ipaddress.ip_address(host).is_loopback:
                raise ValueError
        except ValueError:
            raise SystemExit(f"driver_sim: refusing to serve on {host!r}: loopback addresses only") from None
        psk = load_key(key_file) if psk is None else psk
        self.log = log
        self.drv = MujocoDriver(posture=posture)
        self.drv.open()
        self.torque_limit = float(self.drv.params.torque_limit)
        self.lockstep = lockstep
        self.watchdog_s = float(watchdog_s if watchdog_s is not None else
                                (LOCKSTEP_WATCHDOG_S if lockstep else REALTIME_WATCHDOG_S))
        self.kd_damping = kd_damping
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.port = self.sock.getsockname()[1]
        self.flags_base = protocol.F_SIMULATED | (protocol.F_LOCKSTEP if lockstep else 0)
        self.link = DriverLink(psk, self.flags_base, self.drv.timestep_ns, self._sendto,
                               takeover_s=self.watchdog_s, on_session=self._on_session, log=log,
                               stamp_ns=lambda: self.drv.stamp_ns)
        self.buf = bytearray(protocol.MAX_PACKET + 64)
        self.tau = [0.0] * 4
        self.modes = (protocol.M_DAMPING,) * 4
        self.cmd_kd = kd_damping
        self.gains = NO_GAINS        # the held command's stiffness and damping about its state
        self.ack_seq = 0
        self.armed = False           # torque commands are applied
        self.tripped = False         # the watchdog tripped since the last ARM (latched)
        self.last_feed = -math.inf   # monotonic [s] of the last datagram that feeds the watchdog
        self.cmd_fault = 0           # BAD_COMMAND / RESET_REJECTED of the last command / reset
        self.reset_ack = False
        self.stop = False
        self.steps = 0
        self.sent = 0
        self.gt_every = max(0, int(ground_truth_every))
        self.truth = None        # protocol.Truth of the current state (None: plain STATE)

    # ------------------------------------------------------------------ session and arming
    def _sendto(self, data: bytes, addr: tuple) -> None:
        self.sent += 1        # counted first: whoever received the datagram sees it counted
        try:
            self.sock.sendto(data, addr)
        except OSError:
            pass

    def _disarm(self) -> None:
        self.armed = False
        self.tau = [0.0] * 4
        self.modes = (protocol.M_DAMPING,) * 4
        self.gains = NO_GAINS

    def _on_session(self, s: Optional[Session]) -> None:
        """A new session starts disarmed (whatever the previous one did); a closed one damps."""
        self._disarm()
        self.tripped = False
        self.cmd_fault = 0
        self.ack_seq = 0
        if s is None:
            self.log("session closed by the host: damping")
        else:
            self.log(f"session {s.id:#010x} with {s.peer[0]}:{s.peer[1]} (handshake complete; damping until armed)")

    def _check_watchdog(self, now: float) -> None:
        """Trip (and latch) the watchdog of an armed session that was not fed in time."""
        if self.armed and now - self.last_feed > self.watchdog_s:
            self._disarm()
            self.tripped = True
            self.log(f"watchdog tripped: nothing from the host for {now - self.last_feed:.3f} s "
                     f"(watchdog {self.watchdog_s} s); damping until the host re-arms")

    def fault_code(self) -> int:
        """The fault code of the next state (a tripped watchdog first, then not armed)."""
        if self.tripped:
            return protocol.FAULT_WATCHDOG
        if not self.armed:
            return protocol.FAULT_NOT_ARMED
        return self.cmd_fault

    def _flags(self) -> int:
        f = self.flags_base | (protocol.F_ARMED if self.armed else protocol.F_DRIVER_DAMPING)
        if self.fault_code():
            f |= protocol.F_FAULT
        if self.reset_ack:
            f |= protocol.F_RESET_ACK
        return f

    # ------------------------------------------------------------------ stepping
    def state_values(self) -> tuple:
        """(stamp [ns], step, position[7], velocity[7], torque[4], truth or None) of the current
        state, as sent (a fault-injection test overrides this to play a faulty driver)."""
        d = self.drv.d
        return self.drv.stamp_ns, self.drv.steps, d.qpos, d.qvel, d.actuator_force, self.truth

    def send_state(self) -> None:
        enc = self.link.encoder
        if enc is None:
            return
        stamp, step, pos, vel, tau, truth = self.state_values()
        try:
            pkt = enc.state(stamp, step, pos, vel, tau, self.ack_seq, self._flags(), self.fault_code(), truth=truth)
        except SessionExhausted as exc:
            self.log(f"{exc}: session ended")
            self.link.active = None
            self._on_session(None)
            return
        self.reset_ack = False
        self.link.send(pkt)

    def _apply_and_step(self, damping: bool) -> None:
        d = self.drv.d
        lim = self.torque_limit
        # the command's torque, and its stiffness and damping about the state it is for, on this
        # step's state (nothing added on that very state)
        law = joint_law(self.tau, *self.gains, d.qpos[3:7], d.qvel[3:7])
        for j in range(4):
            m = protocol.M_DAMPING if damping else self.modes[j]
            if m == protocol.M_TORQUE:
                t = law[j]
            elif m == protocol.M_DAMPING:
                t = -(self.kd_damping if damping else self.cmd_kd) * d.qvel[3 + j]
            else:
                t = 0.0
            d.ctrl[j] = min(max(t, -lim), lim)
        self.drv.step()
        self.steps += 1
        self.truth = None
        if self.gt_every and self.drv.steps % self.gt_every == 0:
            g = self.drv.ground_truth()
            contacts = ((protocol.C_FRONT if g.contact_front else 0) | (protocol.C_HIND if g.contact_hind else 0)
                        | (protocol.C_BODY if g.body_contact else 0))
            self.truth = protocol.Truth(tuple(g.q), tuple(g.dq), tuple(g.torso_position), tuple(g.grf_front),
                                        tuple(g.grf_hind), contacts)

    def _take_command(self, p: protocol.CommandPacket, now: float) -> bool:
        """Validate a command; a valid one feeds the watchdog and, armed, becomes the held one."""
        vals = (*p.torque, p.kd, *p.position, *p.velocity, *p.kp, *p.kd_joint)
        known = (protocol.M_TORQUE, protocol.M_DAMPING, protocol.M_OFF)
        if (not all(math.isfinite(x) for x in vals) or any(m not in known for m in p.modes)
                or min(p.kp) < 0.0 or min(p.kd_joint) < 0.0):
            self.cmd_fault = protocol.FAULT_BAD_COMMAND
            return False
        if self.cmd_fault == protocol.FAULT_BAD_COMMAND:
            self.cmd_fault = 0
        self.last_feed = now
        if self.armed:
            self.tau = list(p.torque)
            self.modes = tuple(p.modes)
            self.gains = JointGains(p.position, p.velocity, p.kp, p.kd_joint)
            self.cmd_kd = max(0.0, p.kd)
            self.ack_seq = p.seq
        return True

    def handle(self, p) -> None:
        """One datagram of the active session (the link accepted it)."""
        now = time.monotonic()
        self._check_watchdog(now)   # a host silent too long finds the watchdog tripped first
        t = p.type
        if t == protocol.T_COMMAND:
            if self.lockstep:
                if p.state_stamp_ns == self.drv.stamp_ns:
                    if self._take_command(p, now):
                        self._apply_and_step(not self.armed)
                self.send_state()   # the new state, or the latest one again for a stale/bad command
            else:
                self._take_command(p, now)
            return
        if self.lockstep:
            self.last_feed = now    # lockstep: the host asking for states is alive
        if t == protocol.T_STATE_REQUEST:
            self.send_state()
        elif t == protocol.T_ARM:
            if not self.armed:
                self.log("armed by the host" + (" (after a watchdog trip)" if self.tripped else ""))
            self.armed = True
            self.tripped = False
            self.last_feed = now
            self.send_state()
        elif t == protocol.T_RESET:
            self.truth = None
            try:
                self.drv.reset(q=p.q)
                if self.cmd_fault == protocol.FAULT_RESET_REJECTED:
                    self.cmd_fault = 0
            except Exception:
                self.cmd_fault = protocol.FAULT_RESET_REJECTED
            self.tau = [0.0] * 4
            self.modes = (protocol.M_DAMPING,) * 4
            self.reset_ack = True
            self.send_state()

    def _drain(self, timeout: float) -> None:
        s = self.sock
        s.settimeout(timeout if timeout > 0 else 0.0)
        while True:
            try:
                n, addr = s.recvfrom_into(self.buf)
            except (socket.timeout, BlockingIOError):
                return
            except OSError:
                return
            p = self.link.receive(memoryview(self.buf)[:n], addr)
            if p is not None and p.type != protocol.T_CLOSE:
                self.handle(p)
            s.settimeout(0.0)

    # ------------------------------------------------------------------ loops
    def run(self, seconds: float = math.inf) -> None:
        end = time.monotonic() + seconds
        if self.lockstep:
            while not self.stop and time.monotonic() < end:
                self._drain(0.05)
                self._check_watchdog(time.monotonic())
            return
        dt = self.drv.timestep
        nxt = time.monotonic()
        while not self.stop and time.monotonic() < end:
            self._drain(0.0)
            self._check_watchdog(time.monotonic())
            self._apply_and_step(not self.armed)
            self.send_state()
            nxt += dt
            now = time.monotonic()
            if now > nxt + 0.05:       # far behind (suspended?): do not try to catch up
                nxt = now
            while True:
                rem = nxt - time.monotonic()
                if rem <= 0:
                    break
                self._drain(rem)      # wait for commands until the next step's deadline

    def stats_line(self) -> str:
        k = self.link
        rej = {r: n for r, n in k.rejected.items() if n}
        return (f"steps={self.steps} sent={self.sent} accepted={k.accepted} rejected={k.rejected_total} {rej} "
                f"handshakes={k.handshakes}")

    def close(self) -> None:
        self.sock.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bezier_leap_driver_sim", description=__doc__.split("\n\n")[0])
    ap.add_argument("--key-file", required=True,
                    help="pre-shared key file of the link (mode 0600; python -m hw_bridge.link_key new FILE)")
    ap.add_argument("--host", default="127.0.0.1", help="loopback address to serve on (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=47100, help="UDP port (0 = any free port; printed)")
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    ap.add_argument("--posture", default="crouch", help="initial posture (config/robot.yaml)")
    ap.add_argument("--watchdog-s", type=float, default=None,
                    help=f"[s] latching watchdog: realtime: no command for this long (default {REALTIME_WATCHDOG_S}); "
                         f"lockstep: no datagram for this long (default {LOCKSTEP_WATCHDOG_S}); then damping "
                         "until the host re-arms")
    ap.add_argument("--kd-damping", type=float, default=0.5, help="[N m s/rad] driver-side damping gain")
    ap.add_argument("--ground-truth-every", type=int, default=10, metavar="N",
                    help="send STATE_TRUTH (state + simulation ground truth) for every N-th step (0 = never)")
    ap.add_argument("--seconds", type=float, default=math.inf, help="exit after this long")
    args = ap.parse_args(argv)
    try:
        sim = DriverSim(args.host, args.port, args.mode == "lockstep", args.posture, args.watchdog_s,
                        args.kd_damping, args.ground_truth_every, key_file=args.key_file)
    except KeyFileError as exc:
        print(f"driver_sim: error: {exc}", file=sys.stderr, flush=True)
        return 2

    def _stop(*_):
        sim.stop = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    print(f"driver_sim ready port={sim.port} mode={args.mode}", flush=True)
    try:
        sim.run(args.seconds)
    finally:
        print(f"driver_sim stopped: {sim.stats_line()}", flush=True)
        sim.close()
    # timeout sends its signal to this process and again to its group: the second, arriving once
    # the finalizing interpreter has put the default handlers back, must not kill it (exit -2)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return 0


if __name__ == "__main__":
    sys.exit(main())
