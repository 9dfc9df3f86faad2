"""Pose2Sim TOML calibration: reader and writer.

One table per camera (any table but `metadata`) with `name`, `size` [w, h], `matrix` (K), `distortions`
[k1, k2, p1, p2], `rotation` (Rodrigues vector, world→camera), `translation` (metres, world→camera), `fisheye`.
The writer follows Pose2Sim's own `toml_write` (Pose2Sim/calibration.py): the camera tables in order, then
`[metadata]` with `adjusted = false` and `error = 0.0`; sizes as floats; a fifth distortion term (k3) is written
only when it is not zero (Pose2Sim passes the list to OpenCV, which takes 4 or 5).
The reader recognises Pose2Sim's conversion of a Qualisys `.qca.txt` (distortion divided by 64: `divided_by_64`)
and multiplies it back, and warns about placeholder extrinsics (`warn_placeholder_extrinsics`), both on the
`smplx_jax.io` logger.
"""

from __future__ import annotations

import json
import re
import tomllib

import numpy as np

from smplx_jax.cameras import Cameras
from smplx_jax.io._atomic import atomic_write
from smplx_jax.io._calib_qualisys import SUBPIXELS_PER_PIXEL
from smplx_jax.io._camera_checks import LOG, build_cameras, rodrigues_to_matrix

TOML_KEYS = ("size", "matrix", "distortions", "rotation", "translation")
QCA_DECIMALS = 6
"""Decimals of the numbers in a Qualisys `.qca.txt` (`focalLengthU="107599.671875"`,
`radialDistortion1="-0.046183"`)."""
QCA_GRID_TOL = 1e-9
"""How near `64 * value` must lie to a `QCA_DECIMALS`-decimal number for `value` to read as a `.qca.txt` number
divided by 64 (a float64 division by 64 is exact; a full-precision OpenCV value lies there by chance ~1e-3 times)."""
PLACEHOLDER_TOL_M = 1e-3
"""Camera centres closer than this (metres) to z = 0, or to each other, read as placeholder extrinsics."""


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
    cameras = build_cameras(str(path), entries)  # validated; the checks below read the file's float64 numbers
    K = np.stack([np.asarray(entry["K"], dtype=np.float64) for entry in entries])
    dist = np.stack([np.ravel(np.asarray(entry["dist"], dtype=np.float64))[:4] for entry in entries])  # k1 k2 p1 p2
    if divided_by_64(K, dist):
        LOG.warning(f"{path}: read as Pose2Sim's conversion of a Qualisys .qca.txt, which divides the distortion "
                    f"coefficients by 64 (64 × every fx, fy, cx, cy, k1, k2, p1, p2 has the .qca.txt's "
                    f"{QCA_DECIMALS} decimals): distortion multiplied by 64 (camera {cameras.names[0]!r}: "
                    f"{dist[0].tolist()} -> {(SUBPIXELS_PER_PIXEL * dist[0]).tolist()}), as load_cameras reads "
                    f"the .qca.txt itself")
        cameras = build_cameras(str(path), [{**entry, "dist": SUBPIXELS_PER_PIXEL * np.asarray(entry["dist"],
                                                                                               dtype=np.float64)}
                                            for entry in entries])
    warn_placeholder_extrinsics(path, cameras)
    return cameras


def _on_qca_grid(values: np.ndarray) -> np.ndarray:
    """Whether each value is a number with at most `QCA_DECIMALS` decimals (within `QCA_GRID_TOL`)."""
    return np.abs(values - np.round(values, QCA_DECIMALS)) < QCA_GRID_TOL


def divided_by_64(K: np.ndarray, dist: np.ndarray) -> bool:
    """Whether a TOML's intrinsics `K (C, 3, 3)` and `dist (C, 4)` (k1 k2 p1 p2, as written) are Pose2Sim's
    conversion of a Qualisys `.qca.txt`, whose distortion it divides by 64.

    Every version of Pose2Sim's `calib_qca_to_toml` / `calibration.read_qca` (2022-2026) divides k1 k2 p1 p2 by 64
    along with the focal lengths and centre, which the `.qca.txt` gives in 1/64 pixel. The coefficients are
    unitless (our `.qca.txt` reader takes them as they are), and no change of units scales k1 (of r²) and k2 (of
    r⁴) alike, so the division only shrinks the lens model to 1/64 of itself. Such a file is recognised by its
    numbers: for every camera, 64 × fx, fy, cx, cy, k1, k2, p1, p2 have at most `QCA_DECIMALS` decimals (the
    `.qca.txt`'s), while the distortion as written has more (a TOML written from a `.qca.txt` without the
    division, as `save_cameras` writes it, keeps six decimals and is read as it is).
    """
    intrinsics = np.concatenate([K[:, [0, 1, 0, 1], [0, 1, 2, 2]], dist], axis=1)  # fx fy cx cy k1 k2 p1 p2
    return bool(np.all(_on_qca_grid(SUBPIXELS_PER_PIXEL * intrinsics))
                and np.all(np.any(~_on_qca_grid(dist), axis=1)))


def warn_placeholder_extrinsics(path, cameras: Cameras) -> None:
    """Warn when the extrinsics look like placeholders: several cameras whose centres `-Rᵀ t` all lie at z = 0,
    or all at one point (within `PLACEHOLDER_TOL_M`), as in a TOML written before the extrinsic calibration."""
    R, t = np.asarray(cameras.R, dtype=np.float64), np.asarray(cameras.t, dtype=np.float64)
    centres = -np.einsum("cji,cj->ci", R, t)  # C = -Rᵀ t, world metres
    if cameras.num_cameras < 2:
        return
    if np.all(np.abs(centres[:, 2]) < PLACEHOLDER_TOL_M):
        what = "every camera centre is at z = 0"
    elif np.all(np.linalg.norm(centres - centres[0], axis=1) < PLACEHOLDER_TOL_M):
        what = f"every camera centre is at the same point {np.round(centres[0], 4).tolist()}"
    else:
        return
    LOG.warning(f"{path}: the extrinsics look like placeholders ({what}, within {PLACEHOLDER_TOL_M * 1000:g} mm; "
                f"centres {np.round(centres, 3).tolist()} m): fits will not triangulate; calibrate the extrinsics "
                f"(Pose2Sim's calibration step, extrinsics) or pass the calibration that has them")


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
