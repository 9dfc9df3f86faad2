"""Sessions of a batch: the folders under a root that hold one recording each, and the inputs each one holds.

The layout (``docs/formats.md``, "Batch folders"): a session is a folder with a calibration and either videos or a
keypoint file::

    SESSION/calibration/<one calibration>    our JSON, Pose2Sim .toml, Qualisys .qca.txt, or an EasyMocap intri.yml
                                             (+ extri.yml); or a calibration file in SESSION itself
                                             (calibration.json, calibration.toml, calibration.qca.txt)
    SESSION/videos/<camera>.mp4 ...          synchronized videos (camera name = file name without suffix), or
    SESSION/keypoints.npz                    keypoints (from `smplx-jax detect`); used instead of the videos if both

Sessions are found at any depth under the root (a session's own sub-folders are not searched further); a session's
name is its path relative to the root, with ``/``, and its outputs go to ``OUT/<name>/``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

CALIBRATION_DIR = "calibration"
VIDEOS_DIR = "videos"
KEYPOINTS_FILE = "keypoints.npz"
CALIBRATION_PATTERNS = ("*.toml", "*.json", "*.qca.txt", "intri.yml")
"""Calibration files looked for in ``calibration/``, in this order (the first pattern that matches wins)."""
CALIBRATION_FILES = ("calibration.json", "calibration.toml", "calibration.qca.txt")
"""A calibration in the session folder itself, in this order."""
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv")


@dataclasses.dataclass(frozen=True)
class Session:
    """One recording of a batch.

    Attributes:
        name: path relative to the batch root, ``/``-separated (``"lab1/s01"``); its outputs go to OUT/<name>/.
        folder: the session folder.
    """

    name: str
    folder: Path


@dataclasses.dataclass(frozen=True)
class SessionInputs:
    """What a session holds: ``calibration`` (a file, or an EasyMocap folder), and ``keypoints`` (a keypoints.npz)
    or ``videos`` (one per camera, sorted by name)."""

    calibration: Path
    keypoints: Path | None
    videos: tuple[Path, ...]


def looks_like_session(folder: Path) -> bool:
    """Whether ``folder`` holds (part of) a session: a calibration/ or videos/ folder, a keypoints.npz, or a
    calibration file named as in ``CALIBRATION_FILES``. Incomplete sessions count, so that what is missing is
    reported for them (:func:`session_inputs`) instead of their being skipped silently."""
    return ((folder / CALIBRATION_DIR).is_dir() or (folder / VIDEOS_DIR).is_dir()
            or (folder / KEYPOINTS_FILE).is_file() or any((folder / name).is_file() for name in CALIBRATION_FILES))


def find_sessions(root: Path, *, exclude: Sequence[Path] = ()) -> list[Session]:
    """Every session under ``root`` (``root`` itself if it is one), sorted by name.

    The walk is safe for any tree: the folders of ``exclude`` (the batch's OUT, when it lies under ``root``) and
    hidden folders are not entered, a folder reached twice (a symbolic link back up the tree, two links to one
    folder) is walked once, a session's own sub-folders are not searched (sessions inside sessions are part of the
    outer one), and folders that cannot be listed are skipped.

    Raises FileNotFoundError when ``root`` is not a folder, ValueError when it holds no session.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"batch root {root}: folder not found")
    if looks_like_session(root):
        return [Session(name=root.resolve().name, folder=root)]
    skipped = {Path(folder).resolve() for folder in exclude}
    seen = {root.resolve()}
    found: list[Session] = []
    pending = [root]
    while pending:
        folder = pending.pop()
        try:
            children = sorted(folder.iterdir())
        except OSError:  # unreadable (permissions), or gone meanwhile
            continue
        for child in children:
            try:
                if not child.is_dir() or child.name.startswith("."):
                    continue
                real = child.resolve()
            except (OSError, RuntimeError):  # a broken or looping link
                continue
            if real in seen or real in skipped:
                continue
            seen.add(real)
            if looks_like_session(child):
                found.append(Session(name=child.relative_to(root).as_posix(), folder=child))
            else:
                pending.append(child)
    if not found:
        raise ValueError(f"batch root {root}: no session found; expected folders with {CALIBRATION_DIR}/ and "
                         f"{VIDEOS_DIR}/ or {KEYPOINTS_FILE} (see docs/formats.md, 'Batch folders')")
    return sorted(found, key=lambda session: session.name)


def find_calibration(folder: Path) -> Path:
    """The calibration of a session folder (module docstring); FileNotFoundError naming the folder otherwise."""
    calib_dir = folder / CALIBRATION_DIR
    if calib_dir.is_dir():
        for pattern in CALIBRATION_PATTERNS:
            found = sorted(calib_dir.glob(pattern))
            if found:
                return calib_dir if pattern == "intri.yml" else found[0]
    for name in CALIBRATION_FILES:
        if (folder / name).is_file():
            return folder / name
    raise FileNotFoundError(f"session {folder}: no calibration ({', '.join(CALIBRATION_PATTERNS)} in "
                            f"{CALIBRATION_DIR}/, or {' / '.join(CALIBRATION_FILES)})")


def session_inputs(session: Session) -> SessionInputs:
    """The calibration and the keypoints or videos of a session.

    Raises FileNotFoundError when the calibration is missing, ValueError when there is neither a keypoints file nor
    at least two videos.
    """
    folder = session.folder
    calibration = find_calibration(folder)
    keypoints = folder / KEYPOINTS_FILE
    if keypoints.is_file():
        return SessionInputs(calibration, keypoints, ())
    video_dir = folder / VIDEOS_DIR
    videos = tuple(sorted(p for p in video_dir.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)) \
        if video_dir.is_dir() else ()
    if len(videos) < 2:
        raise ValueError(f"session {folder}: {len(videos)} videos in {video_dir} and no {KEYPOINTS_FILE}; expected "
                         f"a {KEYPOINTS_FILE} or at least two videos ({', '.join(VIDEO_SUFFIXES)})")
    return SessionInputs(calibration, None, videos)
