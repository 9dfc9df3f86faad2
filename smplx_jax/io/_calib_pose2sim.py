"""Pose2Sim TOML calibration reader.

One table per camera (any table but `metadata`) with `name`, `size` [w, h], `matrix` (K), `distortions`
[k1, k2, p1, p2], `rotation` (Rodrigues vector, world→camera), `translation` (metres, world→camera), `fisheye`.
"""

from __future__ import annotations

import tomllib

from smplx_jax.cameras import Cameras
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
