"""Analytic Jacobians of the keypoints-only forward pass with respect to the joint rotations.

A change d of joint j's axis-angle w_j turns everything below j about the posed joint p_j by the world-frame
angle phi = M_j d, with M_j = R^world_j J_r(w_j) (J_r the right Jacobian of the exponential map). A point y carried
by a bone below j then moves by phi x (y - p_j). A skinned vertex x = sum_b w_b A_b x_rest moves by
phi x sum_{b below j} w_b (A_b x_rest - p_j). Pose-corrective blend shapes are not differentiated here (the caller
falls back to automatic differentiation when a model has them).

For one frame (no batch axes); vmap over frames.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from smplx_jax.model._lbs import PointModel, _landmarks, blend_shapes, full_pose, rigid_transforms
from smplx_jax.model._params import BodyParams
from smplx_jax.model._rotation import rodrigues, skew

SMALL_ANGLE_SQUARED = 1e-8


def ancestors_inclusive(parents: tuple[int, ...]) -> np.ndarray:
    """(J, J) table: [b, j] is 1 when j is b or an ancestor of b."""
    table = np.eye(len(parents))
    for b in range(len(parents)):
        j = parents[b]
        while j >= 0:
            table[b, j] = 1.0
            j = parents[j]
    return table


def right_jacobian(axis_angle: Float[Array, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """J_r(w) with exp(w + d) ~ exp(w) exp(J_r(w) d): I - (1 - cos t)/t^2 K + (t - sin t)/t^3 K^2, K = [w]x."""
    theta_sq = jnp.sum(axis_angle**2, axis=-1)
    small = theta_sq < SMALL_ANGLE_SQUARED
    safe_sq = jnp.where(small, 1.0, theta_sq)
    theta = jnp.sqrt(safe_sq)
    a = jnp.where(small, 0.5 - theta_sq / 24.0, (1.0 - jnp.cos(theta)) / safe_sq)
    b = jnp.where(small, 1.0 / 6.0 - theta_sq / 120.0, (theta - jnp.sin(theta)) / (safe_sq * theta))
    k = skew(axis_angle)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=axis_angle.dtype), k.shape)
    return eye - a[..., None, None] * k + b[..., None, None] * (k @ k)


def rotation_jacobian(levers: Float[Array, "*k J 3"], axes: Float[Array, "J 3 3"]) -> Float[Array, "*k 3 J 3"]:
    """d y / d w from the levers y - p_j of points and the joints' world axes M_j (module docstring).

    d[..., a, j, c] = (M_j[:, c] x lever[..., j, :])_a, written out as products (no small contractions, so that
    XLA fuses it into one loop).
    """
    plus1, plus2 = np.array([1, 2, 0]), np.array([2, 0, 1])
    # (3 a, J, 3 c): rows a+1 and a+2 of each M_j
    m1 = jnp.swapaxes(axes[:, plus1, :], 0, 1)
    m2 = jnp.swapaxes(axes[:, plus2, :], 0, 1)
    # (*k, 3 a, J, 1): components a+2 and a+1 of each lever
    l2 = jnp.swapaxes(levers[..., plus2], -1, -2)[..., None]
    l1 = jnp.swapaxes(levers[..., plus1], -1, -2)[..., None]
    lead = (1,) * (levers.ndim - 2)
    return m1.reshape(lead + m1.shape) * l2 - m2.reshape(lead + m2.shape) * l1


def pose_points_levers(points_model: PointModel, params: BodyParams):
    """Keypoints-only forward pass of one frame, with what its rotation Jacobian is made of.

    Returns:
        joints (127, 3) and points (M, 3) as :func:`pose_points`; joint_levers (127, 55, 3) and point_levers
        (M, 55, 3), the levers (y - p_j, weighted by the skinning weight that joint j moves) of each output point
        about each joint; axes (55, 3, 3), the world axes M_j. :func:`rotation_jacobian` turns levers and axes
        into derivatives; levers combine linearly, so barycentric points take the combination of their corners';
        world_r (55, 3, 3), the joints' world rotations.
    """
    parents = points_model.parents
    num_joints = len(parents)
    coefficients = jnp.concatenate([params.betas, params.expression], axis=-1)
    rest_joints = points_model.joint_template + jnp.einsum("k,jck->jc", coefficients, points_model.joint_dirs)
    v_shaped = points_model.v_template + blend_shapes(coefficients, points_model.dirs)
    pose = full_pose(points_model, params)  # (55, 3)
    rotations = rodrigues(pose)
    joints, world_r, skin_t = rigid_transforms(rotations, rest_joints, parents)
    # bone-transformed copies of each vertex, one per bone that weighs on it: (N, W, 3)
    bone_r = world_r[points_model.weight_joints]
    bone_t = skin_t[points_model.weight_joints]
    carried = jnp.sum(bone_r * v_shaped[:, None, None, :], axis=-1) + bone_t
    weights = points_model.weight_values
    vertices = jnp.sum(weights[..., None] * carried, axis=1)
    ancestors = ancestors_inclusive(parents)
    # which joints move each bone copy, times its weight: (N, W, 55)
    moving = jnp.asarray(ancestors, weights.dtype)[points_model.weight_joints] * weights[..., None]
    below = jnp.sum(moving[..., None] * carried[:, :, None, :], axis=1)  # (N, 55, 3) weighted copies below joint j
    lever = below - jnp.sum(moving, axis=1)[..., None] * joints[None]
    axes = world_r @ right_jacobian(pose)  # M_j (55, 3, 3)
    # kinematic joints: p_k moves with the rotations of its strict ancestors
    strict = jnp.asarray(ancestors - np.eye(num_joints), weights.dtype)  # [k, j]
    joint_lever = (joints[:, None, :] - joints[None, :, :]) * strict[..., None]  # (55, 55, 3)
    transl = params.transl[None, :]
    extra = vertices[points_model.extra_rows]
    landmarks = _landmarks(vertices, points_model.lmk_rows, points_model.lmk_bary_coords)
    all_joints = jnp.concatenate([joints, extra, landmarks], axis=0) + transl
    all_levers = jnp.concatenate([joint_lever, lever[points_model.extra_rows],
                                  jnp.einsum("lijc,li->ljc", lever[points_model.lmk_rows], points_model.lmk_bary_coords)],
                                 axis=0)
    points = vertices[points_model.point_rows] + transl
    return all_joints, points, all_levers, lever[points_model.point_rows], axes, world_r


def pose_points_jacobian(points_model: PointModel, params: BodyParams):
    """Keypoints-only forward pass of one frame and its Jacobian with respect to the 55 joint axis-angles.

    Returns:
        joints (127, 3), points (M, 3) as :func:`pose_points`; d_joints (127, 3, 55, 3) and d_points (M, 3, 55, 3),
        the derivatives with respect to the full pose (axis-angle of each joint, hand mean included). The
        translation adds the identity to every point; the shape and expression are not differentiated here.
    """
    joints, points, joint_levers, point_levers, axes, _ = pose_points_levers(points_model, params)
    return joints, points, rotation_jacobian(joint_levers, axes), rotation_jacobian(point_levers, axes)
