"""The running viewer, driven as a browser drives it: a client on viser's own websocket protocol (the installed viser's
wire format: zstd-compressed msgpack windows with the arrays appended raw; GUI clicks sent back as `GuiUpdateMessage`)
presses play, watches the frames arrive and change, and steps with the buttons; and `smplx-jax view` ends at once on
Ctrl-C, playing, paused, or with no client.

Every wait is bounded (`RECEIVE_S`): a viewer that sends nothing (the deadlock of issue 23) fails, it does not hang.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

viser = pytest.importorskip("viser")
msgpack = pytest.importorskip("msgspec.msgpack")
zstandard = pytest.importorskip("zstandard")
from websockets.sync.client import connect  # noqa: E402  (after the skips: websockets comes with viser)

NUM_FRAMES = 12
FPS = 30.0
RECEIVE_S = 10.0
"""The longest a test waits for a message it expects."""
PLAYED_FRAMES = 4
"""Playing, the client must see at least this many different frames (about 0.15 s of a 30 frames/s sequence)."""
QUIET_S = 0.5
"""Paused, no frame arrives for this long."""
START_S = 120.0
"""`smplx-jax view` prints its URL within this many seconds (it poses the fit first)."""
STOP_S = 5.0
"""`FitViewer.stop()` returns within this many seconds."""
CTRL_C_S = 5.0
"""`smplx-jax view` exits within this many seconds of SIGINT."""


def _scene():
    """A tiny synthetic scene: a tetrahedron moving along x, one frame a step (exact float32 vertices per frame)."""
    from smplx_jax.viz import ViewerScene

    offsets = np.arange(NUM_FRAMES, dtype=np.float32)[:, None, None] * np.array([0.1, 0.0, 0.0], np.float32)
    tetrahedron = np.array([[0, 0, 0], [0.3, 0, 0], [0, 0.3, 0], [0, 0, 0.3]], np.float32)
    joints = np.zeros((NUM_FRAMES, 55, 3))
    joints[:, 15, 2] = 0.6  # the head above the pelvis: z up
    joints += offsets
    parents = np.concatenate([[-1], np.zeros(54, int)])
    return ViewerScene(vertices=tetrahedron + offsets, faces=np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]),
                       joints=joints, parents=parents, fps=FPS, view_names=("a", "b"),
                       errors=np.ones((NUM_FRAMES, 2)), frame_numbers=np.arange(NUM_FRAMES))


class ViserClient:
    """A websocket client of a viser server: `receive()` one window of decoded messages, `click(label)`,
    `set(label, value)`; tracks the GUI elements (label -> uuid) and the frames shown (slider value, mesh vertices)."""

    def __init__(self, url: str):
        self._socket = connect(url.replace("http://", "ws://"), subprotocols=[f"viser-v{viser.__version__}"],
                               max_size=None, open_timeout=RECEIVE_S)
        self.uuids: dict[str, str] = {}
        self.slider_values: list[int] = []
        self.meshes: list[bytes] = []
        self._decompress = zstandard.ZstdDecompressor()
        # viser counts a client as connected (and runs its GUI callbacks) from its first camera message, which a
        # browser sends as soon as its 3D view exists
        self._socket.send(msgpack.encode({
            "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [3.0, 0.0, 1.0], "fov": 0.9,
            "near": 0.01, "far": 100.0, "image_height": 600, "image_width": 800, "look_at": [0.0, 0.0, 0.0],
            "up_direction": [0.0, 0.0, 1.0]}))

    def close(self) -> None:
        self._socket.close()

    def receive(self, timeout: float = RECEIVE_S) -> list[dict]:
        data = self._socket.recv(timeout=timeout)
        assert isinstance(data, bytes)
        size, compressed = int.from_bytes(data[:8], "little"), int.from_bytes(data[8:16], "little")
        window = msgpack.decode(self._decompress.decompress(data[16:16 + compressed], max_output_size=size))
        buffers, offset = [], 16 + compressed
        for length in window["binaryBufferLengths"]:
            offset += (8 - offset % 8) % 8
            buffers.append(bytes(data[offset:offset + length]))
            offset += length
        messages = [_with_buffers(message, buffers) for message in window["messages"]]
        for message in messages:
            self._track(message)
        return messages

    def _track(self, message: dict) -> None:
        kind = message["type"]
        if kind.startswith("Gui") and isinstance(message.get("props"), dict) and "label" in message["props"]:
            self.uuids[message["props"]["label"]] = message["uuid"]
        if kind == "GuiUpdateMessage" and message["uuid"] == self.uuids.get("frame") and "value" in message["updates"]:
            self.slider_values.append(int(message["updates"]["value"]))
        if kind == "SceneNodeUpdateMessage" and message["name"] == "/body/mesh" and "vertices" in message["updates"]:
            self.meshes.append(message["updates"]["vertices"])
        if kind == "MeshMessage" and message["name"] == "/body/mesh":
            self.meshes.append(message["props"]["vertices"])

    def wait_for(self, condition, what: str, timeout: float = RECEIVE_S) -> None:
        """Receive until `condition()` holds; fails naming `what` after `timeout` seconds."""
        deadline = time.monotonic() + timeout
        while not condition():
            left = deadline - time.monotonic()
            if left <= 0:
                pytest.fail(f"no {what} within {timeout:.0f} s (slider values seen: {self.slider_values[-10:]})")
            try:
                self.receive(timeout=left)
            except TimeoutError:
                pass

    def drain(self, seconds: float) -> None:
        """Receive whatever arrives for `seconds`."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                self.receive(timeout=left)
            except TimeoutError:
                return

    def set(self, label: str, value) -> None:
        message = {"type": "GuiUpdateMessage", "uuid": self.uuids[label], "updates": {"value": value}}
        self._socket.send(msgpack.encode(message))

    def click(self, label: str) -> None:
        self.set(label, True)


