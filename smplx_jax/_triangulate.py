"""Confidence-weighted DLT triangulation across calibrated views, with outlier views rejected."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from smplx_jax._cameras import Cameras, project, undistort_pixels_np

_project_jit = jax.jit(project)
MIN_VIEWS = 2
INLIER_PX = 20.0
"""A view agrees with a candidate point when it reprojects within this many pixels."""


@dataclasses.dataclass(frozen=True)
class Triangulation:
    """3D points from several views.

    Attributes:
        points: (*b, K, 3) world metres (NaN where fewer than two views agree).
        confidence: (*b, K) mean confidence of the views used (0 where not triangulated).
        used: (*b, C, K) which views were used.
        error_px: (*b, C, K) reprojection error in each view (NaN where the view has no detection).
    """

    points: np.ndarray
    confidence: np.ndarray
    used: np.ndarray
    error_px: np.ndarray


def _normalized(cameras: Cameras, pixels: np.ndarray) -> np.ndarray:
    """Undistorted normalised coordinates of pixels (C, ..., 2), per camera."""
    K, dist = np.asarray(cameras.K, np.float64), np.asarray(cameras.dist, np.float64)
    return np.stack([undistort_pixels_np(K[c], dist[c], pixels[c]) for c in range(len(cameras.names))])


def _dlt(xy: np.ndarray, weights: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Weighted DLT: xy (C, N, 2) normalised, weights (C, N), R (C,3,3), t (C,3) -> homogeneous points (N, 4)."""
    projection = np.concatenate([R, t[:, :, None]], axis=2)  # (C, 3, 4)
    # rows: x P3 - P1 and y P3 - P2, for each view, weighted
    row_x = xy[..., 0:1] * projection[:, None, 2, :] - projection[:, None, 0, :]  # (C, N, 4)
    row_y = xy[..., 1:2] * projection[:, None, 2, :] - projection[:, None, 1, :]
    rows = np.concatenate([row_x, row_y], axis=0) * np.concatenate([weights, weights], axis=0)[..., None]
    rows = np.transpose(rows, (1, 0, 2))  # (N, 2C, 4)
    gram = np.einsum("nri,nrj->nij", rows, rows)
    _, vectors = np.linalg.eigh(gram)
    return vectors[..., 0]


def _points(homogeneous: np.ndarray) -> np.ndarray:
    scale = homogeneous[..., 3:4]
    return homogeneous[..., :3] / np.where(np.abs(scale) < 1e-12, 1e-12, scale)


def _consensus_weights(cameras, xy, pixels, confidence, R, t) -> np.ndarray:
    """Per point, the views that agree with the best two-view triangulation (all pairs tried, as in RANSAC)."""
    num_cameras = xy.shape[0]
    seen = confidence > 0
    best_score = np.full(confidence.shape[1], -np.inf)
    best_inliers = seen.copy()
    for i in range(num_cameras):
        for j in range(i + 1, num_cameras):
            pair = np.zeros_like(confidence)
            pair[[i, j]] = confidence[[i, j]]
            candidate = _points(_dlt(xy, pair, R, t))
            error = _reprojection_error(cameras, candidate, pixels)
            inliers = seen & (error < INLIER_PX) & (_depth(cameras, candidate) > 0)
            # most confident agreeing views first, then the smaller error
            count = np.maximum(inliers.sum(0), 1)
            mean_error = np.sum(np.where(inliers, np.nan_to_num(error), 0.0), 0) / count
            score = np.sum(np.where(inliers, confidence, 0.0), 0) - 1e-3 * mean_error
            score = np.where(pair[i] * pair[j] > 0, score, -np.inf)
            better = score > best_score
            best_score = np.where(better, score, best_score)
            best_inliers = np.where(better[None], inliers, best_inliers)
    # points whose pairs all disagree (or two views only): keep every view, the DLT of all of them
    fallback = ~np.isfinite(best_score) | (best_inliers.sum(0) < MIN_VIEWS)
    return np.where(fallback[None], confidence, np.where(best_inliers, confidence, 0.0))


def triangulate(cameras: Cameras, keypoints: np.ndarray, *, min_confidence: float = 0.0) -> Triangulation:
    """Triangulate keypoints seen in several views.

    Args:
        cameras: C cameras.
        keypoints: (C, *b, K, 3) pixels x, y and confidence per view (confidence 0 = not seen).
        min_confidence: detections at or below this are ignored.
    Returns:
        A :class:`Triangulation` whose arrays have the batch shape ``*b``.
    """
    keypoints = np.asarray(keypoints, np.float64)
    num_cameras = keypoints.shape[0]
    batch = keypoints.shape[1:-1]
    flat = keypoints.reshape(num_cameras, -1, 3)
    confidence = np.where(np.isfinite(flat[..., 2]) & (flat[..., 2] > min_confidence), flat[..., 2], 0.0)
    pixels = np.nan_to_num(flat[..., :2])
    xy = _normalized(cameras, pixels)
    R, t = np.asarray(cameras.R, np.float64), np.asarray(cameras.t, np.float64)
    weights = _consensus_weights(cameras, xy, pixels, confidence, R, t)
    points = _points(_dlt(xy, weights, R, t))
    used = weights > 0
    count = used.sum(0)
    with np.errstate(all="ignore"):
        in_front = np.all(np.where(used, _depth(cameras, points) > 0, True), axis=0)
    valid = (count >= MIN_VIEWS) & in_front & np.all(np.isfinite(points), axis=-1)
    points = np.where(valid[:, None], points, np.nan)
    mean_conf = np.where(valid, np.sum(weights, 0) / np.maximum(count, 1), 0.0)
    error = np.where(confidence > 0, _reprojection_error(cameras, np.nan_to_num(points), pixels), np.nan)
    return Triangulation(
        points=points.reshape(batch + (3,)),
        confidence=mean_conf.reshape(batch),
        used=used.reshape((num_cameras,) + batch),
        error_px=np.where(valid[None], error, np.nan).reshape((num_cameras,) + batch),
    )


def _depth(cameras: Cameras, points: np.ndarray) -> np.ndarray:
    R, t = np.asarray(cameras.R, np.float64), np.asarray(cameras.t, np.float64)
    return np.einsum("cij,nj->cni", R, points)[..., 2] + t[:, None, 2]


def _reprojection_error(cameras: Cameras, points: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    projected, _ = _project_jit(cameras, np.nan_to_num(points))
    return np.linalg.norm(np.asarray(projected, np.float64) - pixels, axis=-1)
