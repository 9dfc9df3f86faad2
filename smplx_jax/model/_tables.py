"""Index tables of the SMPL-X body model.

Sources: the SMPL-X paper (Pavlakos et al. 2019) and the reference smplx package (0.1.28): joint order from
smplx/joint_names.py, vertex ids of the extra joints from smplx/vertex_ids.py, kinematic tree from the
official model files' kintree_table.
"""

from __future__ import annotations

NUM_JOINTS = 55
"""Kinematic joints: pelvis, 21 body joints, jaw, two eyes, 15 per hand."""
NUM_BODY_JOINTS = 21
NUM_HAND_JOINTS = 15
NUM_EXTRA_JOINTS = 21
"""Vertex-based joints: nose, eyes, ears, big and small toes, heels, five fingertips per hand."""
NUM_FACE_LANDMARKS = 51
"""The 51 inner landmarks of the iBUG 68-point scheme (points 17..67) embedded on the mesh."""
NUM_OUTPUT_JOINTS = NUM_JOINTS + NUM_EXTRA_JOINTS + NUM_FACE_LANDMARKS  # 127
NUM_POSE_BASIS = (NUM_JOINTS - 1) * 9  # 486 pose-corrective blend shapes
SMPLX_NUM_VERTICES = 10475
SMPLX_NUM_FACES = 20908
ROOT_PARENT_IN_FILE = 2**32 - 1
"""How the official files store the root's parent in kintree_table (-1 as an unsigned 32-bit integer)."""

SMPLX_PARENTS = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15,
    20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
    21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53,
)
"""Parent of each of the 55 kinematic joints (root: -1), as in the official SMPL-X files."""

SMPLX_EXTRA_VERTEX_IDS = (
    9120, 9929, 9448, 616, 6,  # nose, right eye, left eye, right ear, left ear
    5770, 5780, 8846, 8463, 8474, 8635,  # left big toe, small toe, heel; right big toe, small toe, heel
    5361, 4933, 5058, 5169, 5286,  # left thumb, index, middle, ring, pinky tips
    8079, 7669, 7794, 7905, 8022,  # right thumb, index, middle, ring, pinky tips
)
"""Vertices of the official SMPL-X mesh read as the 21 extra joints, in the reference package's order."""

SMPLX_JOINT_NAMES = (
    'pelvis', 'left_hip', 'right_hip', 'spine1', 'left_knee', 'right_knee',
    'spine2', 'left_ankle', 'right_ankle', 'spine3', 'left_foot', 'right_foot',
    'neck', 'left_collar', 'right_collar', 'head', 'left_shoulder', 'right_shoulder',
    'left_elbow', 'right_elbow', 'left_wrist', 'right_wrist', 'jaw', 'left_eye_smplhf',
    'right_eye_smplhf', 'left_index1', 'left_index2', 'left_index3', 'left_middle1', 'left_middle2',
    'left_middle3', 'left_pinky1', 'left_pinky2', 'left_pinky3', 'left_ring1', 'left_ring2',
    'left_ring3', 'left_thumb1', 'left_thumb2', 'left_thumb3', 'right_index1', 'right_index2',
    'right_index3', 'right_middle1', 'right_middle2', 'right_middle3', 'right_pinky1', 'right_pinky2',
    'right_pinky3', 'right_ring1', 'right_ring2', 'right_ring3', 'right_thumb1', 'right_thumb2',
    'right_thumb3', 'nose', 'right_eye', 'left_eye', 'right_ear', 'left_ear',
    'left_big_toe', 'left_small_toe', 'left_heel', 'right_big_toe', 'right_small_toe', 'right_heel',
    'left_thumb', 'left_index', 'left_middle', 'left_ring', 'left_pinky', 'right_thumb',
    'right_index', 'right_middle', 'right_ring', 'right_pinky', 'right_eye_brow1', 'right_eye_brow2',
    'right_eye_brow3', 'right_eye_brow4', 'right_eye_brow5', 'left_eye_brow5', 'left_eye_brow4', 'left_eye_brow3',
    'left_eye_brow2', 'left_eye_brow1', 'nose1', 'nose2', 'nose3', 'nose4',
    'right_nose_2', 'right_nose_1', 'nose_middle', 'left_nose_1', 'left_nose_2', 'right_eye1',
    'right_eye2', 'right_eye3', 'right_eye4', 'right_eye5', 'right_eye6', 'left_eye4',
    'left_eye3', 'left_eye2', 'left_eye1', 'left_eye6', 'left_eye5', 'right_mouth_1',
    'right_mouth_2', 'right_mouth_3', 'mouth_top', 'left_mouth_3', 'left_mouth_2', 'left_mouth_1',
    'left_mouth_5', 'left_mouth_4', 'mouth_bottom', 'right_mouth_4', 'right_mouth_5', 'right_lip_1',
    'right_lip_2', 'lip_top', 'left_lip_2', 'left_lip_1', 'left_lip_3', 'lip_bottom',
    'right_lip_3',
)
"""Names of the 127 output joints: 55 kinematic, 21 vertex-based, 51 face landmarks."""

JOINT_INDEX = {name: index for index, name in enumerate(SMPLX_JOINT_NAMES)}
LEFT_HAND_JOINTS = tuple(range(25, 40))
RIGHT_HAND_JOINTS = tuple(range(40, 55))
