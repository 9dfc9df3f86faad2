"""Where a rendered-truth fit goes wrong (``rendered_truth.py --diagnose``): joints, scale and the detector's gap.

Three questions, each answered against the known truth of a rendered body:

- **Which joints carry the error?** MPJPE per joint group of the 55 kinematic joints (the benchmark's MPJPE counts
  the 30 finger joints among them), and the worst joints.
- **Is it a global size?** MPJPE after removing, per frame, the translation (root-free), the rigid motion (rotation
  and translation, no scale), one scale for the whole sequence about each frame's centroid (the shape is shared, so
  a stature error is one scale), and the full per-frame similarity (PA-MPJPE). The fitted/true scale is reported.
- **Is the detector's gap systematic?** Per MediaPipe body landmark: the triangulated detections (every view,
  confidence above the benchmark's threshold) minus the true model-mapped landmark, rotated into the true frame of
  the joint the landmark is attached to (``landmarks.attachment_joints``: what the fit's learnt offsets are
  expressed in; at zero pose that frame is the body's: x to the body's left, y up, z forward). Its mean over the
  frames is the constant part the learnt offsets should absorb; its spread over the frames is detector and
  triangulation noise. The learnt offsets of the fit (``FitResult.landmark_offsets``) are shown beside it.

``oracle_fit`` refits with the measured mean gap given as fixed landmark offsets (``fit(..., landmark_offsets=)``):
what the fit would reach if it knew where the detector puts each landmark on this body.
"""

from __future__ import annotations

import numpy as np

from smplx_jax.cameras import triangulate
from smplx_jax.landmarks import keypoint_map
from smplx_jax.landmarks._gather import attachment_joints
from smplx_jax.model import tables

NUM_BODY_LANDMARKS = 33
BODY_LANDMARKS = tuple(range(11, 33))
"""The body landmarks the diagnosis reports (shoulders to toes; the fit's offset landmarks by default)."""
AXES = ("x", "y", "z")
"""Axes of a joint's frame at zero pose: the body's left, up, forward."""


def _joints(*names: str) -> tuple[int, ...]:
    return tuple(tables.JOINT_INDEX[name] for name in names)


JOINT_GROUPS = {
    "pelvis+spine": _joints("pelvis", "spine1", "spine2", "spine3"),
    "hips": _joints("left_hip", "right_hip"),
    "knees": _joints("left_knee", "right_knee"),
    "ankles+feet": _joints("left_ankle", "right_ankle", "left_foot", "right_foot"),
    "neck+collars": _joints("neck", "left_collar", "right_collar"),
    "shoulders": _joints("left_shoulder", "right_shoulder"),
    "elbows+wrists": _joints("left_elbow", "right_elbow", "left_wrist", "right_wrist"),
    "head+jaw+eyes": _joints("head", "jaw", "left_eye_smplhf", "right_eye_smplhf"),
    "fingers": tuple(tables.LEFT_HAND_JOINTS) + tuple(tables.RIGHT_HAND_JOINTS),
}
"""The 55 kinematic joints in groups (each joint in one group)."""
BODY_JOINTS = tuple(range(tables.NUM_BODY_JOINTS + 1))
"""Pelvis and the 21 body joints (no jaw, eyes or fingers)."""