def _with_buffers(value, buffers: list[bytes]):
    """`value` with viser's binary placeholders ({"__binary_index": i, ...}) replaced by the bytes they stand for."""
    if isinstance(value, dict):
        if "__binary_index" in value:
            return buffers[value["__binary_index"]]
        return {key: _with_buffers(item, buffers) for key, item in value.items()}
    if isinstance(value, list):
        return [_with_buffers(item, buffers) for item in value]
    return value


def _frame_of(scene, vertices: bytes) -> int:
    """The scene frame whose float32 vertices are these bytes (-1: none)."""
    for frame in range(scene.num_frames):
        if np.asarray(scene.vertices[frame], np.float32).tobytes() == vertices:
            return frame
    return -1


@pytest.fixture
def viewer():
    from smplx_jax.viz import start_viewer

    scene = _scene()
    running = start_viewer(scene, port=_free_port(), playing=False)
    yield running
    stopper = threading.Thread(target=running.stop, daemon=True)  # bounded even where stop() would hang
    stopper.start()
    stopper.join(STOP_S)
    assert not stopper.is_alive(), f"FitViewer.stop() still running after {STOP_S:.0f} s"


def _free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def test_play_sends_changing_frames_and_the_buttons_step(viewer):
    scene = viewer.scene
    client = ViserClient(viewer.url)
    try:
        client.wait_for(lambda: {"frame", "play", "next frame", "previous frame"} <= client.uuids.keys()
                        and client.meshes, "scene (GUI and mesh)")
        assert _frame_of(scene, client.meshes[-1]) == 0  # paused at the first frame
        client.drain(QUIET_S)
        assert client.slider_values == [] and len(client.meshes) == 1, "paused, yet frames arrived"

        client.set("play", True)  # press play
        client.wait_for(lambda: len(set(client.slider_values)) >= PLAYED_FRAMES, f"{PLAYED_FRAMES} played frames")
        client.wait_for(lambda: len({_frame_of(scene, m) for m in client.meshes}) >= PLAYED_FRAMES,
                        f"{PLAYED_FRAMES} different meshes")
        shown = [_frame_of(scene, mesh) for mesh in client.meshes]
        assert -1 not in shown, "a mesh that is no frame of the scene"
        steps = np.diff(shown) % NUM_FRAMES
        assert (steps > 0).all(), f"playing, the meshes went {shown}: not forwards"
        assert all(0 <= value < NUM_FRAMES for value in client.slider_values)

        client.set("play", False)  # pause, then step with the buttons
        client.drain(QUIET_S)
        stopped = viewer.frame
        assert not viewer.playing
        for label, step in (("next frame", 1), ("next frame", 1), ("previous frame", -1)):
            expected = (stopped + step) % NUM_FRAMES
            client.click(label)
            client.wait_for(lambda: client.slider_values and client.slider_values[-1] == expected
                            and _frame_of(scene, client.meshes[-1]) == expected, f"frame {expected} after {label!r}")
            assert viewer.frame == expected
            stopped = expected
        client.set("frame", 2)  # drag the slider: the scene follows
        client.wait_for(lambda: _frame_of(scene, client.meshes[-1]) == 2, "frame 2 after moving the slider")
        assert viewer.frame == 2
    finally:
        client.close()


