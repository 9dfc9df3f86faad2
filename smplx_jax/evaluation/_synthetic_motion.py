"""A few seconds of plausible motion of a random body, for synthetic sequences: walking-like limb swings, hands
opening and closing, gaze, the feet put on the ground. Seeded: the same arguments give the same motion.

World frame: Z up, metres, the subject around the origin on the ground z = 0 (the model's own frame is Y up, so
``global_orient`` carries a quarter turn about X plus the heading).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from smplx_jax.evaluation._numpy_forward import keypoints_np, matrix_to_axis_angle_np
from smplx_jax.model import BodyParams, SMPLXModel, tables

# Motion.
BETAS_STD = 0.8
MODEL_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Quarter turn about X taking the model's Y-up frame to the world's Z-up frame (model forward +Z -> world -Y)."""
FOOT_JOINTS = tuple(tables.JOINT_INDEX[n] for n in (
    "left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe", "right_heel"))
GROUND_SOFTMIN_M = 0.01
"""Temperature (m) of the soft minimum over the foot points that puts the lower foot on the ground."""
GROUND_SMOOTHING_S = 0.08
"""Standard deviation (s) of the Gaussian that smooths the ground correction over time."""
FIST_CURL = (1.2, 1.35, 0.95)
"""Flexion (rad) of the three joints of each finger in a fist (MCP, PIP, DIP)."""
THUMB_CURL = (0.45, 0.55, 0.6)
HAND_CLOSURE_RANGE = (-0.15, 0.85)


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
    return matrix_to_axis_angle_np(rotations)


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
    body = np.zeros(t.shape + (tables.NUM_BODY_JOINTS, 3))
    for side, side_phase in enumerate((phase, phase + np.pi)):
        angles = _limb_angles(t, side_phase, rng, style)
        for part, names in _BODY_SLOTS.items():
            body[:, tables.JOINT_INDEX[names[side]] - 1] = angles[part] * (MIRROR if side else 1.0)
    turn = _wave(t, rng, (0.15, 0.35))
    spine_lean = 0.05 * _wave(t, rng, (0.1, 0.25))
    for name, share in (("spine1", 0.4), ("spine2", 0.3), ("spine3", 0.3)):
        spine = _rotation((1, share * 0.25 * np.sin(phase)), (2, share * spine_lean),
                          (0, share * (0.1 + 0.05 * np.sin(2 * phase))))
        body[:, tables.JOINT_INDEX[name] - 1] = _axis_angle(spine)
    nod = 0.12 * _wave(t, rng, (0.2, 0.5))
    for name, share in (("neck", 0.4), ("head", 0.6)):
        body[:, tables.JOINT_INDEX[name] - 1] = _axis_angle(_rotation((1, share * 0.6 * turn), (0, share * nod)))
    pelvis = _rotation((1, -0.1 * np.sin(phase)), (2, 0.04 * np.sin(phase)))
    return pelvis, body


def _hand_pose(model: SMPLXModel, t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Hands opening and closing, the fingers in a short wave: ``(F, 15, 3)`` each, relative to the model's mean."""
    fist = np.zeros((tables.NUM_HAND_JOINTS, 3))
    for finger in range(4):  # index, middle, pinky, ring: curl towards the palm, about -z on the left hand
        fist[3 * finger : 3 * finger + 3, 2] = -np.asarray(FIST_CURL)
    thumb_axis = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)  # moves the thumb across the palm
    fist[12:15] = np.asarray(THUMB_CURL)[:, None] * thumb_axis
    low, high = HAND_CLOSURE_RANGE
    hands = []
    for side, model_mean in enumerate((model.hand_mean_left, model.hand_mean_right)):
        mean = np.asarray(model_mean, np.float64).reshape(tables.NUM_HAND_JOINTS, 3)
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


def synthetic_motion(model: SMPLXModel, num_frames: int, *, fps: float = 30.0, seed: int = 0,
                     betas: np.ndarray | None = None) -> BodyParams:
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
        betas: (B,) the body shape to move instead of a random one (the motion is the seed's either way; the feet
            are put on the ground for this shape).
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
    drawn = rng.normal(0.0, BETAS_STD, model.num_betas)  # drawn even when given: the same seed, the same motion
    if betas is None:
        betas = drawn
    else:
        betas = np.asarray(betas, np.float64)
        if betas.shape != (model.num_betas,):
            raise ValueError(f"synthetic_motion: betas have shape {betas.shape}, expected ({model.num_betas},)")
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
    joints, _, _ = keypoints_np(model, as_params(drift))
    feet = joints[:, FOOT_JOINTS, 2]
    lowest = feet.min(axis=1)
    soft_lowest = lowest - GROUND_SOFTMIN_M * np.log(np.exp(-(feet - lowest[:, None]) / GROUND_SOFTMIN_M).sum(1))
    ground = _gaussian_smooth(soft_lowest, GROUND_SMOOTHING_S * fps)
    shift = np.zeros((num, 3))
    shift[:, :2] = drift[:, :2] - joints[:, 0, :2]
    shift[:, 2] = -ground
    return BodyParams(**{k: jnp.asarray(v, model.dtype) for k, v in as_params(drift + shift).items()})
