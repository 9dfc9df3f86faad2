"""OpenPose-style keypoint layouts (BODY_25 + hands + face 70, BODY_25B, OpenPose COCO-18, HALPE_26, COCO-17,
COCO-WholeBody-133, BlazePose-33) -> MediaPipe Holistic landmark correspondences.

Sources: OpenPose's output doc (doc/02_output.md: BODY_25, hand and face keypoint orders), the HALPE full-body and
COCO-WholeBody keypoint definitions (as used by RTMPose / mmpose and Pose2Sim's `skeletons.py`), MediaPipe's Pose
(33), Hand (21) and Face Mesh (468 + 10 iris) landmark definitions, and the widely used iBUG-68 -> Face Mesh index
list. "Left"/"right" are the subject's own in all of them.

BODY_25B, OpenPose COCO-18, HALPE_26, COCO-17 and COCO-WholeBody-133 (`LAYOUTS` at the end) map by keypoint name: nose, eyes, ears, shoulders,
elbows, wrists, hips, knees and ankles to the MediaPipe landmark of the same name; heels to heels and big toes to
foot index where the layout has them; COCO-WholeBody's iBUG-68 face block and hands like OpenPose's face and hands.
The full table, per layout: docs/formats.md.

Body (MediaPipe Pose index <- OpenPose BODY_25 source):

| MediaPipe pose | name              | OpenPose source            |
|---------------:|-------------------|----------------------------|
| 0              | nose              | BODY_25 0 Nose             |
| 1              | left_eye_inner    | face 42 (left eye inner)   |
| 2              | left_eye          | BODY_25 16 LEye            |
| 3              | left_eye_outer    | face 45 (left eye outer)   |
| 4              | right_eye_inner   | face 39 (right eye inner)  |
| 5              | right_eye         | BODY_25 15 REye            |
| 6              | right_eye_outer   | face 36 (right eye outer)  |
| 7              | left_ear          | BODY_25 18 LEar            |
| 8              | right_ear         | BODY_25 17 REar            |
| 9              | mouth_left        | face 54 (left mouth corner)|
| 10             | mouth_right       | face 48 (right mouth corner)|
| 11 / 12        | left / right_shoulder | BODY_25 5 / 2          |
| 13 / 14        | left / right_elbow    | BODY_25 6 / 3          |
| 15 / 16        | left / right_wrist    | BODY_25 7 / 4          |
| 17-22          | pinky, index, thumb   | none (confidence 0): no BODY_25 counterpart; the hand arrays carry them |
| 23 / 24        | left / right_hip      | BODY_25 12 / 9         |
| 25 / 26        | left / right_knee     | BODY_25 13 / 10        |
| 27 / 28        | left / right_ankle    | BODY_25 14 / 11        |
| 29 / 30        | left / right_heel     | BODY_25 21 / 24        |
| 31 / 32        | left / right_foot_index | BODY_25 19 / 22 (big toe) |

BODY_25 1 Neck, 8 MidHip, 20 LSmallToe, 23 RSmallToe have no MediaPipe counterpart and are dropped.

Hands: OpenPose's 21 hand keypoints use MediaPipe Hand's order (wrist, thumb CMC MCP IP tip, index MCP PIP DIP tip,
middle, ring, pinky): identity; `hand_left_keypoints_2d` -> `left_hand`.

Face: iBUG-68 points 17-67 (brows, nose, eyes, lips) map to the Face Mesh vertices in `FACE_FROM_IBUG68`;
OpenPose 68 / 69 (right / left pupil) -> iris centres 468 / 473. The jaw contour 0-16 is dropped (confidence 0):
those points follow the face's silhouette, which slides over the skin as the head turns, so no fixed mesh vertex
matches them (SMPL-X's own landmark set leaves the contour out for the same reason). Every other Face Mesh landmark
gets confidence 0.
"""

import dataclasses

NUM_BODY25 = 25
NUM_OPENPOSE_HAND = 21
NUM_OPENPOSE_FACE = 70

