"""MediaPipe Holistic's landmark layout: four parts, their sizes, and where each lies among the 553 stacked landmarks.

Holistic gives 33 body (pose) landmarks, 21 per hand and 478 face landmarks (468 face-mesh points + 10 iris
points); left and right are the subject's own. Stacked in the order of ``PARTS`` they are the 553 landmarks that
keypoint maps, fits and synthetic data index. Sources: MediaPipe's pose_landmarks.md, hand_landmarks.md and the face
mesh topology (mediapipe 0.10.21).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

NUM_BODY_LANDMARKS = 33
NUM_HAND_LANDMARKS = 21
NUM_FACE_LANDMARKS = 478
PARTS = (("body", NUM_BODY_LANDMARKS), ("left_hand", NUM_HAND_LANDMARKS), ("right_hand", NUM_HAND_LANDMARKS),
         ("face", NUM_FACE_LANDMARKS))
"""(part name, landmark count) in stacking order."""
PART_NAMES = tuple(name for name, _ in PARTS)
PART_SIZES = dict(PARTS)
PART_OFFSETS = {name: sum(count for _, count in PARTS[:i]) for i, (name, _) in enumerate(PARTS)}
"""Index of each part's first landmark among the stacked landmarks (body 0, left hand 33, right hand 54, face 75)."""
PART_SLICES = {name: slice(PART_OFFSETS[name], PART_OFFSETS[name] + count) for name, count in PARTS}
NUM_LANDMARKS = sum(PART_SIZES.values())  # 553


def stack_parts(parts: Mapping[str, np.ndarray]) -> np.ndarray:
    """``(..., 553, D)`` from the four parts ``{part: (..., K_part, D)}`` (e.g. ``Keypoints.parts()``)."""
    missing = [name for name in PART_NAMES if name not in parts]
    if missing:
        raise ValueError(f"stack_parts: parts {missing} missing; expected all of {list(PART_NAMES)}")
    return np.concatenate([parts[name] for name in PART_NAMES], axis=-2)


def split_parts(stacked):
    """``{part: (..., K_part, D)}`` views of stacked landmarks ``(..., 553, D)`` (NumPy or JAX arrays)."""
    if stacked.shape[-2] != NUM_LANDMARKS:
        raise ValueError(f"split_parts: {stacked.shape[-2]} landmarks on axis -2 (shape {stacked.shape}), "
                         f"expected the {NUM_LANDMARKS} stacked Holistic landmarks")
    return {name: stacked[..., part, :] for name, part in PART_SLICES.items()}
