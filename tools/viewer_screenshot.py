"""A screenshot of `smplx-jax view` in headless Chromium (what tests/test_view.py checks and the README shows).

    python tools/viewer_screenshot.py FIT OUT.png [--size 1280x800] [-- more `smplx-jax view` options]

Starts `smplx-jax view FIT --paused` on a free local port, waits for the URL it prints, loads it in Debian's
Chromium (`apt-get install chromium`) with the flags this machine needs (no sandbox as root, no GPU, no background
networking: there is no internet), lets the page render for a few seconds, saves the PNG, and stops
the viewer. Chromium is driven over its DevTools protocol on a local port (open, wait for the canvas, wait a few
seconds, capture): its `--screenshot --virtual-time-budget` mode now and then never returns while the page keeps a
websocket busy.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

CHROMIUM = "chromium"
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader", "--hide-scrollbars")
"""--enable-unsafe-swiftshader: WebGL in software (no GPU here)."""
URL_TIMEOUT_S = 180.0
"""How long the viewer may take to start (it poses every frame; the first run compiles the forward pass)."""
BROWSER_TIMEOUT_S = 60.0
SETTLE_S = 6.0
"""Seconds the page draws, after its canvas appears, before the screenshot (receiving the scene, WebGL in software)."""
STILL_INTERVAL_S = 1.5
STILL_TIMEOUT_S = 60.0
"""After `SETTLE_S`, captures every `STILL_INTERVAL_S` until two agree (at most `STILL_TIMEOUT_S`): the one kept."""


def chromium() -> str | None:
    """The Chromium executable, or None when it is not installed."""
    return shutil.which(CHROMIUM) or shutil.which("chromium-browser")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class DevToolsPage:
    """A page of headless Chromium driven over its DevTools protocol on a local port: `call(method, **params)`,
    `evaluate(expression)`. A context manager: the browser starts on entry and ends on exit."""

    def __init__(self, browser: str, size: tuple[int, int]):
        self._browser, self._size = browser, size

    def __enter__(self) -> DevToolsPage:
        import json
        import urllib.request

        from websockets.sync.client import connect

        port = free_port()
        self._profile = tempfile.TemporaryDirectory(prefix="smplx-jax-chromium-")
        self._process = subprocess.Popen([self._browser, *CHROMIUM_FLAGS, f"--user-data-dir={self._profile.name}",
                                          f"--window-size={self._size[0]},{self._size[1]}",
                                          "--remote-debugging-address=127.0.0.1", f"--remote-debugging-port={port}",
                                          "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + BROWSER_TIMEOUT_S
            while True:  # the DevTools endpoint comes up a moment after the process
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as answer:
                        pages = [t for t in json.load(answer) if t.get("type") == "page"]
                    if pages:
                        break
                except OSError:
                    pass
                if time.monotonic() > deadline or self._process.poll() is not None:
                    raise RuntimeError(f"chromium's DevTools endpoint did not come up (exit {self._process.poll()})")
                time.sleep(0.2)
            self._socket = connect(pages[0]["webSocketDebuggerUrl"], max_size=None, open_timeout=30)
        except BaseException:
            self._end()
            raise
        self._counter = iter(range(1, 1_000_000))
        self.call("Emulation.setDeviceMetricsOverride", width=self._size[0], height=self._size[1],
                  deviceScaleFactor=1, mobile=False)  # the page's viewport, exactly (the window's size has a frame)
        return self

    def __exit__(self, *_exc) -> None:
        self._socket.close()
        self._end()

    def _end(self) -> None:
        self._process.terminate()
        try:
            self._process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        self._profile.cleanup()

    def call(self, method: str, **params):
        """The result of DevTools command `method` (RuntimeError on its error, TimeoutError after
        `BROWSER_TIMEOUT_S`)."""
        import json

        ident = next(self._counter)
        self._socket.send(json.dumps({"id": ident, "method": method, "params": params}))
        while True:
            message = json.loads(self._socket.recv(timeout=BROWSER_TIMEOUT_S))
            if message.get("id") == ident:
                if "error" in message:
                    raise RuntimeError(f"chromium {method}: {message['error']}")
                return message.get("result", {})

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page."""
        return self.call("Runtime.evaluate", expression=expression, returnByValue=True).get("result", {}).get("value")

    def open(self, url: str) -> None:
        """Load `url` and wait until its 3D canvas exists (at most `BROWSER_TIMEOUT_S`)."""
        self.call("Page.navigate", url=url)
        deadline = time.monotonic() + BROWSER_TIMEOUT_S
        while not self.evaluate("document.querySelectorAll('canvas').length"):
            if time.monotonic() > deadline:
                raise RuntimeError(f"{url}: no canvas within {BROWSER_TIMEOUT_S:.0f} s")
            time.sleep(0.2)


