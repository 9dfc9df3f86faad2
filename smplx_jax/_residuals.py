"""Per-frame residuals of the fit: reprojection of model keypoints into every view, robust loss, priors.

The residuals are square-rooted robust costs (|r|^2 = weight * rho(|e|^2)), so that a plain Gauss-Newton solver
minimises the robust cost; the features are the 55 kinematic joints, for the temporal smoothness term.
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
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
    pose_column: Int[Array, "P"]
    """For each per-frame variable, the full-pose coordinate (of 55 x 3) it moves one to one, or 165 (none)."""
    hand_columns: Int[Array, "2 H"]
    """Per-frame variables of the left and right hand pose (H = 45, or the PCA count)."""
    hand_components: Float[Array, "2 H 45"]
    """d(hand axis-angles)/d(hand variables): the identity, or the PCA components."""
    hand_pca: bool = eqx.field(static=True)
    transl_columns: Int[Array, "3"]
    """Columns of the translation among the per-frame variables."""
    expression_columns: Int[Array, "E"]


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
    return _gather(constants, out.joints, out.points), out.joints


def _data_residuals(keypoints, data: FrameData, constants: FrameConstants, mode: str, loss: str, scale: float):
    """Robust data residuals of one frame: (C, K, 2) in pixels, or (33, 3) in millimetres in the 3D stage."""
    if mode == "2d":
        pixels, depth = project(constants.cameras, keypoints)
        error = pixels - data.pixels
        weights = jnp.where(depth > MIN_DEPTH_M, data.weights, 0.0)
    else:
        error = (keypoints[constants.body_rows] - data.target_3d) * SCALE_3D_PX_PER_M
        weights = data.weights_3d
    factor = robust_factor(jnp.sum(error**2, axis=-1), loss, scale)
    return (jnp.sqrt(weights) * factor)[..., None] * error


def _priors(full, constants: FrameConstants):
    """L2 and smoothed-L1 prior residuals of every per-frame variable (elementwise in ``full``)."""
    l2 = jnp.sqrt(constants.reg_l2) * full
    l1 = jnp.sqrt(constants.reg_l1) * full / jnp.sqrt(jnp.sqrt(full**2 + L1_EPSILON**2) + L1_EPSILON)
    return l2, l1


def _frame_residuals(x, s, data: FrameData, constants: FrameConstants, *, layout: Layout, free: tuple[int, ...],
                     mode: str, loss: str, scale: float):
    full = data.base.at[np.asarray(free, dtype=np.int32)].set(x)
    betas = s if s.shape[0] else constants.betas
    params = BodyParams(betas=betas, **layout.unpack(full))
    keypoints, joints = model_keypoints(constants, params)
    data_residuals = _data_residuals(keypoints, data, constants, mode, loss, scale)
    l2, l1 = _priors(full, constants)
    parts = [data_residuals.ravel(), l2, l1]
    if s.shape[0]:
        parts.append(jnp.sqrt(constants.betas_reg) * s)
    return jnp.concatenate(parts), joints[:NUM_SMOOTHED_JOINTS].ravel()


def _gather(constants: FrameConstants, joints, points):
    """The K keypoints from (joints (127, ...), points (M, ...)): joint rows or barycentric combinations."""
    corners = points[constants.point_rows]  # (K, 3 corners, ...)
    from_points = jnp.einsum("ki...,ki->k...", corners, constants.point_weights)
    mask = constants.is_joint.reshape((-1,) + (1,) * (joints.ndim - 1))
    return jnp.where(mask, joints[constants.joint_index], from_points)


def _compress(jacobian_rows, residuals):
    """Per keypoint, replace its residual rows by 3 rows with the same J^T J and J^T r.

    jacobian_rows: (K, R_k, 3) derivatives of keypoint k's residuals with respect to its 3D position;
    residuals: (K, R_k). Returns (K, 3, 3) factors L_k (rows) and (K, 3) residuals, with L^T L = D^T D and
    L^T r' = D^T r.
    """
    h = jnp.einsum("kra,krb->kab", jacobian_rows, jacobian_rows)
    g = jnp.einsum("kra,kr->ka", jacobian_rows, residuals)
    eigenvalues, vectors = jnp.linalg.eigh(h)
    eigenvalues = jnp.maximum(eigenvalues, 0.0)
    keep = eigenvalues > 1e-9 * (jnp.max(eigenvalues, axis=-1, keepdims=True) + 1e-30)
    root = jnp.sqrt(eigenvalues)
    factor = root[..., :, None] * jnp.swapaxes(vectors, -1, -2)  # diag(sqrt(l)) Q^T
    projected = jnp.einsum("kab,ka->kb", vectors, g)  # Q^T g
    reduced = jnp.where(keep, projected / jnp.where(keep, root, 1.0), 0.0)
    return factor, reduced


def _to_variables(d_pose: Float[Array, "... 165"], constants: FrameConstants) -> Float[Array, "... P"]:
    """Chain a derivative with respect to the full pose to the per-frame variables."""
    padded = jnp.concatenate([d_pose, jnp.zeros(d_pose.shape[:-1] + (1,), d_pose.dtype)], axis=-1)
    out = padded[..., constants.pose_column]
    if constants.hand_pca:
        for side, first in ((0, 75), (1, 120)):
            hand = jnp.einsum("...a,ha->...h", d_pose[..., first : first + 45], constants.hand_components[side])
            out = out.at[..., constants.hand_columns[side]].set(hand)
    return out


def _frame_linearize(x, s, data: FrameData, constants: FrameConstants, *, layout: Layout, free: tuple[int, ...],
                     mode: str, loss: str, scale: float):
    """Residuals and Jacobians of one frame, analytically through the kinematic tree (see ``_jacobian``).

    Returns r (R,), g (G,), jx (R, P), js (R, S), gx (G, P), gs (G, S), and the diagonal Gauss-Newton terms of
    the priors: h_diag (P,), g_diag (P,), hs_diag (S,), gs_diag (S,). The data rows are compressed to three per
    keypoint (same normal equations).
    """
    from smplx_jax._jacobian import pose_points_jacobian
    from smplx_jax._lbs import pose_points

    free_index = np.asarray(free, dtype=np.int32)
    full = data.base.at[free_index].set(x)
    betas = s if s.shape[0] else constants.betas
    params = BodyParams(betas=betas, **layout.unpack(full))
    joints, points, d_joints, d_points = pose_points_jacobian(constants.points_model, params)
    num_joints = d_joints.shape[2]
    # d/d(per-frame variables): pose coordinates one to one (hands through their PCA components), translation the
    # identity, expression by JVPs
    d_joints = _to_variables(d_joints.reshape(d_joints.shape[:2] + (num_joints * 3,)), constants)
    d_points = _to_variables(d_points.reshape(d_points.shape[:2] + (num_joints * 3,)), constants)
    eye = jnp.eye(3, dtype=x.dtype)
    d_joints = d_joints.at[:, :, constants.transl_columns].add(eye)
    d_points = d_points.at[:, :, constants.transl_columns].add(eye)
    num_expression = constants.expression_columns.shape[0]
    num_shared = s.shape[0]

    def shape_part(coefficients):
        shaped = BodyParams(**{**params.as_dict(), "betas": coefficients[: betas.shape[0]],
                               "expression": coefficients[betas.shape[0]:]})
        out = pose_points(constants.points_model, shaped)
        return out.joints, out.points

    coefficients = jnp.concatenate([betas, params.expression])
    _, push = jax.linearize(shape_part, coefficients)
    dj_coef, dp_coef = jax.vmap(push, in_axes=1, out_axes=-1)(jnp.eye(coefficients.shape[0], dtype=x.dtype))
    if num_expression:
        d_joints = d_joints.at[:, :, constants.expression_columns].add(dj_coef[..., betas.shape[0]:])
        d_points = d_points.at[:, :, constants.expression_columns].add(dp_coef[..., betas.shape[0]:])
    d_joints_s = dj_coef[..., : betas.shape[0]] if num_shared else jnp.zeros(joints.shape + (0,), x.dtype)
    d_points_s = dp_coef[..., : betas.shape[0]] if num_shared else jnp.zeros(points.shape + (0,), x.dtype)

    keypoints = _gather(constants, joints, points)
    d_keypoints = _gather(constants, d_joints, d_points)[..., free_index]  # (K, 3, P)
    d_keypoints_s = _gather(constants, d_joints_s, d_points_s)  # (K, 3, S)

    residuals = _data_residuals(keypoints, data, constants, mode, loss, scale)
    if mode == "2d":
        # (C, K, 2) residuals; keypoint k's depend on it alone
        def point_residuals(point, pixels, weights):
            pix, depth = project(constants.cameras, point[None])
            error = pix[:, 0] - pixels
            w = jnp.where(depth[:, 0] > MIN_DEPTH_M, weights, 0.0)
            factor = robust_factor(jnp.sum(error**2, axis=-1), loss, scale)
            return (jnp.sqrt(w) * factor)[:, None] * error  # (C, 2)

        jac = jax.vmap(jax.jacfwd(point_residuals), in_axes=(0, 1, 1))(keypoints, data.pixels, data.weights)
        rows = jac.reshape(jac.shape[0], -1, 3)  # (K, 2C, 3)
        values = jnp.swapaxes(residuals, 0, 1).reshape(keypoints.shape[0], -1)
        factor, reduced = _compress(rows, values)
        rows_total = 3 * keypoints.shape[0]
        jx = jnp.einsum("kra,kap->krp", factor, d_keypoints).reshape(rows_total, d_keypoints.shape[-1])
        js = jnp.einsum("kra,kas->krs", factor, d_keypoints_s).reshape(rows_total, num_shared)
        r = reduced.reshape(-1)
    else:
        body = constants.body_rows

        def point_residuals(point, target, weight):
            error = (point - target) * SCALE_3D_PX_PER_M
            factor = robust_factor(jnp.sum(error**2), loss, scale)
            return jnp.sqrt(weight) * factor * error

        jac = jax.vmap(jax.jacfwd(point_residuals))(keypoints[body], data.target_3d, data.weights_3d)  # (33, 3, 3)
        r = residuals.reshape(-1)
        rows_total = 3 * body.shape[0]
        jx = jnp.einsum("kra,kap->krp", jac, d_keypoints[body]).reshape(rows_total, d_keypoints.shape[-1])
        js = jnp.einsum("kra,kas->krs", jac, d_keypoints_s[body]).reshape(rows_total, num_shared)

    # priors: elementwise, so their Jacobian is diagonal
    (l2, l1), (dl2, dl1) = jax.jvp(lambda v: _priors(v, constants), (full,), (jnp.ones_like(full),))
    h_diag = (dl2**2 + dl1**2)[free_index]
    g_diag = (dl2 * l2 + dl1 * l1)[free_index]
    if num_shared:
        root = jnp.sqrt(constants.betas_reg)
        hs_diag, gs_diag = root**2, root**2 * s
    else:
        hs_diag = gs_diag = jnp.zeros((0,), x.dtype)
    features = joints[:NUM_SMOOTHED_JOINTS].ravel()
    gx = d_joints[:NUM_SMOOTHED_JOINTS][..., free_index].reshape(-1, free_index.shape[0])
    gs = d_joints_s[:NUM_SMOOTHED_JOINTS].reshape(3 * NUM_SMOOTHED_JOINTS, num_shared)
    return r, features, jx, js, gx, gs, h_diag, g_diag, hs_diag, gs_diag


@dataclasses.dataclass(frozen=True)
class ResidualFunction:
    """The solver's per-frame function for one layout and stage: residuals, features and (when the model has no
    pose correctives) analytic Jacobians. Hashable, so that jit caches compiled solves."""

    layout: Layout
    free: tuple[int, ...]
    mode: str
    loss: str
    scale: float
    analytic: bool = True

    def _options(self):
        return dict(layout=self.layout, free=self.free, mode=self.mode, loss=self.loss, scale=self.scale)

    def __call__(self, x, s, data, constants):
        return _frame_residuals(x, s, data, constants, **self._options())

    def linearize(self, x, s, data, constants):
        return _frame_linearize(x, s, data, constants, **self._options())


@functools.lru_cache(maxsize=64)
def frame_function(layout: Layout, free: tuple[int, ...], mode: str, loss: str, scale: float, analytic: bool = True):
    """The solver's per-frame function for this layout and stage (cached: the same object keeps jit's cache warm)."""
    return ResidualFunction(layout, free, mode, loss, scale, analytic)
