"""Import folders of OpenPose-style JSON (OpenPose, Pose2Sim, RTMPose / mmpose exports), one folder per camera, as
MediaPipe-layout `Keypoints`.

Layouts (`smplx_jax.io._openpose_table.LAYOUTS`, told apart by the length of `pose_keypoints_2d`): BODY_25 (+ the
`face_keypoints_2d` and `hand_*_keypoints_2d` fields when OpenPose ran with `--face --hand`), HALPE_26 (Pose2Sim's
default), COCO-17 and COCO-WholeBody-133 (body, feet, iBUG-68 face and both hands inside `pose_keypoints_2d`).
Frame files are every `*.json` of a camera folder in natural order of their names: OpenPose's
`<video>_<frame>_keypoints.json` and Pose2Sim's `pose/<video>_json/<video>_<frame>.json` alike. A point written as
NaN (or null), as Pose2Sim and Anipose write a missed point, is a miss: confidence 0, counted and reported by a
warning on the `smplx_jax.io` logger (printed on stderr unless logging is set up otherwise). With several people in
a frame the one with the largest summed body confidence is kept (`person="best"`) or the given index in `people`.
"""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import numpy as np

from smplx_jax.io._openpose_table import (BODY_FROM_FACE70, FACE_FROM_IBUG68, LAYOUTS, NUM_IBUG, NUM_OPENPOSE_FACE,
                                          NUM_OPENPOSE_HAND, KeypointLayout)
from smplx_jax.landmarks import PART_SIZES, Keypoints

LAYOUT_CHOICES = ("auto", *LAYOUTS)
POSE_FIELD = "pose_keypoints_2d"
SIDE_FIELDS = {"face": ("face_keypoints_2d", (NUM_OPENPOSE_FACE, NUM_IBUG)),
               "left_hand": ("hand_left_keypoints_2d", (NUM_OPENPOSE_HAND,)),
               "right_hand": ("hand_right_keypoints_2d", (NUM_OPENPOSE_HAND,))}
"""Optional per-person fields: Holistic part -> (OpenPose field, accepted keypoint counts); empty means absent."""
POSE2SIM_FOLDER_SUFFIX = "_json"
"""Pose2Sim names each camera's folder `<video>_json`; the camera is called `<video>`."""


LOG = logging.getLogger("smplx_jax.io")
"""Where readers report what they repaired (NaN points read as misses): a warning line on stderr by default."""


def _natural_key(name: str):
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def layout_of(path, where: str, count: int) -> KeypointLayout:
    """The layout whose `pose_keypoints_2d` holds `count` numbers; ValueError naming the counts accepted."""
    for layout in LAYOUTS.values():
        if count == 3 * layout.num_keypoints:
            return layout
    accepted = ", ".join(f"{3 * layout.num_keypoints} ({layout.name})" for layout in LAYOUTS.values())
    raise ValueError(f"{path}: {where}.{POSE_FIELD}: {count} numbers found, expected {accepted}: x, y, "
                     f"confidence per keypoint")


def _values(path, where: str, field: str, raw, counts: tuple[int, ...]) -> tuple[np.ndarray | None, int]:
    """One field as `(K, 3)` with NaN points zeroed (None when empty), and how many points were NaN."""
    if raw is None or (isinstance(raw, list) and len(raw) == 0):
        return None, 0
    try:
        values = np.asarray(raw, dtype=np.float64)  # null -> NaN
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {where}.{field}: not a list of numbers") from None
    if values.ndim != 1 or values.size not in tuple(3 * c for c in counts):
        expected = " or ".join(f"{3 * c}" for c in counts)
        raise ValueError(f"{path}: {where}.{field}: {values.size} numbers found, expected {expected} (keypoints × x, "
                         f"y, confidence) or an empty list")
    points = values.reshape(-1, 3)
    if np.any(np.isinf(points)):
        raise ValueError(f"{path}: {where}.{field}: infinite values; expected numbers, or NaN for a missed point")
    missed = np.any(np.isnan(points), axis=1)
    points[missed] = 0
    return points, int(missed.sum())


