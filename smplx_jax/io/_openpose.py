"""Import OpenPose JSON folders (BODY_25 + hands + face, one folder per camera) as `Keypoints`.

The correspondences are listed in `smplx_jax.io._openpose_table`. Each frame file is OpenPose's
`<video>_<frame>_keypoints.json`; frames are taken in natural order of the file names. When a frame has several
people the one with the largest summed body confidence is kept (`person="best"`) or the given index.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from smplx_jax.landmarks import PART_SIZES, Keypoints
from smplx_jax.io._openpose_table import (BODY_FROM_BODY25, BODY_FROM_FACE70, FACE_FROM_IBUG68, NUM_BODY25,
                                          NUM_OPENPOSE_FACE, NUM_OPENPOSE_HAND)

OPENPOSE_FIELDS = {"pose_keypoints_2d": NUM_BODY25, "hand_left_keypoints_2d": NUM_OPENPOSE_HAND,
                   "hand_right_keypoints_2d": NUM_OPENPOSE_HAND, "face_keypoints_2d": NUM_OPENPOSE_FACE}


def _natural_key(name: str):
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _read_person(path: Path, person) -> dict[str, np.ndarray]:
    """One person's OpenPose arrays `(K, 3)` from one frame file (zeros when nobody was detected)."""
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from None
    people = data.get("people") if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise ValueError(f"{path}: missing key 'people' (a list); expected an OpenPose keypoints JSON file")
    arrays = []
    for index, entry in enumerate(people):
        person_arrays = {}
        for field, count in OPENPOSE_FIELDS.items():
            values = np.asarray(entry.get(field) or np.zeros(count * 3), dtype=np.float64)
            if values.shape != (count * 3,):
                raise ValueError(f"{path}: people[{index}].{field}: {values.size} numbers found, expected "
                                 f"{count * 3} ({count} keypoints × x, y, confidence)"
                                 + (" (BODY_25 is required)" if field == "pose_keypoints_2d" else ""))
            if not np.all(np.isfinite(values)):
                raise ValueError(f"{path}: people[{index}].{field}: non-finite values; expected finite numbers")
            person_arrays[field] = values.reshape(count, 3)
        arrays.append(person_arrays)
    if not arrays:
        return {field: np.zeros((count, 3)) for field, count in OPENPOSE_FIELDS.items()}
    if person == "best":
        return max(arrays, key=lambda a: a["pose_keypoints_2d"][:, 2].sum())
    return arrays[person] if person < len(arrays) else {f: np.zeros((c, 3)) for f, c in OPENPOSE_FIELDS.items()}


def openpose_to_mediapipe(frame: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One person's OpenPose arrays -> MediaPipe Holistic parts `(33|21|478, 3)`; unmapped landmarks are zeros."""
    out = {part: np.zeros((count, 3)) for part, count in PART_SIZES.items()}
    pose, face = frame["pose_keypoints_2d"], frame["face_keypoints_2d"]
    for target, source in BODY_FROM_BODY25.items():
        out["body"][target] = pose[source]
    for target, source in BODY_FROM_FACE70.items():
        out["body"][target] = face[source]
    out["left_hand"][:] = frame["hand_left_keypoints_2d"]
    out["right_hand"][:] = frame["hand_right_keypoints_2d"]
    for source, target in FACE_FROM_IBUG68.items():
        out["face"][target] = face[source]
    for array in out.values():
        array[:, 2] = np.clip(array[:, 2], 0, 1)
        array[array[:, 2] == 0] = 0  # OpenPose marks a miss with confidence 0; normalise x = y = 0 too
    return out


def load_openpose(folder, *, fps: float, image_size, camera_names=None, person="best") -> Keypoints:
    """Read OpenPose JSON output, one sub-folder per camera, as MediaPipe-layout `Keypoints`.

    Args:
        folder: a folder whose sub-folders (natural order) each hold one camera's `*_keypoints.json` files.
        fps: frame rate of the videos.
        image_size: `(w, h)` for every camera, or `(C, 2)` per camera (OpenPose files do not record it).
        camera_names: names for the sub-folders' cameras (default: the sub-folder names).
        person: "best" (largest summed body confidence per frame) or the index in OpenPose's `people` list.

    Raises:
        FileNotFoundError: `folder` missing or without camera sub-folders.
        ValueError: frame counts differ between cameras, or a file is malformed (named in the message).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: OpenPose folder not found")
    camera_folders = sorted((p for p in folder.iterdir() if p.is_dir()), key=lambda p: _natural_key(p.name))
    if not camera_folders:
        raise FileNotFoundError(f"{folder}: no camera sub-folders; expected one folder of *_keypoints.json per "
                                f"camera")
    names = [p.name for p in camera_folders] if camera_names is None else [str(n) for n in camera_names]
    if len(names) != len(camera_folders):
        raise ValueError(f"{folder}: {len(names)} camera_names given for {len(camera_folders)} camera folders "
                         f"{[p.name for p in camera_folders]}")
    size = np.asarray(image_size, dtype=np.int64)
    size = np.tile(size, (len(names), 1)) if size.shape == (2,) else size
    per_camera = []
    for camera_folder in camera_folders:
        files = sorted(camera_folder.glob("*_keypoints.json"), key=lambda p: _natural_key(p.name))
        if not files:
            raise FileNotFoundError(f"{camera_folder}: no *_keypoints.json files")
        frames = [openpose_to_mediapipe(_read_person(path, person)) for path in files]
        per_camera.append({part: np.stack([f[part] for f in frames]) for part in PART_SIZES})
    counts = {p.name: cam["body"].shape[0] for p, cam in zip(camera_folders, per_camera)}
    if len(set(counts.values())) != 1:
        raise ValueError(f"{folder}: cameras have different frame counts {counts}; expected the same number of "
                         f"synchronised frames in every camera folder")
    return Keypoints(camera_names=tuple(names), fps=fps, image_size=size,
                     **{part: np.stack([cam[part] for cam in per_camera]) for part in PART_SIZES})
