"""Qualisys `.qca.txt` (XML) calibration: reader and writer, following Pose2Sim's converter convention.

Per `<camera serial=...>`:
- `<fov_video left top right bottom>`: the video window on the sensor, inclusive pixel bounds; image size
  `(right - left + 1, bottom - top + 1)`.
- `<intrinsic>`: `focalLengthU/V`, `centerPointU/V` in sensor sub-pixel units (1/64 pixel):
  `fx = focalLengthU / 64`, `cx = centerPointU / 64 - left`, `fy`, `cy` likewise with `top`.
  `radialDistortion1..3` -> k1, k2, k3 and `tangentalDistortion1/2` -> p1, p2, used as they are (they are
  dimensionless; Pose2Sim also divides them by 64, which shrinks them to nothing: see notes/io.md).
- `<transform x y z r11 .. r33>`: camera position in world millimetres and rotation `M = [[r11, r12, r13], ...]`
  whose rows are the camera axes in a y-up, z-backward camera frame; OpenCV's world→camera rotation is
  `R = diag(1, -1, -1) @ M` (Pose2Sim's "rotate by π about x"), and `t = -R @ position / 1000`.
Cameras are returned in natural order of their serial, as Pose2Sim does.
The writer inverts this with the video window at the sensor's origin (`left = top = 0`) and the camera name as
`serial`; Qualisys has no skew, so a camera with a non-zero skew is refused.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ElementTree

import numpy as np

from smplx_jax.cameras import Cameras
from smplx_jax.io._atomic import atomic_write
from smplx_jax.io._camera_checks import as_array, build_cameras, check_rotation

SUBPIXELS_PER_PIXEL = 64  # Qualisys sensor coordinates are in 1/64 pixel
MM_PER_M = 1000
QUALISYS_TO_OPENCV = np.diag([1.0, -1.0, -1.0])  # camera frame y-up z-backward -> y-down z-forward


def _natural_key(name: str):
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _child(path, camera: str, element: ElementTree.Element, tag: str) -> ElementTree.Element:
    child = element.find(tag)
    if child is None:
        raise ValueError(f"{path}: camera {camera!r}: missing element <{tag}>; expected a Qualisys .qca.txt camera")
    return child


def _attributes(path, camera: str, element: ElementTree.Element, tag: str, keys: tuple[str, ...],
                defaults: dict[str, float] | None = None) -> dict[str, float]:
    child = _child(path, camera, element, tag)
    values = {}
    for key in keys:
        text = child.get(key)
        if text is None and defaults is not None and key in defaults:
            values[key] = defaults[key]
            continue
        if text is None:
            raise ValueError(f"{path}: camera {camera!r}: <{tag}> lacks attribute {key!r}")
        try:
            values[key] = float(text)
        except ValueError:
            raise ValueError(f"{path}: camera {camera!r}: <{tag} {key}={text!r}> is not a number") from None
    return values


def read_qualisys(path, text: str) -> Cameras:
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as error:
        raise ValueError(f"{path}: not valid XML ({error})") from None
    elements = root.findall("cameras/camera")
    if not elements:
        raise ValueError(f"{path}: no <cameras><camera> elements; expected a Qualisys .qca.txt calibration")
    entries = []
    for index, element in enumerate(elements):
        name = element.get("serial") or f"camera{index}"
        fov = _attributes(path, name, element, "fov_video", ("left", "top", "right", "bottom"))
        intr = _attributes(path, name, element, "intrinsic",
                           ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV", "radialDistortion1",
                            "radialDistortion2", "tangentalDistortion1", "tangentalDistortion2", "radialDistortion3"),
                           defaults={"radialDistortion3": 0.0})
        k3 = intr["radialDistortion3"]
        pose = _attributes(path, name, element, "transform",
                           ("x", "y", "z") + tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)))
        M = np.array([[pose[f"r{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)])
        check_rotation(str(path), name, "transform r11..r33", as_array(str(path), name, "transform", M, (3, 3)))
        R = QUALISYS_TO_OPENCV @ M
        position = np.array([pose["x"], pose["y"], pose["z"]]) / MM_PER_M
        fx, fy = intr["focalLengthU"] / SUBPIXELS_PER_PIXEL, intr["focalLengthV"] / SUBPIXELS_PER_PIXEL
        cx = intr["centerPointU"] / SUBPIXELS_PER_PIXEL - fov["left"]
        cy = intr["centerPointV"] / SUBPIXELS_PER_PIXEL - fov["top"]
        K = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
        dist = [intr["radialDistortion1"], intr["radialDistortion2"], intr["tangentalDistortion1"],
                intr["tangentalDistortion2"], k3]
        size = [fov["right"] - fov["left"] + 1, fov["bottom"] - fov["top"] + 1]
        entries.append({"name": name, "image_size": size, "K": K, "dist": dist, "R": R, "t": -R @ position})
    entries.sort(key=lambda entry: _natural_key(entry["name"]))
    return build_cameras(str(path), entries)


def _number(value) -> str:
    return repr(float(value))  # the shortest text that reads back to the same float64


def qualisys_text(cameras: Cameras, source="cameras") -> str:
    """The `.qca.txt` XML of `cameras` (every number written exactly, by repr)."""
    root = ElementTree.Element("calibration", {"source": "smplx-jax", "type": "regular"})
    group = ElementTree.SubElement(root, "cameras")
    for c, name in enumerate(cameras.names):
        K = np.asarray(cameras.K[c], dtype=np.float64)
        if K[0, 1] != 0:
            raise ValueError(f"{source}: camera {name!r} field 'K': skew {float(K[0, 1])!r} found, expected 0 "
                             f"(Qualisys calibrations have no skew)")
        R = np.asarray(cameras.R[c], dtype=np.float64)
        dist = np.asarray(cameras.dist[c], dtype=np.float64)
        width, height = (int(v) for v in np.asarray(cameras.image_size[c]))
        M = QUALISYS_TO_OPENCV @ R  # QUALISYS_TO_OPENCV is its own inverse
        position = -R.T @ np.asarray(cameras.t[c], dtype=np.float64) * MM_PER_M
        camera = ElementTree.SubElement(group, "camera", {"active": "1", "serial": name, "model": "none"})
        window = {"left": "0", "top": "0", "right": str(width - 1), "bottom": str(height - 1)}
        ElementTree.SubElement(camera, "fov_video", window)
        transform = {"x": _number(position[0]), "y": _number(position[1]), "z": _number(position[2])}
        transform.update({f"r{i + 1}{j + 1}": _number(M[i, j]) for i in range(3) for j in range(3)})
        ElementTree.SubElement(camera, "transform", transform)
        ElementTree.SubElement(camera, "intrinsic", {
            "focalLengthU": _number(K[0, 0] * SUBPIXELS_PER_PIXEL),
            "focalLengthV": _number(K[1, 1] * SUBPIXELS_PER_PIXEL),
            "centerPointU": _number(K[0, 2] * SUBPIXELS_PER_PIXEL),
            "centerPointV": _number(K[1, 2] * SUBPIXELS_PER_PIXEL),
            "radialDistortion1": _number(dist[0]), "radialDistortion2": _number(dist[1]),
            "radialDistortion3": _number(dist[4]), "tangentalDistortion1": _number(dist[2]),
            "tangentalDistortion2": _number(dist[3]), "skew": "0.0"})
    ElementTree.indent(root)
    return "<?xml version='1.0' encoding='ASCII'?>\n" + ElementTree.tostring(root, encoding="unicode") + "\n"


def write_qualisys(cameras: Cameras, path) -> None:
    """Write `cameras` as a Qualisys `.qca.txt` (atomically); ValueError for a camera with skew."""
    text = qualisys_text(cameras, source=str(path))
    with atomic_write(path) as temp:
        temp.write_text(text, encoding="ascii", errors="xmlcharrefreplace")
