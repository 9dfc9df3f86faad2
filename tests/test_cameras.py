"""`Cameras`, `project` and undistortion against OpenCV (an independent implementation)."""

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from smplx_jax.cameras import Cameras, project, project_np, undistort_points
from smplx_jax.cameras._cameras import undistort_pixels_np

PROJECT_TOL_PX = 1e-3  # the bound against cv2.projectPoints
UNDISTORT_TOL = 1e-9  # normalised units (about 2e-6 px at f = 2000)
FD_STEP = 1e-6
FD_TOL = 1e-5


def random_cameras(rng, num_cameras=3, distortion_scale=1.0):
    """Cameras on a 3-5 m circle looking at the origin, random intrinsics and distortion."""
    names, K, dist, R, t = [], [], [], [], []
    for c in range(num_cameras):
        angle = 2 * np.pi * c / num_cameras + rng.uniform(-0.3, 0.3)
        center = np.array([np.cos(angle), np.sin(angle), 0.0]) * rng.uniform(3, 5) + rng.normal(0, 0.3, 3)
        forward = -center / np.linalg.norm(center)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        rot = np.stack([right, down, forward])  # rows: camera axes in world
        tilt, _ = cv2.Rodrigues(rng.normal(0, 0.05, 3))
        rot = tilt @ rot
        names.append(f"cam{c}")
        R.append(rot)
        t.append(-rot @ center)
        f = rng.uniform(900, 2000)
        K.append([[f, 0, rng.uniform(500, 560)], [0, f * rng.uniform(0.98, 1.02), rng.uniform(900, 980)], [0, 0, 1]])
        dist.append(distortion_scale * np.array([rng.normal(0, 0.1), rng.normal(0, 0.1), rng.normal(0, 1e-3),
                                                 rng.normal(0, 1e-3), rng.normal(0, 0.05)]))
    return Cameras(names, np.tile([1088, 1920], (num_cameras, 1)), np.array(K), np.array(dist), np.array(R),
                   np.array(t))


@pytest.fixture
def cameras():
    return random_cameras(np.random.default_rng(0))


def test_project_matches_opencv(cameras):
    rng = np.random.default_rng(1)
    points = rng.uniform(-1, 1, (50, 3)) * [0.8, 0.8, 1.0] + [0, 0, 1]
    pixels, depth = project(cameras, jnp.asarray(points))
    for c in range(cameras.num_cameras):
        rvec, _ = cv2.Rodrigues(np.asarray(cameras.R[c]))
        expected, _ = cv2.projectPoints(points, rvec, np.asarray(cameras.t[c]), np.asarray(cameras.K[c]),
                                        np.asarray(cameras.dist[c]))
        np.testing.assert_allclose(pixels[c], expected[:, 0], atol=PROJECT_TOL_PX, err_msg=f"pixels, camera {c}")
        expected_depth = points @ np.asarray(cameras.R[c])[2] + np.asarray(cameras.t[c])[2]
        np.testing.assert_allclose(depth[c], expected_depth, atol=1e-12, err_msg=f"depth, camera {c}")
        assert np.all(depth[c] > 0)


@pytest.mark.parametrize("batch", [(), (1,), (3, 2)])
def test_project_np_matches_opencv(cameras, batch):
    """The NumPy twin (used outside traced code) against cv2.projectPoints, for batched points."""
    rng = np.random.default_rng(4)
    points = rng.uniform(-1, 1, batch + (9, 3)) * [0.8, 0.8, 1.0] + [0, 0, 1]
    pixels, depth = project_np(cameras, points)
    assert pixels.shape == batch + (3, 9, 2) and depth.shape == batch + (3, 9)
    flat = points.reshape(-1, 3)
    for c in range(cameras.num_cameras):
        rvec, _ = cv2.Rodrigues(np.asarray(cameras.R[c]))
        expected, _ = cv2.projectPoints(flat, rvec, np.asarray(cameras.t[c]), np.asarray(cameras.K[c]),
                                        np.asarray(cameras.dist[c]))
        got = np.moveaxis(pixels, -3, 0)[c].reshape(-1, 2)
        np.testing.assert_allclose(got, expected[:, 0], atol=PROJECT_TOL_PX, err_msg=f"pixels, camera {c}")


