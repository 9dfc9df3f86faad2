"""Pinhole cameras with OpenCV lens distortion: projection, undistortion and camera centres (maths only, no file I/O).

Conventions (OpenCV's): a world point `X` (metres) maps to camera coordinates `x_cam = R @ X + t`; the camera looks
along +z, x to the right of the image, y down. Normalised coordinates `(x, y) = x_cam[:2] / x_cam[2]` are distorted
with the Brown-Conrady model of `cv2.projectPoints` (`dist = k1 k2 p1 p2 k3`) and mapped to pixels by `K`, whose
pixel (0, 0) is the centre of the top-left pixel.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

NUM_DISTORTION = 5  # OpenCV k1 k2 p1 p2 k3
UNDISTORT_ITERATIONS = 10  # Newton steps of `undistort_points`; converges to 1e-12 for ordinary lenses in 4-6
_SAFE_DET = 1e-12  # a Jacobian determinant below this is treated as this (outside the lens model's valid region)


class Cameras(eqx.Module):
    """C calibrated cameras (a pytree; `names` is static, the arrays are leaves).

    Build them with `smplx_jax.io.load_cameras` (which validates every value and names the file) or directly.
    """

    names: tuple[str, ...] = eqx.field(static=True, converter=lambda names: tuple(str(n) for n in names))
    """Camera names, in the order of the leading axis of every array."""
    image_size: Int[Array, "C 2"] = eqx.field(converter=jnp.asarray)
    """Image width and height in pixels that `K` refers to."""
    K: Float[Array, "C 3 3"] = eqx.field(converter=jnp.asarray)
    """Intrinsics `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]` in pixels (skew `s` is applied, usually 0)."""
    dist: Float[Array, "C 5"] = eqx.field(converter=jnp.asarray)
    """OpenCV distortion `k1 k2 p1 p2 k3` (dimensionless, on normalised coordinates)."""
    R: Float[Array, "C 3 3"] = eqx.field(converter=jnp.asarray)
    """World-to-camera rotation: `x_cam = R @ x_world + t`."""
    t: Float[Array, "C 3"] = eqx.field(converter=jnp.asarray)
    """World-to-camera translation in metres."""

    def __check_init__(self):
        num = len(self.names)
        expected = {"image_size": (num, 2), "K": (num, 3, 3), "dist": (num, NUM_DISTORTION), "R": (num, 3, 3),
                    "t": (num, 3)}
        for field, shape in expected.items():
            found = getattr(self, field).shape
            if found != shape:
                raise ValueError(f"Cameras.{field}: shape {found} found, expected {shape} for {num} camera names "
                                 f"{list(self.names)}")
        if len(set(self.names)) != num:
            duplicates = sorted({n for n in self.names if self.names.count(n) > 1})
            raise ValueError(f"Cameras.names: duplicate camera names {duplicates}; each camera needs its own name")

    @property
    def num_cameras(self) -> int:
        return len(self.names)

    @property
    def centers(self) -> Float[Array, "C 3"]:
        """Camera centres in world metres: `-Rᵀ t`."""
        # centers[c, i] = -sum_j R[c, j, i] t[c, j]
        return -jnp.einsum("cji,cj->ci", self.R, self.t)

    def select(self, names) -> Cameras:
        """The cameras called `names`, in that order; raises ValueError naming any name this set lacks."""
        names = [str(n) for n in names]
        missing = [n for n in names if n not in self.names]
        if missing:
            raise ValueError(f"cameras {missing} not found; the calibration has {list(self.names)}")
        index = np.array([self.names.index(n) for n in names], dtype=int)
        # host-side indexing: selecting is frequent in triangulation and jnp gathers cost a dispatch each
        host = [np.asarray(a)[index] for a in (self.image_size, self.K, self.dist, self.R, self.t)]
        return Cameras(names, *host)


def _per_camera(array: Array, batch_ndim: int) -> Array:
    """Reshape a per-camera array `(C, *rest)` to `(1,)*batch_ndim + (C, 1, *rest)` to broadcast over `(*b, C, N)`."""
    return array.reshape((1,) * batch_ndim + (array.shape[0], 1) + array.shape[1:])


def _distorted_xy(xy, dist):
    """The distorted (x, y) of OpenCV's radial-tangential model; plain arithmetic, so it serves jnp and NumPy."""
    x, y = xy[..., 0], xy[..., 1]
    k1, k2, p1, p2, k3 = (dist[..., i] for i in range(NUM_DISTORTION))
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    x_d = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    y_d = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return x_d, y_d


