"""Accuracy metrics of a fitted sequence against ground truth: MPJPE, PA-MPJPE, PVE and acceleration error.

Plain numpy, no JAX: these run once per evaluation, on arrays already on the host. Every metric is NaN-safe: a joint
counts only where it is finite in both the prediction and the ground truth, and a metric with nothing left to measure
is NaN (never a warning).

Conventions (as in the human-mesh-recovery literature, e.g. Kanazawa et al. 2019 for the acceleration error):
- MPJPE: mean over frames and joints of the Euclidean distance, no alignment (the fit is in world coordinates).
- PA-MPJPE: the same after a per-frame similarity transform (rotation, translation, scale) that best maps the
  prediction onto the ground truth (Umeyama 1991).
- Acceleration error: mean over frames and joints of ||a_pred - a_gt|| with a = x[t+1] - 2 x[t] + x[t-1]; per frame²
  as it is, or times fps² for m/s².
"""

from __future__ import annotations

import numpy as np

from smplx_jax.model import tables

MIN_PROCRUSTES_POINTS = 3
"""A similarity transform in 3-D needs at least three non-collinear points; frames with fewer are NaN."""

LEFT_WRIST, RIGHT_WRIST = 20, 21
LEFT_FINGERTIPS = tuple(range(66, 71))  # lthumb, lindex, lmiddle, lring, lpinky tips (smplx VertexJointSelector)
RIGHT_FINGERTIPS = tuple(range(71, 76))
FACE_LANDMARKS = tuple(range(76, tables.NUM_OUTPUT_JOINTS))  # the 51 static face landmarks (no contour)

JOINT_GROUPS: dict[str, tuple[int, ...]] = {
    "body": tuple(range(tables.NUM_JOINTS)),
    "left_hand": (LEFT_WRIST, *tables.LEFT_HAND_JOINTS, *LEFT_FINGERTIPS),
    "right_hand": (RIGHT_WRIST, *tables.RIGHT_HAND_JOINTS, *RIGHT_FINGERTIPS),
    "face": FACE_LANDMARKS,
}
"""Indices into the 127 SMPL-X output joints of each evaluated group (21 joints per hand, wrist first)."""

GROUP_ROOTS: dict[str, int | None] = {"body": None, "left_hand": LEFT_WRIST, "right_hand": RIGHT_WRIST, "face": None}
"""The joint subtracted from prediction and ground truth before a group's MPJPE (hands: wrist alignment)."""


def _valid_mask(*arrays: np.ndarray) -> np.ndarray:
    """(..., J) bool: the point is finite (all three coordinates) in every array."""
    return np.logical_and.reduce([np.isfinite(a).all(axis=-1) for a in arrays])


def _safe_mean(values: np.ndarray, mask: np.ndarray) -> float:
    """Mean of values where mask holds; NaN when nothing is left."""
    count = int(mask.sum())
    if count == 0:
        return float("nan")
    return float(np.where(mask, values, 0.0).sum() / count)


