"""The keypoint `.npz` file: `Keypoints` (from `smplx_jax.landmarks`) written and read back, validated.

File keys (exactly the field names): `camera_names (C,)` str, `fps ()`, `image_size (C, 2)` int (w, h),
`body (C, F, 33, 3)`, `left_hand (C, F, 21, 3)`, `right_hand (C, F, 21, 3)`, `face (C, F, 478, 3)` float32:
x and y in pixels of the original video, then confidence in [0, 1]; a missing detection is (0, 0, 0), or NaN
(Pose2Sim's and Anipose's mark, read as (0, 0, 0)).
Left and right are the subject's own.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from smplx_jax.io._atomic import atomic_write
from smplx_jax.io._npz import numeric_array, read_npz, string_array
from smplx_jax.landmarks import PART_NAMES, Keypoints

FILE_KEYS = ("camera_names", "fps", "image_size", *PART_NAMES)


def save_keypoints(keypoints: Keypoints, path) -> None:
    """Write `keypoints` as `.npz` (atomically)."""
    with atomic_write(path) as temp:
        with open(temp, "wb") as handle:
            np.savez_compressed(handle, allow_pickle=True,
                                camera_names=np.array(keypoints.camera_names, dtype=str),
                                fps=np.float64(keypoints.fps), image_size=keypoints.image_size,
                                **keypoints.parts())


def load_keypoints(path, **folder_options) -> Keypoints:
    """Read a keypoint `.npz`, or a folder of OpenPose-style JSON (one sub-folder per camera, see `load_openpose`,
    which takes `folder_options`: fps, image_size, camera_names, person, layout).

    A landmark with NaN in x, y or confidence is a miss: read as (0, 0, 0), counted in a warning on the
    `smplx_jax.io` logger.
    FileNotFoundError if absent, ValueError naming the file and field if malformed.
    """
    path = Path(path)
    if path.is_dir():
        from smplx_jax.io._openpose import load_openpose

        return load_openpose(path, **folder_options)
    if folder_options:
        raise ValueError(f"{path}: options {sorted(folder_options)} apply to a folder of JSON keypoints; a .npz "
                         f"file records them")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: keypoint file not found")
    data = read_npz(path)
    missing = [key for key in FILE_KEYS if key not in data]
    if missing:
        raise ValueError(f"{path}: missing keys {missing}; found {sorted(data)}, expected {list(FILE_KEYS)}")
    for key in (*PART_NAMES, "image_size"):
        numeric_array(path, key, data[key])
    numeric_array(path, "fps", data["fps"], ndim=0)
    if string_array(path, "camera_names", data["camera_names"], ndim=1).size == 0:
        raise ValueError(f"{path}: camera_names: no cameras found; expected at least one")
    if data["body"].ndim == 4 and data["body"].shape[1] == 0:
        raise ValueError(f"{path}: body: shape {data['body'].shape} found, no frames; expected at least one")
    # The file's arrays as they are (camera_names and fps too): the Keypoints constructor validates and converts each.
    fields: dict[str, Any] = {key: data[key] for key in FILE_KEYS}
    missed = sum(int(np.sum(np.any(np.isnan(np.asarray(data[part], np.float64)), axis=-1)))
                 for part in PART_NAMES if np.asarray(data[part]).ndim >= 1)
    if missed:
        from smplx_jax.io._openpose import LOG

        LOG.warning(f"{path}: {missed} landmarks written as NaN read as missed (confidence 0)")
    try:
        return Keypoints(**fields)
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
