"""Confidence-weighted DLT triangulation across calibrated views, with outlier views rejected."""

from __future__ import annotations

import dataclasses

import numpy as np

from smplx_jax.cameras._cameras import Cameras, project_np, undistort_pixels_np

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


def _view_grams(xy: np.ndarray, weights: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Each view's share of the weighted DLT normal equations: (C, N, 4, 4) from xy (C, N, 2) normalised, weights
    (C, N), R (C, 3, 3), t (C, 3).

    A view contributes the rows a = x P3 - P1 and b = y P3 - P2 (P = [R | t]) of the linear system A [X; 1] = 0,
    scaled by its weight; its share is w^2 (a a^T + b b^T).
    """
    projection = np.concatenate([R, t[:, :, None]], axis=2)  # (C, 3, 4)
    row_x = xy[..., 0:1] * projection[:, None, 2, :] - projection[:, None, 0, :]  # (C, N, 4)
    row_y = xy[..., 1:2] * projection[:, None, 2, :] - projection[:, None, 1, :]
    w2 = (weights**2)[..., None, None]
    return w2 * (row_x[..., :, None] * row_x[..., None, :] + row_y[..., :, None] * row_y[..., None, :])


def _solve_gram(gram: np.ndarray) -> np.ndarray:
    """Points (..., N, 3) from summed normal equations (..., N, 4, 4): the inhomogeneous DLT solution."""
    return _solve_3x3(gram[..., :3, :3], -gram[..., :3, 3])


def _solve_3x3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve a x = b for (..., 3, 3) a by Cramer's rule; NaN where a is (numerically) singular."""
    c0, c1, c2 = a[..., :, 0], a[..., :, 1], a[..., :, 2]
    det = np.einsum("...i,...i->...", c0, np.cross(c1, c2))
    scale = np.maximum(np.einsum("...ii->...", a) / 3.0, 1e-300) ** 3
    ok = np.abs(det) > 1e-10 * scale
    safe = np.where(ok, det, 1.0)[..., None]
    x = np.stack([np.einsum("...i,...i->...", b, np.cross(c1, c2)), np.einsum("...i,...i->...", c0, np.cross(b, c2)),
                  np.einsum("...i,...i->...", c0, np.cross(c1, b))], axis=-1) / safe
    return np.where(ok[..., None], x, np.nan)


CONSENSUS_BATCH_ELEMENTS = 4_000_000
"""Points are judged in chunks of about this many (pair x view-set x point) entries (bounded memory)."""


ALL_PAIRS_MAX_VIEWS = 8
"""Up to this many views the consensus tries every pair of views as a candidate (28 pairs for 8 views) ..."""
PAIR_NEIGHBOURS = 3
"""... with more, each view is paired with the next PAIR_NEIGHBOURS views in the calibration's order (cyclically):
C x 3 pairs instead of C (C - 1) / 2, so the consensus grows as C^2 rather than C^3 (16 views: 48 pairs, not 120).
Every candidate is still judged by every view, and a point that none of these pairs sees falls back to all views."""


def _pairs(num_cameras: int) -> np.ndarray:
    """(P, 2) the pairs of views whose two-view triangulations are the consensus's candidates (i < j)."""
    if num_cameras <= ALL_PAIRS_MAX_VIEWS:
        pairs = {(i, j) for i in range(num_cameras) for j in range(i + 1, num_cameras)}
    else:
        pairs = {(min(i, (i + d) % num_cameras), max(i, (i + d) % num_cameras))
                 for i in range(num_cameras) for d in range(1, PAIR_NEIGHBOURS + 1)}
    return np.array(sorted(pairs), np.int64).reshape(-1, 2)


def _consensus_chunk(cameras, pixels, confidence, grams, keep) -> np.ndarray:
    """Weights (E, C, n) of the views each point keeps, for E view sets (``keep`` (E, C) bool): per point and set, the
    views of the set that agree with the best two-view triangulation from the set (every pair tried, as in RANSAC).

    The candidates of all pairs and their reprojection into every view are computed once and shared by the sets;
    a set only changes which views count, so leaving each view out in turn costs little more than one
    triangulation.
    """
    pairs = _pairs(confidence.shape[0])
    seen = confidence > 0
    if not len(pairs):  # one view: nothing to agree on (and nothing to triangulate)
        return np.where(seen[None] & keep[:, :, None], confidence[None], 0.0)
    candidates = _solve_gram(grams[pairs[:, 0]] + grams[pairs[:, 1]])  # (P, n, 3)
    error = _reprojection_error(cameras, candidates, pixels)  # (P, C, n)
    with np.errstate(invalid="ignore"):
        inliers = seen[None] & (error < INLIER_PX) & (_depth(cameras, candidates) > 0)
    kept = keep.astype(np.float64)
    # per pair and set: summed confidence of the agreeing views, their count and summed error
    # (E, C) @ (P, C, n) -> (P, E, n): sums over the views of each set (matmul: NumPy's einsum would not use BLAS)
    agreeing = kept @ np.where(inliers, confidence[None], 0.0)
    count = kept @ inliers.astype(np.float64)
    total_error = kept @ np.where(inliers, np.nan_to_num(error), 0.0)
    # most confident agreeing views first, then the smaller error
    score = agreeing - 1e-3 * total_error / np.maximum(count, 1.0)
    pair_seen = (seen[pairs[:, 0]] & seen[pairs[:, 1]])[:, None, :]  # (P, 1, n)
    pair_kept = (keep[:, pairs[:, 0]] & keep[:, pairs[:, 1]]).T[:, :, None]  # (P, E, 1)
    score = np.where(pair_seen & pair_kept, score, -np.inf)
    best = np.argmax(score, axis=0)  # (E, n)
    points = np.arange(confidence.shape[1])
    best_score = np.take_along_axis(score, best[None], axis=0)[0]
    best_inliers = np.moveaxis(inliers[best, :, points[None, :]], -1, 1) & keep[:, :, None]  # (E, C, n)
    seen_kept = seen[None] & keep[:, :, None]
    # points whose pairs all disagree (or two views only): keep every view of the set, the DLT of all of them
    fallback = ~np.isfinite(best_score) | (best_inliers.sum(1) < MIN_VIEWS)
    return np.where(fallback[:, None], np.where(seen_kept, confidence[None], 0.0),
                    np.where(best_inliers, confidence[None], 0.0))


def _triangulate_sets(cameras: Cameras, keypoints: np.ndarray, min_confidence: float, keep: np.ndarray):
    """Shared work of :func:`triangulate` and :func:`triangulate_leave_one_out`: per view set, the consensus
    weights (E, C, N) and their DLT points (E, N, 3), plus the flattened confidence and pixels."""
    keypoints = np.asarray(keypoints, np.float64)
    num_cameras = keypoints.shape[0]
    flat = keypoints.reshape(num_cameras, -1, 3)
    confidence = np.where(np.isfinite(flat[..., 2]) & (flat[..., 2] > min_confidence), flat[..., 2], 0.0)
    pixels = np.nan_to_num(flat[..., :2])
    xy = _normalized(cameras, pixels)
    R, t = np.asarray(cameras.R, np.float64), np.asarray(cameras.t, np.float64)
    grams = _view_grams(xy, confidence, R, t)  # (C, N, 4, 4)
    num_points = confidence.shape[1]
    chunk = max(1, CONSENSUS_BATCH_ELEMENTS // max(len(_pairs(num_cameras)) * max(num_cameras, len(keep)), 1))
    weights = np.zeros((len(keep), num_cameras, num_points))
    for start in range(0, num_points, chunk):
        part = slice(start, start + chunk)
        weights[:, :, part] = _consensus_chunk(cameras, pixels[:, part], confidence[:, part], grams[:, part], keep)
    # per set and point, the normal equations summed over the views it keeps: (n, E, C) @ (n, C, 16)
    used = np.moveaxis((weights > 0).astype(np.float64), 2, 0)
    summed = used @ np.moveaxis(grams.reshape(num_cameras, num_points, 16), 1, 0)
    points = _solve_gram(np.moveaxis(summed, 0, 1).reshape(len(keep), num_points, 4, 4))
    return weights, points, confidence, pixels


def _validate(cameras: Cameras, weights: np.ndarray, points: np.ndarray):
    """NaN out points (N, 3) with fewer than two views or behind a view they use; returns (points, valid)."""
    used = weights > 0
    with np.errstate(all="ignore"):
        in_front = np.all(np.where(used, _depth(cameras, points) > 0, True), axis=0)
    valid = (used.sum(0) >= MIN_VIEWS) & in_front & np.all(np.isfinite(points), axis=-1)
    return np.where(valid[:, None], points, np.nan), valid


def triangulate(cameras: Cameras, keypoints: np.ndarray, *, min_confidence: float = 0.0) -> Triangulation:
    """Triangulate keypoints seen in several views.

    Args:
        cameras: C cameras.
        keypoints: (C, *b, K, 3) pixels x, y and confidence per view (confidence 0 = not seen).
        min_confidence: detections at or below this are ignored.
    Returns:
        A :class:`Triangulation` whose arrays have the batch shape ``*b``.
    """
    num_cameras = np.shape(keypoints)[0]
    batch = np.shape(keypoints)[1:-1]
    all_views = np.ones((1, num_cameras), bool)
    weights, points, confidence, pixels = _triangulate_sets(cameras, keypoints, min_confidence, all_views)
    weights = weights[0]
    points, valid = _validate(cameras, weights, points[0])
    used = weights > 0
    count = used.sum(0)
    mean_conf = np.where(valid, np.sum(weights, 0) / np.maximum(count, 1), 0.0)
    error = np.where(confidence > 0, _reprojection_error(cameras, np.nan_to_num(points), pixels), np.nan)
    return Triangulation(
        points=points.reshape(batch + (3,)),
        confidence=mean_conf.reshape(batch),
        used=used.reshape((num_cameras,) + batch),
        error_px=np.where(valid[None], error, np.nan).reshape((num_cameras,) + batch),
    )


def triangulate_leave_one_out(cameras: Cameras, keypoints: np.ndarray, *,
                              min_confidence: float = 0.0) -> np.ndarray:
    """For each view, the points triangulated from the other views only (as :func:`triangulate` of them).

    Args:
        cameras: C cameras.
        keypoints: (C, *b, K, 3) as for :func:`triangulate`.
        min_confidence: detections at or below this are ignored.
    Returns:
        (C, *b, K, 3) world points; [c] leaves view c out. NaN where the other views do not determine a point.
    """
    num_cameras = np.shape(keypoints)[0]
    batch = np.shape(keypoints)[1:-1]
    leave_out = ~np.eye(num_cameras, dtype=bool)
    weights, points, _, _ = _triangulate_sets(cameras, keypoints, min_confidence, leave_out)
    return np.stack([_validate(cameras, weights[c], points[c])[0] for c in range(num_cameras)]).reshape(
        (num_cameras,) + batch + (3,))


def _depth(cameras: Cameras, points: np.ndarray) -> np.ndarray:
    """Camera z of points (..., N, 3) in every camera: (..., C, N)."""
    R, t = np.asarray(cameras.R, np.float64), np.asarray(cameras.t, np.float64)
    return np.swapaxes(points @ R[:, 2].T, -1, -2) + t[:, None, 2]


def _reprojection_error(cameras: Cameras, points: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Pixel distance (..., C, N) of points (..., N, 3) reprojected into every camera from pixels (C, N, 2)."""
    projected, _ = project_np(cameras, np.nan_to_num(points))
    return np.linalg.norm(projected - pixels, axis=-1)