def _check_pair(pred: np.ndarray, gt: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.ndim != 3 or pred.shape[-1] != 3:
        raise ValueError(f"{name}: prediction has shape {pred.shape}, expected (F, J, 3)")
    if gt.shape != pred.shape:
        raise ValueError(f"{name}: ground truth has shape {gt.shape}, prediction {pred.shape}; they must match")
    return pred, gt


def mpjpe(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean per-joint position error, in the unit of the inputs.

    Args:
        pred: (F, J, 3) predicted points.
        gt: (F, J, 3) ground-truth points; NaN marks a missing point in either.

    Returns:
        The mean Euclidean distance over all (frame, joint) pairs finite in both; NaN if there are none.
    """
    pred, gt = _check_pair(pred, gt, "mpjpe")
    valid = _valid_mask(pred, gt)
    return _safe_mean(np.linalg.norm(np.nan_to_num(pred - gt), axis=-1), valid)


def pve(pred_vertices: np.ndarray, gt_vertices: np.ndarray) -> float:
    """Per-vertex error: the mean vertex distance (F, V, 3) -> float, same unit as the inputs, NaN-safe."""
    pred, gt = _check_pair(pred_vertices, gt_vertices, "pve")
    valid = _valid_mask(pred, gt)
    return _safe_mean(np.linalg.norm(np.nan_to_num(pred - gt), axis=-1), valid)


def procrustes_align(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Map each frame of pred onto gt by its best similarity transform (Umeyama 1991, with scale).

    Solves min over s, R in SO(3), t of sum_j ||s R p_j + t - g_j||² per frame, using only the points in mask.

    Args:
        pred: (F, J, 3) points to align.
        gt: (F, J, 3) target points.
        mask: (F, J) bool, the points that take part; default all finite in both.

    Returns:
        (F, J, 3) aligned prediction; frames with fewer than three usable points, or all points coincident, are NaN.
    """
    pred, gt = _check_pair(pred, gt, "procrustes_align")
    if mask is None:
        mask = _valid_mask(pred, gt)
    weight = mask.astype(np.float64)[..., None]  # (F, J, 1)
    count = weight.sum(axis=1)  # (F, 1)
    safe_count = np.maximum(count, 1.0)
    p = np.where(weight > 0, pred, 0.0)
    g = np.where(weight > 0, gt, 0.0)
    mu_p = (weight * p).sum(axis=1) / safe_count  # (F, 3)
    mu_g = (weight * g).sum(axis=1) / safe_count
    pc = (p - mu_p[:, None]) * weight
    gc = (g - mu_g[:, None]) * weight
    var_p = (pc**2).sum(axis=(1, 2)) / safe_count[:, 0]  # (F,)
    # fij: covariance Sigma[f] = sum_j gc[f,j,i] pc[f,j,k] / n, maps pred axes (k) to gt axes (i).
    sigma = np.einsum("fji,fjk->fik", gc, pc) / safe_count[:, :, None]
    u, d, vt = np.linalg.svd(sigma)
    sign = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    sign = np.where(sign == 0, 1.0, sign)
    s_diag = np.stack([np.ones_like(sign), np.ones_like(sign), sign], axis=-1)  # (F, 3): reflection guard
    rotation = np.einsum("fij,fj,fjk->fik", u, s_diag, vt)
    ok = (count[:, 0] >= MIN_PROCRUSTES_POINTS) & (var_p > 0)
    scale = np.where(ok, (d * s_diag).sum(axis=-1) / np.where(ok, var_p, 1.0), np.nan)  # (F,)
    translation = mu_g - scale[:, None] * np.einsum("fik,fk->fi", rotation, mu_p)
    # fik: aligned[f,j,i] = s[f] R[f,i,k] pred[f,j,k] + t[f,i]
    aligned = scale[:, None, None] * np.einsum("fik,fjk->fji", rotation, pred) + translation[:, None]
    return np.where(ok[:, None, None], aligned, np.nan)


def pa_mpjpe(pred: np.ndarray, gt: np.ndarray) -> float:
    """MPJPE after a per-frame similarity Procrustes alignment of pred onto gt (F, J, 3) -> float, NaN-safe."""
    pred, gt = _check_pair(pred, gt, "pa_mpjpe")
    valid = _valid_mask(pred, gt)
    aligned = procrustes_align(pred, gt, valid)
    return mpjpe(np.where(valid[..., None], aligned, np.nan), gt)


def acceleration_error(pred: np.ndarray, gt: np.ndarray, fps: float | None = None) -> float:
    """Mean over frames and joints of ||a_pred - a_gt||, a the second difference x[t+1] - 2 x[t] + x[t-1].

    Args:
        pred: (F, J, 3) predicted points.
        gt: (F, J, 3) ground-truth points.
        fps: frames per second; if given the result is multiplied by fps² (metres in -> m/s²), otherwise it is in
            units per frame² (metres in -> m/frame²).

    Returns:
        The mean acceleration difference over the (frame, joint) pairs whose three frames are finite in both;
        NaN with fewer than three frames.
    """
    pred, gt = _check_pair(pred, gt, "acceleration_error")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"acceleration_error: fps is {fps}, expected a positive number")
    if pred.shape[0] < 3:
        return float("nan")
    valid = _valid_mask(pred, gt)
    valid3 = valid[:-2] & valid[1:-1] & valid[2:]

    def second_difference(x: np.ndarray) -> np.ndarray:
        x = np.nan_to_num(x)
        return x[2:] - 2.0 * x[1:-1] + x[:-2]

    diff = np.linalg.norm(second_difference(pred) - second_difference(gt), axis=-1)
    value = _safe_mean(diff, valid3)
    return value * fps**2 if fps is not None else value


def _group_metrics(pred: np.ndarray, gt: np.ndarray, root: int | None, fps: float | None) -> dict[str, float]:
    """The metrics of one joint group, in millimetres (and m/s² for the acceleration)."""
    aligned_pred, aligned_gt = pred, gt
    if root is not None:
        aligned_pred = pred - pred[:, root : root + 1]
        aligned_gt = gt - gt[:, root : root + 1]
    result = {
        "mpjpe_mm": 1000.0 * mpjpe(aligned_pred, aligned_gt),
        "pa_mpjpe_mm": 1000.0 * pa_mpjpe(pred, gt),
        "accel_mm_per_frame2": 1000.0 * acceleration_error(aligned_pred, aligned_gt),
        "accel_m_s2": acceleration_error(aligned_pred, aligned_gt, fps) if fps else float("nan"),
        "valid_fraction": float(_valid_mask(pred, gt).mean()) if pred.size else float("nan"),
    }
    return result


def evaluate(
    fit_joints: np.ndarray,
    gt_joints: np.ndarray,
    *,
    fit_vertices: np.ndarray | None = None,
    gt_vertices: np.ndarray | None = None,
    fps: float | None = None,
) -> dict:
    """Evaluate a fitted sequence against ground truth, body, hands and face separately.

    Args:
        fit_joints: (F, 127, 3) fitted SMPL-X output joints, metres.
        gt_joints: (F, J, 3) ground-truth joints, metres, in the same order; J = 127 (all groups) or 55 (the
            kinematic joints only: just "body" is evaluated, the hands need the fingertips). NaN marks a missing
            joint.
        fit_vertices, gt_vertices: optional (F, V, 3) meshes, metres; PVE is reported when both are given.
        fps: frames per second, for the acceleration error in m/s² (NaN without it).

    Returns:
        {"num_frames": F, "fps": fps, "groups": {name: {"joints", "mpjpe_mm", "pa_mpjpe_mm",
        "accel_mm_per_frame2", "accel_m_s2", "valid_fraction"}}, "pve_mm": float or None}. Groups are
        "body" (joints 0..54, no alignment), "left_hand"/"right_hand" (21 joints: wrist, 15 finger joints,
        5 tips; MPJPE and acceleration after subtracting the wrist), "face" (landmarks 76..126, no alignment).
        PA-MPJPE is a per-frame similarity Procrustes on each group's own joints.
    """
    fit_joints = np.asarray(fit_joints, dtype=np.float64)
    gt_joints = np.asarray(gt_joints, dtype=np.float64)
    if fit_joints.ndim != 3 or fit_joints.shape[1:] != (tables.NUM_OUTPUT_JOINTS, 3):
        raise ValueError(f"fit joints have shape {fit_joints.shape}, expected (F, {tables.NUM_OUTPUT_JOINTS}, 3)")
    if gt_joints.ndim != 3 or gt_joints.shape[-1] != 3:
        raise ValueError(f"ground-truth joints have shape {gt_joints.shape}, expected (F, J, 3)")
    if gt_joints.shape[0] != fit_joints.shape[0]:
        raise ValueError(
            f"frame counts differ: the fit has {fit_joints.shape[0]} frames, the ground truth "
            f"{gt_joints.shape[0]}; evaluate matching frame ranges"
        )
    num_gt_joints = gt_joints.shape[1]
    if num_gt_joints not in (tables.NUM_OUTPUT_JOINTS, tables.NUM_JOINTS):
        raise ValueError(
            f"ground-truth joints have J={num_gt_joints}, expected {tables.NUM_OUTPUT_JOINTS} (all SMPL-X output "
            f"joints) or {tables.NUM_JOINTS} (the kinematic joints only)"
        )
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps is {fps}, expected a positive number")

    groups = {}
    for name, indices in JOINT_GROUPS.items():
        if num_gt_joints == tables.NUM_JOINTS and name != "body":
            continue
        index = np.asarray(indices)
        root = GROUP_ROOTS[name]
        root_position = None if root is None else indices.index(root)
        metrics = _group_metrics(fit_joints[:, index], gt_joints[:, index], root_position, fps)
        groups[name] = {"joints": len(indices), **metrics}

    pve_mm = None
    if fit_vertices is not None and gt_vertices is not None:
        fit_vertices = np.asarray(fit_vertices, dtype=np.float64)
        gt_vertices = np.asarray(gt_vertices, dtype=np.float64)
        if fit_vertices.shape != gt_vertices.shape:
            raise ValueError(
                f"vertices differ in shape: fit {fit_vertices.shape}, ground truth {gt_vertices.shape}; "
                "PVE needs the same mesh topology and frame count"
            )
        pve_mm = 1000.0 * pve(fit_vertices, gt_vertices)
    return {"num_frames": int(fit_joints.shape[0]), "fps": fps, "groups": groups, "pve_mm": pve_mm}


def format_table(result: dict) -> str:
    """A plain-text table of an `evaluate` result, one row per joint group."""
    header = f"{'group':<11}{'joints':>7}{'MPJPE mm':>10}{'PA-MPJPE mm':>13}{'accel mm/f²':>13}{'accel m/s²':>12}"
    lines = [header, "-" * len(header)]
    for name, m in result["groups"].items():
        lines.append(
            f"{name:<11}{m['joints']:>7d}{m['mpjpe_mm']:>10.1f}{m['pa_mpjpe_mm']:>13.1f}"
            f"{m['accel_mm_per_frame2']:>13.2f}{m['accel_m_s2']:>12.2f}"
        )
    lines.append(f"frames: {result['num_frames']}" + (f", fps: {result['fps']:g}" if result["fps"] else ""))
    if result["pve_mm"] is not None:
        lines.append(f"PVE: {result['pve_mm']:.1f} mm")
    lines.append("hands: MPJPE and acceleration after wrist alignment; PA-MPJPE: per-frame Procrustes with scale")
    return "\n".join(lines)
