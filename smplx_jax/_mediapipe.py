"""Model keypoints in MediaPipe Holistic's layout: 33 body, 21 per hand, 478 face landmarks."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from smplx_jax._lbs import BodyOutput, KeypointOutput
from smplx_jax._mediapipe_map import KIND_JOINT, KIND_POINT, PARTS, KeypointMap
from smplx_jax._model import SMPLXModel


def keypoint_map(model: SMPLXModel) -> KeypointMap:
    """The model's MediaPipe table, or a clear error when the model has none."""
    if model.mediapipe_map is None:
        raise ValueError(
            f"model {model.name} has no MediaPipe keypoint map: official SMPL-X files (10475 vertices) and the bundled "
            "open model have one; for another topology put a '<model>.mediapipe.json' table beside the file"
        )
    return model.mediapipe_map


def mediapipe_vertex_ids(model: SMPLXModel) -> np.ndarray:
    """Sorted vertex ids that the map's barycentric points use: pass them to ``forward_keypoints``/``select_points``."""
    return keypoint_map(model).point_vertex_ids


def gather_keypoints(
    table: KeypointMap, joints: Float[Array, "*b 127 3"], points: Float[Array, "*b N 3"], point_ids: np.ndarray
) -> Float[Array, "*b 553 3"]:
    """All 553 landmarks from the 127 joints and the posed vertices ``point_ids`` (NaN where the map has none)."""
    rows = np.searchsorted(point_ids, table.vertices)
    rows = np.where(table.kind[:, None] == KIND_POINT, np.minimum(rows, max(len(point_ids) - 1, 0)), 0)
    from_joints = joints[..., table.joint, :]
    if len(point_ids):
        corners = points[..., rows, :]  # (*b, 553, 3 corners, 3)
        from_points = jnp.einsum("...kic,ki->...kc", corners, jnp.asarray(table.weights, joints.dtype))
    else:
        from_points = jnp.zeros_like(from_joints)
    kind = table.kind[:, None]
    return jnp.where(kind == KIND_JOINT, from_joints, jnp.where(kind == KIND_POINT, from_points, jnp.nan))


def split_parts(keypoints: Float[Array, "*b 553 3"]) -> dict[str, Float[Array, "*b K 3"]]:
    """Split the stacked 553 landmarks into the Holistic parts."""
    out, start = {}, 0
    for part, count in PARTS:
        out[part] = keypoints[..., start : start + count, :]
        start += count
    return out


def mediapipe_keypoints(model: SMPLXModel, output: BodyOutput | KeypointOutput) -> dict[str, Array]:
    """3D positions of MediaPipe Holistic's landmarks on the posed model.

    Args:
        model: the model that produced ``output``.
        output: from :func:`smplx_jax.forward`, or from :func:`smplx_jax.forward_keypoints` called with
            ``vertex_ids=mediapipe_vertex_ids(model)``.
    Returns:
        ``{"body": (*b,33,3), "left_hand": (*b,21,3), "right_hand": (*b,21,3), "face": (*b,478,3)}`` in metres,
        NaN where the model has no counterpart.
    """
    table = keypoint_map(model)
    ids = table.point_vertex_ids
    if isinstance(output, BodyOutput):
        points = output.vertices[..., ids, :]
    else:
        if output.points.shape[-2] != len(ids):
            raise ValueError(
                f"KeypointOutput has {output.points.shape[-2]} points, expected the {len(ids)} vertices of "
                "mediapipe_vertex_ids(model)"
            )
        points = output.points
    return split_parts(gather_keypoints(table, output.joints, points, ids))


@dataclasses.dataclass(frozen=True)
class LandmarkSelector:
    """A hashable gather of chosen landmarks from (joints, points): usable as a static argument of ``jax.jit``.

    Attributes: per landmark, whether it is a joint, its joint index, its rows in the points array, its weights.
    """

    is_joint: tuple[bool, ...]
    joint: tuple[int, ...]
    rows: tuple[tuple[int, int, int], ...]
    weights: tuple[tuple[float, float, float], ...]

    @classmethod
    def build(cls, table: KeypointMap, point_ids: np.ndarray, landmarks: np.ndarray) -> "LandmarkSelector":
        rows = np.searchsorted(point_ids, table.vertices[landmarks]).clip(0, max(len(point_ids) - 1, 0))
        is_point = table.kind[landmarks] == KIND_POINT
        rows = np.where(is_point[:, None], rows, 0)
        return cls(
            is_joint=tuple(bool(k == KIND_JOINT) for k in table.kind[landmarks]),
            joint=tuple(int(j) for j in table.joint[landmarks]),
            rows=tuple(tuple(int(r) for r in row) for row in rows),
            weights=tuple(tuple(float(w) for w in row) for row in np.where(is_point[:, None], table.weights[landmarks], 0.0)),
        )

    def __call__(self, joints: Float[Array, "*b 127 3"], points: Float[Array, "*b N 3"]) -> Float[Array, "*b K 3"]:
        from_joints = joints[..., np.asarray(self.joint), :]
        if points.shape[-2] == 0:
            return from_joints
        corners = points[..., np.asarray(self.rows), :]
        from_points = jnp.einsum("...kic,ki->...kc", corners, jnp.asarray(self.weights, joints.dtype))
        return jnp.where(np.asarray(self.is_joint)[:, None], from_joints, from_points)
