"""`smplx-jax view FIT`: the fit in 3D in the browser (viser): the animated mesh, skeleton, camera frusta, the
triangulated keypoints and the detection rays; prints the URL of a local server and serves until Ctrl-C.

`load_view_scene` builds what the viewer shows from the files (what a test or a notebook calls); `run` parses the
options, starts the server and waits.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

HELP = "Look at a fit in 3D in the browser: mesh, skeleton, cameras, triangulated keypoints, detection rays."

TRIANGULATION_CONFIDENCE = 0.5
"""Detections at or above this confidence are triangulated and drawn as rays."""
BESIDE_FIT = {"calib": "calibration.json", "keypoints": "keypoints.npz"}
"""Files `smplx-jax run` writes beside fit.npz, used when the option is not given."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("fit", type=Path, metavar="FIT", help="fit .npz from `smplx-jax fit` or `run`")
    parser.add_argument("--calib", type=Path, default=None,
                        help="the fit's calibration, for the camera frusta (default: calibration.json beside FIT)")
    parser.add_argument("--keypoints", type=Path, default=None,
                        help="keypoint .npz: triangulated keypoints and detection rays (default: keypoints.npz "
                             "beside FIT)")
    parser.add_argument("--keypoints-start", type=int, default=0, metavar="N",
                        help="video frame of the keypoint file's frame 0 (default 0)")
    parser.add_argument("--videos", nargs="+", type=Path, default=None, metavar="VIDEO",
                        help="videos of the fit's cameras, shown inside the frusta (named after the cameras, or "
                             "with --by-order in the fit's order)")
    parser.add_argument("--by-order", action="store_true",
                        help="pair the calibration's cameras and the videos with the fit's by position")
    from smplx_jax.cli._gender import add_gender_option

    parser.add_argument("--model", default=None, help="SMPL-X model file used for the fit (default: the bundled one)")
    add_gender_option(parser, reads_fit=True)
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to serve on (default 127.0.0.1: this machine only; 0.0.0.0 for the network)")
    parser.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free one if taken)")
    parser.add_argument("--paused", action="store_true", help="start paused (default: playing)")


class _VideoFrames:
    """`read(view, frame)`: frame `start + frame` of each video (sequential reads, seeks otherwise)."""

    def __init__(self, videos: Sequence[Path], start: int):
        import cv2

        self._captures = [cv2.VideoCapture(str(video)) for video in videos]
        self._next = [0] * len(videos)
        self._start = start
        self._lock = threading.Lock()
        for video, capture in zip(videos, self._captures):
            if not capture.isOpened():
                raise ValueError(f"video {video}: OpenCV cannot open it (codec or file problem)")

    def read(self, view: int, frame: int):
        import cv2

        with self._lock:
            capture, index = self._captures[view], self._start + frame
            if self._next[view] != index:
                capture.set(cv2.CAP_PROP_POS_FRAMES, index)
            ok, image = capture.read()
            self._next[view] = index + 1 if ok else -1
            return image if ok else None