BODY_FROM_BODY25 = {0: 0, 2: 16, 5: 15, 7: 18, 8: 17, 11: 5, 12: 2, 13: 6, 14: 3, 15: 7, 16: 4, 23: 12, 24: 9,
                    25: 13, 26: 10, 27: 14, 28: 11, 29: 21, 30: 24, 31: 19, 32: 22}
"""MediaPipe Pose index -> OpenPose BODY_25 index."""

BODY_FROM_FACE70 = {1: 42, 3: 45, 4: 39, 6: 36, 9: 54, 10: 48}
"""MediaPipe Pose index -> OpenPose face-70 index (eye corners, mouth corners)."""

FACE_FROM_IBUG68 = {
    # eyebrows: subject's right 17-21, left 22-26
    17: 71, 18: 63, 19: 105, 20: 66, 21: 107, 22: 336, 23: 296, 24: 334, 25: 293, 26: 301,
    # nose bridge 27-30, nostrils 31-35
    27: 168, 28: 197, 29: 5, 30: 4, 31: 75, 32: 97, 33: 2, 34: 326, 35: 305,
    # right eye 36-41 (outer corner, upper lid, inner corner, lower lid), left eye 42-47
    36: 33, 37: 160, 38: 158, 39: 133, 40: 153, 41: 144, 42: 362, 43: 385, 44: 387, 45: 263, 46: 373, 47: 380,
    # outer lips 48-59 from the right corner, inner lips 60-67
    48: 61, 49: 39, 50: 37, 51: 0, 52: 267, 53: 269, 54: 291, 55: 405, 56: 314, 57: 17, 58: 84, 59: 181,
    60: 78, 61: 82, 62: 13, 63: 312, 64: 308, 65: 317, 66: 14, 67: 87,
    # pupils -> iris centres
    68: 468, 69: 473,
}
"""OpenPose face-70 index -> MediaPipe Face Mesh index (the jaw contour 0-16 is left out on purpose)."""


NUM_IBUG = 68
"""Points of an iBUG-68 face block (COCO-WholeBody's face; OpenPose's face is these 68 + 2 pupils)."""

HALPE26_NAMES = ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
                 "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
                 "right_knee", "left_ankle", "right_ankle", "head", "neck", "hip", "left_big_toe", "right_big_toe",
                 "left_small_toe", "right_small_toe", "left_heel", "right_heel")
"""HALPE_26 keypoint order (0-16 are COCO-17's)."""

BODY_FROM_COCO17 = {0: 0, 2: 1, 5: 2, 7: 3, 8: 4, 11: 5, 12: 6, 13: 7, 14: 8, 15: 9, 16: 10, 23: 11, 24: 12,
                    25: 13, 26: 14, 27: 15, 28: 16}
"""MediaPipe Pose index -> COCO-17 index (nose, eyes, ears, shoulders, elbows, wrists, hips, knees, ankles)."""
BODY_FROM_HALPE26 = {**BODY_FROM_COCO17, 29: 24, 30: 25, 31: 20, 32: 21}
"""MediaPipe Pose index -> HALPE_26 index: COCO-17's, plus heels 24 / 25 and big toes 20 / 21 as foot index.
HALPE's head 17, neck 18, hip 19 and small toes 22 / 23 have no MediaPipe counterpart."""
BODY_FROM_BODY25B = {**BODY_FROM_COCO17, 29: 21, 30: 24, 31: 19, 32: 22}
"""MediaPipe Pose index -> OpenPose BODY_25B index. BODY_25B's 0-16 are COCO-17's (nose, left / right eye, ear,
shoulder, elbow, wrist, hip, knee, ankle), then 17 neck, 18 head top, 19-21 left big toe, small toe, heel, 22-24 the
right's (Pose2Sim's skeletons.py; OpenPose's experimental body_25b model). Heels 21 / 24, big toes 19 / 22 as foot
index; neck, head top and small toes have no MediaPipe counterpart."""
BODY_FROM_COCO18 = {0: 0, 2: 15, 5: 14, 7: 17, 8: 16, 11: 5, 12: 2, 13: 6, 14: 3, 15: 7, 16: 4, 23: 11, 24: 8,
                    25: 12, 26: 9, 27: 13, 28: 10}
