"""Pairing a calibration with keypoints or videos: camera names, image sizes."""

from __future__ import annotations

import numpy as np

from smplx_jax.cameras import Cameras
from smplx_jax.landmarks import Keypoints


def match_cameras(cameras: Cameras, keypoints: Keypoints, *, by_order: bool = False) -> Cameras:
    """The calibration's cameras in the order of the keypoint file's `camera_names`.

    With `by_order=False` names must match exactly; with `by_order=True` the i-th calibration camera is paired with
    the i-th keypoint camera (counts must agree) and renamed after it.

    Raises:
        ValueError: a keypoint camera the calibration lacks, or differing counts with `by_order`.
    """
    wanted = list(keypoints.camera_names)
    if by_order:
        if cameras.num_cameras != len(wanted):
            raise ValueError(f"by_order: the calibration has {cameras.num_cameras} cameras {list(cameras.names)}, "
                             f"the keypoints {len(wanted)} {wanted}; expected the same number")
        return Cameras(tuple(wanted), cameras.image_size, cameras.K, cameras.dist, cameras.R, cameras.t)
    missing = [name for name in wanted if name not in cameras.names]
    if missing:
        raise ValueError(f"keypoint cameras {missing} are not in the calibration, which has {list(cameras.names)}; "
                         f"rename them, or pass by_order=True to pair cameras by position")
    return cameras.select(wanted)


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
