"""The interactive 3D viewer of a fit in the browser, on viser (a local web server; the page and its three.js client
ship inside the viser wheel, so nothing is fetched from the internet).

What it shows: the posed mesh, animated over the sequence (a timeline slider, play/pause, speed), the 55-joint
skeleton, the camera frusta with their names (and, given images, each view's video frame inside its frustum), the
triangulated keypoints, and, toggled per view, the rays of the detections (from the camera centre through each
detected body landmark). The panel shows the frame's reprojection error per view.

Pure scene building: callers pass arrays (`ViewerScene`) and, optionally, a function that reads a view's video
frame; nothing here reads a file. viser is optional (the `[view]` extra).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from smplx_jax.cameras import Cameras

MESH_COLOR = (90, 160, 255)  # RGB light blue
SKELETON_COLOR = (230, 60, 40)
TRIANGULATED_COLOR = (30, 200, 60)
FRUSTUM_COLOR = (40, 40, 40)
RAY_COLORS = ((255, 140, 0), (200, 0, 200), (0, 170, 200), (140, 100, 0), (0, 90, 255), (255, 60, 120))
FRUSTUM_SCALE_M = 0.3
"""Depth of the drawn camera frusta, metres."""
JOINT_RADIUS_M = 0.012
KEYPOINT_RADIUS_M = 0.015
THUMBNAIL_WIDTH = 192
"""Width in pixels of the video frame shown in each frustum."""
VIEW_DISTANCE_M = 5.0
"""The browser's camera starts this far from the body (horizontally), `VIEW_ELEVATION_M` above it."""
UP_SNAP_DEG = 35.0
MAX_UPDATES_PER_S = 30.0
"""Playback sends at most this many frames a second to the browser (faster sequences skip frames, keeping time)."""
VIEW_ANGLE_DEG = 40.0
"""The browser's camera starts this far round (about the up axis) from the first camera, so that camera's frustum
does not hide the body."""
VIEW_ELEVATION_M = 1.5
VIEW_FOV_DEG = 50.0
"""Vertical field of view of the browser's camera."""
DEFAULT_PORT = 8080
STOP_TIMEOUT_S = 2.0
"""`stop` waits at most this long for the playback thread (it is a daemon: it never holds up the exit)."""
UNDISTORT_ITERATIONS = 50
NUM_JOINTS = 55
HEAD, PELVIS = 15, 0
"""SMPL-X joint indices used to find the body's up direction."""


@dataclasses.dataclass(frozen=True)
class ViewerScene:
    """What the viewer shows (numpy arrays).

    Attributes:
        vertices: (F, V, 3) world metres, the posed mesh per frame.
        faces: (Fc, 3) triangles.
        joints: (F, J, 3) world metres, the kinematic joints (J = 55 for SMPL-X).
        parents: (J,) parent of each joint (-1 for the root).
        fps: frames per second of the sequence.
        view_names: (C,) the fit's cameras, the columns of `errors`.
        errors: (F, C) the fit's mean reprojection error per frame and view, px (NaN: not seen).
        frame_numbers: (F,) video frame of each fit frame.
        cameras: optional cameras to draw (any subset of the views; world -> camera R, t).
        triangulated: optional (F, K, 3) world metres, triangulated keypoints (NaN where not triangulated).
        rays: optional (C', F, N, 3) unit world directions of the detections of each of `cameras` (NaN: none).
        ray_length: metres, the length of the drawn rays.
        read_image: optional `read_image(view, frame) -> BGR image or None`: view indexes `cameras`.
    """

    vertices: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    parents: np.ndarray
    fps: float
    view_names: tuple[str, ...]
    errors: np.ndarray
    frame_numbers: np.ndarray
    cameras: Cameras | None = None
    triangulated: np.ndarray | None = None
    rays: np.ndarray | None = None
    ray_length: float = 6.0
    read_image: Callable[[int, int], np.ndarray | None] | None = None

    @property
    def num_frames(self) -> int:
        return int(self.vertices.shape[0])


def detection_rays(cameras: Cameras, pixels: np.ndarray) -> np.ndarray:
    """Unit world directions of the rays through detected pixels (C, ..., 2); NaN pixels give NaN rays.

    The ray of pixel p in camera (K, dist, R, t) is R^T [x, y, 1] normalised, with (x, y) the undistorted normalised
    coordinates of p (OpenCV's model, inverted iteratively by `cv2.undistortPoints` with a convergence criterion).
    """
    import cv2

    pixels = np.asarray(pixels, np.float64)
    K, dist, R = (np.asarray(a, np.float64) for a in (cameras.K, cameras.dist, cameras.R))
    rays = np.full(pixels.shape[:-1] + (3,), np.nan)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, UNDISTORT_ITERATIONS, 1e-12)
    for c in range(cameras.num_cameras):
        finite = np.isfinite(pixels[c]).all(axis=-1)
        flat = np.where(finite[..., None], pixels[c], 0.0).reshape(-1, 1, 2)
        xy = cv2.undistortPoints(flat, K[c], dist[c], R=None, P=None, criteria=criteria).reshape(finite.shape + (2,))
        local = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)  # camera frame
        world = local @ R[c]  # R^T applied to each row
        world /= np.linalg.norm(world, axis=-1, keepdims=True)
        rays[c] = np.where(finite[..., None], world, np.nan)
    return rays


