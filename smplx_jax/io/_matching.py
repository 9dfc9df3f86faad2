"""Pairing a calibration with keypoints or videos: camera names, image sizes."""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from smplx_jax.cameras import Cameras
from smplx_jax.landmarks import Keypoints


NAME_AFFIXES = frozenset({"int", "ext", "img", "imgs", "image", "images", "json", "video", "videos", "calib",
                          "intrinsics", "extrinsics"})
"""Words that tools add around a camera's name and that pairing ignores: Pose2Sim's `int_cam01_img` calibration
sections and `cam01_json` keypoint folders, Qualisys / EasyMocap names."""


def camera_key(name: str) -> str:
    """The name that pairing compares: lower case, split into words at separators and letter/digit boundaries,
    `NAME_AFFIXES` words dropped, leading zeros dropped (`int_cam01_img`, `cam_01`, `Cam1`, `cam01_json` -> `cam1`)."""
    words = [word for word in re.findall(r"[a-z]+|\d+", name.lower()) if word not in NAME_AFFIXES]
    return "".join(str(int(word)) if word.isdigit() else word for word in words) or name.lower()


def pair_names(available: Sequence[str], wanted: Sequence[str], *, by_order: bool = False,
               source: str = "the calibration", target: str = "the keypoints") -> tuple[list[str], str]:
    """The one camera-pairing rule: for each name of `wanted`, the name of `available` it pairs with, and a line
    saying how (empty when every name is the same).

    Equal names pair; else names equal after `camera_key` (each key once on both sides); with `by_order` the i-th of
    `available` pairs with the i-th of `wanted` (the counts must agree).

    Raises:
        ValueError: naming both lists, the keys compared and the option that pairs by position.
    """
    available, wanted = [str(n) for n in available], [str(n) for n in wanted]
    if by_order:
        if len(available) != len(wanted):
            raise ValueError(f"by position (--by-order): {source} has {len(available)} cameras {available}, "
                             f"{target} {len(wanted)} {wanted}; expected the same number")
        chosen = available
        how = "by position (--by-order)"
    elif all(name in available for name in wanted):
        return list(wanted), ""
    else:
        keys = {camera_key(name): name for name in available}
        unique = len(keys) == len(available) and len({camera_key(n) for n in wanted}) == len(wanted)
        if not unique or any(camera_key(name) not in keys for name in wanted):
            missing = [name for name in wanted if camera_key(name) not in keys]
            raise ValueError(
                f"cameras of {target} {wanted} do not pair with those of {source} {available}"
                f"{f' ({missing} have no counterpart)' if missing else ' (names repeat once normalised)'}: names "
                f"are compared without case, separators, leading zeros and the words {sorted(NAME_AFFIXES)} "
                f"({[camera_key(n) for n in wanted]} against {[camera_key(n) for n in available]}); rename them, or "
                f"pair them by position with --by-order (by_order=True in the library)")
        chosen = [keys[camera_key(name)] for name in wanted]
        how = "by name"
    pairs = ", ".join(f"{w} = {a}" for w, a in zip(wanted, chosen))
    return chosen, f"cameras paired {how}: {pairs}"


def pair_cameras(cameras: Cameras, names: Sequence[str], *, by_order: bool = False,
                 source: str = "the calibration", target: str = "the keypoints") -> tuple[Cameras, str]:
    """The calibration's cameras for `names`, in their order and renamed after them (`pair_names`' rule), and the
    pairing line (empty when the names were equal)."""
    chosen, how = pair_names(cameras.names, names, by_order=by_order, source=source, target=target)
    picked = cameras.select(chosen)
    return Cameras(tuple(str(n) for n in names), picked.image_size, picked.K, picked.dist, picked.R, picked.t), how


def match_cameras(cameras: Cameras, keypoints: Keypoints, *, by_order: bool = False) -> Cameras:
    """The calibration's cameras in the order of the keypoint file's `camera_names`, renamed after them: paired by
    `pair_names`' rule (equal names, names equal once normalised, or with `by_order` by position).

    Raises:
        ValueError: cameras that do not pair (both lists named), or differing counts with `by_order`.
    """
    return pair_cameras(cameras, keypoints.camera_names, by_order=by_order)[0]


def check_image_sizes(cameras: Cameras, sizes) -> list[str]:
    """Warnings (empty when all agree) for each camera whose video size differs from its calibration's.

    `sizes` is `(C, 2)` (w, h) in camera order, or a dict name -> (w, h) (cameras absent from it are skipped).
    """
    if isinstance(sizes, dict):
        pairs = [(name, sizes[name]) for name in cameras.names if name in sizes]
    else:
        sizes = np.asarray(sizes)
        if sizes.shape != (cameras.num_cameras, 2):
            raise ValueError(f"sizes: shape {sizes.shape} found, expected ({cameras.num_cameras}, 2) (w, h) for "
                             f"cameras {list(cameras.names)}")
        pairs = list(zip(cameras.names, sizes))
    warnings = []
    for name, (width, height) in pairs:
        c = cameras.names.index(name)
        cal_w, cal_h = (int(v) for v in np.asarray(cameras.image_size[c]))
        if (int(width), int(height)) != (cal_w, cal_h):
            scale = min(width / cal_w, height / cal_h)
            warnings.append(f"camera {name!r}: video is {int(width)}×{int(height)} but its calibration is "
                            f"{cal_w}×{cal_h}; if the video is the calibration image scaled by {scale:.6g} and "
                            f"centred (letterboxed), use rescale_cameras(cameras, sizes)")
    return warnings


def rescale_cameras(cameras: Cameras, sizes) -> Cameras:
    """Cameras for videos that are the calibration images scaled uniformly to fit `sizes (C, 2)` and centred.

    Scale `s = min(w / w_cal, h / h_cal)`; `K' = [[s, 0, ox], [0, s, oy], [0, 0, 1]] @ K` with the letterbox
    offsets `ox = (w - s w_cal) / 2`, `oy = (h - s h_cal) / 2` (pixel centres, OpenCV convention). Distortion and
    pose are unchanged.
    """
    sizes = np.asarray(sizes, dtype=np.float64)
    if sizes.shape != (cameras.num_cameras, 2) or np.any(sizes <= 0):
        raise ValueError(f"sizes: {sizes.tolist()} found, expected ({cameras.num_cameras}, 2) positive (w, h) for "
                         f"cameras {list(cameras.names)}")
    calibrated = np.asarray(cameras.image_size, dtype=np.float64)
    scale = np.min(sizes / calibrated, axis=1)
    offset = (sizes - scale[:, None] * calibrated) / 2 + (scale[:, None] - 1) / 2  # pixel-centre convention
    affine = np.zeros((cameras.num_cameras, 3, 3))
    affine[:, 0, 0] = affine[:, 1, 1] = scale
    affine[:, :2, 2] = offset
    affine[:, 2, 2] = 1
    K = np.einsum("cij,cjk->cik", affine, np.asarray(cameras.K, dtype=np.float64))  # K'[c] = A[c] @ K[c]
    return Cameras(cameras.names, sizes.astype(np.int64), K, cameras.dist, cameras.R, cameras.t)
