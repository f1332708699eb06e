"""Progress bars for the long commands (``reproduce``, ``bench``), with tqdm.

A bar is drawn on stderr only when stderr is a terminal and the command does not print JSON;
otherwise :class:`Progress` does nothing, so piped or captured output stays clean.
"""
from __future__ import annotations

import sys
import threading
from typing import Any, TextIO

from tqdm import tqdm

#: redraw at least this often [s], so the elapsed time moves during one long step
REFRESH_S = 1.0


def progress_wanted(json_output: bool, stream: TextIO | None = None) -> bool:
    """True if a bar should be drawn: no JSON output and ``stream`` (stderr) is a terminal."""
    stream = sys.stderr if stream is None else stream
    return not json_output and bool(getattr(stream, "isatty", lambda: False)())


class Progress:
    """A step counter shown as a tqdm bar (or nothing when disabled).

    ``step(text)`` finishes one step and shows ``text`` after the bar; ``note(text)`` only
    shows ``text``; ``write(text)`` prints a line above the bar (or to stderr without one).
    Use it as a context manager so the bar is closed on errors too.
    """

    def __init__(self, total: int, desc: str, enabled: bool, unit: str = "step") -> None:
        self._bar: Any = None
        self._stop = threading.Event()
        if enabled:
            self._bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True,
                             leave=True, bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}]{postfix}")
            # tqdm redraws only on update(): a background tick keeps the clock moving while one
            # step (a batch of solves, a timed loop) runs for a minute
            threading.Thread(target=self._tick, name="progress", daemon=True).start()

    @property
    def enabled(self) -> bool:
        return self._bar is not None

    def _tick(self) -> None:
        while not self._stop.wait(REFRESH_S):
            bar = self._bar
            if bar is None:
                return
            bar.refresh()

    def note(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=True)

    def step(self, text: str = "") -> None:
        if self._bar is not None:
            if text:
                self._bar.set_postfix_str(text, refresh=False)
            self._bar.update(1)

    def write(self, text: str) -> None:
        if self._bar is not None:
            self._bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        self._stop.set()
        bar, self._bar = self._bar, None
        if bar is not None:
            bar.close()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