@pytest.mark.parametrize("batch", [(), (1,), (3, 2)])
def test_project_batch_shapes_and_jit_vmap(cameras, batch):
    points = jnp.asarray(np.random.default_rng(2).normal(0, 0.5, batch + (7, 3)))
    pixels, depth = jax.jit(project)(cameras, points)
    assert pixels.shape == batch + (3, 7, 2) and depth.shape == batch + (3, 7)
    flat_pixels, _ = project(cameras, points.reshape(-1, 7, 3))
    np.testing.assert_allclose(pixels.reshape(-1, 3, 7, 2), flat_pixels, atol=1e-9)
    if batch:
        vmapped, _ = jax.vmap(project, in_axes=(None, 0))(cameras, points)
        np.testing.assert_allclose(vmapped, pixels, atol=1e-9)


def test_project_gradient_matches_finite_differences(cameras):
    points = jnp.asarray(np.random.default_rng(3).normal(0, 0.5, (4, 3)))

    def loss(cams, pts):
        pixels, _ = project(cams, pts)
        return jnp.sum(jnp.sin(pixels / 100.0))

    grad_points = jax.jit(jax.grad(loss, argnums=1))(cameras, points)
    direction = jnp.asarray(np.random.default_rng(4).normal(size=points.shape))
    jit_loss = jax.jit(loss)
    numeric = (jit_loss(cameras, points + FD_STEP * direction) - jit_loss(cameras, points - FD_STEP * direction)) / (
        2 * FD_STEP)
    np.testing.assert_allclose(jnp.sum(grad_points * direction), numeric, rtol=FD_TOL)
    grad_cams = eqx.filter_jit(eqx.filter_grad(loss))(cameras, points)  # image_size is an integer leaf: filter it out
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree_util.tree_leaves(grad_cams))


def test_project_point_at_zero_depth_is_finite(cameras):
    point = cameras.centers[0][None]  # depth 0 in camera 0
    pixels, depth = project(cameras, point)
    assert abs(float(depth[0, 0])) < 1e-12
    grad = jax.jit(jax.grad(lambda p: jnp.sum(project(cameras, p)[0])))(point)
    assert bool(jnp.all(jnp.isfinite(pixels))) and bool(jnp.all(jnp.isfinite(grad)))


def test_centers_and_select(cameras):
    for c in range(cameras.num_cameras):
        np.testing.assert_allclose(cameras.R[c] @ cameras.centers[c] + cameras.t[c], 0, atol=1e-12)
    sub = cameras.select(["cam2", "cam0"])
    assert sub.names == ("cam2", "cam0")
    np.testing.assert_array_equal(sub.K[0], cameras.K[2])
    with pytest.raises(ValueError, match=r"cameras \['camX'\] not found; the calibration has"):
        cameras.select(["camX"])


def test_constructor_rejects_bad_shapes_and_duplicates(cameras):
    with pytest.raises(ValueError, match=r"Cameras.dist: shape \(3, 4\) found, expected \(3, 5\)"):
        Cameras(cameras.names, cameras.image_size, cameras.K, cameras.dist[:, :4], cameras.R, cameras.t)
    with pytest.raises(ValueError, match=r"duplicate camera names \['a'\]"):
        Cameras(["a", "a", "b"], cameras.image_size, cameras.K, cameras.dist, cameras.R, cameras.t)


def test_undistort_inverts_project_and_matches_opencv(cameras):
    rng = np.random.default_rng(5)
    points = rng.uniform(-1, 1, (40, 3)) * [0.8, 0.8, 1.0] + [0, 0, 1]
    pixels, _ = project(cameras, jnp.asarray(points))
    x_cam = np.einsum("cij,nj->cni", cameras.R, points) + np.asarray(cameras.t)[:, None]
    expected = x_cam[..., :2] / x_cam[..., 2:]
    normalized = undistort_points(cameras, pixels)  # jit-compiled itself
    np.testing.assert_allclose(normalized, expected, atol=UNDISTORT_TOL)
    for c in range(cameras.num_cameras):
        opencv = undistort_pixels_np(cameras.K[c], cameras.dist[c], np.asarray(pixels[c]))
        np.testing.assert_allclose(opencv, expected[c], atol=UNDISTORT_TOL, err_msg=f"camera {c}")
    batched = undistort_points(cameras, jnp.stack([pixels, pixels]))
    assert batched.shape == (2,) + pixels.shape
    grad = jax.jit(jax.grad(lambda p: jnp.sum(undistort_points(cameras, p))))(pixels)
    assert bool(jnp.all(jnp.isfinite(grad)))
