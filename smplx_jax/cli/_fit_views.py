"""The views of a fit, for the commands that draw it (`render`, `view`): the calibration and the videos paired with
the cameras the fit used, exactly as `fit` pairs them, and refused when they are not the fit's.

A fit stores the names and order of its cameras (`fit.npz` `camera_names`). A calibration is paired with them by
name, or with `by_order` by position (the calibration's i-th camera is the fit's i-th, renamed after it), as
`fit --by-order` does; videos by file stem, or with `by_order` by position. Then the calibration is checked against
the fitted body: the body must stand in front of every camera and inside its image, and, when detections are given,
its keypoints must reproject near them (a calibration of another rig, or cameras swapped, lands far off).
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

VIDEO_FPS_TOLERANCE = 0.01
"""Videos whose frame rate differs from the fit's by more than this fraction are refused."""
UNIFORM_SCALE_TOLERANCE = 0.02
"""A video size is the calibration image scaled uniformly (and letterboxed) when its width and height ratios to the
calibration's differ by less than this fraction (the rule `fit` applies to the keypoints' image sizes)."""
MIN_FRAMES_IN_VIEW = 0.5
"""The fitted body's pelvis must lie in front of each camera and inside its image in at least this fraction of the
frames; fewer means the calibration does not see the fitted body."""
IN_VIEW_MARGIN = 0.25
"""How far outside the image (as a fraction of its size) the pelvis may project and still count as in view."""
REFUSE_FRACTION = 0.1
"""With detections: a view whose median distance between the reprojected fitted body landmarks and the confident
detections exceeds this fraction of the detected body's size in that view (the median over frames of the larger side
of its bounding box), `REFUSE_FACTOR` times the fit's own median error there, and `REFUSE_MIN_PX`, is refused. A
camera of the rig exchanged with another, 120 degrees round, lands about 0.15 body sizes off."""
REFUSE_FACTOR = 3.0
REFUSE_MIN_PX = 5.0
CHECK_CONFIDENCE = 0.5
"""Body detections at or above this confidence take part in the reprojection check."""
NUM_BODY_LANDMARKS = 33
PELVIS = 0
"""Joint index of the pelvis (the root) in the fit's `joints`."""


def pair_calibration(cameras, fit_names: Sequence[str], *, by_order: bool, calib: Path, fit: Path):
    """The calibration's cameras for the fit's cameras, in the fit's order and renamed after them, paired by
    `smplx_jax.io.pair_names`' rule (names, normalised names, or with `by_order` by position).

    Raises:
        ValueError: cameras that do not pair (both lists named), or a different camera count (`by_order`).
    """
    from smplx_jax.io import pair_cameras

    try:
        return pair_cameras(cameras, list(fit_names), by_order=by_order, source=f"the calibration {calib}",
                            target=f"the fit {fit}")[0]
    except ValueError as error:
        raise ValueError(f"{error}; pass the calibration the fit used (the calibration.json beside its fit.npz)") \
            from None


def pair_videos(videos: Sequence[Path], fit_names: Sequence[str], *, by_order: bool) -> list[str]:
    """The fit camera of each video: by file stem with `smplx_jax.io.pair_names`' rule (any subset of the fit's
    cameras), or with `by_order` by position (one video per fit camera)."""
    videos = [Path(video) for video in videos]
    for video in videos:
        if not video.is_file():
            raise FileNotFoundError(f"video {video} does not exist")
    repeated = sorted({str(video) for video in videos if videos.count(video) > 1})
    if repeated:
        raise ValueError(f"videos {repeated} given more than once; pass one video per camera")
    stems = [video.stem for video in videos]
    fit_names = list(fit_names)
    if by_order:
        if len(videos) != len(fit_names):
            raise ValueError(f"--by-order: {len(videos)} videos {stems} for the fit's {len(fit_names)} cameras "
                             f"{fit_names}; expected one video per fit camera, in that order")
        return fit_names
    from smplx_jax.io import pair_names

    if len(set(stems)) != len(stems):
        raise ValueError(f"videos {stems}: file names (without suffix) repeat; expected one video per fit camera")
    return pair_names(fit_names, stems, source="the fit", target="the videos (file names without suffix)")[0]