def read_people(path: Path, layout: str = "auto") -> tuple[list[dict], KeypointLayout | None, int]:
    """The people of one frame file: per person `{"pose": (K, 3), "face"|"left_hand"|"right_hand": (n, 3) or None}`,
    the layout found (None when nobody is in the file) and the number of NaN points read as misses."""
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from None
    people = data.get("people") if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise ValueError(f"{path}: missing key 'people' (a list); expected an OpenPose-style keypoints JSON file")
    found, chosen, missed = [], None, 0
    for index, entry in enumerate(people):
        where = f"people[{index}]"
        if not isinstance(entry, dict):
            raise ValueError(f"{path}: {where}: a {type(entry).__name__}, expected an object with {POSE_FIELD}")
        raw = entry.get(POSE_FIELD)
        count = len(raw) if isinstance(raw, list) else 0
        this = layout_of(path, where, count) if layout == "auto" else LAYOUTS[layout]
        if count != 3 * this.num_keypoints:
            raise ValueError(f"{path}: {where}.{POSE_FIELD}: {count} numbers found, expected "
                             f"{3 * this.num_keypoints} ({this.name}, as asked)")
        if chosen is not None and this != chosen:
            raise ValueError(f"{path}: {where}.{POSE_FIELD}: layout {this.name}, but people[0] is {chosen.name}")
        chosen = this
        pose, nan_count = _values(path, where, POSE_FIELD, raw, (this.num_keypoints,))
        person = {"pose": pose}
        missed += nan_count
        for part, (field, counts) in SIDE_FIELDS.items():
            person[part], nan_count = _values(path, where, field, entry.get(field), counts)
            missed += nan_count
        found.append(person)
    return found, chosen, missed


def to_holistic(person: dict, layout: KeypointLayout) -> dict[str, np.ndarray]:
    """One person's arrays -> MediaPipe Holistic parts `(33|21|478, 3)`; landmarks without a source are zeros."""
    out = {part: np.zeros((count, 3)) for part, count in PART_SIZES.items()}
    pose = person["pose"]
    for target, source in layout.body.items():
        out["body"][target] = pose[source]
    face = person["face"] if layout.face_start is None else pose[layout.face_start:layout.face_start + NUM_IBUG]
    hands = {"left_hand": layout.left_hand_start, "right_hand": layout.right_hand_start}
    for part, start in hands.items():
        hand = person[part] if start is None else pose[start:start + NUM_OPENPOSE_HAND]
        if hand is not None:
            out[part][:] = hand
    if face is not None:
        for target, source in BODY_FROM_FACE70.items():
            out["body"][target] = face[source]
        for source, target in FACE_FROM_IBUG68.items():
            if source < len(face):  # the pupils 68 / 69 are OpenPose's only
                out["face"][target] = face[source]
    for array in out.values():
        array[:, 2] = np.clip(array[:, 2], 0, 1)
        array[array[:, 2] == 0] = 0  # a miss is confidence 0; normalise x = y = 0 too
    return out


def _choose(people: list[dict], person) -> dict | None:
    if not people:
        return None
    if person == "best":
        return max(people, key=lambda p: float(p["pose"][:, 2].sum()))
    return people[person] if person < len(people) else None


def camera_folders(folder: Path) -> list[Path]:
    """The camera sub-folders of `folder` that hold JSON files, in natural order (a Pose2Sim project's `pose/`)."""
    def with_json(root: Path) -> list[Path]:
        return sorted((p for p in root.iterdir() if p.is_dir() and any(p.glob("*.json"))),
                      key=lambda p: _natural_key(p.name))

    found = with_json(folder)
    if not found and (folder / "pose").is_dir():
        found = with_json(folder / "pose")  # a Pose2Sim project folder
    return found


def camera_name(camera_folder: Path) -> str:
    """`cam01` for Pose2Sim's `cam01_json`, else the folder's name."""
    name = camera_folder.name
    return name[:-len(POSE2SIM_FOLDER_SUFFIX)] if name.endswith(POSE2SIM_FOLDER_SUFFIX) else name


