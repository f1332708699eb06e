"""Real-time deadline loop and its timing statistics (ROS-free).

An rclpy timer does not hold 4 kHz on these machines; a plain loop on absolute
deadlines can. :class:`DeadlineLoop` keeps absolute deadlines ``D_k = D_0 + k·period`` from
``time.perf_counter_ns()`` (so errors never accumulate), sleeps until ``spin_margin`` before the
next deadline (``time.sleep`` releases the GIL for the other threads and wakes tens of
microseconds late on Linux), then busy-waits the rest, runs the tick, and records:

* **period** — start-to-start time of consecutive ticks [µs];
* **tick** — compute time of the tick callback [µs];
* **overruns** — ticks that started later than one period after their deadline. Missed
  deadlines are caught up (ticks run back to back, each on the latest state) for at most
  ``max_catch_up`` periods (default 40 = 10 ms at 4 kHz), so a short stall of the OS does not cost
  ticks; beyond that the missed deadlines are skipped (no long burst), counted in ``skipped``.

Optionally the loop thread asks for ``SCHED_FIFO`` (``rt_priority`` > 0; needs the privilege,
ignored with a note otherwise): the sleeping-then-spinning thread then preempts everything else
on its core when its sleep ends, which removes most wake-up jitter.

Samples go to fixed-size ring buffers (``array('d')``, no allocation per tick); percentiles are
computed on demand from a copy (:meth:`LoopStats.snapshot`), outside the loop.
"""
from __future__ import annotations

import math
import threading
import time
from array import array
from typing import Callable

import numpy as np


def set_realtime_priority(priority: int) -> str:
    """Ask for SCHED_FIFO for the calling thread; returns "" or why it was not granted."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return ""
    except (AttributeError, PermissionError, OSError) as exc:
        return f"SCHED_FIFO not available ({exc}); running with normal priority"


class LoopStats:
    """Ring buffers of period and tick-compute samples [µs], plus counters."""

    def __init__(self, capacity: int = 8192):
        self.capacity = int(capacity)
        self.period_us = array("d", bytes(8 * self.capacity))
        self.tick_us = array("d", bytes(8 * self.capacity))
        self.n = 0                 # samples written (ticks with a previous tick)
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0
        self.t_first_ns = 0
        self.t_last_ns = 0

    def record(self, period_us: float, tick_us: float) -> None:
        i = self.n % self.capacity
        self.period_us[i] = period_us
        self.tick_us[i] = tick_us
        self.n += 1

    def window(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the samples in the ring (oldest first is not guaranteed; order-free stats)."""
        m = min(self.n, self.capacity)
        return (np.frombuffer(self.period_us, dtype=float, count=m).copy(),
                np.frombuffer(self.tick_us, dtype=float, count=m).copy())

    def snapshot(self) -> dict:
        p, c = self.window()
        out = {"ticks": self.ticks, "overruns": self.overruns, "skipped": self.skipped,
               "window": int(len(p))}
        if len(p):
            mean_p = float(np.mean(p))
            out.update(period_p50_us=float(np.percentile(p, 50)), period_p99_us=float(np.percentile(p, 99)),
                       period_max_us=float(np.max(p)), period_mean_us=mean_p,
                       rate_hz_window=1e6 / mean_p if mean_p > 0 else math.nan,
                       tick_p50_us=float(np.percentile(c, 50)), tick_p99_us=float(np.percentile(c, 99)),
                       tick_max_us=float(np.max(c)))
        else:
            out.update(period_p50_us=math.nan, period_p99_us=math.nan, period_max_us=math.nan,
                       period_mean_us=math.nan, rate_hz_window=math.nan, tick_p50_us=math.nan,
                       tick_p99_us=math.nan, tick_max_us=math.nan)
        if self.ticks > 1 and self.t_last_ns > self.t_first_ns:
            out["rate_hz_mean"] = (self.ticks - 1) * 1e9 / (self.t_last_ns - self.t_first_ns)
            out["duration_s"] = (self.t_last_ns - self.t_first_ns) * 1e-9
        else:
            out["rate_hz_mean"] = math.nan
            out["duration_s"] = 0.0
        return out


class DeadlineLoop:
    """Call ``tick(now_ns)`` at ``rate_hz`` on absolute deadlines until stopped.

    Args:
        tick: the work of one period; gets ``perf_counter_ns()`` at the tick start.
        rate_hz: loop rate (4000 for the controller).
        spin_margin_us: sleep until this long before the deadline, then spin.
        stats: where to record (a new :class:`LoopStats` by default).
    """

    def __init__(self, tick: Callable[[int], None], rate_hz: float = 4000.0, spin_margin_us: float = 80.0,
                 stats: LoopStats | None = None, max_catch_up: int = 40, rt_priority: int = 0):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.tick = tick
        self.rate_hz = float(rate_hz)
        self.period_ns = int(round(1e9 / rate_hz))
        self.spin_margin_ns = int(spin_margin_us * 1e3)
        self.stats = stats or LoopStats()
        self.max_catch_up = int(max_catch_up)
        self.rt_priority = int(rt_priority)
        self.rt_note = ""
        self._stop = threading.Event()
        self.thread: threading.Thread | None = None

    def stop(self) -> None:
        self._stop.set()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def run(self, duration_s: float | None = None) -> LoopStats:
        """Run in the calling thread for ``duration_s`` (None: until :meth:`stop`)."""
        clock = time.perf_counter_ns
        sleep = time.sleep
        period = self.period_ns
        margin = self.spin_margin_ns
        st = self.stats
        stop = self._stop
        tick = self.tick
        max_behind = max(self.max_catch_up, 0) * period
        if self.rt_priority > 0:
            self.rt_note = set_realtime_priority(self.rt_priority)
        t_begin = clock()
        t_end = t_begin + int(duration_s * 1e9) if duration_s is not None else None
        deadline = t_begin + period
        last_start = 0
        while not stop.is_set():
            now = clock()
            rem = deadline - now
            if rem > margin:
                sleep((rem - margin) * 1e-9)
            while clock() < deadline:
                pass
            start = clock()
            if t_end is not None and start >= t_end:
                break
            late = start - deadline
            tick(start)
            end = clock()
            if last_start:
                st.record((start - last_start) * 1e-3, (end - start) * 1e-3)
            else:
                st.t_first_ns = start
            st.ticks += 1
            st.t_last_ns = start
            last_start = start
            deadline += period
            if late > period:
                st.overruns += 1
            if end - deadline > max_behind:
                # too far behind to catch up: skip the missed deadlines, keep the grid's phase
                missed = (end - deadline) // period
                st.skipped += missed
                deadline += missed * period
        return st

    def start_thread(self, name: str = "controller-loop") -> threading.Thread:
        self.thread = threading.Thread(target=self.run, name=name, daemon=True)
        self.thread.start()
        return self.thread

    def join(self, timeout: float | None = None) -> None:
        if self.thread is not None:
            self.thread.join(timeout)