"""MediaPipe Pose index -> OpenPose COCO-18 index (0 nose, 1 neck, 2-4 right shoulder, elbow, wrist, 5-7 the left's,
8-10 right hip, knee, ankle, 11-13 the left's, 14 / 15 right / left eye, 16 / 17 right / left ear: OpenPose's
doc/02_output.md and Pose2Sim's skeletons.py `COCO`). The neck has no MediaPipe counterpart."""
NUM_BLAZEPOSE = 33
BODY_FROM_BLAZEPOSE = {index: index for index in range(NUM_BLAZEPOSE)}
"""BlazePose (Pose2Sim's `BLAZEPOSE`, MediaPipe Pose's 33 landmarks written as OpenPose JSON): the identity."""
BODY_FROM_COCO133 = {**BODY_FROM_COCO17, 29: 19, 30: 22, 31: 17, 32: 20}
"""MediaPipe Pose index -> COCO-WholeBody index: COCO-17's, plus heels 19 / 22 and big toes 17 / 20 (small toes
18 / 21 dropped)."""


@dataclasses.dataclass(frozen=True)
class KeypointLayout:
    """Where one OpenPose-style layout's `pose_keypoints_2d` keeps each Holistic part."""

    name: str
    """The layout's name as Pose2Sim spells it (BODY_25, BODY_25B, COCO, HALPE_26, COCO_17, COCO_133, BLAZEPOSE)."""
    num_keypoints: int
    """Keypoints in `pose_keypoints_2d` (x, y, confidence each)."""
    body: dict[int, int]
    """MediaPipe Pose index -> index in `pose_keypoints_2d`."""
    face_start: int | None = None
    """First index of an iBUG-68 face block inside `pose_keypoints_2d` (None: the face, if any, comes from
    `face_keypoints_2d`)."""
    left_hand_start: int | None = None
    """First of the 21 left-hand keypoints inside `pose_keypoints_2d` (None: from `hand_left_keypoints_2d`)."""
    right_hand_start: int | None = None
    """First of the 21 right-hand keypoints inside `pose_keypoints_2d` (None: from `hand_right_keypoints_2d`)."""


LAYOUTS = {
    "body25": KeypointLayout("BODY_25", NUM_BODY25, BODY_FROM_BODY25),
    "halpe26": KeypointLayout("HALPE_26", 26, BODY_FROM_HALPE26),
    "coco17": KeypointLayout("COCO_17", 17, BODY_FROM_COCO17),
    "coco133": KeypointLayout("COCO_133", 133, BODY_FROM_COCO133, face_start=23, left_hand_start=91,
                              right_hand_start=112),
    "body25b": KeypointLayout("BODY_25B", NUM_BODY25, BODY_FROM_BODY25B),
    "coco18": KeypointLayout("COCO", 18, BODY_FROM_COCO18),
    "blazepose": KeypointLayout("BLAZEPOSE", NUM_BLAZEPOSE, BODY_FROM_BLAZEPOSE),
}
"""The layouts `load_openpose` reads, by the name its `layout` argument takes. Told apart by their keypoint counts,
except BODY_25 and BODY_25B (25 each): those by Pose2Sim's Config.toml, else by the anatomy
(`smplx_jax.io._openpose_layout`)."""

POSE2SIM_MODELS = {"BODY_25": "body25", "BODY_25B": "body25b", "COCO": "coco18", "HALPE_26": "halpe26",
                   "BODY_WITH_FEET": "halpe26", "COCO_17": "coco17", "BODY": "coco17", "COCO_133": "coco133",
                   "COCO_133_WRIST": "coco133", "WHOLE_BODY": "coco133", "WHOLE_BODY_WRIST": "coco133",
                   "BLAZEPOSE": "blazepose"}
"""Pose2Sim's Config.toml `[pose] pose_model` (upper-cased) -> layout name here. Pose2Sim >= 0.9 spells RTMLib's
models Body_with_feet (HALPE_26), Whole_body / Whole_body_wrist (COCO_133) and Body (COCO_17). Its BODY_135, MPII,
HALPE_68 / HALPE_136 and animal models are not read (no mapping onto Holistic checked on real files)."""
