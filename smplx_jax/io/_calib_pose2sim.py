"""Pose2Sim TOML calibration: reader and writer.

One table per camera (any table but `metadata`) with `name`, `size` [w, h], `matrix` (K), `distortions`
[k1, k2, p1, p2], `rotation` (Rodrigues vector, world→camera), `translation` (metres, world→camera), `fisheye`.
The writer follows Pose2Sim's own `toml_write` (Pose2Sim/calibration.py): the camera tables in order, then
`[metadata]` with `adjusted = false` and `error = 0.0`; sizes as floats; a fifth distortion term (k3) is written
only when it is not zero (Pose2Sim passes the list to OpenCV, which takes 4 or 5).
"""

from __future__ import annotations

import json
import re
import tomllib

import numpy as np

from smplx_jax.cameras import Cameras
from smplx_jax.io._atomic import atomic_write
from smplx_jax.io._camera_checks import build_cameras, rodrigues_to_matrix

TOML_KEYS = ("size", "matrix", "distortions", "rotation", "translation")


def read_pose2sim_toml(path, text: str) -> Cameras:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path}: not valid TOML ({error})") from None
    entries = []
    for section, table in data.items():
        if section == "metadata" or not isinstance(table, dict):
            continue
        missing = [key for key in TOML_KEYS if key not in table]
        if missing:
            raise ValueError(f"{path}: section [{section}] lacks keys {missing}; expected keys "
                             f"{['name', *TOML_KEYS]} (Pose2Sim calibration)")
        if table.get("fisheye", False):
            raise ValueError(f"{path}: section [{section}] has fisheye = true; only the pinhole OpenCV model "
                             f"(fisheye = false) is supported")
        name = str(table.get("name", section))
        entries.append({"name": name, "image_size": table["size"], "K": table["matrix"],
                        "dist": table["distortions"],
                        "R": rodrigues_to_matrix(str(path), name, "rotation", table["rotation"]),
                        "t": table["translation"]})
    return build_cameras(str(path), entries)


def _toml_key(name: str) -> str:
    """A TOML table name: bare when it can be, else a quoted string."""
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)


def _numbers(values) -> str:
    """`[ a, b, c]` with every float written exactly (repr), nested lists for matrices (Pose2Sim's spacing)."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 1:
        return "[ " + ", ".join(repr(float(v)) for v in array) + "]"
    return "[ " + ", ".join(_numbers(row) for row in array) + "]"


def pose2sim_toml_text(cameras: Cameras) -> str:
    """The Pose2Sim TOML text of `cameras` (rotation as a Rodrigues vector, via OpenCV)."""
    import cv2

    lines = []
    for c, name in enumerate(cameras.names):
        dist = np.asarray(cameras.dist[c], dtype=np.float64)
        dist = dist[:4] if dist[4] == 0 else dist
        rvec, _ = cv2.Rodrigues(np.asarray(cameras.R[c], dtype=np.float64))
        lines += [f"[{_toml_key(name)}]", f"name = {json.dumps(name)}",
                  f"size = {_numbers(np.asarray(cameras.image_size[c], dtype=np.float64))}",
                  f"matrix = {_numbers(cameras.K[c])}", f"distortions = {_numbers(dist)}",
                  f"rotation = {_numbers(rvec.ravel())}", f"translation = {_numbers(cameras.t[c])}",
                  "fisheye = false", ""]
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    return "\n".join(lines)


def write_pose2sim_toml(cameras: Cameras, path) -> None:
    """Write `cameras` as a Pose2Sim calibration TOML (atomically); ValueError if a camera is named `metadata`."""
    if "metadata" in cameras.names:
        raise ValueError(f"{path}: a camera is named 'metadata', which Pose2Sim reserves for its [metadata] table; "
                         f"rename it")
    with atomic_write(path) as temp:
        temp.write_text(pose2sim_toml_text(cameras))
