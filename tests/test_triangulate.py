"""Confidence-weighted DLT triangulation (`smplx_jax.triangulate`) on points projected by OpenCV.

The reference pixels come from ``cv2.projectPoints`` (an independent implementation of the distortion model), the
reference 3D points are the ones projected; nothing is taken from the code under test.
"""

from __future__ import annotations

import cv2
import jax.numpy as jnp
import numpy as np
import pytest

import smplx_jax
from smplx_jax.evaluation import ring_cameras

EXACT_TOL_M = 1e-6
"""Noiseless detections, distorted lenses: iterated undistortion and the DLT are exact to far below a micron."""
NOISY_TOL_M = 0.02
"""1 px of noise at 3.5 m and f = 1500 px moves a ray by about 2 mm; 4 views average it."""
OUTLIER_PX = 150.0
"""A gross error, far above the library's inlier threshold (20 px)."""
SEED = 11
NUM_CAMERAS = 4
NUM_POINTS = 25


@pytest.fixture(scope="module")
def cameras():
    """Four cameras of a ring with OpenCV distortion (k1 k2 p1 p2 k3), float64."""
    return ring_cameras(NUM_CAMERAS, distortion=True, seed=SEED, dtype=jnp.float64)


def random_points(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Points (*shape, 3) in the volume a standing person fills (Z up, metres)."""
    return np.stack([rng.uniform(-0.4, 0.4, shape), rng.uniform(-0.4, 0.4, shape), rng.uniform(0.1, 1.8, shape)], -1)


def opencv_pixels(cameras, points: np.ndarray) -> np.ndarray:
    """(C, *b, 2) pixels of points (*b, 3) by ``cv2.projectPoints``."""
    out = []
    for c in range(cameras.num_cameras):
        rvec, _ = cv2.Rodrigues(np.asarray(cameras.R[c], np.float64))
        pixels, _ = cv2.projectPoints(points.reshape(-1, 3), rvec, np.asarray(cameras.t[c], np.float64),
                                      np.asarray(cameras.K[c], np.float64), np.asarray(cameras.dist[c], np.float64))
        out.append(pixels.reshape(points.shape[:-1] + (2,)))
    return np.stack(out)


def detections(cameras, points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(C, *b, 3) exact pixels and a confidence in [0.6, 1] per view and point."""
    pixels = opencv_pixels(cameras, points)
    confidence = rng.uniform(0.6, 1.0, pixels.shape[:-1])
    return np.concatenate([pixels, confidence[..., None]], -1)


@pytest.mark.parametrize("batch", [(), (1,), (3, 2)])
def test_exact_on_noiseless_distorted_points(cameras, batch):
    rng = np.random.default_rng(SEED)
    points = random_points(rng, batch + (NUM_POINTS,))
    result = smplx_jax.triangulate(cameras, detections(cameras, points, rng))
    assert result.points.shape == batch + (NUM_POINTS, 3)
    assert result.confidence.shape == batch + (NUM_POINTS,)
    assert result.used.shape == (NUM_CAMERAS,) + batch + (NUM_POINTS,)
    assert result.error_px.shape == (NUM_CAMERAS,) + batch + (NUM_POINTS,)
    np.testing.assert_allclose(result.points, points, atol=EXACT_TOL_M, err_msg="triangulated points")
    assert result.used.all(), "every view agrees with noiseless points"
    assert np.nanmax(result.error_px) < 1e-3, "reprojection error of exact detections (px)"


def test_noise_averages_over_views(cameras):
    rng = np.random.default_rng(SEED + 1)
    points = random_points(rng, (NUM_POINTS,))
    keypoints = detections(cameras, points, rng)
    keypoints[..., :2] += rng.normal(0.0, 1.0, keypoints[..., :2].shape)
    result = smplx_jax.triangulate(cameras, keypoints)
    error = np.linalg.norm(result.points - points, axis=-1)
    assert error.max() < NOISY_TOL_M, f"worst error {error.max():.4f} m with 1 px noise"


@pytest.mark.parametrize("view", [0, 2])
def test_outlier_view_is_rejected(cameras, view):
    rng = np.random.default_rng(SEED + 2)
    points = random_points(rng, (NUM_POINTS,))
    keypoints = detections(cameras, points, rng)
    bad = np.arange(0, NUM_POINTS, 3)
    angle = rng.uniform(0, 2 * np.pi, len(bad))
    keypoints[view, bad, :2] += OUTLIER_PX * np.stack([np.cos(angle), np.sin(angle)], -1)
    keypoints[view, bad, 2] = 1.0  # a confident wrong detection
    result = smplx_jax.triangulate(cameras, keypoints)
    np.testing.assert_allclose(result.points, points, atol=EXACT_TOL_M,
                               err_msg="the three agreeing views give the exact point")
    assert not result.used[view, bad].any(), "the outlier view must be dropped for the corrupted points"
    good = np.setdiff1d(np.arange(NUM_POINTS), bad)
    assert result.used[:, good].all(), "no view dropped where all agree"
    assert np.all(result.error_px[view, bad] > OUTLIER_PX / 2), "error_px reports the rejected view's error"


def test_point_seen_by_one_view_is_nan(cameras):
    rng = np.random.default_rng(SEED + 3)
    points = random_points(rng, (NUM_POINTS,))
    keypoints = detections(cameras, points, rng)
    keypoints[1:, :4, 2] = 0.0  # points 0-3 only in view 0
    keypoints[2:, 4, 2] = 0.0  # point 4 in views 0 and 1: still triangulated
    keypoints[:, 5] = 0.0  # point 5 nowhere (x = y = 0, confidence 0, as the keypoint files store it)
    result = smplx_jax.triangulate(cameras, keypoints)
    assert np.isnan(result.points[:4]).all() and np.isnan(result.points[5]).all()
    assert np.all(result.confidence[:4] == 0.0) and result.confidence[5] == 0.0
    assert np.all(np.isnan(result.error_px[:, :4])), "no reprojection error for an untriangulated point"
    np.testing.assert_allclose(result.points[4], points[4], atol=EXACT_TOL_M, err_msg="two views suffice")
    np.testing.assert_allclose(result.points[6:], points[6:], atol=EXACT_TOL_M)


def test_zero_confidence_is_ignored(cameras):
    rng = np.random.default_rng(SEED + 4)
    points = random_points(rng, (NUM_POINTS,))
    keypoints = detections(cameras, points, rng)
    # View 3 holds garbage with confidence 0: it must not count, nor even be considered an outlier.
    keypoints[3, :, :2] = rng.uniform(0, 1000, (NUM_POINTS, 2))
    keypoints[3, :, 2] = 0.0
    # View 1 has low confidence on a few points: ignored below min_confidence.
    keypoints[1, :5, :2] += 80.0
    keypoints[1, :5, 2] = 0.3
    result = smplx_jax.triangulate(cameras, keypoints, min_confidence=0.5)
    np.testing.assert_allclose(result.points, points, atol=EXACT_TOL_M)
    assert not result.used[3].any(), "a view with confidence 0 is never used"
    assert not result.used[1, :5].any(), "detections at or below min_confidence are ignored"
    assert np.isnan(result.error_px[3]).all(), "no error is reported where nothing was detected"
    without = smplx_jax.triangulate(cameras.select(cameras.names[:3]), keypoints[:3], min_confidence=0.5)
    np.testing.assert_allclose(result.points, without.points, atol=EXACT_TOL_M,
                               err_msg="the same as leaving the view out")


def test_confidence_weights_the_mean(cameras):
    """The reported confidence is the mean confidence of the views used."""
    rng = np.random.default_rng(SEED + 5)
    points = random_points(rng, (NUM_POINTS,))
    keypoints = detections(cameras, points, rng)
    result = smplx_jax.triangulate(cameras, keypoints)
    np.testing.assert_allclose(result.confidence, keypoints[..., 2].mean(0), rtol=1e-12)


def test_leave_one_out_equals_triangulating_the_other_views(cameras):
    """Each view left out in turn, from one shared pass, is the triangulation of the remaining views, with a gross
    outlier in one view and some points seen by too few views."""
    from smplx_jax.cameras import triangulate_leave_one_out

    rng = np.random.default_rng(SEED + 3)
    points = random_points(rng, (2, NUM_POINTS))
    observed = detections(cameras, points, rng) + np.concatenate([rng.normal(0.0, 1.0, (NUM_CAMERAS, 2, NUM_POINTS, 2)),
                                                                   np.zeros((NUM_CAMERAS, 2, NUM_POINTS, 1))], -1)
    observed[2, 0, :5, :2] += OUTLIER_PX
    observed[:3, 1, :3, 2] = 0.0  # seen by one view only
    left_out = triangulate_leave_one_out(cameras, observed)
    assert left_out.shape == (NUM_CAMERAS, 2, NUM_POINTS, 3)
    for view in range(NUM_CAMERAS):
        others = [c for c in range(NUM_CAMERAS) if c != view]
        direct = smplx_jax.triangulate(cameras.select([cameras.names[c] for c in others]), observed[others])
        np.testing.assert_allclose(left_out[view], direct.points, atol=1e-9, err_msg=f"view {view} left out")
    assert np.isnan(left_out[:, 1, :3]).all(), "points seen by one view cannot be triangulated"


def test_one_view_triangulates_nothing(cameras):
    rng = np.random.default_rng(SEED + 4)
    observed = detections(cameras, random_points(rng, (NUM_POINTS,)), rng)[:1]
    result = smplx_jax.triangulate(cameras.select(cameras.names[:1]), observed)
    assert np.isnan(result.points).all() and np.all(result.confidence == 0)
