"""MediaPipe Holistic landmarks: their layout (one owner), the `Keypoints` type, and where they lie on a body model.

Imports the model and cameras floors only. ``PARTS`` and its derived tables are the single declaration of the
layout (33 body, 21 + 21 hand, 478 face landmarks; 553 stacked); ``keypoint_map(model)`` is the table of a model
(joint or barycentric point per landmark), found from the model's file and cached; ``KeypointTable`` is the one
gather of chosen landmarks from a posed model's joints and vertices.
"""

from smplx_jax.landmarks._gather import KeypointTable, attachment_joints
from smplx_jax.landmarks._keypoints import Keypoints
from smplx_jax.landmarks._layout import (
    NUM_BODY_LANDMARKS,
    NUM_FACE_LANDMARKS,
    NUM_HAND_LANDMARKS,
    NUM_LANDMARKS,
    PART_NAMES,
    PART_OFFSETS,
    PART_SIZES,
    PART_SLICES,
    PARTS,
    split_parts,
    stack_parts,
)
from smplx_jax.landmarks._mediapipe import (
    detector_gap,
    find_keypoint_map,
    keypoint_map,
    mediapipe_keypoints,
    mediapipe_landmarks,
    mediapipe_vertex_ids,
)
from smplx_jax.landmarks._mediapipe_map import (
    BODY_LANDMARK_NAMES,
    HAND_LANDMARK_NAMES,
    KIND_JOINT,
    KIND_NONE,
    KIND_POINT,
    MEDIAPIPE_FOR_IBUG_17_67,
    KeypointMap,
    load_keypoint_map,
)

__all__ = [
    "detector_gap",
    "BODY_LANDMARK_NAMES",
    "HAND_LANDMARK_NAMES",
    "KIND_JOINT",
    "KIND_NONE",
    "KIND_POINT",
    "MEDIAPIPE_FOR_IBUG_17_67",
    "NUM_BODY_LANDMARKS",
    "NUM_FACE_LANDMARKS",
    "NUM_HAND_LANDMARKS",
    "NUM_LANDMARKS",
    "PARTS",
    "PART_NAMES",
    "PART_OFFSETS",
    "PART_SIZES",
    "PART_SLICES",
    "KeypointMap",
    "Keypoints",
    "KeypointTable",
    "attachment_joints",
    "find_keypoint_map",
    "keypoint_map",
    "load_keypoint_map",
    "mediapipe_keypoints",
    "mediapipe_landmarks",
    "mediapipe_vertex_ids",
    "split_parts",
    "stack_parts",
]
