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
    """Weighted DLT: xy (C, N, 2) normalised, weights (C, N), R (C,3,3), t (C,3) -> points (N, 3), NaN where the
    views do not determine the point.

    Each view contributes the rows x P3 - P1 and y P3 - P2 (P = [R | t]) of the linear system A [X; 1] = 0, scaled by
    its weight; X solves the 3 x 3 normal equations of the inhomogeneous form (closed form, batched).
    """
    projection = np.concatenate([R, t[:, :, None]], axis=2)  # (C, 3, 4)
    row_x = xy[..., 0:1] * projection[:, None, 2, :] - projection[:, None, 0, :]  # (C, N, 4)
    row_y = xy[..., 1:2] * projection[:, None, 2, :] - projection[:, None, 1, :]
    w2 = (weights**2)[..., None, None]
    # normal equations summed over views and both rows: gram (N, 4, 4) = sum_c w_c^2 (a a^T + b b^T)
    gram = np.sum(w2 * (row_x[..., :, None] * row_x[..., None, :] + row_y[..., :, None] * row_y[..., None, :]), 0)
    return _solve_3x3(gram[:, :3, :3], -gram[:, :3, 3])


def _solve_3x3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve a x = b for (N, 3, 3) a by Cramer's rule; NaN where a is (numerically) singular."""
    c0, c1, c2 = a[:, :, 0], a[:, :, 1], a[:, :, 2]
    det = np.einsum("ni,ni->n", c0, np.cross(c1, c2))
    scale = np.maximum(np.einsum("nii->n", a) / 3.0, 1e-300) ** 3
    ok = np.abs(det) > 1e-10 * scale
    safe = np.where(ok, det, 1.0)[:, None]
    x = np.stack([np.einsum("ni,ni->n", b, np.cross(c1, c2)), np.einsum("ni,ni->n", c0, np.cross(b, c2)),
                  np.einsum("ni,ni->n", c0, np.cross(c1, b))], axis=-1) / safe
    return np.where(ok[:, None], x, np.nan)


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
            candidate = _dlt(xy, pair, R, t)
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
    points = _dlt(xy, weights, R, t)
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