def camera_centres(cameras: Cameras) -> np.ndarray:
    """(C, 3) world positions of the camera centres: -R^T t."""
    R, t = np.asarray(cameras.R, np.float64), np.asarray(cameras.t, np.float64)
    return -np.einsum("cji,cj->ci", R, t)


def body_up(joints: np.ndarray) -> np.ndarray:
    """(3,) the scene's up direction: the world axis (±x, ±y, ±z) nearest the pelvis-to-head direction averaged over
    the frames, or that direction itself when no axis is within `UP_SNAP_DEG` of it."""
    direction = np.nanmean(joints[:, HEAD] - joints[:, PELVIS], axis=0)
    norm = np.linalg.norm(direction)
    if not (np.isfinite(norm) and norm > 0):
        return np.array([0.0, 0.0, 1.0])
    direction = direction / norm
    axis = int(np.argmax(np.abs(direction)))
    if abs(direction[axis]) >= np.cos(np.radians(UP_SNAP_DEG)):
        snapped = np.zeros(3)
        snapped[axis] = np.sign(direction[axis])
        return snapped
    return direction


def initial_view(joints: np.ndarray, centres: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) of the browser's first view: looking at the body's joints (J, 3) from `VIEW_DISTANCE_M`
    away horizontally and `VIEW_ELEVATION_M` above, `VIEW_ANGLE_DEG` round (about `up`) from the first camera centre
    of `centres (C, 3)` (or from an arbitrary side without cameras)."""
    centre = np.nanmean(joints, axis=0)
    side = (centres[0] - centre) if len(centres) else np.array([1.0, -1.0, 0.0])
    side = side - up * np.dot(side, up)  # horizontal
    if np.linalg.norm(side) < 1e-9:
        side = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    side = side / np.linalg.norm(side)
    angle = np.radians(VIEW_ANGLE_DEG)  # Rodrigues about `up` (side is perpendicular to it)
    side = side * np.cos(angle) + np.cross(up, side) * np.sin(angle)
    return centre + VIEW_DISTANCE_M * side + VIEW_ELEVATION_M * up, centre


def error_text(scene: ViewerScene, frame: int) -> str:
    """Markdown: the frame and the fit's reprojection error per view (the panel of the frame picker)."""
    errors = scene.errors[frame]
    rows = "\n".join(f"| {name} | {f'{errors[c]:.1f}' if np.isfinite(errors[c]) else 'not seen'} |"
                     for c, name in enumerate(scene.view_names))
    seen = np.isfinite(errors)
    mean = f"{np.mean(errors[seen]):.1f} px" if seen.any() else "n/a"
    return (f"**frame {frame}** (video frame {int(scene.frame_numbers[frame])}), mean {mean}\n\n"
            f"| view | reprojection px |\n| --- | --- |\n{rows}")


def _finite_rows(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, np.float32).reshape(-1, 3)
    kept = points[np.isfinite(points).all(axis=1)]
    return kept if len(kept) else np.zeros((1, 3), np.float32)  # viser wants at least one point


