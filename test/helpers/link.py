"""Helpers of the driver-link tests (test_protocol.py, test_link_security.py): a driver simulator
in a thread or in its own process, a loopback UDP relay that records what passes (an on-path
attacker's view), an attacker socket, and the version 1 datagram format (to show it refused)."""
from __future__ import annotations

import contextlib
import os
import re
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path
from typing import Iterator, Optional

from hw_bridge import protocol
from hw_bridge.driver_sim import DriverSim
from hw_bridge.link_key import write_key

ROOT = Path(__file__).resolve().parents[2]


def key_file(directory: Path, name: str = "link.key") -> str:
    """A fresh key file (mode 0600) in ``directory``."""
    return str(write_key(Path(directory) / name))


@contextlib.contextmanager
def sim_thread(sim: DriverSim) -> Iterator[DriverSim]:
    """Serve ``sim`` in a thread for the duration of the block."""
    th = threading.Thread(target=sim.run, daemon=True)
    th.start()
    try:
        yield sim
    finally:
        sim.stop = True
        th.join(5)
        sim.close()


@contextlib.contextmanager
def sim_process(key: str, log_path: Path, *args: str) -> Iterator[tuple]:
    """``bezier_leap_driver_sim`` as its own process (``python -m hw_bridge.driver_sim``) on a
    free port; yields (port, Popen). Output to ``log_path``."""
    log = open(log_path, "wb")
    p = subprocess.Popen(["timeout", "-k", "5", "120", sys.executable, "-m", "hw_bridge.driver_sim",
                          "--key-file", key, "--port", "0", *args],
                         stdout=log, stderr=subprocess.STDOUT, cwd=str(ROOT),
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        deadline = time.monotonic() + 60
        while True:
            text = log_path.read_text(errors="replace")
            m = re.search(r"driver_sim ready port=(\d+)", text)
            if m:
                break
            assert p.poll() is None and time.monotonic() < deadline, text
            time.sleep(0.05)
        yield int(m.group(1)), p
    finally:
        if p.poll() is None:
            p.terminate()
        p.wait(15)
        log.close()


class Relay:
    """A loopback UDP relay between a host and a driver, recording every datagram the host sent
    (what an attacker on the link sees). The driver sees the relay's driver-side socket as the
    host, so datagrams injected through :meth:`inject` come from the host's address (as from an
    attacker who spoofs it)."""

    def __init__(self, driver_port: int):
        self.to_host = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_host.bind(("127.0.0.1", 0))
        self.port = self.to_host.getsockname()[1]
        self.to_driver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_driver.bind(("127.0.0.1", 0))
        self.to_driver.connect(("127.0.0.1", driver_port))
        self.host_addr: Optional[tuple] = None
        self.from_host: list[bytes] = []
        self.from_driver: list[bytes] = []
        self.drop_host = False          # swallow the host's datagrams (they are still recorded)
        self._stop = False
        self._threads = [threading.Thread(target=self._up, daemon=True),
                         threading.Thread(target=self._down, daemon=True)]
        for t in self._threads:
            t.start()

    def _up(self) -> None:
        self.to_host.settimeout(0.05)
        while not self._stop:
            try:
                data, addr = self.to_host.recvfrom(2048)
            except (socket.timeout, OSError):
                continue
            self.host_addr = addr
            self.from_host.append(data)
            if not self.drop_host:
                with contextlib.suppress(OSError):
                    self.to_driver.send(data)

    def _down(self) -> None:
        self.to_driver.settimeout(0.05)
        while not self._stop:
            try:
                data = self.to_driver.recv(2048)
            except (socket.timeout, OSError):
                continue
            self.from_driver.append(data)
            if self.host_addr is not None:
                with contextlib.suppress(OSError):
                    self.to_host.sendto(data, self.host_addr)

    def inject(self, data: bytes) -> None:
        """Send ``data`` to the driver from the host's (relayed) address."""
        self.to_driver.send(data)

    def close(self) -> None:
        self._stop = True
        for t in self._threads:
            t.join(2)
        self.to_host.close()
        self.to_driver.close()


def of_type(datagrams: list[bytes], ptype: int) -> list[bytes]:
    """The datagrams of one message type (header byte 5)."""
    return [d for d in datagrams if len(d) > 5 and d[5] == ptype]


def header(data: bytes) -> tuple:
    """(magic, version, type, payload_len, session, seq, stamp) of a datagram."""
    return protocol.HEADER.unpack_from(data, 0)


def v1_datagram(ptype: int, session: int, seq: int, stamp_ns: int, payload: bytes = b"") -> bytes:
    """A datagram in the version 1 format: header | payload | CRC32 (no key: anyone can make one)."""
    body = struct.pack("<4sBBHIIQ", b"BLWP", 1, ptype, len(payload), session, seq, stamp_ns) + payload
    return body + struct.pack("<I", zlib.crc32(body))


#: the COMMAND payload of versions 1 and 2: torques and modes only
OLD_COMMAND_PAYLOAD = struct.Struct("<IQd4d4B")


def v1_command(session: int, seq: int, state_stamp_ns: int = 0, torque=(10.0, 10.0, 10.0, 10.0)) -> bytes:
    """The finding's forged version 1 COMMAND: +10 N m on every joint."""
    payload = OLD_COMMAND_PAYLOAD.pack(0, state_stamp_ns, 0.0, *torque, *(protocol.M_TORQUE,) * 4)
    return v1_datagram(protocol.T_COMMAND, session, seq, time.time_ns(), payload)



def wait_until(cond, timeout: float = 10.0, poll: float = 0.005) -> bool:
    """Poll ``cond`` until it is true or ``timeout`` [s] passed (a liveness bound for another
    thread or process to catch up, not a timing assertion)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(poll)
    return cond()
