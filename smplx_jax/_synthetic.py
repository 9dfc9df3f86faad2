"""Synthetic multi-view sequences with known ground truth: a ring of cameras, a plausible motion of a random body,
and MediaPipe-like detections with noise, gross outliers, hand dropouts and a left/right swap.

Used by ``smplx-jax demo``, the accuracy benchmark and the fitting tests. Everything is seeded: the same arguments give
the same sequence.

World frame (as in the shared Pose2Sim data): Z up, metres, the subject moves around the origin on the ground z = 0.
The model's own frame is Y up, so the generated ``global_orient`` carries a quarter turn about X plus the heading: a
fitter that only handles Y-up worlds fails here. Cameras follow OpenCV's conventions (x right, y down, z forward,
``x_cam = R @ x_world + t``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from smplx_jax import _tables
from smplx_jax._cameras import Cameras
from smplx_jax._mediapipe import keypoint_map, split_parts
from smplx_jax._mediapipe_map import BODY_LANDMARK_NAMES, KIND_JOINT, KIND_POINT, PARTS
from smplx_jax._model import SMPLXModel
from smplx_jax._params import FIELDS, BodyParams
from smplx_jax.io import Keypoints
from smplx_jax.io._atomic import atomic_write

# Cameras.
DEFAULT_IMAGE_SIZE = (1080, 1920)
"""Portrait width x height in pixels, like the shared real sequence; pass (1920, 1080) for landscape."""
DEFAULT_FOCAL_RANGE = (1400.0, 1700.0)
"""Focal lengths (px) drawn uniformly per camera."""
LOOK_AT_HEIGHT = 0.9
"""Height (m) of the point the cameras aim at: about the subject's hips."""
DISTORTION_STD = (0.04, 0.02, 0.0008, 0.0008, 0.004)
"""Standard deviation of k1 k2 p1 p2 k3: small lenses, a few pixels at the image corners."""

# Motion.
BETAS_STD = 0.8
MODEL_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Quarter turn about X taking the model's Y-up frame to the world's Z-up frame (model forward +Z -> world -Y)."""
FOOT_JOINTS = tuple(_tables.JOINT_INDEX[n] for n in (
    "left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe", "right_heel"))
GROUND_SOFTMIN_M = 0.01
"""Temperature (m) of the soft minimum over the foot points that puts the lower foot on the ground."""
GROUND_SMOOTHING_S = 0.08
"""Standard deviation (s) of the Gaussian that smooths the ground correction over time."""
FIST_CURL = (1.2, 1.35, 0.95)
"""Flexion (rad) of the three joints of each finger in a fist (MCP, PIP, DIP)."""
THUMB_CURL = (0.45, 0.55, 0.6)
HAND_CLOSURE_RANGE = (-0.15, 0.85)
"""Hand closure s: full hand pose = mean + s (fist - mean); 0 is the model's mean hand, 1 a fist."""

# Detections.
BODY_CONFIDENCE_RANGE = (0.6, 1.0)
LOW_CONFIDENCE_RATE = 0.05
"""Fraction of body landmarks given a low visibility in (0.05, 0.5), as MediaPipe does for occluded points."""
HAND_CONFIDENCE_RANGE = (0.75, 1.0)
"""Per hand and frame (MediaPipe's hand presence score), the same for the hand's 21 landmarks."""
FACE_CONFIDENCE = 0.9
MAX_FACE_ANGLE_DEG = 70.0
"""Face landmarks are detected only while the face turns less than this from the camera."""
OUTLIER_OFFSET_PX = (30.0, 300.0)
"""Gross outliers move a landmark this far (px, uniform) in a random direction, keeping a high confidence."""
OUTLIER_CONFIDENCE_RANGE = (0.7, 1.0)
MIN_DEPTH_M = 0.1
"""Landmarks closer than this to a camera's plane (or behind it) are not detected."""
MAX_DROPOUT_STRETCHES = 3
GT_CHUNK_FRAMES = 32
"""Frames skinned at once when writing ground-truth vertices (bounds memory to ~100 MB)."""