def check_video_rates(videos: Sequence[Path], fit_fps: float, fit: Path) -> list[tuple[int, int]]:
    """(width, height) of each video; ValueError when a video's frame rate is not the fit's."""
    from smplx_jax.detect import probe_video

    sizes = []
    for video in videos:
        info = probe_video(video)
        if not abs(info.fps - fit_fps) <= VIDEO_FPS_TOLERANCE * fit_fps:
            raise ValueError(f"video {video}: {info.fps:g} frames/s, but the fit {fit} is at {fit_fps:g} frames/s; "
                             "expected the videos the fit was made from (same frame rate)")
        sizes.append(info.size)
    return sizes


def cameras_for_videos(cameras, sizes: Sequence[tuple[int, int]], *, command: str):
    """The cameras rescaled to the videos' sizes where a video is its calibration image scaled uniformly
    (letterboxed), as `fit` does for the keypoints' image sizes; other mismatches are warned about on stderr."""
    from smplx_jax.io import rescale_cameras

    sizes_array = np.asarray(sizes, np.float64)
    calibrated = np.asarray(cameras.image_size, np.float64)
    differs = np.any(sizes_array != calibrated, axis=1)
    if not differs.any():
        return cameras
    ratio = sizes_array / calibrated
    uniform = np.abs(ratio[:, 0] - ratio[:, 1]) <= UNIFORM_SCALE_TOLERANCE * ratio.max(axis=1)
    for c in np.flatnonzero(differs):
        (w, h), (cw, ch) = sizes_array[c].astype(int), calibrated[c].astype(int)
        what = (f"rescaled the camera by {min(ratio[c]):.6g} (letterboxed, centred)" if uniform[c] else
                "not a uniform scale; the calibration is used as it is (rotated or cropped video?)")
        print(f"smplx-jax {command}: warning: camera {cameras.names[c]!r}: the video is {w}×{h}, its calibration "
              f"{cw}×{ch}; {what}", file=sys.stderr)
    target = np.where((differs & uniform)[:, None], sizes_array, calibrated)
    return rescale_cameras(cameras, target)


def keypoints_of_views(path: Path, names: Sequence[str]):
    """(Keypoints, stacked (C, F, 553, 3)) of the keypoint file's cameras ``names``, in that order; ValueError
    naming the file when one is missing."""
    from smplx_jax.io import load_keypoints
    from smplx_jax.landmarks import stack_parts

    detected = load_keypoints(path)
    missing = [name for name in names if name not in detected.camera_names]
    if missing:
        raise ValueError(f"{path}: cameras {missing} missing; it has {list(detected.camera_names)}")
    views = [detected.camera_names.index(name) for name in names]
    return detected, stack_parts({part: array[views] for part, array in detected.parts().items()})


def check_body_in_views(cameras, joints: np.ndarray, *, calib: Path) -> None:
    """ValueError naming each camera that does not see the fitted body: its pelvis (joints (F, J, 3), world metres)
    behind the camera or far outside the image in more than half of the frames."""
    from smplx_jax.cameras import project_np

    pixels, depth = project_np(cameras, joints[:, PELVIS : PELVIS + 1])  # (F, C, 1, 2), (F, C, 1)
    size = np.asarray(cameras.image_size, np.float64)[None, :, None, :]
    low, high = -IN_VIEW_MARGIN * size, (1 + IN_VIEW_MARGIN) * size
    seen = (depth > 0) & np.all((pixels >= low) & (pixels <= high), axis=-1)  # (F, C, 1)
    fraction = seen[:, :, 0].mean(axis=0)
    bad = [f"{name} ({100 * fraction[c]:.0f} % of frames)" for c, name in enumerate(cameras.names)
           if fraction[c] < MIN_FRAMES_IN_VIEW]
    if bad:
        raise ValueError(f"the calibration {calib} does not see the fitted body: it lies in front of and inside the "
                         f"image of {', '.join(bad)}, expected at least {100 * MIN_FRAMES_IN_VIEW:.0f} %; this is "
                         "not the calibration the fit was made with (or its cameras are in another order)")


