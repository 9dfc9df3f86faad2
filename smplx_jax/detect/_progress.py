"""A minimal progress line on stderr (frames done, images per second, time left), until `smplx_jax._progress` exists."""

from __future__ import annotations

import sys
import time


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class Progress:
    """`update(n)` after n more images; `close()` at the end. Redraws in place on a terminal, else every 10 s."""

    def __init__(self, total: int, label: str, *, done: int = 0, stream=None):
        self.total, self.label, self.done, self._resumed = total, label, done, done
        self._stream = sys.stderr if stream is None else stream
        self._tty = self._stream.isatty()
        self._start = self._last = time.perf_counter()
        self._draw(force=True)

    @property
    def rate(self) -> float:
        """Images per second detected in this run (frames taken from resume files do not count)."""
        elapsed = time.perf_counter() - self._start
        return (self.done - self._resumed) / elapsed if elapsed > 0 else 0.0

    def update(self, count: int = 1) -> None:
        self.done += count
        self._draw()

    def _draw(self, force: bool = False, end: str = "") -> None:
        now = time.perf_counter()
        if not force and now - self._last < (0.2 if self._tty else 10.0):
            return
        self._last = now
        rate = self.rate
        left = _clock((self.total - self.done) / rate) if rate > 0 else "?"
        width = 24
        filled = int(width * self.done / max(self.total, 1))
        line = (f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} images, "
                f"{rate:.1f} images/s, {left} left")
        self._stream.write(("\r" + line + end) if self._tty else (line + "\n"))
        self._stream.flush()

    def close(self) -> None:
        self._draw(force=True, end="\n")
