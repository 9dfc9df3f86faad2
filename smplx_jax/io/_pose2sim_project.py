"""What OpenPose-style JSON does not record, found beside it: image sizes and frame rate from a Pose2Sim project.

A Pose2Sim project holds `pose/<video>_json/` (the keypoints), `videos/<video>.<ext>` and `calibration/*.toml`,
and a `Config.toml` whose `[project] frame_rate` is a number or "auto" (from the videos). For a pose folder
`P`, the project is `P`'s parent (or `P` itself when it holds the camera folders' `pose/`). Image sizes come from the
videos named after the camera folders (OpenCV), else from the calibration in `calibration/` (any format
`load_cameras` reads) with as many cameras (taken in order, as Pose2Sim pairs them; several must agree); the frame
rate from the videos, else from Config.toml.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")


def _video(folder: Path, stem: str) -> Path | None:
    for suffix in VIDEO_SUFFIXES:
        for candidate in (folder / f"{stem}{suffix}", folder / f"{stem}{suffix.upper()}"):
            if candidate.is_file():
                return candidate
    return None


def _video_info(path: Path) -> tuple[tuple[int, int], float] | None:
    import cv2

    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            return None
        size = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        fps = float(capture.get(cv2.CAP_PROP_FPS))
    finally:
        capture.release()
    return (size, fps) if min(size) > 0 else None


def _calibration_sizes(folder: Path, num_cameras: int) -> np.ndarray | None:
    from smplx_jax.io._calibration import load_cameras

    if not folder.is_dir():
        return None
    found = []
    candidates = sorted(p for p in folder.iterdir() if p.is_file() and p.name.endswith((".toml", ".qca.txt", ".json")))
    if (folder / "intri.yml").is_file():
        candidates.append(folder)  # EasyMocap's pair
    for path in candidates:
        try:
            cameras = load_cameras(path)
        except (ValueError, FileNotFoundError):
            continue
        if cameras.num_cameras == num_cameras:
            found.append(np.asarray(cameras.image_size, dtype=np.int64))
    return found[0] if len(found) == 1 or (found and all(np.array_equal(found[0], f) for f in found)) else None


def _config_fps(path: Path) -> float | None:
    if not path.is_file():
        return None
    try:
        rate = tomllib.loads(path.read_text()).get("project", {}).get("frame_rate")
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        return None
    return float(rate) if isinstance(rate, (int, float)) and not isinstance(rate, bool) and rate > 0 else None


def find_video_info(camera_folders: list[Path], names: list[str]) -> tuple[np.ndarray, float]:
    """`(image_size (C, 2), fps)` for the cameras of `camera_folders`, found in the Pose2Sim project around them.

    Raises ValueError saying where it looked and how to pass the values instead.
    """
    pose_folder = camera_folders[0].parent
    project = pose_folder.parent
    stems = [folder.name.removesuffix("_json") for folder in camera_folders]
    videos = [_video(project / "videos", stem) for stem in stems]
    infos = [_video_info(video) if video is not None else None for video in videos]
    sizes: np.ndarray | None = None
    fps: float | None = None
    if all(info is not None for info in infos):
        sizes = np.array([info[0] for info in infos if info is not None], dtype=np.int64)
        rates = [info[1] for info in infos if info is not None and info[1] > 0]
        fps = float(np.median(rates)) if rates else None
    if sizes is None:
        sizes = _calibration_sizes(project / "calibration", len(camera_folders))
    if fps is None:
        fps = _config_fps(project / "Config.toml")
    if sizes is None or fps is None:
        missing = [what for what, value in (("image size", sizes), ("frame rate", fps)) if value is None]
        raise ValueError(
            f"{pose_folder}: {' and '.join(missing)} of cameras {names} unknown: OpenPose-style JSON does not record "
            f"them, and none was found beside it (videos {project / 'videos'}/<camera>{VIDEO_SUFFIXES[0]} named after "
            f"the camera folders {stems}, a calibration with {len(names)} cameras in {project / 'calibration'}, "
            f"[project] frame_rate in {project / 'Config.toml'}); put the videos there, or pass image_size=(w, h) "
            f"and fps= to load_openpose")
    return sizes, fps
