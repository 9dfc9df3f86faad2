"""What OpenPose-style JSON does not record, found beside it: image sizes, frame rate and layout from a Pose2Sim
project.

A Pose2Sim trial holds `pose/<video>_json/` (the keypoints; `pose-associated/` after its person association),
`videos/<video>.<ext>` and `calibration/*.toml`, and a `Config.toml`. In a batch session the trial's Config.toml
inherits from the participant's one folder up and the session's two folders up, as Pose2Sim reads them: each key
set deeper wins (`project_config`). `[project] frame_rate` is a number or "auto" (from the videos), `[pose]
pose_model` the layout. For a pose folder `P`, the trial is `P`'s parent. Image sizes come from the videos named
after the camera folders (OpenCV), else from a calibration in `calibration/` (any format `load_cameras` reads) with
as many cameras (taken in order, as Pose2Sim pairs them; several must agree); the frame rate from the videos, else
from Config.toml.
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


CONFIG_NAME = "Config.toml"
CONFIG_LEVELS = 3
"""Config.toml files read at most: the trial's, its participant's and its session's (Pose2Sim's batch layout)."""


def config_files(trial: Path) -> list[Path]:
    """The Config.toml files that a Pose2Sim trial reads, deepest (the trial's) first: the trial's, then each folder
    up that holds one, up to `CONFIG_LEVELS`; the walk stops at the first folder without one."""
    found: list[Path] = []
    for folder in [trial, *trial.parents][:CONFIG_LEVELS]:
        if not (folder / CONFIG_NAME).is_file():
            break
        found.append(folder / CONFIG_NAME)
    return found


def _merge(base: dict, over: dict) -> dict:
    merged = dict(base)
    for key, value in over.items():
        merged[key] = _merge(merged[key], value) if isinstance(value, dict) and isinstance(merged.get(key), dict) \
            else value
    return merged


def project_config(trial: Path) -> tuple[dict, dict[tuple[str, str], Path]]:
    """The merged Config.toml of a Pose2Sim trial (session < participant < trial), and for each `(section, key)` of
    the top-level sections the file that set it. Unreadable files are skipped (a reader needs only a few keys)."""
    merged: dict = {}
    origin: dict[tuple[str, str], Path] = {}
    for path in reversed(config_files(trial)):
        try:
            data = tomllib.loads(path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError):
            continue
        merged = _merge(merged, data)
        for section, values in data.items():
            if isinstance(values, dict):
                origin.update({(section, key): path for key in values})
    return merged, origin


def config_value(trial: Path, section: str, key: str):
    """`(value, Config.toml that set it)` for Pose2Sim's `[section] key` in the trial's merged config, or None."""
    merged, origin = project_config(trial)
    values = merged.get(section)
    if not isinstance(values, dict) or key not in values:
        return None
    return values[key], origin[(section, key)]


def _config_fps(trial: Path) -> float | None:
    found = config_value(trial, "project", "frame_rate")
    rate = None if found is None else found[0]
    return float(rate) if isinstance(rate, (int, float)) and not isinstance(rate, bool) and rate > 0 else None


def find_video_info(camera_folders: list[Path], names: list[str], *, calibration_sizes: np.ndarray | None = None,
                    image_size=None, fps: float | None = None) -> tuple[np.ndarray, float]:
    """`(image_size (C, 2), fps)` for the cameras of `camera_folders`, found in the Pose2Sim project around them.

    `calibration_sizes` (C, 2), from the calibration the caller pairs with these cameras, serve when neither videos
    nor a calibration beside the folder give sizes. A given `image_size` or `fps` wins and is not looked for.

    Raises ValueError saying where it looked and how to pass the values instead.
    """
    pose_folder = camera_folders[0].parent
    project = pose_folder.parent
    stems = [folder.name.removesuffix("_json") for folder in camera_folders]
    videos = [_video(project / "videos", stem) for stem in stems]
    infos = [_video_info(video) if video is not None else None for video in videos]
    sizes: np.ndarray | None = None
    given_fps = fps
    if all(info is not None for info in infos):
        sizes = np.array([info[0] for info in infos if info is not None], dtype=np.int64)
        rates = [info[1] for info in infos if info is not None and info[1] > 0]
        fps = float(np.median(rates)) if rates else None
    if image_size is not None:
        sizes = np.asarray(image_size, dtype=np.int64)
    if given_fps is not None:
        fps = given_fps
    if sizes is None:
        sizes = _calibration_sizes(project / "calibration", len(camera_folders))
    if sizes is None and calibration_sizes is not None:
        sizes = np.asarray(calibration_sizes, dtype=np.int64)
    if fps is None:
        fps = _config_fps(project)
    if sizes is None or fps is None:
        missing = [what for what, value in (("image size", sizes), ("frame rate", fps)) if value is None]
        raise ValueError(
            f"{pose_folder}: {' and '.join(missing)} of cameras {names} unknown: OpenPose-style JSON does not record "
            f"them, and none was found beside it (videos {project / 'videos'}/<camera>{VIDEO_SUFFIXES[0]} named after "
            f"the camera folders {stems}, a calibration with {len(names)} cameras in {project / 'calibration'}, "
            f"[project] frame_rate in {project / CONFIG_NAME} or the Config.toml of its participant or session); put "
            f"the videos there, or pass image_size=(w, h) and fps= to load_openpose (--image-size WxH and --fps)")
    return sizes, fps
