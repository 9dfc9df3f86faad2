"""The progress line: on a terminal redrawn in place, into a file or a pipe a full line now and then, and during one
long call (a compile, a stage) a line keeps coming when the output is a log file."""

from __future__ import annotations

import io
import time

from smplx_jax import _progress
from smplx_jax._progress import Progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_file_gets_lines_during_one_long_call(monkeypatch):
    monkeypatch.setattr(_progress, "LOG_INTERVAL_S", 0.05)
    stream = io.StringIO()
    progress = Progress(10, "fit", stream=stream, ticker=True)
    time.sleep(0.4)  # no update: one long call
    progress.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) >= 4, lines  # the first line, ticks while it waits, the last
    assert all(line.startswith("fit [") for line in lines)
    assert "\r" not in stream.getvalue()


def test_without_ticker_a_log_file_gets_first_and_last_lines_only(monkeypatch):
    monkeypatch.setattr(_progress, "LOG_INTERVAL_S", 0.05)
    stream = io.StringIO()
    progress = Progress(10, "fit", stream=stream)
    time.sleep(0.2)
    progress.close()
    assert len(stream.getvalue().splitlines()) == 2


def test_a_terminal_line_is_redrawn_in_place():
    stream = Terminal()
    with Progress(4, "render", stream=stream, unit="frames") as progress:
        for _ in range(4):
            progress.update()
    text = stream.getvalue()
    assert text.count("\r") >= 2 and text.endswith("\n")
    assert "4/4 frames" in text.splitlines()[-1].split("\r")[-1]
