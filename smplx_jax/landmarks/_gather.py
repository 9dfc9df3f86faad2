"""The one gather of landmarks from a posed model: :class:`KeypointTable`.

A landmark sits on a joint, or at a barycentric combination of three vertices. The table holds, for K chosen
landmarks, where each one is among (the 127 joints, M chosen vertices); :meth:`KeypointTable.gather` combines joints
and points, or anything that combines like them (levers, derivatives). The fit gathers its keypoints with it, and
:func:`~smplx_jax.landmarks.mediapipe_landmarks` the 553 Holistic landmarks of a posed model.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from smplx_jax.landmarks._mediapipe_map import KIND_JOINT, KIND_POINT, KeypointMap
from smplx_jax.model import SMPLXModel, tables


class KeypointTable(eqx.Module):
    """Where K landmarks sit among (joints, M chosen vertices): a joint, or three of the vertices with weights."""

    joint_index: Int[Array, "K"]
    point_rows: Int[Array, "K 3"]
    point_weights: Float[Array, "K 3"]
    is_joint: Array

    @classmethod
    def build(cls, table: KeypointMap, vertex_ids: np.ndarray, landmarks: np.ndarray, dtype=jnp.float32
              ) -> KeypointTable:
        """The table of ``landmarks`` (indices into the map ``table``) for points at the sorted ``vertex_ids``."""
        vertex_ids, landmarks = np.asarray(vertex_ids), np.asarray(landmarks)
        is_point = table.kind[landmarks] == KIND_POINT
        rows = (np.searchsorted(vertex_ids, table.vertices[landmarks]).clip(0, len(vertex_ids) - 1)
                if len(vertex_ids) else np.zeros((len(landmarks), 3), np.int64))
        return cls(
            joint_index=jnp.asarray(np.where(table.kind[landmarks] == KIND_JOINT, table.joint[landmarks], 0),
                                    jnp.int32),
            point_rows=jnp.asarray(np.where(is_point[:, None], rows, 0), jnp.int32),
            point_weights=jnp.asarray(np.where(is_point[:, None], table.weights[landmarks], 0.0), dtype),
            is_joint=jnp.asarray(table.kind[landmarks] == KIND_JOINT))

    def gather(self, joints: Float[Array, "127 *rest"], points: Float[Array, "M *rest"]) -> Float[Array, "K *rest"]:
        """The K landmarks (or anything that combines like them) from joints and points, landmark axis first."""
        mask = self.is_joint.reshape((-1,) + (1,) * (joints.ndim - 1))
        from_joints = joints[self.joint_index]
        if points.shape[0] == 0:
            return from_joints
        corners = points[self.point_rows]  # (K, 3 corners, ...)
        from_points = jnp.einsum("ki...,ki->k...", corners, self.point_weights.astype(points.dtype))
        return jnp.where(mask, from_joints, from_points)

    def __call__(self, joints: Float[Array, "*b 127 3"], points: Float[Array, "*b M 3"]) -> Float[Array, "*b K 3"]:
        """:meth:`gather` for batched positions, landmark axis second to last (as a model's outputs are)."""
        landmarks = self.gather(jnp.moveaxis(joints, -2, 0), jnp.moveaxis(points, -2, 0))
        return jnp.moveaxis(landmarks, 0, -2)


def attachment_joints(model: SMPLXModel, table: KeypointMap) -> np.ndarray:
    """(553,) the kinematic joint (0..54) each landmark moves with: itself for a kinematic joint, else the joint with
    the largest skinning weight on its vertices (a vertex joint's vertex, a face landmark's or a point's corners)."""
    weights = np.asarray(model.weights, np.float64)
    extra = np.asarray(model.extra_vertex_ids)
    lmk = np.asarray(model.lmk_vertex_ids)
    num_kinematic = tables.NUM_JOINTS
    out = np.zeros(len(table.kind), np.int64)
    for landmark, kind in enumerate(table.kind):
        if kind == KIND_JOINT:
            joint = int(table.joint[landmark])
            if joint < num_kinematic:
                out[landmark] = joint
                continue
            vertices = ([extra[joint - num_kinematic]] if joint < num_kinematic + len(extra)
                        else list(lmk[joint - num_kinematic - len(extra)]))
        elif kind == KIND_POINT:
            vertices = list(table.vertices[landmark])
        else:
            continue
        out[landmark] = int(np.argmax(weights[vertices].sum(axis=0)))
    return out
