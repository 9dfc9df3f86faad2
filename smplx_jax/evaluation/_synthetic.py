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

from smplx_jax.cameras import Cameras
from smplx_jax.evaluation._numpy_forward import keypoints_np, pose_np
from smplx_jax.evaluation._synthetic_motion import synthetic_motion
from smplx_jax.io import atomic_write
from smplx_jax.landmarks import (BODY_LANDMARK_NAMES, NUM_BODY_LANDMARKS, NUM_HAND_LANDMARKS, PART_NAMES, PART_SLICES,
                                 Keypoints, split_parts)
from smplx_jax.model import FIELDS, BodyParams, SMPLXModel, tables

# Cameras.
DEFAULT_IMAGE_SIZE = (1080, 1920)
"""Portrait width x height in pixels, like the shared real sequence; pass (1920, 1080) for landscape."""
DEFAULT_FOCAL_RANGE = (1400.0, 1700.0)
"""Focal lengths (px) drawn uniformly per camera."""
LOOK_AT_HEIGHT = 0.9
"""Height (m) of the point the cameras aim at: about the subject's hips."""
DISTORTION_STD = (0.04, 0.02, 0.0008, 0.0008, 0.004)
"""Standard deviation of k1 k2 p1 p2 k3: small lenses, a few pixels at the image corners."""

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
# Detections


def _body_swap_permutation() -> np.ndarray:
    """Index permutation of the 33 body landmarks exchanging every left_* with its right_* counterpart."""
    names = list(BODY_LANDMARK_NAMES)

    def mirrored(name):
        if "left" in name:
            return name.replace("left", "right")
        return name.replace("right", "left")

    return np.array([names.index(mirrored(n)) for n in names])


def _faces_camera(cameras: Cameras, joints: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """``(C, F)`` bool: the face (looking along ``facing (F, 3)``, unit) turns less than ``MAX_FACE_ANGLE_DEG`` away
    from the camera (a face detector needs to see it; the back of the head gives no face landmarks)."""
    nose = joints[:, tables.JOINT_INDEX["nose"]]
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
    """NumPy twin of :func:`smplx_jax.cameras.project` (same conventions, float64): points ``(F, N, 3)`` ->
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
    joints, landmarks, facing = keypoints_np(model, {k: np.asarray(getattr(params, k), np.float64) for k in FIELDS})
    rng = np.random.default_rng([seed, 1])

    finite = np.isfinite(landmarks).all(-1)  # (F, 553)
    pixels, depth = _project_np(cameras, np.where(finite[..., None], landmarks, 0.0))  # (C, F, 553, 2), (C, F, 553)
    size = np.asarray(cameras.image_size, np.float64)[:, None, None, :]
    inside = ((pixels >= 0) & (pixels <= size - 1)).all(-1)
    visible: np.ndarray = finite[None] & (depth > MIN_DEPTH_M) & inside  # (C, F, 553)
    visible[..., PART_SLICES["face"]] &= _faces_camera(cameras, joints, facing)[..., None]

    shape = (num_views, num_frames)
    parts = PART_SLICES
    confidence = np.zeros(visible.shape)
    body = parts["body"]
    body_conf = rng.uniform(*BODY_CONFIDENCE_RANGE, shape + (NUM_BODY_LANDMARKS,))
    low = rng.uniform(size=shape + (NUM_BODY_LANDMARKS,)) < LOW_CONFIDENCE_RATE
    confidence[..., body] = np.where(low, rng.uniform(0.05, 0.5, shape + (NUM_BODY_LANDMARKS,)), body_conf)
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
    hand = np.arange(NUM_HAND_LANDMARKS)
    order[parts["left_hand"]] = hand + parts["right_hand"].start
    order[parts["right_hand"]] = hand + parts["left_hand"].start
    stacked = np.concatenate([detected, confidence[..., None], outlier[..., None]], -1)
    stacked = np.where(swapped[..., None, None], stacked[..., order, :], stacked)
    hands = np.stack([hand_missing["left_hand"], hand_missing["right_hand"]], -1)
    hands = np.where(swapped[..., None], hands[..., ::-1], hands)

    detections = split_parts(np.concatenate([stacked[..., :2], stacked[..., 2:3]], -1).astype(np.float32))
    keypoints = Keypoints(
        camera_names=tuple(cameras.names),
        fps=float(fps),
        image_size=np.asarray(cameras.image_size, np.int64),
        **{part: np.ascontiguousarray(detections[part]) for part in PART_NAMES},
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
        chunks = [pose_np(model, {k: v[i : i + GT_CHUNK_FRAMES] for k, v in params.items()}, everything)[1]
                  for i in range(0, sequence.num_frames, GT_CHUNK_FRAMES)]
        arrays["vertices"] = np.concatenate(chunks).astype(np.float32)
    with atomic_write(path) as temp:
        with open(temp, "wb") as handle:
            np.savez(handle, allow_pickle=True, **arrays)
    return path