def load_view_scene(fit: Path, *, calib: Path | None = None, keypoints: Path | None = None,
                    keypoints_start: int = 0, videos: Sequence[Path] | None = None, by_order: bool = False,
                    model: str | None = None, gender: str | None = None):
    """The `smplx_jax.viz.ViewerScene` of a fit file: its posed meshes and joints, and, when given (or found beside
    it), the calibration paired as `fit` paired it, the triangulated detections and their rays, and the videos.

    Raises ValueError when the calibration or the videos are not the fit's (see `smplx_jax.cli._fit_views`).
    """
    import numpy as np

    from smplx_jax.cameras import triangulate
    from smplx_jax.cli._fit_views import (check_body_in_views, check_video_rates, keypoints_of_views,
                                          pair_calibration, pair_videos)
    from smplx_jax.cli._posing import load_matching_model, pose_sequence
    from smplx_jax.io import load_cameras, load_fit
    from smplx_jax.landmarks import PART_SLICES
    from smplx_jax.viz import ViewerScene, detection_rays

    fit = Path(fit)
    fitted = load_fit(fit)
    if keypoints_start < 0:
        raise ValueError(f"--keypoints-start {keypoints_start}: expected a frame index >= 0")
    calib = calib if calib is not None else _beside(fit, "calib")
    keypoints = keypoints if keypoints is not None else _beside(fit, "keypoints")
    names = fitted["camera_names"]
    params = fitted["params"]
    num_frames = params["global_orient"].shape[0]
    frame_index = fitted["extra"].get("frame_index")
    start = int(np.asarray(frame_index).reshape(-1)[0]) if frame_index is not None and np.size(frame_index) else 0
    body = load_matching_model(model, params, fitted, command="view", gender=gender)
    vertices, _, joints, _ = pose_sequence(body, params)
    cameras = None
    if calib is not None:
        cameras = pair_calibration(load_cameras(calib), names, by_order=by_order, calib=calib, fit=fit)
        check_body_in_views(cameras, np.asarray(fitted["joints"], np.float64), calib=calib)
    triangulated = rays = None
    if keypoints is not None and cameras is not None:
        detected, stacked = keypoints_of_views(keypoints, names)
        used = np.concatenate([np.arange(stacked.shape[2])[PART_SLICES[part]]
                               for part in ("body", "left_hand", "right_hand")])
        rows = start - keypoints_start + np.arange(num_frames)
        inside = (rows >= 0) & (rows < detected.num_frames)
        points = np.zeros((len(names), num_frames, used.size, 3), np.float64)  # confidence 0: not seen
        points[:, inside] = stacked[:, rows[inside]][:, :, used]
        triangulated = triangulate(cameras, points, min_confidence=TRIANGULATION_CONFIDENCE).points
        pixels = np.where((points[..., 2:] >= TRIANGULATION_CONFIDENCE), points[..., :2], np.nan)
        rays = detection_rays(cameras, pixels[:, :, : PART_SLICES["body"].stop])  # body landmarks only
    read_image = None
    if videos:
        if cameras is None:
            raise ValueError("--videos are shown inside the camera frusta: pass --calib too (or keep "
                             "calibration.json beside the fit)")
        video_names = pair_videos(videos, names, by_order=by_order)
        check_video_rates(videos, fitted["fps"], fit)
        frames = _VideoFrames(videos, start)
        shown = [names.index(name) for name in video_names]  # the fit view of each video

        def read_image(view: int, frame: int):
            return frames.read(shown.index(view), frame) if view in shown else None

    return ViewerScene(vertices=vertices.astype(np.float32), faces=np.asarray(body.faces),
                       joints=np.asarray(joints[:, :55], np.float64), parents=np.asarray(body.parents[:55]),
                       fps=fitted["fps"], view_names=tuple(names),
                       errors=np.asarray(fitted["reprojection_error_px"], np.float64),
                       frame_numbers=start + np.arange(num_frames), cameras=cameras, triangulated=triangulated,
                       rays=rays, read_image=read_image)


def _beside(fit: Path, what: str) -> Path | None:
    path = fit.parent / BESIDE_FIT[what]
    return path if path.is_file() else None


def run(args: argparse.Namespace) -> int:
    from smplx_jax.cli._gender import gender_option
    from smplx_jax.viz import start_viewer

    if not 0 <= args.port < 65536:
        raise ValueError(f"--port {args.port}: expected 0..65535")
    scene = load_view_scene(args.fit, calib=args.calib, keypoints=args.keypoints,
                            keypoints_start=args.keypoints_start, videos=args.videos, by_order=args.by_order,
                            model=args.model, gender=gender_option(args))
    viewer = start_viewer(scene, host=args.host, port=args.port, playing=not args.paused)
    shown = [f"{scene.num_frames} frames", "mesh", "skeleton"]
    if scene.cameras is not None:
        shown.append(f"{scene.cameras.num_cameras} cameras")
    if scene.triangulated is not None:
        shown.append("triangulated keypoints, detection rays")
    print(f"smplx-jax view: {args.fit} ({', '.join(shown)}) at {viewer.url}  (Ctrl-C stops)", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        print("smplx-jax view: stopped", file=sys.stderr)
    finally:
        viewer.stop()
    return 0
