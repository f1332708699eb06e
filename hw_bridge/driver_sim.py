"""``bezier_leap_driver_sim``: a motor-driver simulator serving the wire protocol, backed by MuJoCo.

It plays the role of the robot's motor driver for the ``udp`` driver of hw_bridge, on the
loopback interface only (``bezier_leap_driver_sim --port 47100 --mode lockstep``, then
``hw_bridge -p driver:=udp``). How it steps in lockstep and real time, resets, and sends ground
truth: ``docs/bridge.md``. Prints ``driver_sim ready port=<port> mode=<mode>`` when serving
(``--port 0`` picks a free port) and a stats line on exit (SIGINT/SIGTERM or ``--seconds``).
"""
from __future__ import annotations

import argparse
import ipaddress
import math
import signal
import socket
import sys
import time

from bezier_leap.sim.mujoco_driver import MujocoDriver

from . import protocol

__all__ = ["DriverSim", "main"]


class DriverSim:
    """The simulator: a MuJoCo driver behind a UDP socket on ``host``:``port`` (loopback only).

    ``lockstep``: step once per command answering the latest state (else step at wall pace);
    ``posture``: initial posture; ``watchdog_s``: real time, damp after this long without a
    command; ``kd_damping``: driver-side damping gain [N m s/rad]; ``ground_truth_every``: send
    STATE_TRUTH for every N-th step (0 = never).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, lockstep: bool = True,
                 posture: str = "crouch", watchdog_s: float = 0.1, kd_damping: float = 0.5,
                 ground_truth_every: int = 10):
        try:
            if not ipaddress.ip_address(host).is_loopback:
                raise ValueError
        except ValueError:
            raise SystemExit(f"driver_sim: refusing to serve on {host!r}: loopback addresses only") from None
        self.drv = MujocoDriver(posture=posture)
        self.drv.open()
        self.torque_limit = float(self.drv.params.torque_limit)
        self.lockstep = lockstep
        self.watchdog_s = watchdog_s
        self.kd_damping = kd_damping
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.port = self.sock.getsockname()[1]
        self.enc = protocol.Encoder()
        self.rx = protocol.Receiver()
        self.peer = None
        self.buf = bytearray(protocol.MAX_PACKET + 64)
        self.flags_base = protocol.F_SIMULATED | (protocol.F_LOCKSTEP if lockstep else 0)
        self.tau = [0.0] * 4
        self.modes = (protocol.M_DAMPING,) * 4
        self.cmd_kd = kd_damping
        self.ack_seq = 0
        self.last_cmd = -math.inf
        self.fault_code = 0
        self.reset_ack = False
        self.stop = False
        self.steps = 0
        self.sent = 0
        self.gt_every = max(0, int(ground_truth_every))
        self.truth = None        # protocol.Truth of the current state (None: plain STATE)

    # ------------------------------------------------------------------ helpers
    def _flags(self) -> int:
        f = self.flags_base
        if self.fault_code:
            f |= protocol.F_FAULT
        if not self.lockstep and time.monotonic() - self.last_cmd > self.watchdog_s:
            f |= protocol.F_DRIVER_DAMPING
        if self.reset_ack:
            f |= protocol.F_RESET_ACK
        return f

    def send_state(self) -> None:
        if self.peer is None:
            return
        d = self.drv.d
        pkt = self.enc.state(self.drv.stamp_ns, self.drv.steps, d.qpos, d.qvel, d.actuator_force,
                             self.ack_seq, self._flags(), self.fault_code, truth=self.truth)
        self.reset_ack = False
        try:
            self.sock.sendto(pkt, self.peer)
            self.sent += 1
        except OSError:
            pass

    def _apply_and_step(self, damping: bool) -> None:
        d = self.drv.d
        lim = self.torque_limit
        for j in range(4):
            m = protocol.M_DAMPING if damping else self.modes[j]
            if m == protocol.M_TORQUE:
                t = self.tau[j]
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

    def _take_command(self, p: protocol.CommandPacket) -> bool:
        vals = (*p.torque, p.kd)
        known = (protocol.M_TORQUE, protocol.M_DAMPING, protocol.M_OFF)
        if not all(math.isfinite(x) for x in vals) or any(m not in known for m in p.modes):
            self.fault_code = protocol.FAULT_BAD_COMMAND
            return False
        if self.fault_code == protocol.FAULT_BAD_COMMAND:
            self.fault_code = 0
        self.tau = list(p.torque)
        self.modes = tuple(p.modes)
        self.cmd_kd = max(0.0, p.kd)
        self.ack_seq = p.seq
        self.last_cmd = time.monotonic()
        return True

    def handle(self, p, addr) -> None:
        """One accepted datagram."""
        self.peer = addr
        if p.type == protocol.T_COMMAND:
            if self.lockstep:
                if p.state_stamp_ns == self.drv.stamp_ns:
                    if self._take_command(p):
                        self._apply_and_step(False)
                self.send_state()   # the new state, or the latest one again for a stale/bad command
            else:
                self._take_command(p)
        elif p.type == protocol.T_STATE_REQUEST:
            self.send_state()
        elif p.type == protocol.T_RESET:
            self.truth = None
            try:
                self.drv.reset(q=p.q)
                if self.fault_code == protocol.FAULT_RESET_REJECTED:
                    self.fault_code = 0
            except Exception:
                self.fault_code = protocol.FAULT_RESET_REJECTED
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
            p = self.rx.accept(memoryview(self.buf)[:n])
            if p is not None:
                self.handle(p, addr)
            s.settimeout(0.0)

    # ------------------------------------------------------------------ loops
    def run(self, seconds: float = math.inf) -> None:
        end = time.monotonic() + seconds
        if self.lockstep:
            while not self.stop and time.monotonic() < end:
                self._drain(0.05)
            return
        dt = self.drv.timestep
        nxt = time.monotonic()
        while not self.stop and time.monotonic() < end:
            self._drain(0.0)
            damping = time.monotonic() - self.last_cmd > self.watchdog_s
            if damping and self.fault_code == 0:
                self.fault_code = protocol.FAULT_WATCHDOG
            elif not damping and self.fault_code == protocol.FAULT_WATCHDOG:
                self.fault_code = 0
            self._apply_and_step(damping)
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

    def close(self) -> None:
        self.sock.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bezier_leap_driver_sim", description=__doc__.split("\n\n")[0])
    ap.add_argument("--host", default="127.0.0.1", help="loopback address to serve on (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=47100, help="UDP port (0 = any free port; printed)")
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    ap.add_argument("--posture", default="crouch", help="initial posture (config/robot.yaml)")
    ap.add_argument("--watchdog-s", type=float, default=0.1, help="realtime: damp after this long without a command")
    ap.add_argument("--kd-damping", type=float, default=0.5, help="[N m s/rad] driver-side damping gain")
    ap.add_argument("--ground-truth-every", type=int, default=10, metavar="N",
                    help="send STATE_TRUTH (state + simulation ground truth) for every N-th step (0 = never)")
    ap.add_argument("--seconds", type=float, default=math.inf, help="exit after this long")
    args = ap.parse_args(argv)
    sim = DriverSim(args.host, args.port, args.mode == "lockstep", args.posture, args.watchdog_s, args.kd_damping,
                    args.ground_truth_every)

    def _stop(*_):
        sim.stop = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    print(f"driver_sim ready port={sim.port} mode={args.mode}", flush=True)
    try:
        sim.run(args.seconds)
    finally:
        rej = sim.rx.rejected_total
        print(f"driver_sim stopped: steps={sim.steps} sent={sim.sent} accepted={sim.rx.accepted} "
              f"rejected={rej} {sim.rx.rejected}", flush=True)
        sim.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
