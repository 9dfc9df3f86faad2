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

from smplx_jax._lbs import PointModel, blend_shapes, full_pose, rigid_transforms, _landmarks
from smplx_jax._params import BodyParams
from smplx_jax._rotation import rodrigues, skew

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


def pose_points_jacobian(points_model: PointModel, params: BodyParams):
    """Keypoints-only forward pass of one frame and its Jacobian with respect to the 55 joint axis-angles.

    Returns:
        joints (127, 3), points (M, 3) as :func:`pose_points`; d_joints (127, 3, 55, 3) and d_points (M, 3, 55, 3),
        the derivatives with respect to the full pose (axis-angle of each joint, hand mean included). The
        translation adds the identity to every point; the shape and expression are not differentiated here.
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
    carried = jnp.einsum("nwab,nb->nwa", bone_r, v_shaped) + bone_t
    weights = points_model.weight_values
    vertices = jnp.einsum("nw,nwa->na", weights, carried)
    # which joints move each bone copy: (N, W, 55)
    moving = jnp.asarray(ancestors_inclusive(parents), weights.dtype)[points_model.weight_joints]
    below = jnp.einsum("nwj,nw,nwa->nja", moving, weights, carried)  # sum of weighted copies below joint j
    weight_below = jnp.einsum("nwj,nw->nj", moving, weights)
    lever = below - weight_below[..., None] * joints[None]  # (N, 55, 3)
    world_jacobian = world_r @ right_jacobian(pose)  # M_j (55, 3, 3)
    d_vertices = -jnp.einsum("njab,jbc->najc", skew(lever), world_jacobian)  # (N, 3, 55, 3)
    # kinematic joints: p_k moves with the rotations of its strict ancestors
    strict = jnp.asarray(ancestors_inclusive(parents) - np.eye(num_joints), weights.dtype)  # [k, j]
    joint_lever = (joints[:, None, :] - joints[None, :, :]) * strict[..., None]  # (55, 55, 3)
    d_joints55 = -jnp.einsum("kjab,jbc->kajc", skew(joint_lever), world_jacobian)
    d_extra = d_vertices[points_model.extra_rows]
    d_landmarks = jnp.einsum("lians,li->lans", d_vertices[points_model.lmk_rows], points_model.lmk_bary_coords)
    transl = params.transl[None, :]
    extra = vertices[points_model.extra_rows]
    landmarks = _landmarks(vertices, points_model.lmk_rows, points_model.lmk_bary_coords)
    all_joints = jnp.concatenate([joints, extra, landmarks], axis=0) + transl
    d_all = jnp.concatenate([d_joints55, d_extra, d_landmarks], axis=0)
    points = vertices[points_model.point_rows] + transl
    return all_joints, points, d_all, d_vertices[points_model.point_rows]