@dataclasses.dataclass(frozen=True, eq=False)
class SyntheticSequence:
    """A synthetic multi-view sequence and its ground truth. Masks index the detections as labelled (after the
    swap), so ``outliers["body"][c, f, k]`` refers to ``keypoints.body[c, f, k]``."""

    cameras: Cameras
    """The C cameras of the ring."""
    keypoints: Keypoints
    """MediaPipe-layout detections: ``(C, F, K, 3)`` x, y pixels and confidence per part."""
    params: BodyParams
    """Ground-truth parameters with a leading F axis (``betas`` the same in every frame)."""
    joints: np.ndarray
    """``(F, 127, 3)`` ground-truth joints, world metres."""
    mediapipe_3d: dict[str, np.ndarray]
    """Ground-truth landmarks ``{"body": (F,33,3), "left_hand": (F,21,3), "right_hand", "face": (F,478,3)}``, metres,
    NaN where the model has no counterpart."""
    swapped: np.ndarray
    """``(C, F)`` bool: frames of a view whose left and right labels (body sides and hands) are exchanged."""
    outliers: dict[str, np.ndarray]
    """``{"body": (C,F,33), "left_hand": (C,F,21), "right_hand": (C,F,21)}`` bool: gross outliers."""
    hand_missing: dict[str, np.ndarray]
    """``{"left_hand": (C,F), "right_hand": (C,F)}`` bool: hands dropped by the simulated detector."""

    @property
    def num_frames(self) -> int:
        return self.joints.shape[0]


# --------------------------------------------------------------------------------------------------------------------
# Cameras