def distort_normalized(xy: Float[Array, "*b 2"], dist: Float[Array, "*b 5"]) -> Float[Array, "*b 2"]:
    """OpenCV's radial-tangential distortion of normalised coordinates (`dist` broadcast against `xy`, same rank)."""
    return jnp.stack(_distorted_xy(xy, dist), axis=-1)


def _apply_intrinsics(xy: Float[Array, "*b 2"], K: Float[Array, "*b 3 3"]) -> Float[Array, "*b 2"]:
    # pixel[..., i] = sum_j K[..., i, j] xy[..., j] + K[..., i, 2], for i, j in {0, 1}
    return jnp.einsum("...ij,...j->...i", K[..., :2, :2], xy) + K[..., :2, 2]


def _remove_intrinsics(pixels: Float[Array, "*b 2"], K: Float[Array, "*b 3 3"]) -> Float[Array, "*b 2"]:
    y = (pixels[..., 1] - K[..., 1, 2]) / K[..., 1, 1]
    x = (pixels[..., 0] - K[..., 0, 2] - K[..., 0, 1] * y) / K[..., 0, 0]
    return jnp.stack([x, y], axis=-1)


def transform_points(cameras: Cameras, points: Float[Array, "*b N 3"]) -> Float[Array, "*b C N 3"]:
    """World points in every camera's coordinates: `x_cam = R @ x + t` (metres)."""
    batch_ndim = points.ndim - 2
    # x_cam[..., c, n, i] = sum_j R[c, i, j] points[..., n, j] + t[c, i]
    return jnp.einsum("cij,...nj->...cni", cameras.R, points) + _per_camera(cameras.t, batch_ndim)


def project(cameras: Cameras,
            points: Float[Array, "*b N 3"]) -> tuple[Float[Array, "*b C N 2"], Float[Array, "*b C N"]]:
    """Project world points into every camera, with lens distortion, as `cv2.projectPoints` does.

    Args:
        cameras: C cameras.
        points: `(*b, N, 3)` world points in metres.

    Returns:
        `pixels (*b, C, N, 2)` (u right, v down) and `depth (*b, C, N)`, the camera z in metres. Points with depth
        <= 0 are behind the camera and their pixels are meaningless; mask them with `depth > 0`. At depth exactly
        0 the division is skipped (as OpenCV does), so values and gradients stay finite.
    """
    batch_ndim = points.ndim - 2
    x_cam = transform_points(cameras, points)
    depth = x_cam[..., 2]
    safe_depth = jnp.where(depth == 0, 1, depth)
    xy = x_cam[..., :2] / safe_depth[..., None]
    xy_distorted = distort_normalized(xy, _per_camera(cameras.dist, batch_ndim))
    return _apply_intrinsics(xy_distorted, _per_camera(cameras.K, batch_ndim)), depth