def load_openpose(folder, *, fps: float | None = None, image_size=None, camera_names=None, person="best",
                  layout: str = "auto") -> Keypoints:
    """Read OpenPose-style JSON, one sub-folder per camera, as MediaPipe-layout `Keypoints`.

    Args:
        folder: a folder whose sub-folders (natural order) each hold one camera's JSON frame files: OpenPose's
            output folders, Pose2Sim's `pose/` folder (`<video>_json/`), or a Pose2Sim project holding `pose/`.
        fps: frame rate (None: from the videos or Pose2Sim's Config.toml beside the pose folder).
        image_size: `(w, h)` for every camera, or `(C, 2)` per camera (None: from the videos, or the Pose2Sim
            calibration, beside the pose folder; see `smplx_jax.io._pose2sim_project`).
        camera_names: names for the sub-folders' cameras (default: the folder names, `_json` removed).
        person: "best" (largest summed body confidence per frame) or the index in the `people` list.
        layout: "auto" (from the keypoint count), "body25", "halpe26", "coco17" or "coco133".

    Raises:
        FileNotFoundError: `folder` missing or without camera sub-folders of JSON files.
        ValueError: frame counts or layouts differ between files, a file is malformed (named in the message), or the
            image size or frame rate is not given and cannot be found.
    Logs:
        a warning on `smplx_jax.io` with the number of NaN points read as misses.
    """
    from smplx_jax.io._pose2sim_project import find_video_info

    folder = Path(folder)
    if layout not in LAYOUT_CHOICES:
        raise ValueError(f"layout: {layout!r} found, expected one of {list(LAYOUT_CHOICES)}")
    if person != "best" and not (isinstance(person, int) and person >= 0):
        raise ValueError(f"person: {person!r} found, expected 'best' or a person index >= 0")
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: OpenPose folder not found")
    cameras = camera_folders(folder)
    if not cameras:
        raise FileNotFoundError(f"{folder}: no camera sub-folders with JSON files; expected one folder of OpenPose "
                                f"*_keypoints.json or Pose2Sim <video>_json/<video>_000000.json files per camera")
    names = [camera_name(p) for p in cameras] if camera_names is None else [str(n) for n in camera_names]
    if len(names) != len(cameras):
        raise ValueError(f"{folder}: {len(names)} camera_names given for {len(cameras)} camera folders "
                         f"{[p.name for p in cameras]}")
    per_camera: list[dict[str, np.ndarray]] = []
    layouts: dict[str, Path] = {}
    missed = 0
    for camera_folder in cameras:
        files = sorted(camera_folder.glob("*.json"), key=lambda p: _natural_key(p.name))
        frames = []
        for path in files:
            people, found, nan_count = read_people(path, layout)
            missed += nan_count
            if found is not None:
                layouts.setdefault(found.name, path)
            chosen = _choose(people, person)
            frames.append(to_holistic(chosen, found) if chosen is not None and found is not None else
                          {part: np.zeros((count, 3)) for part, count in PART_SIZES.items()})
        per_camera.append({part: np.stack([f[part] for f in frames]) for part in PART_SIZES})
    if len(layouts) > 1:
        seen = ", ".join(f"{name} ({path})" for name, path in layouts.items())
        raise ValueError(f"{folder}: files in several layouts: {seen}; expected one layout for every camera")
    counts = {p.name: cam["body"].shape[0] for p, cam in zip(cameras, per_camera)}
    if len(set(counts.values())) != 1:
        raise ValueError(f"{folder}: cameras have different frame counts {counts}; expected the same number of "
                         f"synchronised frames in every camera folder")
    if image_size is None or fps is None:
        found_size, found_fps = find_video_info(cameras, names)
        image_size = found_size if image_size is None else image_size
        fps = found_fps if fps is None else fps
    size = np.asarray(image_size, dtype=np.int64)
    size = np.tile(size, (len(names), 1)) if size.shape == (2,) else size
    if missed:
        LOG.warning(f"{folder}: {missed} keypoints written as NaN read as missed (confidence 0)")
    return Keypoints(camera_names=tuple(names), fps=float(fps), image_size=size,
                     **{part: np.stack([cam[part] for cam in per_camera]) for part in PART_SIZES})
