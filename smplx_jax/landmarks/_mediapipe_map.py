"""Where MediaPipe Holistic's landmarks lie on a body model: one table entry per landmark.

One entry per landmark of MediaPipe Holistic's layout (``_layout``: 33 body, 21 per hand, 478 face). Each
entry is a model joint (one of the 127 output joints), a barycentric point on the mesh, or nothing. The table for the
official SMPL-X topology is built here from SMPL-X's joints and its 51 embedded iBUG-68 face landmarks (points 17-67);
the bundled open model ships its own table (``smplx_jax/data/open_model_mediapipe_map.json``).

Sources: MediaPipe's landmark definitions (pose_landmarks.md, hand_landmarks.md, face mesh topology) and the widely
used MediaPipe-to-iBUG-68 correspondence (e.g. PeizhiYan/Mediapipe_2_Dlib_Landmarks).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from smplx_jax.landmarks._layout import NUM_FACE_LANDMARKS, NUM_LANDMARKS, PART_NAMES, PART_OFFSETS, PART_SLICES, PARTS
from smplx_jax.model import tables

KIND_NONE, KIND_JOINT, KIND_POINT = 0, 1, 2

BODY_LANDMARK_NAMES = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
    "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
    "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_heel", "right_heel", "left_foot_index", "right_foot_index",
)
HAND_LANDMARK_NAMES = (
    "wrist", "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip", "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip", "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip",
)

# iBUG-68 points 17..67 as MediaPipe face-mesh indices: brows, nose bridge and base, eyes, outer and inner lips.
MEDIAPIPE_FOR_IBUG_17_67 = (
    70, 63, 105, 66, 107, 336, 296, 334, 293, 300,
    168, 197, 5, 4, 75, 97, 2, 326, 305,
    33, 160, 158, 133, 153, 144, 362, 385, 387, 263, 373, 380,
    61, 39, 37, 0, 267, 269, 291, 405, 314, 17, 84, 181,
    78, 82, 13, 312, 308, 317, 14, 87,
)
FIRST_FACE_LANDMARK_JOINT = 76
"""Index of iBUG point 17 among SMPL-X's 127 output joints."""

# Body landmarks on SMPL-X's 127 joints: (joint name, why).
SMPLX_BODY = (
    ("nose", "extra vertex joint at the nose tip"),
    ("left_eye4", "inner corner of the left eye (iBUG 42)"),
    ("left_eye", "extra vertex joint on the left eye"),
    ("left_eye1", "outer corner of the left eye (iBUG 45)"),
    ("right_eye4", "inner corner of the right eye (iBUG 39)"),
    ("right_eye", "extra vertex joint on the right eye"),
    ("right_eye1", "outer corner of the right eye (iBUG 36)"),
    ("left_ear", "extra vertex joint on the left ear"),
    ("right_ear", "extra vertex joint on the right ear"),
    ("left_mouth_1", "left mouth corner (iBUG 54)"),
    ("right_mouth_1", "right mouth corner (iBUG 48)"),
    ("left_shoulder", "shoulder joint"),
    ("right_shoulder", "shoulder joint"),
    ("left_elbow", "elbow joint"),
    ("right_elbow", "elbow joint"),
    ("left_wrist", "wrist joint"),
    ("right_wrist", "wrist joint"),
    ("left_pinky1", "MediaPipe's pose 'pinky' is the fifth knuckle"),
    ("right_pinky1", "fifth knuckle"),
    ("left_index1", "MediaPipe's pose 'index' is the second knuckle"),
    ("right_index1", "second knuckle"),
    ("left_thumb2", "MediaPipe's pose 'thumb' lies near the thumb's MCP joint"),
    ("right_thumb2", "thumb MCP joint"),
    ("left_hip", "hip joint (MediaPipe's hip sits a little higher and wider: lower default weight)"),
    ("right_hip", "hip joint"),
    ("left_knee", "knee joint"),
    ("right_knee", "knee joint"),
    ("left_ankle", "ankle joint"),
    ("right_ankle", "ankle joint"),
    ("left_heel", "extra vertex joint at the heel"),
    ("right_heel", "extra vertex joint at the heel"),
    ("left_big_toe", "MediaPipe's 'foot index' is the big-toe tip"),
    ("right_big_toe", "big-toe tip"),
)
HAND_JOINT_SUFFIXES = (
    "wrist", "thumb1", "thumb2", "thumb3", "thumb", "index1", "index2", "index3", "index", "middle1", "middle2",
    "middle3", "middle", "ring1", "ring2", "ring3", "ring", "pinky1", "pinky2", "pinky3", "pinky",
)
"""SMPL-X joint for each MediaPipe hand landmark (prefixed with left_/right_); the bare finger names are the tips."""