def browser_screenshot(browser: str, url: str, size: tuple[int, int], *, settle_s: float = SETTLE_S) -> bytes:
    """PNG bytes of `url` in headless Chromium (`DevToolsPage`): open the page, wait until its 3D canvas exists, let
    it draw for `settle_s` seconds of real time, then capture until two captures `STILL_INTERVAL_S` apart agree (the
    page is still)."""
    import base64

    with DevToolsPage(browser, size) as page:
        page.open(url)
        time.sleep(settle_s)
        # then until two captures agree: the paused page is still once its fade-in is over, which takes longer than
        # settle_s where software WebGL shares a loaded machine
        shot = page.call("Page.captureScreenshot", format="png")["data"]
        still_until = time.monotonic() + STILL_TIMEOUT_S
        while time.monotonic() < still_until:
            time.sleep(STILL_INTERVAL_S)
            previous, shot = shot, page.call("Page.captureScreenshot", format="png")["data"]
            if shot == previous:
                break
        return base64.b64decode(shot)


@contextlib.contextmanager
def running_view(fit: Path, *options: str) -> Iterator[str]:
    """`smplx-jax view FIT OPTIONS` on a free local port, for the `with` block: yields its URL; on exit, Ctrl-C
    (SIGINT), then SIGKILL if it has not ended within 20 s."""
    command = [sys.executable, "-m", "smplx_jax.cli", "view", str(fit), "--port", str(free_port()), *options]
    log = tempfile.TemporaryFile(mode="w+")  # not a pipe: a full pipe would stall the server
    viewer = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=log, text=True,
                              env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        yield _wait_for_url(viewer, log)
    finally:
        viewer.send_signal(signal.SIGINT)
        try:
            viewer.wait(timeout=20)
        except subprocess.TimeoutExpired:
            viewer.kill()
            viewer.wait()
        if viewer.stdout is not None:
            viewer.stdout.close()
        log.close()


def screenshot_viewer(fit: Path, out: Path, *, size: tuple[int, int] = (1280, 800), extra: tuple[str, ...] = (),
                      settle_s: float = SETTLE_S) -> str:
    """Start the viewer of `fit` (paused), save a screenshot of its page to `out`; returns the URL it served."""
    browser = chromium()
    if browser is None:
        raise RuntimeError("chromium is not installed (apt-get install chromium)")
    with running_view(fit, "--paused", *extra) as url:
        Path(out).write_bytes(browser_screenshot(browser, url, size, settle_s=settle_s))
        return url


def _wait_for_url(viewer: subprocess.Popen, log) -> str:
    assert viewer.stdout is not None
    deadline = time.monotonic() + URL_TIMEOUT_S
    while time.monotonic() < deadline:
        line = viewer.stdout.readline()
        if not line:
            code = viewer.wait()
            log.seek(0)
            raise RuntimeError(f"smplx-jax view ended (exit {code}) before printing its URL: {log.read()[-2000:]}")
        if " at http://" in line:
            return line.split(" at ", 1)[1].split()[0]
    raise RuntimeError(f"smplx-jax view printed no URL within {URL_TIMEOUT_S:.0f} s")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("fit", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--size", default="1280x800", help="window WxH (default 1280x800)")
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    args = parser.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    try:
        size = args.size.lower().split("x")
        if len(size) != 2 or not all(part.strip().isdigit() and int(part) > 0 for part in size):
            raise ValueError(f"--size {args.size!r}: expected WxH in pixels, e.g. 1280x800")
        if chromium() is None:  # before the viewer starts
            raise RuntimeError(f"chromium is not installed (looked for {CHROMIUM!r} and 'chromium-browser' on PATH; "
                               "apt-get install chromium)")
        if not args.fit.is_file():
            raise FileNotFoundError(f"{args.fit}: fit file not found")
        url = screenshot_viewer(args.fit, args.out, size=(int(size[0]), int(size[1])), extra=tuple(extra))
    except (RuntimeError, ValueError, OSError) as error:
        print(f"viewer_screenshot: error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} (screenshot of {url})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
