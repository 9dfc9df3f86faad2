"""A progress line for long work on stderr: items done of total, rate, time left.

On a terminal the line is redrawn in place (at most every ``TTY_INTERVAL_S``, and by a background ticker while the
work is inside one long call, so the elapsed time keeps moving); when stderr is a file or a pipe, a full line is
written at the start, at most every ``LOG_INTERVAL_S`` after that, and at the end. ``quiet=True`` writes nothing.

A top-level leaf module, not part of a floor: ``detect`` (a long detection run) and ``cli`` (fits, videos) both draw
it, and it imports nothing of smplx_jax, so neither arrow points up. It is terminal output, not file I/O, so it does
not belong in ``io``.
"""

from __future__ import annotations

import sys
import threading
import time

TTY_INTERVAL_S = 0.2
"""Shortest time between two redraws on a terminal."""
LOG_INTERVAL_S = 10.0
"""Shortest time between two lines when stderr is not a terminal."""
TICK_S = 0.5
"""Period of the background redraw on a terminal (keeps the elapsed time moving during one long call)."""
BAR_WIDTH = 24


def format_clock(seconds: float) -> str:
    """``h:mm:ss`` of a duration in seconds."""
    seconds = int(round(max(seconds, 0.0)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class Progress:
    """A progress line: ``update(n)`` after n more items, ``close()`` at the end (or use it as a context manager).

    Args:
        total: number of items of the whole job.
        label: a word in front of the line ("fit", "detect").
        unit: what an item is, plural ("frames", "images").
        done: items already done before this run (resumed work; they do not count towards the rate).
        stream: where to write (default ``sys.stderr``).
        quiet: write nothing.
        ticker: redraw from a background thread while the work is inside one long call: every ``TICK_S`` on a
            terminal, a line every ``LOG_INTERVAL_S`` otherwise (a log file then shows that the work goes on).
    """

    def __init__(self, total: int, label: str, *, unit: str = "frames", done: int = 0, stream=None,
                 quiet: bool = False, ticker: bool = False):
        self.total, self.label, self.unit = int(total), label, unit
        self.done = self._resumed = int(done)
        self.status = ""
        self._stream = sys.stderr if stream is None else stream
        self._quiet = quiet
        self._tty = bool(getattr(self._stream, "isatty", lambda: False)())
        self._start = self._last = time.perf_counter()
        self._lock = threading.Lock()
        self._closed = False
        self._stop = threading.Event()
        self._thread = None
        self._draw(force=True)
        if ticker and not quiet:
            self._thread = threading.Thread(target=self._tick, daemon=True)
            self._thread.start()

    @property
    def elapsed(self) -> float:
        """Seconds since the line was created."""
        return time.perf_counter() - self._start

    @property
    def rate(self) -> float:
        """Items per second done in this run (resumed items do not count)."""
        elapsed = self.elapsed
        return (self.done - self._resumed) / elapsed if elapsed > 0 else 0.0

    def update(self, count: int = 1, *, status: str | None = None) -> None:
        """Count ``count`` more items done (and optionally change the status text after the numbers)."""
        self.set(self.done + count, status=status)

    def set(self, done: int, *, status: str | None = None) -> None:
        """Set the items done to ``done`` (and optionally the status text)."""
        with self._lock:
            self.done = min(int(done), self.total) if self.total > 0 else int(done)
            if status is not None:
                self.status = status
        self._draw(force=status is not None and not self._tty)

    def reset(self, total: int | None = None, *, done: int = 0) -> None:
        """Start counting again (a new stage of the work): new total, items done, and the clock for the rate."""
        with self._lock:
            if total is not None:
                self.total = int(total)
            self.done = self._resumed = int(done)
            self._start = time.perf_counter()

    def close(self, status: str | None = None) -> None:
        """Draw the final line (ends it with a newline on a terminal); later calls do nothing."""
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if status is not None:
            self.status = status
        self._draw(force=True, end="\n")
        self._closed = True

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def line(self) -> str:
        """The current progress line (without a line end)."""
        rate = self.rate
        remaining = self.total - self.done
        if remaining <= 0:
            left = f"{format_clock(self.elapsed)} elapsed"
        else:
            left = f"{format_clock(remaining / rate)} left" if rate > 0 else f"{format_clock(self.elapsed)} elapsed"
        filled = int(BAR_WIDTH * self.done / self.total) if self.total > 0 else BAR_WIDTH
        status = f"  {self.status}" if self.status else ""
        return (f"{self.label} [{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {self.done}/{self.total} {self.unit}, "
                f"{rate:.1f} {self.unit}/s, {left}{status}")

    def _tick(self) -> None:
        while not self._stop.wait(TICK_S if self._tty else LOG_INTERVAL_S):
            self._draw(force=True)

    def _draw(self, force: bool = False, end: str = "") -> None:
        if self._quiet or self._closed:
            return
        with self._lock:
            now = time.perf_counter()
            if not force and now - self._last < (TTY_INTERVAL_S if self._tty else LOG_INTERVAL_S):
                return
            self._last = now
            line = self.line()
            if self._tty:
                self._stream.write("\r" + line + "\x1b[K" + end)
            else:
                self._stream.write(line + "\n")
            self._stream.flush()