@dataclasses.dataclass(frozen=True, eq=False)
class KeypointMap:
    """One entry per MediaPipe landmark (553, parts in ``PARTS`` order). Compared and hashed by identity.

    Attributes:
        kind: (553,) 0 none, 1 joint, 2 barycentric point.
        joint: (553,) index into the 127 output joints (kind 1), else 0.
        vertices: (553, 3) vertex ids of the point (kind 2), else 0.
        weights: (553, 3) barycentric weights (kind 2), else 0.
        names: landmark names, ``part/index name``.
        comments: how each entry was chosen.
    """

    kind: np.ndarray
    joint: np.ndarray
    vertices: np.ndarray
    weights: np.ndarray
    names: tuple[str, ...]
    comments: tuple[str, ...]

    def part_slice(self, part: str) -> slice:
        if part not in PART_SLICES:
            raise ValueError(f"unknown MediaPipe part '{part}', expected one of {list(PART_NAMES)}")
        return PART_SLICES[part]

    @property
    def point_vertex_ids(self) -> np.ndarray:
        """Sorted unique vertex ids used by the barycentric entries."""
        return np.unique(self.vertices[self.kind == KIND_POINT])


def _landmark_names() -> list[str]:
    names = [f"body/{i} {n}" for i, n in enumerate(BODY_LANDMARK_NAMES)]
    for side in ("left_hand", "right_hand"):
        names += [f"{side}/{i} {n}" for i, n in enumerate(HAND_LANDMARK_NAMES)]
    names += [f"face/{i}" for i in range(NUM_FACE_LANDMARKS)]
    return names


def smplx_keypoint_map() -> KeypointMap:
    """The table for the official SMPL-X topology: body and hands on joints, the face on the 51 iBUG landmarks."""
    kind = np.zeros(NUM_LANDMARKS, np.int32)
    joint = np.zeros(NUM_LANDMARKS, np.int32)
    comments = ["no counterpart on SMPL-X"] * NUM_LANDMARKS
    for i, (name, why) in enumerate(SMPLX_BODY):
        kind[i], joint[i], comments[i] = KIND_JOINT, tables.JOINT_INDEX[name], why
    for side in ("left", "right"):
        offset = PART_OFFSETS[f"{side}_hand"]
        for i, suffix in enumerate(HAND_JOINT_SUFFIXES):
            kind[offset + i] = KIND_JOINT
            joint[offset + i] = tables.JOINT_INDEX[f"{side}_{suffix}"]
            is_tip = suffix != "wrist" and not suffix[-1].isdigit()
            comments[offset + i] = "fingertip vertex joint" if is_tip else "kinematic joint"
    for ibug, mediapipe_index in enumerate(MEDIAPIPE_FOR_IBUG_17_67):
        k = PART_OFFSETS["face"] + mediapipe_index
        kind[k], joint[k] = KIND_JOINT, FIRST_FACE_LANDMARK_JOINT + ibug
        comments[k] = f"SMPL-X's embedded landmark for iBUG point {17 + ibug}"
    zeros3 = np.zeros((NUM_LANDMARKS, 3))
    return KeypointMap(kind, joint, zeros3.astype(np.int32), zeros3, tuple(_landmark_names()), tuple(comments))


def load_keypoint_map(path: Path | None, num_vertices: int) -> KeypointMap:
    """Read a keypoint-map JSON (see ``notes``/README for its format), or the SMPL-X table when ``path`` is None."""
    if path is None:
        return smplx_keypoint_map()
    try:
        document = json.loads(Path(path).read_text())
        entries = document["entries"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path}: not a keypoint-map JSON with an 'entries' list ({error})") from None
    offsets = {part: (PART_OFFSETS[part], count) for part, count in PARTS}
    kind = np.zeros(NUM_LANDMARKS, np.int32)
    joint = np.zeros(NUM_LANDMARKS, np.int32)
    vertices = np.zeros((NUM_LANDMARKS, 3), np.int32)
    weights = np.zeros((NUM_LANDMARKS, 3))
    comments = ["no entry"] * NUM_LANDMARKS
    for n, entry in enumerate(entries):
        try:
            first, count = offsets[entry["part"]]
            index = int(entry["index"])
            if not 0 <= index < count:
                raise ValueError(f"index {index} outside 0..{count - 1}")
            k = first + index
            comments[k] = str(entry.get("comment", ""))
            if entry["kind"] == "joint":
                kind[k], joint[k] = KIND_JOINT, int(entry["joint"])
                if not 0 <= joint[k] < tables.NUM_OUTPUT_JOINTS:
                    raise ValueError(f"joint {joint[k]} outside 0..{tables.NUM_OUTPUT_JOINTS - 1}")
            elif entry["kind"] == "point":
                kind[k] = KIND_POINT
                vertices[k] = np.asarray(entry["vertices"], np.int64)
                weights[k] = np.asarray(entry["weights"], np.float64)
                if vertices[k].min() < 0 or vertices[k].max() >= num_vertices:
                    raise ValueError(f"vertices {vertices[k].tolist()} outside 0..{num_vertices - 1}")
            elif entry["kind"] != "none":
                raise ValueError(f"kind '{entry['kind']}', expected joint, point or none")
        except (KeyError, ValueError, TypeError) as error:
            raise ValueError(f"{path}: entry {n} is malformed: {error}") from None
    return KeypointMap(kind, joint, vertices, weights, tuple(_landmark_names()), tuple(comments))
