"""Progress of long library loops: a bar on a terminal, a line every few seconds in a log.

A loop that runs for minutes must never go silent: on a terminal it shows a tqdm bar (gone when
done); when stderr is a file or a pipe (a log, CI) it writes one line at least every
:data:`INTERVAL_S` seconds while it advances, with the items done, the rate and the time left.
:class:`Heartbeat` covers a step with no loop of its own to report (a line every interval, saying how
long it has run), and stays quiet while a bar or a line of a loop already speaks.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

INTERVAL_S = 10.0  # the longest silence allowed in a log

# when a loop last reported (monotonic seconds) and how many terminal bars are open: the heartbeat's cue
_last_report = [0.0]
_open_bars = [0]
_scenes_forecast = [0]  # scenes through ``inference.predict`` in this process: the heartbeat's count of work


def count_scenes(n: int) -> None:
    """Count ``n`` scenes forecast (called by the prediction loop; read by :class:`Heartbeat`)."""
    _scenes_forecast[0] += n


def _reported() -> None:
    _last_report[0] = time.monotonic()


def seconds_since_report() -> float:
    """Seconds since any loop last wrote a progress line or opened a bar."""
    return time.monotonic() - _last_report[0]


def fmt_duration(seconds: float) -> str:
    """``42 s``, ``3.5 min``, ``1.2 h``: short enough for a progress line."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


class LineProgress:
    """tqdm's interface (``update``, ``set_postfix``, ``close``, a context manager) writing plain lines:
    ``desc: 40/132 steps (30%), 1.25 steps/s, about 1.2 min left[, postfix]``, at most one every
    ``interval`` seconds (and one at the end when anything was written)."""

    def __init__(self, total: int | None, desc: str, unit: str = "scene", initial: int = 0,
                 interval: float | None = None, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.desc, self.unit, self.n = total, desc, unit, initial
        self.interval, self.clock = INTERVAL_S if interval is None else interval, clock
        self.stream = stream
        self.start = clock()
        self.start_n = initial
        self.last = self.start
        self.postfix = ""
        self.lines = 0

    def _write(self, line: str) -> None:
        print(line, file=self.stream or sys.stderr, flush=True)
        self.lines += 1
        _reported()

    def line(self) -> str:
        """The current line (what the next report will say)."""
        elapsed = max(self.clock() - self.start, 1e-9)
        done = self.n - self.start_n
        rate = done / elapsed
        units = self.unit if self.unit.endswith("s") else self.unit + "s"
        text = f"{self.desc}: {self.n}"
        if self.total:
            text += f"/{self.total} {units} ({100.0 * self.n / self.total:.0f}%)"
        else:
            text += f" {units}"
        text += f", {rate:.2f} {units}/s" if rate < 10 else f", {rate:.0f} {units}/s"
        if self.total and rate > 0 and self.n < self.total:
            text += f", about {fmt_duration((self.total - self.n) / rate)} left"
        elif not self.total or self.n >= self.total:
            text += f", {fmt_duration(elapsed)}"
        return text + (f", {self.postfix}" if self.postfix else "")

    def update(self, n: int = 1) -> None:
        self.n += n
        now = self.clock()
        if now - self.last >= self.interval:
            self.last = now
            self._write(self.line())

    def set_postfix(self, **values: Any) -> None:
        self.postfix = ", ".join(f"{k} {v}" for k, v in values.items())

    def close(self) -> None:
        if self.lines:  # a loop that reported says where it ended; a short one stays quiet
            self._write(self.line())
            self.lines = 0

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _TerminalBar:
    """A tqdm bar counted as open while it lives (the heartbeat stays quiet under it)."""

    def __init__(self, bar: Any) -> None:
        self.bar = bar
        _open_bars[0] += 1
        self.open = True

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bar, name)

    def close(self) -> None:
        if self.open:
            self.open = False
            _open_bars[0] -= 1
        self.bar.close()

    def __enter__(self) -> _TerminalBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress_bar(total: int | None, desc: str, unit: str = "scene", show: bool | None = None,
                 initial: int = 0) -> Any:
    """The progress of a loop over ``total`` items on stderr.

    ``show``: None (default) gives a tqdm bar on a terminal and :class:`LineProgress` lines otherwise;
    True forces the bar, False shows nothing."""
    from tqdm import tqdm

    if show is False:
        return tqdm(total=total, disable=True)
    if show is None and not sys.stderr.isatty():
        return LineProgress(total, desc, unit, initial=initial)
    return _TerminalBar(tqdm(total=total, initial=initial, desc=desc, unit=unit, dynamic_ncols=True,
                             leave=False))


class Heartbeat:
    """While a step runs, ``say`` a line every ``interval`` seconds in which no loop reported.

    For steps made of calls that report nothing themselves (a table's rows, a render): the line names
    the step, how long it has run, how many scenes it has forecast and at what rate, and, where the
    step's duration is known beforehand (``expected_s``), about how long it has left."""

    def __init__(self, name: str, say: Callable[[str], None], interval: float | None = None,
                 expected_s: float | None = None) -> None:
        self.name, self.say, self.expected_s = name, say, expected_s
        self.interval = INTERVAL_S if interval is None else interval
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._beat, name=f"heartbeat {name}", daemon=True)

    def _beat(self) -> None:
        start = time.monotonic()
        scenes0 = _scenes_forecast[0]
        _reported()
        tick = min(1.0, self.interval / 4)
        while not self.stop.wait(tick):
            # one tick early, so that no silence in the log outlasts the interval
            if _open_bars[0] or seconds_since_report() < self.interval - tick:
                continue
            elapsed = time.monotonic() - start
            line = f"[{self.name}] running for {fmt_duration(elapsed)}"
            done = _scenes_forecast[0] - scenes0
            if done:
                line += f", {done:,} scenes forecast ({done / elapsed:.1f} scenes/s)"
            if self.expected_s:
                left = self.expected_s - elapsed
                line += (f", about {fmt_duration(left)} left (predicted {fmt_duration(self.expected_s)})"
                         if left > 0 else f", longer than the {fmt_duration(self.expected_s)} predicted")
            self.say(line)
            _reported()

    def __enter__(self) -> Heartbeat:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()
