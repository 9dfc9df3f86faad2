"""Per-frame residuals of the fit: reprojection of model keypoints into every view, robust loss, priors.

The residuals are square-rooted robust costs (|r|^2 = weight * rho(|e|^2)), so that a plain Gauss-Newton solver
minimises the robust cost; the features are the 55 kinematic joints, for the temporal smoothness term.
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from smplx_jax._cameras import Cameras, project
from smplx_jax._lbs import PointModel, pose_points
from smplx_jax._params import BodyParams

SCALE_3D_PX_PER_M = 1000.0
"""3D residuals (the staged start against triangulated points) are in millimetres, comparable to pixels."""
MIN_DEPTH_M = 0.05
"""Model keypoints closer to a camera than this (or behind it) do not count in that view."""
L1_EPSILON = 1e-3
"""Smoothing of |x| in the L1 prior: sqrt(x^2 + eps^2) - eps."""
NUM_SMOOTHED_JOINTS = 55


@dataclasses.dataclass(frozen=True)
class Layout:
    """Order of the per-frame variables in the solver's vector: (field name, shape) pairs."""

    fields: tuple[tuple[str, tuple[int, ...]], ...]

    @property
    def size(self) -> int:
        return sum(int(np.prod(shape)) for _, shape in self.fields)

    def offsets(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, shape in self.fields:
            size = int(np.prod(shape))
            out[name] = slice(start, start + size)
            start += size
        return out

    def pack(self, values: dict[str, np.ndarray], batch: tuple[int, ...]) -> np.ndarray:
        return np.concatenate([np.reshape(values[name], batch + (-1,)) for name, _ in self.fields], axis=-1)

    def unpack(self, vector: Array) -> dict[str, Array]:
        batch = vector.shape[:-1]
        return {name: vector[..., s].reshape(batch + shape) for (name, shape), s in
                zip(self.fields, self.offsets().values())}


class FrameConstants(eqx.Module):
    """What every frame's residual shares: the model's keypoint part, the cameras, the keypoint table, priors."""

    points_model: PointModel
    cameras: Cameras
    joint_index: Int[Array, "K"]
    """Joint (of the 127) of each keypoint, for joint-type keypoints."""
    point_rows: Int[Array, "K 3"]
    """Rows in the points model's chosen vertices of each keypoint's triangle, for barycentric keypoints."""
    point_weights: Float[Array, "K 3"]
    is_joint: Array
    body_rows: Int[Array, "33"]
    """Position of the 33 body landmarks among the K keypoints (3D stage)."""
    reg_l2: Float[Array, "P"]
    reg_l1: Float[Array, "P"]
    betas: Float[Array, "B"]
    """Betas when they are not solved for."""
    betas_reg: Float[Array, "B"]


class FrameData(eqx.Module):
    """One frame's observations (a leading F axis when batched)."""

    base: Float[Array, "P"]
    """All per-frame variables; the solved ones are overwritten by the solver's vector."""
    pixels: Float[Array, "C K 2"]
    weights: Float[Array, "C K"]
    """Per view and keypoint: part weight x keypoint weight x confidence / number of views that see it."""
    target_3d: Float[Array, "33 3"]
    weights_3d: Float[Array, "33"]


def robust_factor(squared: Array, loss: str, scale: float) -> Array:
    """sqrt(rho(s) / s) so that |factor * e|^2 = rho(|e|^2); smooth at s = 0 (Taylor branch)."""
    if loss == "l2":
        return jnp.ones_like(squared)
    u = squared / scale**2
    if loss == "geman_mcclure":
        return jnp.sqrt(1.0 / (1.0 + u))
    small = u < 1e-4
    safe = jnp.where(small, 1.0, u)
    ratio = jnp.where(small, 1.0 - u / 2.0 + u * u / 3.0, jnp.log1p(safe) / safe)
    return jnp.sqrt(ratio)


def model_keypoints(constants: FrameConstants, params: BodyParams) -> tuple[Array, Array]:
    """The K fitted keypoints (K, 3) and the 127 joints of one frame."""
    out = pose_points(constants.points_model, params)
    corners = out.points[constants.point_rows]  # (K, 3 corners, 3)
    from_points = jnp.einsum("kic,ki->kc", corners, constants.point_weights)
    keypoints = jnp.where(constants.is_joint[:, None], out.joints[constants.joint_index], from_points)
    return keypoints, out.joints


def _frame_residuals(x, s, data: FrameData, constants: FrameConstants, *, layout: Layout, free: tuple[int, ...],
                     mode: str, loss: str, scale: float):
    full = data.base.at[np.asarray(free, dtype=np.int32)].set(x)
    betas = s if s.shape[0] else constants.betas
    params = BodyParams(betas=betas, **layout.unpack(full))
    keypoints, joints = model_keypoints(constants, params)
    if mode == "2d":
        pixels, depth = project(constants.cameras, keypoints)
        error = pixels - data.pixels
        weights = jnp.where(depth > MIN_DEPTH_M, data.weights, 0.0)
    else:
        error = (keypoints[constants.body_rows] - data.target_3d) * SCALE_3D_PX_PER_M
        weights = data.weights_3d
    factor = robust_factor(jnp.sum(error**2, axis=-1), loss, scale)
    data_residuals = (jnp.sqrt(weights) * factor)[..., None] * error
    l2 = jnp.sqrt(constants.reg_l2) * full
    l1 = jnp.sqrt(constants.reg_l1) * full / jnp.sqrt(jnp.sqrt(full**2 + L1_EPSILON**2) + L1_EPSILON)
    parts = [data_residuals.ravel(), l2, l1]
    if s.shape[0]:
        parts.append(jnp.sqrt(constants.betas_reg) * s)
    return jnp.concatenate(parts), joints[:NUM_SMOOTHED_JOINTS].ravel()


@functools.lru_cache(maxsize=64)
def frame_function(layout: Layout, free: tuple[int, ...], mode: str, loss: str, scale: float):
    """The solver's per-frame function for this layout and stage (cached: the same object keeps jit's cache warm)."""
    return functools.partial(_frame_residuals, layout=layout, free=free, mode=mode, loss=loss, scale=scale)