def project_np(cameras: Cameras, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NumPy (float64) twin of :func:`project` for code outside traced functions (no compilation): the same formulas,
    the same shapes: points `(*b, N, 3)` -> pixels `(*b, C, N, 2)`, depth `(*b, C, N)`."""
    points = np.asarray(points, np.float64)
    batch_ndim = points.ndim - 2
    R, t = np.asarray(cameras.R, np.float64), np.asarray(cameras.t, np.float64)
    K, dist = np.asarray(cameras.K, np.float64), np.asarray(cameras.dist, np.float64)

    def per_camera(array):
        return array.reshape((1,) * batch_ndim + (array.shape[0], 1) + array.shape[1:])

    # x_cam[..., c, n, i] = sum_j R[c, i, j] points[..., n, j] + t[c, i] (a broadcast matmul: NumPy's einsum of this
    # form does not use BLAS and is several times slower)
    x_cam = points[..., None, :, :] @ np.swapaxes(R, 1, 2) + per_camera(t)
    depth = x_cam[..., 2]
    safe_depth = np.where(depth == 0, 1.0, depth)
    xy = x_cam[..., :2] / safe_depth[..., None]
    x_d, y_d = _distorted_xy(xy, per_camera(dist))
    K = per_camera(K)
    pixels = np.stack([K[..., 0, 0] * x_d + K[..., 0, 1] * y_d + K[..., 0, 2],
                       K[..., 1, 0] * x_d + K[..., 1, 1] * y_d + K[..., 1, 2]], axis=-1)
    return pixels, depth


project_jit = jax.jit(project)
"""`project` compiled once (for callers that project JAX arrays outside a traced function; NumPy code uses
:func:`project_np`)."""


@eqx.filter_jit
def undistort_points(cameras: Cameras, pixels: Float[Array, "*b C N 2"], *,
                     num_iterations: int = UNDISTORT_ITERATIONS) -> Float[Array, "*b C N 2"]:
    """Normalised undistorted coordinates `(x/z, y/z)` of observed pixels: the inverse of `project`'s distortion.

    Newton's method on the distortion map, started at the distorted coordinates; jit-able and differentiable.
    Multiply by `K` (no distortion) for undistorted pixels; `(x, y, 1)` is the viewing ray in camera coordinates.

    Args:
        cameras: C cameras.
        pixels: `(*b, C, N, 2)` observed pixels in each camera.

    Returns:
        `(*b, C, N, 2)` normalised coordinates.
    """
    batch_ndim = pixels.ndim - 3
    dist = _per_camera(cameras.dist, batch_ndim)
    target = _remove_intrinsics(pixels, _per_camera(cameras.K, batch_ndim))
    unit_x = jnp.zeros_like(target).at[..., 0].set(1)
    unit_y = jnp.zeros_like(target).at[..., 1].set(1)

    def newton_step(_, xy):
        distort = lambda p: distort_normalized(p, dist)  # noqa: E731
        residual, d_dx = jax.jvp(distort, (xy,), (unit_x,))  # each point depends only on itself: columns of J
        _, d_dy = jax.jvp(distort, (xy,), (unit_y,))
        residual = residual - target
        a, c = d_dx[..., 0], d_dx[..., 1]
        b, d = d_dy[..., 0], d_dy[..., 1]
        det = a * d - b * c
        det = jnp.where(jnp.abs(det) < _SAFE_DET, _SAFE_DET, det)
        step_x = (d * residual[..., 0] - b * residual[..., 1]) / det
        step_y = (a * residual[..., 1] - c * residual[..., 0]) / det
        return xy - jnp.stack([step_x, step_y], axis=-1)

    return jax.lax.fori_loop(0, num_iterations, newton_step, target)


def undistort_pixels_np(K: np.ndarray, dist: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Numpy/OpenCV twin of `undistort_points` for one camera: pixels `(..., 2)` -> normalised coordinates `(..., 2)`.

    `K (3, 3)` (skew honoured), `dist` OpenCV coefficients (4, 5, 8, 12 or 14 of them). Iterates
    `cv2.undistortPoints` to convergence (OpenCV's default stops after 5 iterations).
    """
    import cv2

    pixels = np.asarray(pixels, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    fy, cy, fx, skew, cx = K[1, 1], K[1, 2], K[0, 0], K[0, 1], K[0, 2]
    y = (pixels[..., 1] - cy) / fy
    x = (pixels[..., 0] - cx - skew * y) / fx
    distorted = np.stack([x, y], axis=-1).reshape(-1, 1, 2)
    if distorted.shape[0] == 0:
        return np.zeros(pixels.shape, dtype=np.float64)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    out = cv2.undistortPoints(distorted, np.eye(3), np.asarray(dist, dtype=np.float64).ravel(), criteria=criteria)
    return out.reshape(pixels.shape)
