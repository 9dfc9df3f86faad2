"""Model keypoints in MediaPipe Holistic's layout (33 body, 21 per hand, 478 face landmarks), and which keypoint map
belongs to a model.

A model's map is found from the file it was loaded from (``SMPLXModel.path``): the bundled open model has its shipped
table (``smplx_jax/data/open_model_mediapipe_map.json``, one for its three sexes), the official SMPL-X topology (10475
vertices) the table built from its joints, any other model a ``<model>.mediapipe.json`` table beside its file. Each table is read once
(again only if its file changes), so every caller of one model gets the same object.
"""

from __future__ import annotations

import functools
from pathlib import Path

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from smplx_jax.landmarks._gather import KeypointTable
from smplx_jax.landmarks._layout import NUM_LANDMARKS, split_parts
from smplx_jax.landmarks._mediapipe_map import KIND_NONE, KeypointMap, load_keypoint_map
from smplx_jax.model import GENDERS, BodyOutput, KeypointOutput, SMPLXModel, bundled_model_path, tables

BUNDLED_KEYPOINT_MAP = "open_model_mediapipe_map.json"
"""File name of the bundled open model's table, next to the model in ``smplx_jax/data``."""
SIDECAR_SUFFIX = ".mediapipe.json"
"""Suffix of the table beside a model file of another topology: ``MODEL.npz`` -> ``MODEL.mediapipe.json``."""
BUNDLED_DETECTOR_GAP = "open_model_mediapipe_gap.json"
"""Where MediaPipe puts the body landmarks on the bundled model relative to its map, measured through the real
detector on rendered known bodies (``benchmarks/rendered_truth.py --diagnose``), next to the model."""


@functools.cache
def _bundled_models() -> frozenset[Path]:
    """The bundled model's files, one per sex: they share the mesh and so the one table."""
    return frozenset(bundled_model_path(gender).resolve() for gender in GENDERS)


@functools.cache
def _smplx_table() -> KeypointMap:
    return load_keypoint_map(None, tables.SMPLX_NUM_VERTICES)


@functools.cache
def _read_table(path: str, version: tuple[int, int], num_vertices: int) -> KeypointMap:
    """A table file, read again only when it changes (``version``: its modification time and size)."""
    return load_keypoint_map(Path(path), num_vertices)


def find_keypoint_map(model: SMPLXModel) -> KeypointMap | None:
    """The model's MediaPipe table (see the module docstring for where it comes from), or None if it has none.

    A malformed table file raises ValueError naming the file and entry.
    """
    path = Path(model.path)
    if path in _bundled_models():
        table_file = path.with_name(BUNDLED_KEYPOINT_MAP)
    elif model.num_vertices == tables.SMPLX_NUM_VERTICES:
        return _smplx_table()
    else:
        table_file = path.with_suffix(SIDECAR_SUFFIX)
    if not table_file.is_file():
        return None
    stat = table_file.stat()
    return _read_table(str(table_file), (stat.st_mtime_ns, stat.st_size), model.num_vertices)


@functools.cache
def _read_gap(path: str) -> np.ndarray:
    import json

    data = json.loads(Path(path).read_text())
    offsets = np.asarray(data.get("offsets_m"), np.float64)
    if offsets.shape != (33, 3) or not np.isfinite(offsets).all():
        raise ValueError(f"{path}: offsets_m has shape {offsets.shape}, expected (33, 3) finite metres")
    return offsets


def detector_gap(model: SMPLXModel) -> np.ndarray | None:
    """(33, 3) where MediaPipe's body landmarks sit relative to the model's map, metres in the frame of each
    landmark's joint (``BUNDLED_DETECTOR_GAP``; the bundled model's, for its three sexes), or None for a model that
    has no such measurement."""
    path = Path(model.path)
    if path not in _bundled_models() or not path.with_name(BUNDLED_DETECTOR_GAP).is_file():
        return None
    return _read_gap(str(path.with_name(BUNDLED_DETECTOR_GAP))).copy()


def keypoint_map(model: SMPLXModel) -> KeypointMap:
    """The model's MediaPipe table, or a clear error when the model has none."""
    table = find_keypoint_map(model)
    if table is None:
        raise ValueError(
            f"model {model.name} has no MediaPipe keypoint map: official SMPL-X files (10475 vertices) and the bundled "
            f"open model have one; for another topology put a '<model>{SIDECAR_SUFFIX}' table beside the file"
        )
    return table


def mediapipe_vertex_ids(model: SMPLXModel) -> np.ndarray:
    """Sorted vertex ids that the map's barycentric points use: pass them to ``forward_keypoints``/``select_points``."""
    return keypoint_map(model).point_vertex_ids


def mediapipe_landmarks(model: SMPLXModel, output: BodyOutput | KeypointOutput) -> Float[Array, "*b 553 3"]:
    """The 553 stacked MediaPipe Holistic landmarks on the posed model, in metres (NaN where it has no counterpart).

    Args and the layout as in :func:`mediapipe_keypoints`, which splits this into the four parts.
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
    landmarks = KeypointTable.build(table, ids, np.arange(NUM_LANDMARKS), points.dtype)(output.joints, points)
    return jnp.where(table.kind[:, None] == KIND_NONE, jnp.nan, landmarks)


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
    return split_parts(mediapipe_landmarks(model, output))