def _kabsch(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Each frame of pred (F, J, 3) moved onto gt by its best rotation and translation (no scale)."""
    mu_p, mu_g = pred.mean(1, keepdims=True), gt.mean(1, keepdims=True)
    # fji,fjk->fik: covariance of gt axes (i) and pred axes (k) over the joints j
    u, _, vt = np.linalg.svd(np.einsum("fji,fjk->fik", gt - mu_g, pred - mu_p))
    sign = np.sign(np.linalg.det(u @ vt))
    rotation = u @ (np.eye(3) * np.stack([np.ones_like(sign), np.ones_like(sign), sign], -1)[:, None]) @ vt
    return np.einsum("fik,fjk->fji", rotation, pred - mu_p) + mu_g


def joint_diagnosis(fit_joints: np.ndarray, true_joints: np.ndarray) -> dict:
    """Errors of the 55 kinematic joints (mm): per group, per joint, and after each alignment.

    fit_joints, true_joints: (F, >=55, 3) world metres."""
    from smplx_jax.evaluation import procrustes_align

    pred = np.asarray(fit_joints, np.float64)[:, : tables.NUM_JOINTS]
    gt = np.asarray(true_joints, np.float64)[:, : tables.NUM_JOINTS]

    def error(p: np.ndarray, index=slice(None)) -> float:
        return 1000.0 * float(np.linalg.norm(p[:, index] - gt[:, index], axis=-1).mean())

    per_joint = 1000.0 * np.linalg.norm(pred - gt, axis=-1).mean(0)  # (55,)
    pc, gc = pred - pred.mean(1, keepdims=True), gt - gt.mean(1, keepdims=True)
    scale = float((pc * gc).sum() / (pc * pc).sum())  # one scale for the sequence, about each frame's centroid
    root = tables.JOINT_INDEX["pelvis"]
    names = list(tables.SMPLX_JOINT_NAMES[: tables.NUM_JOINTS])
    worst = np.argsort(per_joint)[::-1][:5]
    return {
        "mpjpe_mm": error(pred),
        "body22_mm": error(pred, list(BODY_JOINTS)),
        "root_relative_mm": error(pred - pred[:, root : root + 1] + gt[:, root : root + 1]),
        "centred_mm": error(pc + gt.mean(1, keepdims=True)),
        "rigid_mm": error(_kabsch(pred, gt)),
        "scaled_mm": error(scale * pc + gt.mean(1, keepdims=True)),
        "pa_mm": error(procrustes_align(pred, gt)),
        "scale_true_over_fit": scale,
        "groups_mm": {name: float(per_joint[list(index)].mean()) for name, index in JOINT_GROUPS.items()},
        "per_joint_mm": {names[j]: float(per_joint[j]) for j in range(tables.NUM_JOINTS)},
        "worst": [f"{names[j]} {per_joint[j]:.0f}" for j in worst],
    }


def landmark_gaps(model, cameras, body_keypoints: np.ndarray, true_landmarks: np.ndarray,
                  true_rotations: np.ndarray, fitted_offsets: np.ndarray, fitted_landmarks: np.ndarray,
                  min_confidence: float) -> dict:
    """The detector's gap per body landmark, in the true frame of the landmark's joint.

    Args:
        model: the body's model (its MediaPipe map gives each landmark's joint).
        cameras: the views, in the order of ``body_keypoints``.
        body_keypoints: (C, F, 33, 3) detections (x, y, confidence).
        true_landmarks: (F, >=33, 3) the true mesh's mapped landmarks, world metres.
        true_rotations: (F, 55, 3, 3) the true joints' world rotations.
        fitted_offsets: (33, 3) the fit's learnt offsets (NaN where none), metres in the fitted joints' frames.
        fitted_landmarks: (F, >=33, 3) the fit's landmarks (map plus offsets), world metres.
        min_confidence: detections at or below this are not triangulated.
    Returns:
        ``gap_mm`` (33, 3) mean over frames of triangulated minus true, joint frame; ``spread_mm`` (33,) the RMS
        over frames of its deviation from that mean; ``fit_gap_mm`` (33, 3) the fit's landmarks minus the truth,
        the same way; ``learnt_mm`` (33, 3); ``frames`` (33,) frames that triangulated each landmark; and
        ``landmark_joints`` (33,) the joint of each landmark.
    """
    joint = attachment_joints(model, keypoint_map(model))[:NUM_BODY_LANDMARKS]
    rotation = np.asarray(true_rotations, np.float64)[:, joint]  # (F, 33, 3, 3)
    truth = np.asarray(true_landmarks, np.float64)[:, :NUM_BODY_LANDMARKS]
    tri = triangulate(cameras, np.asarray(body_keypoints, np.float64), min_confidence=min_confidence)

    def local(points: np.ndarray) -> np.ndarray:
        # fkba,fkb->fka: R^T (points - truth), the world gap in the joint's frame
        return np.einsum("fkba,fkb->fka", rotation, points - truth)

    gap = local(np.asarray(tri.points, np.float64))
    mean = np.nanmean(gap, axis=0)
    spread = np.sqrt(np.nanmean(np.sum((gap - mean) ** 2, axis=-1), axis=0))
    fit_gap = np.nanmean(local(np.asarray(fitted_landmarks, np.float64)[:, :NUM_BODY_LANDMARKS]), axis=0)
    return {"gap_mm": 1000.0 * mean, "spread_mm": 1000.0 * spread, "fit_gap_mm": 1000.0 * fit_gap,
            "learnt_mm": 1000.0 * np.asarray(fitted_offsets, np.float64),
            "frames": np.isfinite(gap).all(-1).sum(0), "landmark_joints": joint}


def oracle_offsets(gaps: dict, landmarks=BODY_LANDMARKS) -> np.ndarray:
    """(33, 3) metres: the measured mean gap as fixed landmark offsets for ``fit``, NaN outside ``landmarks``."""
    offsets = np.full((NUM_BODY_LANDMARKS, 3), np.nan)
    chosen = list(landmarks)
    offsets[chosen] = np.asarray(gaps["gap_mm"], np.float64)[chosen] / 1000.0
    return offsets


def landmark_table(rows: list[dict], names) -> list[dict]:
    """Rows for ``_common.format_table``: per body landmark, the gap and the learnt offset averaged over the bodies
    (mm, joint frame), the spread of the gap across bodies and over frames."""
    table = []
    for k in BODY_LANDMARKS:
        gaps = np.array([r["gap_mm"][k] for r in rows])  # (bodies, 3)
        learnt = np.array([r["learnt_mm"][k] for r in rows])
        fitted = np.array([r["fit_gap_mm"][k] for r in rows])
        line = {"landmark": f"{k} {names[k]}"}
        for a, axis in enumerate(AXES):
            line[f"gap_{axis}"] = float(np.nanmean(gaps[:, a]))
            line[f"learnt_{axis}"] = float(np.nanmean(learnt[:, a])) if np.isfinite(learnt[:, a]).any() else None
        line["gap_norm"] = float(np.linalg.norm(np.nanmean(gaps, 0)))
        line["across_bodies"] = float(np.sqrt(np.nanmean(np.sum((gaps - np.nanmean(gaps, 0)) ** 2, -1))))
        line["over_frames"] = float(np.nanmean([r["spread_mm"][k] for r in rows]))
        line["fit_left"] = float(np.nanmean(np.linalg.norm(fitted, axis=-1)))
        table.append(line)
    return table


LANDMARK_COLUMNS = (
    [("landmark", "landmark", "s")]
    + [(f"gap {a}", f"gap_{a}", "+.0f") for a in AXES]
    + [("|gap|", "gap_norm", ".0f"), ("across bodies", "across_bodies", ".0f"), ("over frames", "over_frames", ".0f")]
    + [(f"learnt {a}", f"learnt_{a}", "+.0f") for a in AXES]
    + [("|fit - truth|", "fit_left", ".0f")]
)
"""Columns of `landmark_table`."""