def test_set_frame_from_any_thread_moves_the_slider(viewer):
    """The library call (what a notebook does): every client sees the slider and the mesh at that frame."""
    client = ViserClient(viewer.url)
    try:
        client.wait_for(lambda: "frame" in client.uuids and client.meshes, "scene")
        setter = threading.Thread(target=viewer.set_frame, args=(5,), daemon=True)  # bounded: it could deadlock
        setter.start()
        setter.join(STOP_S)
        assert not setter.is_alive(), f"set_frame(5) still running after {STOP_S:.0f} s"
        client.wait_for(lambda: client.slider_values[-1:] == [5] and _frame_of(viewer.scene, client.meshes[-1]) == 5,
                        "frame 5")
        with pytest.raises(ValueError, match=f"frame {NUM_FRAMES}: expected 0 <= frame < {NUM_FRAMES}"):
            viewer.set_frame(NUM_FRAMES)
    finally:
        client.close()


# -- the command ---------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from fit_rig import make_rig

    return make_rig(tmp_path_factory.mktemp("live"), num_frames=NUM_FRAMES)


def _start_view(fit, *options: str) -> tuple[subprocess.Popen, str]:
    command = [sys.executable, "-m", "smplx_jax.cli", "view", str(fit), "--port", str(_free_port()), *options]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1,
                               env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in process.stdout], daemon=True).start()
    seen: list[str] = []
    deadline = time.monotonic() + START_S
    while time.monotonic() < deadline:  # viser prints its banner first; the command its line with the URL
        try:
            line = lines.get(timeout=max(deadline - time.monotonic(), 0.01))
        except queue.Empty:
            break
        seen.append(line)
        if line.startswith("smplx-jax view:") and " at http://" in line:
            return process, line.split(" at ", 1)[1].split()[0]
    process.kill()
    pytest.fail(f"smplx-jax view printed no URL within {START_S:.0f} s: {''.join(seen)[-1000:]!r}, "
                f"stderr {process.communicate(timeout=10)[1][-2000:]!r}")


def _ctrl_c(process: subprocess.Popen) -> float:
    """Seconds from SIGINT to the process's exit (fails after `CTRL_C_S`)."""
    start = time.monotonic()
    process.send_signal(signal.SIGINT)
    try:
        code = process.wait(timeout=CTRL_C_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        pytest.fail(f"smplx-jax view still running {CTRL_C_S:.0f} s after Ctrl-C")
    assert code == 0, process.stderr.read() if process.stderr else code
    return time.monotonic() - start


@pytest.mark.slow  # poses the bundled model in a new process, three times
@pytest.mark.parametrize("state", ["playing with a client", "paused with a client", "no client"])
def test_view_command_plays_and_ends_at_once_on_ctrl_c(rig, state):
    options = ("--paused",) if state.startswith("paused") else ()
    process, url = _start_view(rig["fit"], *options)
    try:
        if state != "no client":
            client = ViserClient(url)
            client.wait_for(lambda: "frame" in client.uuids and client.meshes, "scene")
            if state.startswith("playing"):
                client.wait_for(lambda: len(set(client.slider_values)) >= PLAYED_FRAMES,
                                f"{PLAYED_FRAMES} played frames")
                assert len({bytes(m) for m in client.meshes}) >= PLAYED_FRAMES
            else:
                client.drain(QUIET_S)
                assert client.slider_values == []
                client.click("next frame")
                client.wait_for(lambda: client.slider_values[-1:] == [1], "frame 1 after 'next frame'")
        else:
            time.sleep(QUIET_S)
        assert _ctrl_c(process) < CTRL_C_S
        assert "smplx-jax view: stopped" in process.stderr.read()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        process.stdout.close()
        process.stderr.close()