def reprojection_medians(cameras, landmarks: np.ndarray, detections: np.ndarray) -> np.ndarray:
    """(C,) median pixel distance per view between projected body landmarks and confident detections.

    Args:
        cameras: C cameras.
        landmarks: (F, 33, 3) world metres, the fitted MediaPipe body landmarks (NaN where the model has none).
        detections: (C, F, 33, 3) pixels + confidence, the same frames.
    Returns:
        (C,) pixels, NaN for a view with no confident detection.
    """
    from smplx_jax.cameras import project_np

    finite = np.isfinite(landmarks).all(axis=-1)  # (F, 33)
    pixels, depth = project_np(cameras, np.where(finite[..., None], landmarks, 0.0))  # (F, C, 33, 2)
    pixels = np.moveaxis(pixels, 1, 0)  # (C, F, 33, 2)
    distance = np.linalg.norm(pixels - detections[..., :2], axis=-1)
    used = (detections[..., 2] >= CHECK_CONFIDENCE) & finite[None] & (np.moveaxis(depth, 1, 0) > 0)
    return np.array([np.median(distance[c][used[c]]) if used[c].any() else np.nan for c in range(len(distance))])


def detected_body_size(detections: np.ndarray) -> np.ndarray:
    """(C,) pixels: per view, the median over frames of the larger side of the confident body detections' bounding
    box (detections (C, F, 33, 3)); NaN where a view has none."""
    confident = detections[..., 2] >= CHECK_CONFIDENCE  # (C, F, 33)
    xy = np.where(confident[..., None], detections[..., :2], np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames or views with no confident detection
        sides = np.nanmax(xy, axis=2) - np.nanmin(xy, axis=2)  # (C, F, 2)
        return np.nanmedian(np.nanmax(sides, axis=-1), axis=1)


def check_reprojection(cameras, landmarks: np.ndarray, detections: np.ndarray, fit_errors: np.ndarray, *,
                       calib: Path, keypoints: Path) -> np.ndarray:
    """The per-view medians of `reprojection_medians`; ValueError naming every view where the fitted body lands far
    off the detections: over `REFUSE_FRACTION` of the detected body's size, `REFUSE_FACTOR` times the fit's own
    error there (`fit_errors (F, C)`) and `REFUSE_MIN_PX`."""
    medians = reprojection_medians(cameras, landmarks, detections)
    size = detected_body_size(detections)
    with np.errstate(all="ignore"):
        recorded = np.array([np.nanmedian(fit_errors[:, c]) if np.isfinite(fit_errors[:, c]).any() else np.nan
                             for c in range(fit_errors.shape[1])])
    limit = np.maximum.reduce([np.full(len(medians), REFUSE_MIN_PX), REFUSE_FRACTION * np.nan_to_num(size),
                               REFUSE_FACTOR * np.nan_to_num(recorded)])
    bad = [f"{name} {medians[c]:.0f} px (the fit recorded {recorded[c]:.1f} px; at most {limit[c]:.0f} px expected)"
           for c, name in enumerate(cameras.names) if np.isfinite(medians[c]) and medians[c] > limit[c]]
    if bad:
        raise ValueError(f"with the calibration {calib}, the fitted body reprojects far from the detections of "
                         f"{keypoints}: median {'; '.join(bad)}; this is not the calibration the fit was made with "
                         "(or its cameras are in another order)")
    return medians
