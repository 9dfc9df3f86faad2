"""A float64 NumPy forward pass of what synthetic sequences need (joints, landmarks, facing): ground truth that
does not come from the JAX code under test. A test checks it against the library's forward pass.
"""

from __future__ import annotations

import numpy as np

from smplx_jax.landmarks import KIND_JOINT, KIND_POINT, keypoint_map
from smplx_jax.model import SMPLXModel, tables


def _einsum(subscripts: str, *operands: np.ndarray) -> np.ndarray:
    return np.einsum(subscripts, *operands, optimize=True)  # contract with BLAS where possible


def rodrigues_np(axis_angle: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices of axis-angle vectors ``(..., 3)`` (float64 numpy)."""
    theta = np.linalg.norm(axis_angle, axis=-1, keepdims=True)
    axis = axis_angle / np.where(theta < 1e-12, 1.0, theta)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(axis.shape[:-1] + (3, 3))
    s, c = np.sin(theta)[..., None], np.cos(theta)[..., None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def pose_np(model: SMPLXModel, params: dict[str, np.ndarray], ids: np.ndarray) -> tuple[np.ndarray, ...]:
    """The 127 joints ``(F, 127, 3)``, the posed vertices ``ids`` ``(F, len(ids), 3)`` (world metres) and the joints'
    world rotations ``(F, 55, 3, 3)``.

    A float64 NumPy twin of :func:`smplx_jax.forward_keypoints` (same steps: blend shapes, joint regression,
    Rodrigues, rigid transforms, skinning of only the vertices needed). Generating data this way costs no
    compilation (the jitted pass takes seconds to compile on a 2-core CPU) and keeps the ground truth independent of
    the code a fitter runs; ``tests/test_synthetic.py`` checks the two agree.
    """
    ids = np.asarray(ids, np.int64)
    extra = np.asarray(model.extra_vertex_ids)
    lmk_ids = np.asarray(model.lmk_vertex_ids)
    needed, inverse = np.unique(np.concatenate([extra, lmk_ids.ravel(), ids]), return_inverse=True)
    rows_extra = inverse[: extra.size]
    rows_lmk = inverse[extra.size : extra.size + lmk_ids.size].reshape(lmk_ids.shape)
    rows_points = inverse[extra.size + lmk_ids.size :]

    def arr(x, rows=slice(None)):
        return np.asarray(x)[rows].astype(np.float64)  # index before casting: posedirs is large

    regressor = np.asarray(model.J_regressor)
    used = np.flatnonzero(np.any(regressor != 0, axis=0))  # the regressor is sparse: a few vertices per joint
    regressor = regressor[:, used].astype(np.float64)
    directions = np.concatenate([np.asarray(model.shapedirs), np.asarray(model.exprdirs)], axis=-1)  # (V, 3, K)
    coefficients = np.concatenate([params["betas"], params["expression"]], axis=-1)  # (F, K)
    # rest_joints[f, j, c] = sum_v J[j, v] (template[v, c] + sum_k dirs[v, c, k] coefficients[f, k])
    joint_dirs = _einsum("jv,vck->jck", regressor, arr(directions, used))
    rest_joints = regressor @ arr(model.v_template, used) + _einsum("fk,jck->fjc", coefficients, joint_dirs)
    v_shaped = arr(model.v_template, needed) + _einsum("fk,nck->fnc", coefficients, arr(directions, needed))

    num = coefficients.shape[0]
    hands = []
    for side in ("left", "right"):
        pose = params[f"{side}_hand_pose"].reshape(num, -1) @ arr(getattr(model, f"hand_components_{side}"))
        hands.append((pose + arr(getattr(model, f"hand_mean_{side}"))).reshape(num, tables.NUM_HAND_JOINTS, 3))
    full = np.concatenate([params["global_orient"][:, None], params["body_pose"], params["jaw_pose"][:, None],
                           params["leye_pose"][:, None], params["reye_pose"][:, None], *hands], axis=1)
    rotations = rodrigues_np(full)  # (F, 55, 3, 3)
    features = (rotations[:, 1:] - np.eye(3)).reshape(num, tables.NUM_POSE_BASIS)
    posedirs = np.asarray(model.posedirs).reshape(486, model.num_vertices, 3)[:, needed].astype(np.float64)
    v_posed = v_shaped + _einsum("fp,pnc->fnc", features, posedirs)

    parents = model.parents
    global_r = np.empty_like(rotations)
    global_t = np.empty_like(rest_joints)
    global_r[:, 0], global_t[:, 0] = rotations[:, 0], rest_joints[:, 0]
    for j in range(1, len(parents)):  # parents precede their children in SMPL-X's order
        p = parents[j]
        global_r[:, j] = global_r[:, p] @ rotations[:, j]
        global_t[:, j] = _einsum("fab,fb->fa", global_r[:, p], rest_joints[:, j] - rest_joints[:, p]) + global_t[:, p]
    skin_t = global_t - _einsum("fjab,fjb->fja", global_r, rest_joints)
    weights = arr(model.weights, needed)  # (N, 55)
    # vertices[f, n] = sum_j w[n, j] (R_j v_posed[f, n] + t_j)
    blended_r = _einsum("nj,fjab->fnab", weights, global_r)
    vertices = _einsum("fnab,fnb->fna", blended_r, v_posed) + _einsum("nj,fja->fna", weights, skin_t)
    vertices += params["transl"][:, None]
    landmarks = _einsum("flic,li->flc", vertices[:, rows_lmk], arr(model.lmk_bary_coords))
    joints = np.concatenate([global_t + params["transl"][:, None], vertices[:, rows_extra], landmarks], axis=1)
    return joints, vertices[:, rows_points], global_r


def keypoints_np(model: SMPLXModel, params: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 127 joints ``(F, 127, 3)``, the 553 stacked MediaPipe landmarks ``(F, 553, 3)`` (NaN where none) and the
    direction the face looks at ``(F, 3)`` (the head's rotation applied to the model's forward +z)."""
    table = keypoint_map(model)
    ids = table.point_vertex_ids
    joints, points, rotations = pose_np(model, params, ids)
    kind = table.kind
    out = np.full((joints.shape[0], kind.size, 3), np.nan)
    is_joint = kind == KIND_JOINT
    out[:, is_joint] = joints[:, table.joint[is_joint]]
    is_point = kind == KIND_POINT
    if is_point.any():
        corners = points[:, np.searchsorted(ids, table.vertices[is_point])]  # (F, P, 3 corners, 3)
        out[:, is_point] = _einsum("fpic,pi->fpc", corners, table.weights[is_point])
    return joints, out, rotations[:, tables.JOINT_INDEX["head"], :, 2]


def matrix_to_axis_angle_np(matrix: np.ndarray) -> np.ndarray:
    """Axis-angle ``(..., 3)`` (angle in [0, pi]) of rotation matrices, through the best-conditioned quaternion."""
    m = matrix
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    candidates = np.stack([
        np.stack([1 + trace, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                  m[..., 1, 0] - m[..., 0, 1]], -1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                  m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0],
                  1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 1, 2] + m[..., 2, 1]], -1),
        np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1],
                  1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1),
    ], axis=-2)
    best = np.argmax(np.stack([trace, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1), axis=-1)
    quaternion = np.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    quaternion /= np.linalg.norm(quaternion, axis=-1, keepdims=True)
    quaternion *= np.where(quaternion[..., :1] < 0, -1.0, 1.0)
    norm = np.linalg.norm(quaternion[..., 1:], axis=-1, keepdims=True)
    angle = 2 * np.arctan2(norm, quaternion[..., :1])
    return quaternion[..., 1:] * np.where(norm < 1e-12, 2.0, angle / np.where(norm < 1e-12, 1.0, norm))
