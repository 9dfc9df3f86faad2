"""Rotations: axis-angle to matrix (Rodrigues) and back, safe at zero angle and at pi."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

SMALL_ANGLE_SQUARED = 1e-8
"""Below this squared angle (rad^2) Rodrigues' coefficients use their Taylor series."""


def skew(v: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3 3"]:
    """The cross-product matrix [v]x, so that skew(v) @ u == cross(v, u)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = jnp.zeros_like(x)
    return jnp.stack(
        [
            jnp.stack([zero, -z, y], axis=-1),
            jnp.stack([z, zero, -x], axis=-1),
            jnp.stack([-y, x, zero], axis=-1),
        ],
        axis=-2,
    )


def rodrigues(axis_angle: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3 3"]:
    """Rotation matrix of an axis-angle vector: R = I + sin(t)/t K + (1 - cos(t))/t^2 K^2, K = [r]x, t = |r|.

    Differentiable everywhere: near t = 0 the coefficients switch to their Taylor series, and the angle is taken
    from a safe value inside `where` so that no NaN reaches the gradient.
    """
    theta_sq = jnp.sum(axis_angle**2, axis=-1)
    small = theta_sq < SMALL_ANGLE_SQUARED
    safe_sq = jnp.where(small, 1.0, theta_sq)
    theta = jnp.sqrt(safe_sq)
    a = jnp.where(small, 1.0 - theta_sq / 6.0, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5 - theta_sq / 24.0, (1.0 - jnp.cos(theta)) / safe_sq)
    k = skew(axis_angle)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=axis_angle.dtype), k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def matrix_to_axis_angle(matrix: Float[Array, "*batch 3 3"]) -> Float[Array, "*batch 3"]:
    """Axis-angle vector of a rotation matrix (angle in [0, pi]); robust near 0 and pi via the quaternion route."""
    quaternion = matrix_to_quaternion(matrix)
    w, xyz = quaternion[..., 0], quaternion[..., 1:]
    # Keep w >= 0 so that the angle lies in [0, pi].
    sign = jnp.where(w < 0, -1.0, 1.0)
    w, xyz = w * sign, xyz * sign[..., None]
    norm_sq = jnp.sum(xyz**2, axis=-1)
    small = norm_sq < SMALL_ANGLE_SQUARED
    norm = jnp.sqrt(jnp.where(small, 1.0, norm_sq))
    angle = 2.0 * jnp.arctan2(norm, w)
    scale = jnp.where(small, 2.0 / jnp.maximum(w, 1e-12), angle / norm)
    return xyz * scale[..., None]


def matrix_to_quaternion(matrix: Float[Array, "*batch 3 3"]) -> Float[Array, "*batch 4"]:
    """Unit quaternion (w, x, y, z) of a rotation matrix, choosing the best-conditioned of the four formulas."""
    m = matrix
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    candidates = jnp.stack(
        [
            jnp.stack([1.0 + trace, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            jnp.stack([m[..., 2, 1] - m[..., 1, 2], 1.0 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
            jnp.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1.0 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 1, 2] + m[..., 2, 1]], -1),
            jnp.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1.0 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1),
        ],
        axis=-2,
    )
    diagonal = jnp.stack([trace, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], axis=-1)
    best = jnp.argmax(diagonal, axis=-1)
    chosen = jnp.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    return chosen / jnp.linalg.norm(chosen, axis=-1, keepdims=True)
