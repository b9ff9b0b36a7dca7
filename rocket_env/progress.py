"""Progress of a long phase (tuning, design, flights, training): one helper for every layer.

On a terminal (the stream's ``isatty()``) a single line updated in place with ``\\r``, tqdm-style::

    tune bayes |##########----------|  24/48  50 % [00:12<00:12] best 0.0123

Elsewhere (a log file, a pipe, CI) plain lines, never ``\\r``: one each time another ``every_pct``
of the work is done (or after ``heartbeat_s`` with no line, for slow phases), and a final line, so a
log holds a bounded number of lines whatever the total. The percent shown never exceeds 100 (a
phase may overshoot its nominal total, as SB3 does when it rounds the steps up to whole rollouts).
No dependency (tqdm's output in a log is one endless ``\\r`` line unless told otherwise).
"""

from __future__ import annotations

import shutil
import sys
import time
from typing import IO, Any

BAR_WIDTH = 20
TTY_INTERVAL_S = 0.1  # the fastest a terminal line is redrawn


def _clock(seconds: float) -> str:
    """``mm:ss`` (or ``h:mm:ss``) of a duration in seconds."""
    s = int(max(seconds, 0.0))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


def is_terminal(stream: Any) -> bool:
    """Whether ``stream`` is an interactive terminal (its ``isatty()``; False when it has none or fails)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class Progress:
    """Progress of ``total`` units of work labelled ``label`` (module docstring).

    Parameters
    ----------
    total : the units the phase will do (evaluations, episodes, steps); <= 0 turns the display off.
    label : what the phase is ("tune bayes", "validation flights").
    enabled : False shows nothing (the callers' ``--quiet``).
    stream : where to write (default: ``sys.stderr`` at the time of each write).
    every_pct : off a terminal, a line each time another ``every_pct`` percent is done.
    heartbeat_s : off a terminal, a line also after this many seconds without one.
    unit : a word after the counts ("steps"), or "".

    Use as a context manager, or call :meth:`close` at the end (it writes the final line).
    """

    def __init__(self, total: int, label: str, enabled: bool = True, stream: IO[str] | None = None,
                 every_pct: float = 10.0, heartbeat_s: float = 60.0, unit: str = ""):
        self.total, self.label, self.unit = int(total), label, unit
        self.enabled = bool(enabled) and self.total > 0
        self._stream = stream
        self.every_pct, self.heartbeat_s = float(every_pct), float(heartbeat_s)
        self.t0 = time.perf_counter()
        self.done = 0
        self.postfix = ""
        self._last_write = self.t0
        self._next_pct = self.every_pct
        self._width = 0  # the terminal line's length, to blank what a shorter line leaves
        self._closed = False
        self.tty = self.enabled and is_terminal(self.stream)

    @property
    def stream(self) -> IO[str]:
        return self._stream if self._stream is not None else sys.stderr

    def percent(self) -> float:
        """Percent done, clamped to 0-100."""
        return min(max(100.0 * self.done / self.total, 0.0), 100.0) if self.total > 0 else 100.0

    def line(self, now: float | None = None) -> str:
        """The progress line at ``now`` (``time.perf_counter()``; default: now), no ``\\r``, no newline."""
        pct = self.percent()
        filled = int(BAR_WIDTH * pct / 100.0)
        elapsed = (time.perf_counter() if now is None else now) - self.t0
        eta = elapsed * (self.total - self.done) / self.done if 0 < self.done < self.total else 0.0
        n = len(str(self.total))
        unit = f" {self.unit}" if self.unit else ""
        text = (f"{self.label} |{'#' * filled}{'-' * (BAR_WIDTH - filled)}| {self.done:>{n}}/{self.total}{unit} "
                f"{pct:3.0f} % [{_clock(elapsed)}<{_clock(eta)}]")
        return f"{text} {self.postfix}" if self.postfix else text

    def update(self, done: int, postfix: str | None = None) -> None:
        """``done`` units finished so far (absolute); ``postfix``: a short note after the bar (best cost)."""
        if not self.enabled or self._closed:
            return
        self.done = int(done)
        if postfix is not None:
            self.postfix = postfix
        now = time.perf_counter()
        if self.tty:
            if now - self._last_write >= TTY_INTERVAL_S or self.done >= self.total or not self._width:
                self._draw(now)
            return
        pct = self.percent()
        if pct >= self._next_pct or now - self._last_write >= self.heartbeat_s:
            if pct >= self._next_pct:
                self._next_pct = (int(pct // self.every_pct) + 1) * self.every_pct
            if pct < 100.0:  # the 100 % line is close()'s
                self._emit(now)

    def advance(self, n: int = 1, postfix: str | None = None) -> None:
        """``n`` more units finished."""
        self.update(self.done + n, postfix)

    def write(self, message: str) -> None:
        """A line of its own (a note between updates) that does not break the bar."""
        if not self.enabled:
            return
        s = self.stream
        if self.tty and self._width:
            s.write("\r" + " " * self._width + "\r")
            self._width = 0
        s.write(message + "\n")
        s.flush()

    def close(self, postfix: str | None = None) -> None:
        """The final line (once; the count as it stands, which may be short of the total when stopped early)."""
        if not self.enabled or self._closed:
            return
        if postfix is not None:
            self.postfix = postfix
        now = time.perf_counter()
        if self.tty:
            self._draw(now)
            self.stream.write("\n")
            self.stream.flush()
        else:
            self._emit(now)
        self._closed = True

    def _draw(self, now: float) -> None:
        text = self.line(now)
        cols = shutil.get_terminal_size((100, 24)).columns - 1  # a wrapped line cannot be redrawn with \r
        if len(text) > cols:
            text = text[: max(cols - 3, 0)] + "..."
        pad = " " * max(self._width - len(text), 0)
        self.stream.write(f"\r{text}{pad}")
        self.stream.flush()
        self._width = len(text)
        self._last_write = now

    def _emit(self, now: float) -> None:
        self.stream.write(self.line(now) + "\n")
        self.stream.flush()
        self._last_write = now

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["Progress", "is_terminal"]