def look_at(center: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera ``R, t`` (OpenCV: z towards ``target``, y down along ``-up``) of a camera at ``center``."""
    center, target, up = (np.asarray(v, np.float64) for v in (center, target, up))
    forward = target - center
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:
        raise ValueError(f"look_at: camera at {center.tolist()} looks along the up direction {up.tolist()}")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])
    return rotation, -rotation @ center


def _roll(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ring_cameras(
    num_cameras: int,
    *,
    radius: float = 3.5,
    height: float = 1.5,
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE,
    focal_range: tuple[float, float] = DEFAULT_FOCAL_RANGE,
    distortion: bool = True,
    jitter: float = 1.0,
    seed: int = 0,
    dtype=jnp.float64,
) -> Cameras:
    """A ring of cameras around the origin, all aiming at the subject's hips.

    Args:
        num_cameras: C >= 1, evenly spaced in azimuth.
        radius: horizontal distance (m) from the origin.
        height: camera height (m) above the ground z = 0 (world Z up).
        image_size: (width, height) in pixels; the default is portrait, (1920, 1080) is landscape.
        focal_range: focal lengths (px) drawn uniformly per camera.
        distortion: draw small OpenCV k1 k2 p1 p2 k3 (see ``DISTORTION_STD``); False gives ideal pinholes.
        jitter: scale of the random departures from a perfect ring (azimuth ±0.15 of the spacing, radius and height
            ±0.2 m, aim ±0.1 m, roll ±2°, principal point ±10 px); 0 for a perfect ring.
        seed: random seed.
        dtype: float dtype of the arrays.
    Returns:
        :class:`smplx_jax.Cameras` named ``cam01``, ``cam02``, ...
    """
    if int(num_cameras) < 1:
        raise ValueError(f"ring_cameras: num_cameras is {num_cameras}, expected at least 1")
    if radius <= 0:
        raise ValueError(f"ring_cameras: radius is {radius} m, expected a positive distance")
    width, image_height = (int(v) for v in image_size)
    if width <= 0 or image_height <= 0:
        raise ValueError(f"ring_cameras: image_size is {tuple(image_size)}, expected positive (width, height) pixels")
    rng = np.random.default_rng(seed)
    num = int(num_cameras)
    spacing = 2 * np.pi / num
    azimuth = np.arange(num) * spacing + rng.uniform(0, 2 * np.pi) + jitter * rng.uniform(-0.15, 0.15, num) * spacing
    distance = radius + jitter * rng.uniform(-0.2, 0.2, num)
    elevation = height + jitter * rng.uniform(-0.2, 0.2, num)
    rotations, translations, intrinsics = [], [], []
    for c in range(num):
        center = np.array([distance[c] * np.cos(azimuth[c]), distance[c] * np.sin(azimuth[c]), elevation[c]])
        target = np.array([0.0, 0.0, LOOK_AT_HEIGHT]) + jitter * rng.uniform(-0.1, 0.1, 3)
        rotation, _ = look_at(center, target)
        rotation = _roll(jitter * np.deg2rad(rng.uniform(-2, 2))) @ rotation
        rotations.append(rotation)
        translations.append(-rotation @ center)
        focal = rng.uniform(*focal_range)
        aspect = 1.0 + jitter * rng.normal(0.0, 0.002)
        principal = np.array([(width - 1) / 2, (image_height - 1) / 2]) + jitter * rng.uniform(-10, 10, 2)
        intrinsics.append(np.array([[focal, 0.0, principal[0]], [0.0, focal * aspect, principal[1]], [0, 0, 1.0]]))
    dist = rng.normal(0.0, DISTORTION_STD, (num, 5)) if distortion else np.zeros((num, 5))
    return Cameras(
        names=tuple(f"cam{c + 1:02d}" for c in range(num)),
        image_size=jnp.asarray(np.tile([width, image_height], (num, 1)), jnp.int32),
        K=jnp.asarray(np.stack(intrinsics), dtype),
        dist=jnp.asarray(dist, dtype),
        R=jnp.asarray(np.stack(rotations), dtype),
        t=jnp.asarray(np.stack(translations), dtype),
    )


# --------------------------------------------------------------------------------------------------------------------
# Motion


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` rotations by ``angle (F,)`` radians about the x, y or z axis."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i], out[..., i, j], out[..., j, i], out[..., j, j] = c, -s, s, c
    return out


def _rotation(*factors: tuple[int, np.ndarray]) -> np.ndarray:
    """Product of axis rotations, leftmost applied last: ``_rotation((2, a), (0, b)) = Rz(a) @ Rx(b)``."""
    out = _axis_rotation(*factors[-1])
    for axis, angle in reversed(factors[:-1]):
        out = _axis_rotation(axis, angle) @ out
    return out


def _axis_angle(rotations: np.ndarray) -> np.ndarray:
    return _matrix_to_axis_angle_np(rotations)


MIRROR = np.array([1.0, -1.0, -1.0])
"""An axis-angle rotation of the subject's left side maps to the right side's by negating y and z (the model's
sagittal plane is x = 0)."""


def _wave(t: np.ndarray, rng: np.random.Generator, freq_range: tuple[float, float]) -> np.ndarray:
    """A unit sinusoid of random frequency (Hz) and phase."""
    return np.sin(2 * np.pi * rng.uniform(*freq_range) * t + rng.uniform(0, 2 * np.pi))


def _limb_angles(t: np.ndarray, phase: np.ndarray, rng: np.random.Generator, style: dict) -> dict[str, np.ndarray]:
    """Axis-angles (F, 3) of one side's limb joints in the left side's convention, for gait phase ``phase``.

    Model axes: x to the subject's left, y up, z forward. Hip flexion is -x, knee flexion +x, ankle plantar flexion +x,
    the left arm lowers about -z and swings back about +x, the left elbow flexes about -y.
    """
    lift = ((1.0 + np.sin(phase)) / 2.0) ** 3  # 1 with the leg raised, about 0 when it stands
    slow_arm = _wave(t, rng, (0.12, 0.3))
    zero = np.zeros_like(t)
    hip = _rotation((2, 0.06 + 0.03 * _wave(t, rng, (0.1, 0.3))), (0, -(0.05 + style["step"] * lift)))
    knee = _rotation((0, 0.08 + 1.5 * style["step"] * lift))
    ankle = _rotation((0, 0.05 + 0.25 * lift))
    shoulder = _rotation((0, style["swing"] * np.sin(phase)), (1, 0.15 * _wave(t, rng, (0.1, 0.3))),
                         (2, -0.95 + 0.3 * slow_arm))
    elbow = _rotation((1, -(0.6 + 0.25 * np.sin(phase + 0.5) + 0.25 * _wave(t, rng, (0.15, 0.35)))))
    wrist = _rotation((2, 0.15 * _wave(t, rng, (0.3, 0.6))), (0, 0.2 * _wave(t, rng, (0.2, 0.5))))
    collar = _rotation((2, 0.05 * slow_arm))
    return {
        "hip": _axis_angle(hip), "knee": _axis_angle(knee), "ankle": _axis_angle(ankle),
        "foot": np.stack([0.1 * lift, zero, zero], -1), "collar": _axis_angle(collar),
        "shoulder": _axis_angle(shoulder), "elbow": _axis_angle(elbow), "wrist": _axis_angle(wrist),
    }


_BODY_SLOTS = {  # index into body_pose (joint - 1) of each side's limb joint
    "hip": ("left_hip", "right_hip"), "knee": ("left_knee", "right_knee"), "ankle": ("left_ankle", "right_ankle"),
    "foot": ("left_foot", "right_foot"), "collar": ("left_collar", "right_collar"),
    "shoulder": ("left_shoulder", "right_shoulder"), "elbow": ("left_elbow", "right_elbow"),
    "wrist": ("left_wrist", "right_wrist"),
}


def _body_pose(t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Stepping in place with swinging arms, a twisting spine and a turning head.

    Returns the pelvis rotation in the model frame ``(F, 3, 3)`` and ``body_pose (F, 21, 3)``.
    """
    phase = 2 * np.pi * rng.uniform(0.7, 1.0) * t + rng.uniform(0, 2 * np.pi)
    style = {"step": rng.uniform(0.45, 0.75), "swing": rng.uniform(0.25, 0.45)}
    body = np.zeros(t.shape + (_tables.NUM_BODY_JOINTS, 3))
    for side, side_phase in enumerate((phase, phase + np.pi)):
        angles = _limb_angles(t, side_phase, rng, style)
        for part, names in _BODY_SLOTS.items():
            body[:, _tables.JOINT_INDEX[names[side]] - 1] = angles[part] * (MIRROR if side else 1.0)
    turn = _wave(t, rng, (0.15, 0.35))
    spine_lean = 0.05 * _wave(t, rng, (0.1, 0.25))
    for name, share in (("spine1", 0.4), ("spine2", 0.3), ("spine3", 0.3)):
        spine = _rotation((1, share * 0.25 * np.sin(phase)), (2, share * spine_lean),
                          (0, share * (0.1 + 0.05 * np.sin(2 * phase))))
        body[:, _tables.JOINT_INDEX[name] - 1] = _axis_angle(spine)
    nod = 0.12 * _wave(t, rng, (0.2, 0.5))
    for name, share in (("neck", 0.4), ("head", 0.6)):
        body[:, _tables.JOINT_INDEX[name] - 1] = _axis_angle(_rotation((1, share * 0.6 * turn), (0, share * nod)))
    pelvis = _rotation((1, -0.1 * np.sin(phase)), (2, 0.04 * np.sin(phase)))
    return pelvis, body


def _hand_pose(model: SMPLXModel, t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Hands opening and closing, the fingers in a short wave: ``(F, 15, 3)`` each, relative to the model's mean."""
    fist = np.zeros((_tables.NUM_HAND_JOINTS, 3))
    for finger in range(4):  # index, middle, pinky, ring: curl towards the palm, about -z on the left hand
        fist[3 * finger : 3 * finger + 3, 2] = -np.asarray(FIST_CURL)
    thumb_axis = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)  # moves the thumb across the palm
    fist[12:15] = np.asarray(THUMB_CURL)[:, None] * thumb_axis
    low, high = HAND_CLOSURE_RANGE
    hands = []
    for side, mean in enumerate((model.hand_mean_left, model.hand_mean_right)):
        mean = np.asarray(mean, np.float64).reshape(_tables.NUM_HAND_JOINTS, 3)
        target = fist * (MIRROR if side else 1.0)
        base = 2 * np.pi * rng.uniform(0.3, 0.6) * t + rng.uniform(0, 2 * np.pi)
        finger_lag = np.array([0.0, 0.3, 0.9, 0.6, -0.4])  # index, middle, pinky, ring, thumb
        closure = low + (high - low) * (1.0 + np.sin(base[:, None] - finger_lag)) / 2.0  # (F, 5)
        closure = np.repeat(closure, 3, axis=1)  # (F, 15)
        hands.append(closure[..., None] * (target - mean))
    return hands[0], hands[1]


def _hand_params(model: SMPLXModel, hand_pose: np.ndarray, components) -> np.ndarray:
    """Axis-angle hand pose, or its least-squares PCA coefficients when the model uses PCA hands."""
    if not model.use_pca:
        return hand_pose
    flat = hand_pose.reshape(hand_pose.shape[0], -1)
    basis = np.asarray(components, np.float64)  # (P, 45): pose = coefficients @ basis
    coefficients, *_ = np.linalg.lstsq(basis.T, flat.T, rcond=None)
    return coefficients.T


def _gaussian_smooth(signal: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Smooth a ``(F,)`` signal along time with a Gaussian (edges reflected)."""
    if sigma_frames < 0.5 or signal.shape[0] < 2:
        return signal
    half = int(np.ceil(3 * sigma_frames))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma_frames) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(signal, half, mode="reflect" if signal.shape[0] > half else "edge")
    return np.convolve(padded, kernel, mode="valid")


def _einsum(subscripts: str, *operands: np.ndarray) -> np.ndarray:
    return np.einsum(subscripts, *operands, optimize=True)  # contract with BLAS where possible


def _rodrigues_np(axis_angle: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices of axis-angle vectors ``(..., 3)`` (float64 numpy)."""
    theta = np.linalg.norm(axis_angle, axis=-1, keepdims=True)
    axis = axis_angle / np.where(theta < 1e-12, 1.0, theta)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(axis.shape[:-1] + (3, 3))
    s, c = np.sin(theta)[..., None], np.cos(theta)[..., None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def _pose_np(model: SMPLXModel, params: dict[str, np.ndarray], ids: np.ndarray) -> tuple[np.ndarray, ...]:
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
        hands.append((pose + arr(getattr(model, f"hand_mean_{side}"))).reshape(num, _tables.NUM_HAND_JOINTS, 3))
    full = np.concatenate([params["global_orient"][:, None], params["body_pose"], params["jaw_pose"][:, None],
                           params["leye_pose"][:, None], params["reye_pose"][:, None], *hands], axis=1)
    rotations = _rodrigues_np(full)  # (F, 55, 3, 3)
    features = (rotations[:, 1:] - np.eye(3)).reshape(num, _tables.NUM_POSE_BASIS)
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


def _keypoints_np(model: SMPLXModel, params: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 127 joints ``(F, 127, 3)``, the 553 stacked MediaPipe landmarks ``(F, 553, 3)`` (NaN where none) and the
    direction the face looks at ``(F, 3)`` (the head's rotation applied to the model's forward +z)."""
    table = keypoint_map(model)
    ids = table.point_vertex_ids
    joints, points, rotations = _pose_np(model, params, ids)
    kind = table.kind
    out = np.full((joints.shape[0], kind.size, 3), np.nan)
    is_joint = kind == KIND_JOINT
    out[:, is_joint] = joints[:, table.joint[is_joint]]
    is_point = kind == KIND_POINT
    if is_point.any():
        corners = points[:, np.searchsorted(ids, table.vertices[is_point])]  # (F, P, 3 corners, 3)
        out[:, is_point] = _einsum("fpic,pi->fpc", corners, table.weights[is_point])
    return joints, out, rotations[:, _tables.JOINT_INDEX["head"], :, 2]


def _matrix_to_axis_angle_np(matrix: np.ndarray) -> np.ndarray:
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


def synthetic_motion(model: SMPLXModel, num_frames: int, *, fps: float = 30.0, seed: int = 0) -> BodyParams:
    """A few seconds of plausible motion of a random body, in a Z-up world.

    The subject steps in place while drifting slowly over the ground around the origin and turning about the world
    vertical; arms swing against the legs and rise and fall, the spine twists, the head turns and nods, the eyes
    look around, the jaw opens and closes, the expression varies and the hands open and close (fingers in a short
    wave), all from smooth sinusoids within human ranges. The lower foot touches the ground z = 0.

    Args:
        model: the body model (its betas, expression and hand conventions are used: axis-angle hands relative to
            the model's hand mean, or PCA coefficients when ``model.use_pca``).
        num_frames: F >= 1.
        fps: frames per second.
        seed: random seed (body shape and motion).
    Returns:
        :class:`BodyParams` with leading axis F in the model's dtype; ``betas`` (drawn from N(0, 0.8²)) repeated in
        every frame.
    """
    if int(num_frames) < 1:
        raise ValueError(f"synthetic_motion: num_frames is {num_frames}, expected at least 1")
    if not fps > 0:
        raise ValueError(f"synthetic_motion: fps is {fps}, expected a positive frame rate")
    num = int(num_frames)
    rng = np.random.default_rng(seed)
    t = np.arange(num) / float(fps)
    betas = rng.normal(0.0, BETAS_STD, model.num_betas)
    pelvis, body_pose = _body_pose(t, rng)
    left_hand, right_hand = _hand_pose(model, t, rng)

    turn_rate = rng.choice([-1, 1]) * rng.uniform(0.25, 0.5)  # rad/s about the world vertical
    heading = rng.uniform(0, 2 * np.pi) + turn_rate * t + 0.2 * _wave(t, rng, (0.1, 0.2))
    world = _axis_rotation(2, heading) @ MODEL_UP @ pelvis
    drift = np.stack([0.35 * _wave(t, rng, (0.05, 0.15)), 0.35 * _wave(t, rng, (0.05, 0.15)), np.zeros(num)], -1)

    jaw_opening = 0.05 + 0.15 * (1.0 - _wave(t, rng, (0.3, 0.7)))
    gaze = _rotation((1, 0.15 * _wave(t, rng, (0.2, 0.5))), (0, 0.08 * _wave(t, rng, (0.2, 0.5))))
    expression = np.stack(
        [rng.uniform(0.5, 1.5) / (1.0 + k / 5.0) * _wave(t, rng, (0.15, 0.6)) for k in range(model.num_expression)],
        axis=-1,
    ).reshape(num, model.num_expression)
    eyes = _axis_angle(gaze)

    def as_params(transl):
        fields = {
            "betas": np.broadcast_to(betas, (num, model.num_betas)),
            "expression": expression,
            "global_orient": _axis_angle(world),
            "transl": transl,
            "body_pose": body_pose,
            "jaw_pose": np.stack([jaw_opening, np.zeros(num), np.zeros(num)], -1),
            "leye_pose": eyes,
            "reye_pose": eyes,
            "left_hand_pose": _hand_params(model, left_hand, model.hand_components_left),
            "right_hand_pose": _hand_params(model, right_hand, model.hand_components_right),
        }
        return fields

    # Place the pelvis over the drift path and the lower foot on the ground: joints move rigidly with transl.
    joints, _, _ = _keypoints_np(model, as_params(drift))
    feet = joints[:, FOOT_JOINTS, 2]
    lowest = feet.min(axis=1)
    soft_lowest = lowest - GROUND_SOFTMIN_M * np.log(np.exp(-(feet - lowest[:, None]) / GROUND_SOFTMIN_M).sum(1))
    ground = _gaussian_smooth(soft_lowest, GROUND_SMOOTHING_S * fps)
    shift = np.zeros((num, 3))
    shift[:, :2] = drift[:, :2] - joints[:, 0, :2]
    shift[:, 2] = -ground
    return BodyParams(**{k: jnp.asarray(v, model.dtype) for k, v in as_params(drift + shift).items()})


# --------------------------------------------------------------------------------------------------------------------
# Detections


def _body_swap_permutation() -> np.ndarray:
    """Index permutation of the 33 body landmarks exchanging every left_* with its right_* counterpart."""
    names = list(BODY_LANDMARK_NAMES)

    def mirrored(name):
        if "left" in name:
            return name.replace("left", "right")
        return name.replace("right", "left")

    return np.array([names.index(mirrored(n)) for n in names])


def _part_slices() -> dict[str, slice]:
    """Where each Holistic part lies among the 553 stacked landmarks."""
    slices, start = {}, 0
    for part, count in PARTS:
        slices[part] = slice(start, start + count)
        start += count
    return slices


def _faces_camera(cameras: Cameras, joints: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """``(C, F)`` bool: the face (looking along ``facing (F, 3)``, unit) turns less than ``MAX_FACE_ANGLE_DEG`` away
    from the camera (a face detector needs to see it; the back of the head gives no face landmarks)."""
    nose = joints[:, _tables.JOINT_INDEX["nose"]]
    rotation, translation = np.asarray(cameras.R, np.float64), np.asarray(cameras.t, np.float64)
    centers = -np.einsum("cji,cj->ci", rotation, translation)  # -R^T t
    to_camera = centers[:, None, :] - nose[None]
    to_camera /= np.linalg.norm(to_camera, axis=-1, keepdims=True)
    return np.sum(to_camera * facing[None], axis=-1) > np.cos(np.deg2rad(MAX_FACE_ANGLE_DEG))


def _dropout_mask(rng: np.random.Generator, num_frames: int, fraction: float) -> np.ndarray:
    """``(F,)`` bool with round(fraction F) True frames in 1 to 3 contiguous stretches at random places."""
    missing = int(round(fraction * num_frames))
    mask = np.zeros(num_frames, bool)
    if missing == 0:
        return mask
    if missing >= num_frames:
        return ~mask
    kept = num_frames - missing
    stretches = int(min(MAX_DROPOUT_STRETCHES, missing, kept + 1, max(1, missing // 8)))
    stretches = int(rng.integers(1, stretches + 1))
    lengths = np.diff(np.concatenate([[0], np.sort(rng.choice(np.arange(1, missing), stretches - 1, replace=False)),
                                      [missing]]))
    # Gaps between stretches need at least one kept frame; spread the remaining kept frames over all gaps.
    spare = kept - (stretches - 1)
    cuts = np.sort(rng.choice(np.arange(spare + stretches), stretches, replace=False))
    gaps = np.diff(np.concatenate([[-1], cuts, [spare + stretches]])) - 1
    gaps[1:-1] += 1
    start = 0
    for k in range(stretches):
        start += gaps[k]
        mask[start : start + lengths[k]] = True
        start += lengths[k]
    return mask


def _project_np(cameras: Cameras, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NumPy twin of :func:`smplx_jax._cameras.project` (same conventions, float64): points ``(F, N, 3)`` ->
    pixels ``(C, F, N, 2)`` and depth ``(C, F, N)``."""
    rotation, translation = np.asarray(cameras.R, np.float64), np.asarray(cameras.t, np.float64)
    intrinsics, dist = np.asarray(cameras.K, np.float64), np.asarray(cameras.dist, np.float64)
    # x_cam[c, f, n, i] = sum_j R[c, i, j] points[f, n, j] + t[c, i]
    x_cam = np.einsum("cij,fnj->cfni", rotation, points) + translation[:, None, None, :]
    depth = x_cam[..., 2]
    xy = x_cam[..., :2] / np.where(depth == 0, 1.0, depth)[..., None]
    k1, k2, p1, p2, k3 = (dist[:, i, None, None] for i in range(5))
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    distorted = np.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                          y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y], -1)
    pixels = np.einsum("cij,cfnj->cfni", intrinsics[:, :2, :2], distorted) + intrinsics[:, None, None, :2, 2]
    return pixels, depth


def synthetic_sequence(
    model: SMPLXModel,
    *,
    num_cameras: int = 4,
    num_frames: int = 100,
    fps: float = 30.0,
    noise_px: float = 2.5,
    outlier_rate: float = 0.05,
    hand_dropout: float = 1 / 3,
    hand_dropout_shared: bool = False,
    swap_view: int | None = 1,
    swap_frames: int = 20,
    cameras: Cameras | None = None,
    seed: int = 0,
) -> SyntheticSequence:
    """A synthetic multi-view sequence: motion, cameras and MediaPipe-like detections with known corruptions.

    Detections are the model's MediaPipe landmarks projected (with distortion) into each camera, then:
    Gaussian noise of ``noise_px`` per pixel axis; ``outlier_rate`` of the body and hand landmarks moved 30-300 px
    with a high confidence; each hand dropped (confidence 0) in ``hand_dropout`` of the frames, in 1-3 contiguous
    stretches; confidence 0 where the model has no counterpart, behind the camera or outside the image, and for the
    face when it turns more than 70° away from the camera; body confidences like MediaPipe's visibility (0.6-1.0, 5%
    of them below 0.5), hands 0.75-1.0 per hand and frame, face 0.9; finally ``swap_view`` has its left and right labels (body sides and the two hands) exchanged for
    ``swap_frames`` consecutive frames starting at a random frame.

    Args:
        model: the body model (must have a MediaPipe map).
        num_cameras: C, for :func:`ring_cameras` (ignored when ``cameras`` is given).
        num_frames: F.
        fps: frames per second.
        noise_px: standard deviation of the pixel noise per axis.
        outlier_rate: fraction of detected body and hand landmarks that are gross outliers, in [0, 1].
        hand_dropout: fraction of frames in which each hand is missing, in [0, 1].
        hand_dropout_shared: the same missing stretches in every view (default: drawn per view).
        swap_view: index of the view with a left/right swap, or None for none.
        swap_frames: length of the swap in frames (the whole sequence when longer than F).
        cameras: cameras to use instead of a ring.
        seed: random seed of everything (cameras, motion, detections).
    Returns:
        :class:`SyntheticSequence`.
    """
    for name, value in (("outlier_rate", outlier_rate), ("hand_dropout", hand_dropout)):
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"synthetic_sequence: {name} is {value}, expected a fraction in [0, 1]")
    if noise_px < 0:
        raise ValueError(f"synthetic_sequence: noise_px is {noise_px}, expected a standard deviation >= 0 pixels")
    if cameras is None:
        cameras = ring_cameras(num_cameras, seed=seed, dtype=model.dtype)
    num_views = cameras.num_cameras
    if swap_view is not None:
        if not 0 <= swap_view < num_views:
            raise ValueError(f"synthetic_sequence: swap_view is {swap_view}, expected a view in 0..{num_views - 1} "
                             "or None for no swap")
        if swap_frames < 0:
            raise ValueError(f"synthetic_sequence: swap_frames is {swap_frames}, expected a length >= 0 frames")
    params = synthetic_motion(model, num_frames, fps=fps, seed=seed)
    joints, landmarks, facing = _keypoints_np(model, {k: np.asarray(getattr(params, k), np.float64) for k in FIELDS})
    rng = np.random.default_rng([seed, 1])

    finite = np.isfinite(landmarks).all(-1)  # (F, 553)
    pixels, depth = _project_np(cameras, np.where(finite[..., None], landmarks, 0.0))  # (C, F, 553, 2), (C, F, 553)
    size = np.asarray(cameras.image_size, np.float64)[:, None, None, :]
    inside = ((pixels >= 0) & (pixels <= size - 1)).all(-1)
    visible = finite[None] & (depth > MIN_DEPTH_M) & inside  # (C, F, 553)
    visible[..., _part_slices()["face"]] &= _faces_camera(cameras, joints, facing)[..., None]

    shape = (num_views, num_frames)
    parts = _part_slices()
    confidence = np.zeros(visible.shape)
    body = parts["body"]
    body_conf = rng.uniform(*BODY_CONFIDENCE_RANGE, shape + (33,))
    low = rng.uniform(size=shape + (33,)) < LOW_CONFIDENCE_RATE
    confidence[..., body] = np.where(low, rng.uniform(0.05, 0.5, shape + (33,)), body_conf)
    hand_missing = {}
    for part in ("left_hand", "right_hand"):
        confidence[..., parts[part]] = rng.uniform(*HAND_CONFIDENCE_RANGE, shape)[..., None]
        if hand_dropout_shared:
            missing = np.broadcast_to(_dropout_mask(rng, num_frames, hand_dropout), shape).copy()
        else:
            missing = np.stack([_dropout_mask(rng, num_frames, hand_dropout) for _ in range(num_views)])
        confidence[..., parts[part]] *= ~missing[..., None]
        hand_missing[part] = missing
    confidence[..., parts["face"]] = FACE_CONFIDENCE
    confidence *= visible

    detected = pixels + rng.normal(0.0, 1.0, pixels.shape) * noise_px
    outlier = np.zeros(visible.shape, bool)
    limbs = np.zeros(visible.shape[-1], bool)
    for part in ("body", "left_hand", "right_hand"):
        limbs[parts[part]] = True
    outlier[..., limbs] = (rng.uniform(size=shape + (int(limbs.sum()),)) < outlier_rate) & (confidence[..., limbs] > 0)
    angle = rng.uniform(0, 2 * np.pi, outlier.shape)
    offset = rng.uniform(*OUTLIER_OFFSET_PX, outlier.shape)
    moved = detected + offset[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)
    moved = np.clip(moved, 0.0, size - 1)
    detected = np.where(outlier[..., None], moved, detected)
    confidence = np.where(outlier, np.maximum(confidence, rng.uniform(*OUTLIER_CONFIDENCE_RANGE, outlier.shape)),
                          confidence)
    detected = np.where(confidence[..., None] > 0, detected, 0.0)

    swapped = np.zeros(shape, bool)
    if swap_view is not None and swap_frames > 0:
        length = min(int(swap_frames), num_frames)
        first = int(rng.integers(0, num_frames - length + 1))
        swapped[swap_view, first : first + length] = True
    order = np.arange(visible.shape[-1])
    order[body] = _body_swap_permutation()
    order[parts["left_hand"]], order[parts["right_hand"]] = (np.arange(21) + parts["right_hand"].start,
                                                           np.arange(21) + parts["left_hand"].start)
    stacked = np.concatenate([detected, confidence[..., None], outlier[..., None]], -1)
    stacked = np.where(swapped[..., None, None], stacked[..., order, :], stacked)
    hands = np.stack([hand_missing["left_hand"], hand_missing["right_hand"]], -1)
    hands = np.where(swapped[..., None], hands[..., ::-1], hands)

    detections = split_parts(np.concatenate([stacked[..., :2], stacked[..., 2:3]], -1).astype(np.float32))
    keypoints = Keypoints(
        camera_names=tuple(cameras.names),
        fps=float(fps),
        image_size=np.asarray(cameras.image_size, np.int64),
        **{part: np.ascontiguousarray(detections[part]) for part, _ in PARTS},
    )
    outlier_parts = split_parts(stacked[..., 3:4] > 0.5)
    return SyntheticSequence(
        cameras=cameras,
        keypoints=keypoints,
        params=params,
        joints=joints,
        mediapipe_3d=split_parts(landmarks),
        swapped=swapped,
        outliers={part: outlier_parts[part][..., 0] for part in ("body", "left_hand", "right_hand")},
        hand_missing={"left_hand": hands[..., 0], "right_hand": hands[..., 1]},
    )


# --------------------------------------------------------------------------------------------------------------------
# Ground truth file


def save_ground_truth(path: str | Path, sequence: SyntheticSequence, *, model: SMPLXModel | None = None) -> Path:
    """Write the ground truth as ``.npz``: ``joints (F,127,3)`` metres, the BodyParams fields (``betas (B,)``
    shared, the others with a leading F), ``fps``, ``swapped (C,F)``, ``camera_names``, the MediaPipe landmarks as
    ``mediapipe_<part>`` and, when ``model`` is given, ``vertices (F,V,3)`` float32. Written atomically."""
    path = Path(path)
    arrays = {"joints": np.asarray(sequence.joints, np.float64)}
    for name in FIELDS:
        value = np.asarray(getattr(sequence.params, name))
        arrays[name] = value[0] if name == "betas" else value
    arrays["fps"] = np.asarray(sequence.keypoints.fps, np.float64)
    arrays["swapped"] = sequence.swapped
    arrays["camera_names"] = np.asarray(sequence.keypoints.camera_names)
    for part, value in sequence.mediapipe_3d.items():
        arrays[f"mediapipe_{part}"] = value
    if model is not None:
        params = {k: np.asarray(getattr(sequence.params, k), np.float64) for k in FIELDS}
        everything = np.arange(model.num_vertices)
        chunks = [_pose_np(model, {k: v[i : i + GT_CHUNK_FRAMES] for k, v in params.items()}, everything)[1]
                  for i in range(0, sequence.num_frames, GT_CHUNK_FRAMES)]
        arrays["vertices"] = np.concatenate(chunks).astype(np.float32)
    with atomic_write(path) as temp:
        with open(temp, "wb") as handle:
            np.savez(handle, **arrays)
    return path
