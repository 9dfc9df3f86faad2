"""The SMPL-X forward pass, in the steps of the paper: blend shapes, joint regression, Rodrigues, rigid transforms,
linear blend skinning. Pure functions of (model, params); any leading batch shape.

Index letters in einsums: v vertices, c xyz, k blend-shape components, j joints, p pose features (486).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from smplx_jax.model import _tables
from smplx_jax.model._model import SMPLXModel
from smplx_jax.model._params import BodyParams
from smplx_jax.model._rotation import rodrigues


class BodyOutput(eqx.Module):
    """Result of the full forward pass."""

    vertices: Float[Array, "*b V 3"]
    """Posed mesh, world metres (translation included)."""
    joints: Float[Array, "*b 127 3"]
    """55 kinematic joints, 21 vertex joints, 51 face landmarks, world metres."""
    rest_joints: Float[Array, "*b 55 3"]
    """Joints of the shaped body in the rest pose (no translation)."""
    transforms: Float[Array, "*b 55 4 4"]
    """Per-joint skinning transforms (reference package's ``A``): rest -> posed, without translation."""


class KeypointOutput(eqx.Module):
    """Result of the keypoints-only pass: the joints and a few chosen vertices, without skinning the whole mesh."""

    joints: Float[Array, "*b 127 3"]
    points: Float[Array, "*b N 3"]
    """Posed positions of the chosen vertices, world metres."""
    rotations: Float[Array, "*b 55 3 3"]
    """World rotation of each kinematic joint's frame (what a point rigidly attached to the joint turns with)."""


def blend_shapes(coefficients: Float[Array, "*b K"], directions: Float[Array, "V 3 K"]) -> Float[Array, "*b V 3"]:
    """Linear blend shape offsets: sum_k coefficients[k] * directions[..., k]."""
    return jnp.einsum("...k,vck->...vc", coefficients, directions)


def full_pose(model: SMPLXModel | PointModel, params: BodyParams) -> Float[Array, "*b 55 3"]:
    """All 55 joint rotations (axis-angle) in SMPL-X order, hand PCA expanded and the hand mean added."""
    batch = params.global_orient.shape[:-1]
    left = jnp.einsum("...i,ij->...j", params.left_hand_pose.reshape(*batch, -1), model.hand_components_left)
    right = jnp.einsum("...i,ij->...j", params.right_hand_pose.reshape(*batch, -1), model.hand_components_right)
    left = left + jnp.broadcast_to(model.hand_mean_left, left.shape)
    right = right + jnp.broadcast_to(model.hand_mean_right, right.shape)
    return jnp.concatenate(
        [
            params.global_orient[..., None, :],
            params.body_pose,
            params.jaw_pose[..., None, :],
            params.leye_pose[..., None, :],
            params.reye_pose[..., None, :],
            left.reshape(*batch, _tables.NUM_HAND_JOINTS, 3),
            right.reshape(*batch, _tables.NUM_HAND_JOINTS, 3),
        ],
        axis=-2,
    )


def pose_features(rotations: Float[Array, "*b 55 3 3"]) -> Float[Array, "*b 486"]:
    """Pose-corrective blend shape drivers: (R_j - I) of joints 1..54, flattened row-major."""
    relative = rotations[..., 1:, :, :]
    eye = jnp.broadcast_to(jnp.eye(3, dtype=rotations.dtype), relative.shape)
    return (relative - eye).reshape(*rotations.shape[:-3], _tables.NUM_POSE_BASIS)


def _levels(parents: tuple[int, ...]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Joints grouped by depth in the tree (root excluded): [(joints, their parents), ...], shallowest first."""
    depth = [0] * len(parents)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    levels = []
    for d in range(1, max(depth) + 1):
        joints = np.array([j for j in range(len(parents)) if depth[j] == d])
        levels.append((joints, np.array([parents[j] for j in joints])))
    return levels


def rigid_transforms(
    rotations: Float[Array, "*b J 3 3"], rest_joints: Float[Array, "*b J 3"], parents: tuple[int, ...]
) -> tuple[Float[Array, "*b J 3"], Float[Array, "*b J 3 3"], Float[Array, "*b J 3"]]:
    """Walk the kinematic tree level by level (all joints of one depth at once).

    Returns the posed joints, and each joint's skinning transform x -> A_R x + A_t that maps rest-pose points to
    posed points (the rest joint removed, as in the reference package's ``A``).
    """
    num_joints = len(parents)
    parent_index = np.array(parents[1:])  # the root (joint 0, validated at load) has no parent
    offsets = jnp.concatenate(
        [rest_joints[..., :1, :], rest_joints[..., 1:, :] - rest_joints[..., parent_index, :]], axis=-2
    )
    # each joint's world transform, level by level (a joint's parent lies on the level above): every level updates
    # the whole (J, 3, 3) stack from its parents' rows and keeps its own joints' rows. A handful of whole-stack
    # operations per level (not one slice per joint) keeps the traced program small: it is inlined many times.
    parent_all = np.array((0,) + tuple(parents[1:]))
    global_r, global_t = rotations, offsets  # the root's rows are final; the others are filled in level by level
    for joints, _ in _levels(parents):
        on_level = np.zeros(num_joints, bool)
        on_level[joints] = True
        parent_r, parent_t = jnp.take(global_r, parent_all, axis=-3), jnp.take(global_t, parent_all, axis=-2)
        # G_j = G_parent @ [R_j | offset_j]
        new_r = parent_r @ rotations
        new_t = jnp.einsum("...jab,...jb->...ja", parent_r, offsets) + parent_t
        global_r = jnp.where(on_level[:, None, None], new_r, global_r)
        global_t = jnp.where(on_level[:, None], new_t, global_t)
    skin_t = global_t - jnp.einsum("...jab,...jb->...ja", global_r, rest_joints)
    return global_t, global_r, skin_t


def skin(
    weights: Float[Array, "V J"],
    skin_r: Float[Array, "*b J 3 3"],
    skin_t: Float[Array, "*b J 3"],
    points: Float[Array, "*b V 3"],
) -> Float[Array, "*b V 3"]:
    """Linear blend skinning: x_v' = sum_j w_vj (A_R_j x_v + A_t_j)."""
    blended_r = jnp.einsum("vj,...jab->...vab", weights, skin_r)
    blended_t = jnp.einsum("vj,...ja->...va", weights, skin_t)
    return jnp.einsum("...vab,...vb->...va", blended_r, points) + blended_t


def _landmarks(vertices, lmk_vertex_ids, lmk_bary_coords):
    """Barycentric face landmarks: sum_i bary[l, i] * vertices[ids[l, i]]."""
    return jnp.einsum("...lic,li->...lc", vertices[..., lmk_vertex_ids, :], lmk_bary_coords)


def _check_params(model: SMPLXModel, params: BodyParams) -> None:
    """Trace-time check that the parameters fit the model, with a message naming the field."""
    batch = params.global_orient.shape[:-1]
    hand = (model.num_hand_pose,) if model.use_pca else (_tables.NUM_HAND_JOINTS, 3)
    expected = {
        "betas": (model.num_betas,), "expression": (model.num_expression,), "global_orient": (3,), "transl": (3,),
        "body_pose": (_tables.NUM_BODY_JOINTS, 3), "jaw_pose": (3,), "leye_pose": (3,), "reye_pose": (3,),
        "left_hand_pose": hand, "right_hand_pose": hand,
    }
    for name, tail in expected.items():
        shape = getattr(params, name).shape
        if shape != batch + tail:
            raise ValueError(
                f"BodyParams.{name} has shape {shape}, expected {batch + tail} for this model "
                f"(batch {batch}; model {model.name}: {model.num_betas} betas, {model.num_expression} expression, "
                f"{'PCA' if model.use_pca else 'axis-angle'} hands)"
            )


def forward(model: SMPLXModel, params: BodyParams) -> BodyOutput:
    """SMPL-X forward pass: the posed mesh and the 127 joints, as the reference ``smplx`` package 0.1.28 computes them.

    Args:
        model: from :func:`smplx_jax.load_model`.
        params: :class:`BodyParams` with any leading batch shape ``*b``.
    Returns:
        :class:`BodyOutput` with vertices ``(*b, V, 3)`` and joints ``(*b, 127, 3)`` in metres.
    """
    _check_params(model, params)
    coefficients = jnp.concatenate([params.betas, params.expression], axis=-1)
    directions = jnp.concatenate([model.shapedirs, model.exprdirs], axis=-1)
    offsets = blend_shapes(coefficients, directions)
    v_shaped = jnp.broadcast_to(model.v_template, offsets.shape) + offsets
    rest_joints = jnp.einsum("jv,...vc->...jc", model.J_regressor, v_shaped)
    rotations = rodrigues(full_pose(model, params))
    pose_offsets = (pose_features(rotations) @ model.posedirs).reshape(v_shaped.shape)
    v_posed = v_shaped + pose_offsets
    joints, skin_r, skin_t = rigid_transforms(rotations, rest_joints, model.parents)
    vertices = skin(model.weights, skin_r, skin_t, v_posed)
    extra = vertices[..., np.asarray(model.extra_vertex_ids), :]
    landmarks = _landmarks(vertices, np.asarray(model.lmk_vertex_ids), model.lmk_bary_coords)
    transl = params.transl[..., None, :]
    all_joints = jnp.concatenate([joints, extra, landmarks], axis=-2) + transl
    transforms = jnp.concatenate([skin_r, skin_t[..., None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], dtype=skin_r.dtype), transforms.shape[:-2] + (1, 4))
    return BodyOutput(
        vertices=vertices + transl,
        joints=all_joints,
        rest_joints=rest_joints,
        transforms=jnp.concatenate([transforms, bottom], axis=-2),
    )


class PointModel(eqx.Module):
    """The part of a model that the keypoints-only pass needs: joint regression folded into (55, 3, K) blend shapes,
    and the template, blend shapes, pose correctives and weights of only the chosen vertices."""

    joint_template: Float[Array, "55 3"]
    joint_dirs: Float[Array, "55 3 K"]
    v_template: Float[Array, "N 3"]
    dirs: Float[Array, "N 3 K"]
    posedirs: Float[Array, "N 3 486"] | None
    """Pose correctives of the chosen vertices, or None when they are all zero (the open model)."""
    weight_joints: Int[Array, "N W"]
    """The joints with non-zero skinning weight for each chosen vertex (padded), W = the largest such count."""
    weight_values: Float[Array, "N W"]
    hand_components_left: Float[Array, "P 45"]
    hand_components_right: Float[Array, "P 45"]
    hand_mean_left: Float[Array, "45"]
    hand_mean_right: Float[Array, "45"]
    extra_rows: Int[Array, "21"]
    lmk_rows: Int[Array, "51 3"]
    lmk_bary_coords: Float[Array, "51 3"]
    point_rows: Int[Array, "M"]
    parents: tuple[int, ...] = eqx.field(static=True)
    num_betas: int = eqx.field(static=True)


def select_points(model: SMPLXModel, vertex_ids: tuple[int, ...] | np.ndarray = ()) -> PointModel:
    """Precompute what the keypoints-only pass needs for these vertices (plus the extra joints and landmarks)."""
    requested = np.asarray(vertex_ids, dtype=np.int64).reshape(-1)
    if requested.size and (requested.min() < 0 or requested.max() >= model.num_vertices):
        raise ValueError(f"vertex_ids must lie in 0..{model.num_vertices - 1}, found {requested.min()}..{requested.max()}")
    lmk_ids = np.asarray(model.lmk_vertex_ids)
    extra = np.asarray(model.extra_vertex_ids)
    needed, inverse = np.unique(np.concatenate([extra, lmk_ids.reshape(-1), requested]), return_inverse=True)
    rows_extra = inverse[: extra.size]
    rows_lmk = inverse[extra.size : extra.size + lmk_ids.size].reshape(lmk_ids.shape)
    rows_points = inverse[extra.size + lmk_ids.size :]
    traced = isinstance(model.weights, jax.core.Tracer)
    # An untraced model is reduced in NumPy (host arrays, nothing compiles: eager jnp on these large arrays costs a
    # compilation per operation); a traced one with jnp, keeping the skinning weights dense.
    xp: Any = jnp if traced else np
    dtype = model.dtype
    directions = xp.concatenate([xp.asarray(model.shapedirs), xp.asarray(model.exprdirs)], axis=-1)
    weights = xp.asarray(model.weights)[needed]
    # (486, V*3) -> the chosen vertices' (N, 3, 486)
    posedirs = xp.transpose(
        xp.asarray(model.posedirs).reshape(_tables.NUM_POSE_BASIS, model.num_vertices, 3)[:, needed], (1, 2, 0))
    if traced:
        weight_joints: Int[Array, "N W"] = jnp.broadcast_to(jnp.arange(weights.shape[1]), weights.shape)
        weight_values: Float[Array, "N W"] = weights
        kept_posedirs: Float[Array, "N 3 486"] | None = posedirs
    else:
        width = max(int((weights != 0).sum(1).max()), 1)
        order = np.argsort(-np.abs(weights), axis=1)[:, :width]
        weight_joints = jnp.asarray(order, jnp.int32)
        weight_values = jnp.asarray(np.take_along_axis(weights, order, axis=1), dtype)
        kept_posedirs = jnp.asarray(posedirs, dtype) if np.any(posedirs) else None
    regressor, template = xp.asarray(model.J_regressor), xp.asarray(model.v_template)
    return PointModel(
        joint_template=jnp.asarray(regressor @ template, dtype),
        joint_dirs=jnp.asarray(xp.einsum("jv,vck->jck", regressor, directions), dtype),
        v_template=jnp.asarray(template[needed], dtype),
        dirs=jnp.asarray(directions[needed], dtype),
        posedirs=kept_posedirs,
        weight_joints=weight_joints,
        weight_values=weight_values,
        hand_components_left=model.hand_components_left,
        hand_components_right=model.hand_components_right,
        hand_mean_left=model.hand_mean_left,
        hand_mean_right=model.hand_mean_right,
        extra_rows=jnp.asarray(rows_extra, jnp.int32),
        lmk_rows=jnp.asarray(rows_lmk, jnp.int32),
        lmk_bary_coords=model.lmk_bary_coords,
        point_rows=jnp.asarray(rows_points, jnp.int32),
        parents=model.parents,
        num_betas=model.num_betas,
    )


def pose_points(points_model: PointModel, params: BodyParams) -> KeypointOutput:
    """Keypoints-only forward pass: 127 joints and the chosen vertices, skinning only those vertices."""
    coefficients = jnp.concatenate([params.betas, params.expression], axis=-1)
    joint_offsets = jnp.einsum("...k,jck->...jc", coefficients, points_model.joint_dirs)
    rest_joints = jnp.broadcast_to(points_model.joint_template, joint_offsets.shape) + joint_offsets
    offsets = blend_shapes(coefficients, points_model.dirs)
    v_shaped = jnp.broadcast_to(points_model.v_template, offsets.shape) + offsets
    rotations = rodrigues(full_pose(points_model, params))
    v_posed = v_shaped
    if points_model.posedirs is not None:
        v_posed = v_posed + jnp.einsum("...p,vcp->...vc", pose_features(rotations), points_model.posedirs)
    joints, skin_r, skin_t = rigid_transforms(rotations, rest_joints, points_model.parents)
    # sparse skinning: only the joints that weigh on each chosen vertex (index w)
    blended_r = jnp.einsum("vw,...vwab->...vab", points_model.weight_values, skin_r[..., points_model.weight_joints, :, :])
    blended_t = jnp.einsum("vw,...vwa->...va", points_model.weight_values, skin_t[..., points_model.weight_joints, :])
    vertices = jnp.einsum("...vab,...vb->...va", blended_r, v_posed) + blended_t
    extra = vertices[..., points_model.extra_rows, :]
    landmarks = _landmarks(vertices, points_model.lmk_rows, points_model.lmk_bary_coords)
    transl = params.transl[..., None, :]
    return KeypointOutput(
        joints=jnp.concatenate([joints, extra, landmarks], axis=-2) + transl,
        points=vertices[..., points_model.point_rows, :] + transl,
        rotations=skin_r,
    )


def forward_keypoints(
    model: SMPLXModel, params: BodyParams, vertex_ids: tuple[int, ...] | np.ndarray = ()
) -> KeypointOutput:
    """The 127 joints and the posed positions of ``vertex_ids``, without skinning the whole mesh.

    For repeated calls (a solver), build :func:`select_points` once and call :func:`pose_points`.
    """
    _check_params(model, params)
    return pose_points(select_points(model, vertex_ids), params)
