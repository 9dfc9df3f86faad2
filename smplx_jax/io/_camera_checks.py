"""Validation of calibration values read from a file, with messages naming the file, camera and field."""

from __future__ import annotations

import logging

import numpy as np

from smplx_jax.cameras import NUM_DISTORTION, Cameras

LOG = logging.getLogger("smplx_jax.io")
"""The io floor's logger: warnings about files that load but look wrong (cameras left out, placeholders)."""
ROTATION_TOL = 1e-5  # max |RᵀR - I| and |det R - 1| accepted for a rotation matrix read from a file


def as_array(source: str, camera: str, field: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """`value` as a finite float64 array of `shape`, or ValueError naming the file, camera and field."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{source}: camera {camera!r} field {field!r}: {value!r} is not numeric ({error}); "
                         f"expected a {shape_text(shape)} array of numbers") from None
    if array.shape != shape:
        if array.size == int(np.prod(shape)) and array.ndim in (1, 2) and len(shape) <= 2:
            array = array.reshape(shape)  # e.g. a 3x1 Rodrigues vector, a 1x5 distortion row
        else:
            raise ValueError(f"{source}: camera {camera!r} field {field!r}: shape {array.shape} found, "
                             f"expected {shape_text(shape)}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{source}: camera {camera!r} field {field!r}: non-finite values {array.tolist()}; "
                         f"expected finite numbers")
    return array


def shape_text(shape: tuple[int, ...]) -> str:
    return "×".join(str(s) for s in shape) if shape else "scalar"


def distortion_5(source: str, camera: str, field: str, value) -> np.ndarray:
    """OpenCV distortion of 4 (k1 k2 p1 p2) or 5 (… k3) coefficients, padded to 5; more non-zero terms are refused."""
    try:
        array = np.asarray(value, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"{source}: camera {camera!r} field {field!r}: {value!r} is not numeric; expected 4 or 5 "
                         f"distortion coefficients") from None
    if array.size in (4, 5):
        return as_array(source, camera, field, np.pad(array, (0, NUM_DISTORTION - array.size)), (NUM_DISTORTION,))
    if array.size > 5 and np.all(array[5:] == 0):
        return as_array(source, camera, field, array[:5], (NUM_DISTORTION,))
    raise ValueError(f"{source}: camera {camera!r} field {field!r}: {array.size} distortion coefficients "
                     f"{array.tolist()} found, expected 4 (k1 k2 p1 p2) or 5 (k1 k2 p1 p2 k3); the rational and "
                     f"thin-prism terms (k4-k6, s1-s4) are not supported unless zero")


def check_rotation(source: str, camera: str, field: str, rotation: np.ndarray) -> np.ndarray:
    """Raise ValueError unless `rotation (3, 3)` is orthonormal with determinant +1."""
    error = float(np.max(np.abs(rotation.T @ rotation - np.eye(3))))
    det = float(np.linalg.det(rotation))
    if error > ROTATION_TOL or abs(det - 1) > ROTATION_TOL:
        raise ValueError(f"{source}: camera {camera!r} field {field!r} is not a rotation: max |RᵀR - I| = "
                         f"{error:.3g}, det = {det:.6g}; expected an orthonormal 3×3 matrix with det +1 "
                         f"(tolerance {ROTATION_TOL})")
    return rotation


def check_intrinsics(source: str, camera: str, field: str, K: np.ndarray) -> np.ndarray:
    """Raise ValueError unless `K` is `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]` with positive focal lengths."""
    if not (K[1, 0] == 0 and K[2, 0] == 0 and K[2, 1] == 0 and K[2, 2] == 1 and K[0, 0] > 0 and K[1, 1] > 0):
        raise ValueError(f"{source}: camera {camera!r} field {field!r}: {K.tolist()} is not a camera matrix; "
                         f"expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 (pixels)")
    return K


def check_names(source: str, names) -> tuple[str, ...]:
    names = tuple(str(n) for n in names)
    if not names:
        raise ValueError(f"{source}: no cameras found; expected at least one")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f"{source}: duplicate camera names {duplicates}; each camera needs its own name")
    return names


def build_cameras(source: str, entries: list[dict]) -> Cameras:
    """Validated `Cameras` from per-camera dicts with keys name, image_size, K, dist, R (3×3), t (metres)."""
    names = check_names(source, [entry["name"] for entry in entries])
    sizes, Ks, dists, Rs, ts = [], [], [], [], []
    for name, entry in zip(names, entries):
        size = as_array(source, name, "image_size", entry["image_size"], (2,))
        if np.any(size <= 0) or np.any(size != np.round(size)):
            raise ValueError(f"{source}: camera {name!r} field 'image_size': {size.tolist()} found, expected two "
                             f"positive whole numbers [width, height] in pixels")
        sizes.append(size.astype(np.int64))
        Ks.append(check_intrinsics(source, name, "K", as_array(source, name, "K", entry["K"], (3, 3))))
        dists.append(distortion_5(source, name, "dist", entry["dist"]))
        Rs.append(check_rotation(source, name, "R", as_array(source, name, "R", entry["R"], (3, 3))))
        ts.append(as_array(source, name, "t", entry["t"], (3,)))
    image_size, K, dist, R, t = np.stack(sizes), np.stack(Ks), np.stack(dists), np.stack(Rs), np.stack(ts)
    # The ignore: each Cameras field's converter (jnp.asarray) takes these numpy arrays, but mypy does not model
    # dataclass_transform converters and asks for the converted type, Array (python/mypy#17547).
    return Cameras(names, image_size, K, dist, R, t)  # type: ignore[arg-type]


def rodrigues_to_matrix(source: str, camera: str, field: str, value) -> np.ndarray:
    """Rotation matrix of a Rodrigues (axis-angle) vector, via OpenCV."""
    import cv2

    vector = as_array(source, camera, field, value, (3,))
    matrix, _ = cv2.Rodrigues(vector)
    return matrix