class FitViewer:
    """A running viewer: `url`, `set_frame(f)`, `playing`, `stop()`. Made by `start_viewer`."""

    def __init__(self, scene: ViewerScene, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 playing: bool = True):
        try:
            import viser
            import viser.transforms as tf
        except ModuleNotFoundError as error:
            raise ValueError("the viewer needs viser: pip install 'smplx-jax[view]' (or pip install viser)") from error
        self.scene = scene
        self._lock = threading.Lock()
        self._stop = threading.Event()
        server = viser.ViserServer(host=host, port=port, label="smplx-jax", verbose=False)
        self.server = server
        up = body_up(scene.joints)
        server.scene.set_up_direction(np.asarray(up, np.float64))
        axis = int(np.argmax(np.abs(up)))  # the world axis nearest the body's up: the ground is across it
        ground = np.zeros(3)
        ground[axis] = float(np.nanmin(scene.joints[0][:, axis] * np.sign(up[axis]))) * np.sign(up[axis])
        server.scene.add_grid("/ground", width=8.0, height=8.0, plane=("yz", "xz", "xy")[axis],
                              position=ground)
        first = 0
        self._mesh = server.scene.add_mesh_simple("/body/mesh", scene.vertices[first], scene.faces, color=MESH_COLOR)
        children = np.flatnonzero(np.asarray(scene.parents) >= 0)
        self._bones = (children, np.asarray(scene.parents)[children])
        self._skeleton = server.scene.add_line_segments("/body/skeleton", self._bone_points(first),
                                                        colors=SKELETON_COLOR, thickness=3.0,
                                                        thickness_units="screen")
        self._joints = server.scene.add_point_cloud("/body/joints", _finite_rows(scene.joints[first]),
                                                    colors=SKELETON_COLOR, point_size=2 * JOINT_RADIUS_M,
                                                    point_shape="circle")
        self._triangulated = None
        if scene.triangulated is not None:
            self._triangulated = server.scene.add_point_cloud(
                "/keypoints/triangulated", _finite_rows(scene.triangulated[first]), colors=TRIANGULATED_COLOR,
                point_size=2 * KEYPOINT_RADIUS_M, point_shape="circle")
        self._frusta: list = []
        self._rays: list = []
        self._centres = np.zeros((0, 3))
        if scene.cameras is not None:
            cameras = scene.cameras
            self._centres = camera_centres(cameras)
            R = np.asarray(cameras.R, np.float64)
            for c, name in enumerate(cameras.names):
                width, height = (float(v) for v in np.asarray(cameras.image_size)[c])
                fy = float(np.asarray(cameras.K)[c, 1, 1])
                wxyz = tf.SO3.from_matrix(R[c].T).wxyz  # camera -> world
                frustum = server.scene.add_camera_frustum(
                    f"/cameras/{name}", fov=2 * np.arctan2(height / 2, fy), aspect=width / height,
                    scale=FRUSTUM_SCALE_M, color=FRUSTUM_COLOR, thickness=2.0, thickness_units="screen", wxyz=wxyz,
                    position=self._centres[c])
                server.scene.add_label(f"/cameras/{name}/name", name)
                self._frusta.append(frustum)
                if scene.rays is not None:
                    self._rays.append(server.scene.add_line_segments(
                        f"/rays/{name}", self._ray_points(c, first), colors=RAY_COLORS[c % len(RAY_COLORS)],
                        thickness=1.5, thickness_units="screen", visible=False))
        self._gui(first, playing)
        self._frame = -1
        self.set_frame(first)
        self._camera_start(up)
        self._thread = threading.Thread(target=self._play, daemon=True, name="viewer-playback")
        self._thread.start()

    # -- scene pieces ---------------------------------------------------------------------------------------------

    def _bone_points(self, frame: int) -> np.ndarray:
        child, parent = self._bones
        joints = self.scene.joints[frame]
        segments = np.stack([joints[parent], joints[child]], axis=1).astype(np.float32)  # (B, 2, 3)
        segments = segments[np.isfinite(segments).all(axis=(1, 2))]
        return segments if len(segments) else np.zeros((1, 2, 3), np.float32)

    def _ray_points(self, view: int, frame: int) -> np.ndarray:
        assert self.scene.rays is not None  # only called when rays were given
        directions = self.scene.rays[view, frame]
        directions = directions[np.isfinite(directions).all(axis=1)]
        start = np.broadcast_to(self._centres[view], directions.shape)
        segments = np.stack([start, start + self.scene.ray_length * directions], axis=1).astype(np.float32)
        return segments if len(segments) else np.zeros((1, 2, 3), np.float32)

    def _gui(self, first: int, playing: bool) -> None:
        gui: Any = self.server.gui  # viser's handles: their `value` is assignable (typed read-only)
        scene = self.scene
        with gui.add_folder("Timeline"):
            self._slider = gui.add_slider("frame", min=0, max=max(scene.num_frames - 1, 1), step=1,
                                          initial_value=first, disabled=scene.num_frames < 2)
            self._play_box = gui.add_checkbox("play", initial_value=playing and scene.num_frames > 1)
            self._speed = gui.add_slider("speed", min=0.1, max=2.0, step=0.1, initial_value=1.0)
            previous, following = gui.add_button("previous frame"), gui.add_button("next frame")
            self._panel = gui.add_markdown(error_text(scene, first))
        with gui.add_folder("Show"):
            toggles = [("mesh", self._mesh, True), ("skeleton", [self._skeleton, self._joints], True)]
            if self._triangulated is not None:
                toggles.append(("triangulated keypoints", self._triangulated, True))
            toggles.append(("cameras", self._frusta, True))
            for label, handles, value in toggles:
                self._toggle(gui.add_checkbox(label, initial_value=value), handles)
            if self._rays and scene.cameras is not None:
                for name, rays in zip(scene.cameras.names, self._rays):
                    self._toggle(gui.add_checkbox(f"rays {name}", initial_value=False), rays)

        @self._slider.on_update
        def _(_event) -> None:
            self.set_frame(int(self._slider.value))  # returns at once when set_frame moved the slider itself

        @previous.on_click
        def _(_event) -> None:
            self._play_box.value = False
            self.set_frame((self._frame - 1) % scene.num_frames)

        @following.on_click
        def _(_event) -> None:
            self._play_box.value = False
            self.set_frame((self._frame + 1) % scene.num_frames)

    @staticmethod
    def _toggle(checkbox, handles) -> None:
        handles = handles if isinstance(handles, list) else [handles]

        @checkbox.on_update
        def _(_event) -> None:
            for handle in handles:
                handle.visible = bool(checkbox.value)

    def _camera_start(self, up: np.ndarray) -> None:
        position, look_at = initial_view(self.scene.joints[0], self._centres, up)
        self.server.initial_camera.look_at = np.asarray(look_at, np.float64)
        self.server.initial_camera.position = np.asarray(position, np.float64)
        self.server.initial_camera.up = np.asarray(up, np.float64)
        self.server.initial_camera.fov = float(np.radians(VIEW_FOV_DEG))

    # -- state ----------------------------------------------------------------------------------------------------

    @property
    def url(self) -> str:
        host = self.server.get_host()
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{host}:{self.server.get_port()}"

    @property
    def frame(self) -> int:
        return self._frame

    @property
    def playing(self) -> bool:
        return bool(self._play_box.value)

    @playing.setter
    def playing(self, value: bool) -> None:
        self._play_box.value = bool(value)

    def set_frame(self, frame: int) -> None:
        """Show fit frame `frame` (0..F-1): mesh, skeleton, keypoints, rays, frustum images and the error panel.

        Safe from any thread and from viser's callbacks: the frame slider is moved after the scene is sent and the
        lock released (viser runs the slider's `on_update` synchronously on that assignment, which calls back here
        and finds the frame already shown)."""
        scene = self.scene
        if not 0 <= frame < scene.num_frames:
            raise ValueError(f"frame {frame}: expected 0 <= frame < {scene.num_frames}")
        with self._lock:
            if frame == self._frame:
                return
            self._frame = frame
            with self.server.atomic():
                self._mesh.vertices = np.asarray(scene.vertices[frame], np.float32)
                self._skeleton.points = self._bone_points(frame)
                self._joints.points = _finite_rows(scene.joints[frame])
                if self._triangulated is not None and scene.triangulated is not None:
                    self._triangulated.points = _finite_rows(scene.triangulated[frame])
                for view, rays in enumerate(self._rays):
                    rays.points = self._ray_points(view, frame)
                self._panel.content = error_text(scene, frame)
            if scene.read_image is not None:
                for view, frustum in enumerate(self._frusta):
                    image = scene.read_image(view, frame)
                    if image is not None:
                        scale = THUMBNAIL_WIDTH / image.shape[1]
                        small = image[:: max(1, int(1 / scale)), :: max(1, int(1 / scale))]
                        frustum.image = np.ascontiguousarray(small[..., ::-1])  # BGR -> RGB
        if int(self._slider.value) != frame:  # not under the lock: this runs the slider's callback (see above)
            self._slider.value = frame

    def _play(self) -> None:
        """Advance the frame by the time elapsed (at fps x speed), at most `MAX_UPDATES_PER_S` times a second."""
        clock, position = time.perf_counter(), float(self._frame)
        while not self._stop.wait(1.0 / MAX_UPDATES_PER_S):
            now = time.perf_counter()
            if not self.playing or self.scene.num_frames < 2:
                clock, position = now, float(self._frame)
                continue
            position += (now - clock) * self.scene.fps * float(self._speed.value)
            clock = now
            if int(position) != self._frame:
                position %= self.scene.num_frames
                self.set_frame(int(position))

    def stop(self) -> None:
        """Stop playback and the server (at once: the playback thread wakes within 1 / `MAX_UPDATES_PER_S` s, and
        viser's server thread is given `STOP_TIMEOUT_S`); calling it again does nothing."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=STOP_TIMEOUT_S)
        self.server.stop()


def start_viewer(scene: ViewerScene, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 playing: bool = True) -> FitViewer:
    """Start the viewer's web server (a free port from `port` on if it is taken) and return it; open `viewer.url`."""
    return FitViewer(scene, host=host, port=port, playing=playing)
