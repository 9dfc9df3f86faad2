"""Per-frame residuals of the fit: reprojection of model keypoints into every view, robust loss, priors.

The cost is the robust one: residuals sqrt(weight * rho(|e|^2)) e / |e|, whose squares sum to it. The solver
linearises them in IRLS form instead, sqrt(weight * rho'(|e|^2)) e with the robust weight held fixed: the same
gradient, and a Gauss-Newton model that majorises the robust cost (rho is concave), so that Levenberg-Marquardt
takes full steps from a far start. (Differentiating the square-rooted residual itself flattens the model for errors
beyond the robust scale and made LM crawl: 12 iterations reached what 5 now do.) The features are the 55 kinematic
joints, for the temporal smoothness term.
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from smplx_jax.cameras import Cameras, project
from smplx_jax.model import BodyParams, PointModel, pose_points, pose_points_levers, rotation_jacobian
from smplx_jax.model import tables as _tables
from smplx_jax.solvers._levenberg import linearize_by_autodiff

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


def robust_weight(squared: Array, loss: str, scale: float) -> Array:
    """rho'(s), the IRLS weight of a squared error s: 1 (l2), 1 / (1 + u) (Cauchy), 1 / (1 + u)^2 (Geman-McClure),
    u = s / scale^2. Gauss-Newton on sqrt(rho'(s)) e with the weight held fixed is the majorise-minimise step of the
    robust cost (rho is concave in s), and its gradient is the robust cost's own."""
    if loss == "l2":
        return jnp.ones_like(squared)
    u = squared / scale**2
    return 1.0 / (1.0 + u) if loss == "cauchy" else 1.0 / (1.0 + u) ** 2


def model_keypoints(constants: FrameConstants, params: BodyParams) -> tuple[Array, Array]:
    """The K fitted keypoints (K, 3) and the 127 joints of one frame."""
    out = pose_points(constants.points_model, params)
    return _gather(constants, out.joints, out.points), out.joints


def _observed_residuals(points, targets, weights, cameras: Cameras, mode: str, loss: str, scale: float, irls: bool):
    """Robust residuals of points against what was observed of them.

    mode '2d': points (K, 3), targets the detections (C, K, 2) in pixels, weights (C, K) -> (C, K, 2) pixels (a point
    behind or too close to a camera does not count there); mode '3d': points, targets (K, 3), weights (K,) ->
    (K, 3) millimetres. With ``irls`` the residuals take the form the solver linearises, sqrt(w rho'(s)) e with the
    robust weight held fixed (no derivative through it); otherwise sqrt(w rho(s) / s) e, whose squares sum to the
    robust cost.
    """
    if mode == "2d":
        pixels, depth = project(cameras, points)
        error = pixels - targets
        weights = jnp.where(depth > MIN_DEPTH_M, weights, 0.0)
    else:
        error = (points - targets) * SCALE_3D_PX_PER_M
    squared = jnp.sum(error**2, axis=-1)
    if irls:
        factor = jax.lax.stop_gradient(jnp.sqrt(robust_weight(squared, loss, scale)))
    else:
        factor = robust_factor(squared, loss, scale)
    return (jnp.sqrt(weights) * factor)[..., None] * error


def _data_residuals(keypoints, data: FrameData, constants: FrameConstants, mode: str, loss: str, scale: float,
                    irls: bool = False):
    """Robust data residuals of one frame: (C, K, 2) in pixels, or (33, 3) in millimetres in the 3D stage (see
    :func:`_observed_residuals`)."""
    if mode == "2d":
        return _observed_residuals(keypoints, data.pixels, data.weights, constants.cameras, mode, loss, scale, irls)
    return _observed_residuals(keypoints[constants.body_rows], data.target_3d, data.weights_3d, constants.cameras,
                               mode, loss, scale, irls)


def _priors(full, constants: FrameConstants):
    """L2 and smoothed-L1 prior residuals of every per-frame variable (elementwise in ``full``)."""
    l2 = jnp.sqrt(constants.reg_l2) * full
    l1 = jnp.sqrt(constants.reg_l1) * full / jnp.sqrt(jnp.sqrt(full**2 + L1_EPSILON**2) + L1_EPSILON)
    return l2, l1


def _frame_residuals(x, s, data: FrameData, constants: FrameConstants, *, layout: Layout, free: tuple[int, ...],
                     mode: str, loss: str, scale: float, irls: bool = False):
    full = data.base.at[np.asarray(free, dtype=np.int32)].set(x)
    betas = s if s.shape[0] else constants.betas
    params = BodyParams(betas=betas, **layout.unpack(full))
    keypoints, joints = model_keypoints(constants, params)
    data_residuals = _data_residuals(keypoints, data, constants, mode, loss, scale, irls)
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
    residuals: (K, R_k). Returns (K, 3, 3) factors U_k (rows) and (K, 3) residuals r' with U^T U = D^T D + eps I
    and U^T r' = D^T r: U is the transposed Cholesky factor (closed form for 3 x 3), and eps, a few units of
    roundoff relative to the trace, keeps keypoints seen by one view (rank 2) or none (zero) well defined.
    """
    h = jnp.sum(jacobian_rows[..., :, None] * jacobian_rows[..., None, :], axis=1)  # (K, 3, 3)
    g = jnp.sum(jacobian_rows * residuals[..., None], axis=1)  # (K, 3)
    eps = 10.0 * jnp.finfo(h.dtype).eps
    ridge = eps * (h[:, 0, 0] + h[:, 1, 1] + h[:, 2, 2]) + jnp.finfo(h.dtype).tiny ** 0.5
    h = h + ridge[:, None, None] * jnp.eye(3, dtype=h.dtype)[None]

    def root(value):
        return jnp.sqrt(jnp.maximum(value, ridge))

    l11 = root(h[:, 0, 0])
    l21, l31 = h[:, 1, 0] / l11, h[:, 2, 0] / l11
    l22 = root(h[:, 1, 1] - l21**2)
    l32 = (h[:, 2, 1] - l31 * l21) / l22
    l33 = root(h[:, 2, 2] - l31**2 - l32**2)
    y1 = g[:, 0] / l11
    y2 = (g[:, 1] - l21 * y1) / l22
    y3 = (g[:, 2] - l31 * y1 - l32 * y2) / l33
    zero = jnp.zeros_like(l11)
    factor = jnp.stack([jnp.stack([l11, l21, l31], -1), jnp.stack([zero, l22, l32], -1),
                        jnp.stack([zero, zero, l33], -1)], axis=1)
    return factor, jnp.stack([y1, y2, y3], axis=-1)


def _variable_runs(layout: Layout, free: tuple[int, ...]) -> tuple[tuple, ...]:
    """How the solved per-frame variables move the points, as runs of consecutive variables (static):
    ('pose', a, b) the full-pose coordinates a..b one to one; ('transl', a, b) translation axes a..b (the identity);
    ('pca', side, a, b) hand PCA coefficients a..b of a side (through its components); ('none', a, b) variables
    whose derivative is added elsewhere (expression)."""
    first_joint = {"global_orient": 0, "body_pose": 1, "jaw_pose": _tables.JOINT_INDEX["jaw"],
                   "leye_pose": _tables.JOINT_INDEX["left_eye_smplhf"],
                   "reye_pose": _tables.JOINT_INDEX["right_eye_smplhf"],
                   "left_hand_pose": _tables.LEFT_HAND_JOINTS[0], "right_hand_pose": _tables.RIGHT_HAND_JOINTS[0]}
    pose_start = {name: 3 * joint for name, joint in first_joint.items()}
    offsets = layout.offsets()
    pca = {name: len(shape) == 1 for name, shape in layout.fields if name.endswith("hand_pose")}
    targets = []
    for column in free:
        name = next(n for n, sl in offsets.items() if sl.start <= column < sl.stop)
        k = column - offsets[name].start
        if name == "transl":
            targets.append(("transl", k))
        elif name == "expression":
            targets.append(("none", k))
        elif pca.get(name, False):
            targets.append(("pca", name.startswith("right"), k))
        else:
            targets.append(("pose", pose_start[name] + k))
    return _merge_runs(targets)


def _merge_runs(targets: list[tuple]) -> tuple[tuple, ...]:
    """Merge consecutive targets of one kind with consecutive indices into (kind, [side,] start, stop) runs."""
    runs: list[list] = []
    for target in targets:
        kind, key, index = target[0], target[1:-1], target[-1]
        if runs and runs[-1][0] == kind and tuple(runs[-1][1:-2]) == key and runs[-1][-1] == index:
            runs[-1][-1] = index + 1
        else:
            runs.append([kind, *key, index, index + 1])
    return tuple(tuple(run) for run in runs)


def _variable_jacobian(d_pose: Float[Array, "N 3 55 3"], points_model: PointModel,
                       runs: tuple[tuple, ...]) -> Float[Array, "N 3 P"]:
    """From derivatives with respect to the 55 joint rotations to the solved per-frame variables, run by run
    (slices and one small product per PCA hand; see :func:`_variable_runs`)."""
    d = d_pose.reshape(d_pose.shape[:2] + (-1,))  # (N, 3, 165)
    pieces = []
    for run in runs:
        kind, start, stop = run[0], run[-2], run[-1]
        if kind == "pose":
            pieces.append(d[..., start:stop])
        elif kind == "transl":
            pieces.append(jnp.broadcast_to(jnp.eye(3, dtype=d.dtype)[:, start:stop], d.shape[:2] + (stop - start,)))
        elif kind == "none":
            pieces.append(jnp.zeros(d.shape[:2] + (stop - start,), d.dtype))
        else:
            right = run[1]
            components = points_model.hand_components_right if right else points_model.hand_components_left
            first = 3 * (_tables.RIGHT_HAND_JOINTS[0] if right else _tables.LEFT_HAND_JOINTS[0])
            hand = slice(first, first + 3 * _tables.NUM_HAND_JOINTS)
            pieces.append(jnp.einsum("nia,ha->nih", d[..., hand], components[start:stop]))
    return jnp.concatenate(pieces, axis=-1)


def _frame_linearize(x, s, data: FrameData, constants: FrameConstants, *, layout: Layout, free: tuple[int, ...],
                     mode: str, loss: str, scale: float):
    """Residuals and Jacobians of one frame, analytically through the kinematic tree (see ``_jacobian``).

    Returns r (R,), g (G,), jx (R, P), js (R, S), gx (G, P), gs (G, S), and the diagonal Gauss-Newton terms of
    the priors: h_diag (P,), g_diag (P,), hs_diag (S,), gs_diag (S,). The data rows are in IRLS form (robust
    weights held fixed) and compressed to three per keypoint (same normal equations).
    """
    free_index = np.asarray(free, dtype=np.int32)
    full = data.base.at[free_index].set(x)
    betas = s if s.shape[0] else constants.betas
    params = BodyParams(betas=betas, **layout.unpack(full))
    joints, points, joint_levers, point_levers, axes = pose_points_levers(constants.points_model, params)
    keypoints = _gather(constants, joints, points)
    keypoint_levers = _gather(constants, joint_levers, point_levers)  # (K, 55, 3): levers combine linearly
    if mode == "3d":  # only the body landmarks have 3D targets
        keypoints, keypoint_levers = keypoints[constants.body_rows], keypoint_levers[constants.body_rows]
    num_keypoints = keypoints.shape[0]
    runs = _variable_runs(layout, free)
    d_keypoints = _variable_jacobian(rotation_jacobian(keypoint_levers, axes), constants.points_model, runs)
    d_features = _variable_jacobian(rotation_jacobian(joint_levers[:NUM_SMOOTHED_JOINTS], axes),
                                    constants.points_model, runs)  # (K, 3, P) and (55, 3, P)

    # shape and expression (linear in the rest pose, posed nonlinearly): forward-mode over their coefficients, and
    # only over those that are solved for
    num_shared = s.shape[0]
    offsets = layout.offsets()
    expression_free = [i for i, column in enumerate(free) if offsets["expression"].start <= column
                       < offsets["expression"].stop]
    d_keypoints_s = jnp.zeros((num_keypoints, 3, num_shared), x.dtype)
    d_features_s = jnp.zeros((NUM_SMOOTHED_JOINTS, 3, num_shared), x.dtype)
    if num_shared or expression_free:
        def coefficient_points(coefficients):
            shaped = BodyParams(**{**params.as_dict(), "betas": coefficients[: betas.shape[0]],
                                   "expression": coefficients[betas.shape[0]:]})
            out = pose_points(constants.points_model, shaped)
            selected = _gather(constants, out.joints, out.points)
            if mode == "3d":
                selected = selected[constants.body_rows]
            return selected, out.joints[:NUM_SMOOTHED_JOINTS]

        coefficients = jnp.concatenate([betas, params.expression])
        chosen = list(range(num_shared)) + [betas.shape[0] + i for i in range(len(expression_free))]
        _, push = jax.linearize(coefficient_points, coefficients)
        directions = jnp.eye(coefficients.shape[0], dtype=x.dtype)[:, np.asarray(chosen, np.int32)]
        dk, df = jax.vmap(push, in_axes=1, out_axes=-1)(directions)
        d_keypoints_s, d_features_s = dk[..., :num_shared], df[..., :num_shared]
        if expression_free:
            columns = np.asarray(expression_free, np.int32)
            d_keypoints = d_keypoints.at[..., columns].add(dk[..., num_shared:])
            d_features = d_features.at[..., columns].add(df[..., num_shared:])

    # one keypoint's residuals depend on it alone: (C, 2) in 2D, (3,) in 3D
    if mode == "2d":
        def point_residuals(point, target, weight):
            return _observed_residuals(point[None], target[:, None], weight[:, None], constants.cameras, mode, loss,
                                       scale, True)[:, 0]

        axes_in = (0, 1, 1)
        targets = (data.pixels, data.weights)
    else:
        def point_residuals(point, target, weight):
            return _observed_residuals(point[None], target[None], weight[None], constants.cameras, mode, loss, scale,
                                       True)[0]

        axes_in = (0, 0, 0)
        targets = (data.target_3d, data.weights_3d)
    values = jax.vmap(point_residuals, in_axes=axes_in)(keypoints, *targets).reshape(num_keypoints, -1)
    rows = jax.vmap(jax.jacfwd(point_residuals), in_axes=axes_in)(keypoints, *targets)
    factor, reduced = _compress(rows.reshape(num_keypoints, -1, 3), values)
    # (K, 3 rows, 3) x (K, 3, P): products and a sum over the small axis, which XLA fuses
    jx = jnp.sum(factor[..., None] * d_keypoints[:, None], axis=2).reshape(3 * num_keypoints, -1)
    js = jnp.sum(factor[..., None] * d_keypoints_s[:, None], axis=2).reshape(3 * num_keypoints, num_shared)
    r = reduced.reshape(-1)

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
    gx = d_features.reshape(3 * NUM_SMOOTHED_JOINTS, -1)
    gs = d_features_s.reshape(3 * NUM_SMOOTHED_JOINTS, num_shared)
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
        """Residuals in IRLS form and their Jacobians (analytic, or forward-mode automatic differentiation)."""
        if self.analytic:
            return _frame_linearize(x, s, data, constants, **self._options())
        irls = functools.partial(_frame_residuals, irls=True, **self._options())
        return linearize_by_autodiff(irls, x, s, data, constants)


@functools.lru_cache(maxsize=64)
def frame_function(layout: Layout, free: tuple[int, ...], mode: str, loss: str, scale: float, analytic: bool = True):
    """The solver's per-frame function for this layout and stage (cached: the same object keeps jit's cache warm)."""
    return ResidualFunction(layout, free, mode, loss, scale, analytic)
