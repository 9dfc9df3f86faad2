"""Which OpenPose-style layout a folder of JSON holds: from Pose2Sim's Config.toml, else the keypoint count, else the
anatomy.

Two layouts share a count: BODY_25 and BODY_25B (25 keypoints each). They differ in where the neck is: BODY_25's
index 1 is the neck, halfway between its shoulders 2 and 5, and 8 the mid-hip, halfway between its hips 9 and 12;
BODY_25B's 17 is the neck, halfway between its shoulders 5 and 6 (its 1 and 2 are the eyes). Each layout's
`MIDPOINT_TESTS` are measured on every confident person of the files: the median distance from the point to the
midpoint of its pair, divided by the pair's distance. A layout is taken when its residual is under
`MIDPOINT_TOLERANCE` and at most 1 / `MIDPOINT_MARGIN` of every other's; otherwise the reader refuses, naming them.
"""

from __future__ import annotations

import numpy as np

from smplx_jax.io._openpose_table import LAYOUTS, POSE2SIM_MODELS, KeypointLayout

MIDPOINT_TESTS = {"body25": ((1, 2, 5), (8, 9, 12)), "body25b": ((17, 5, 6),)}
"""Layout -> (point, pair a, pair b) triples, measured on the most confident person of each file, where the point is the midpoint of the pair (neck between the shoulders,
mid-hip between the hips), in that layout's indices."""
MIDPOINT_TOLERANCE = 0.6
"""Largest median |point - (a + b) / 2| / |a - b| of the layout taken. On Pose2Sim's real BODY_25B demo files the
neck sits 0.19-0.46 shoulder widths off the shoulders' midpoint (above the shoulder line; more in the trials with a
second person), and the same files read as BODY_25 give 0.59-1.11 (its "neck" and "mid-hip" are an eye and an elbow
there)."""
MIDPOINT_MARGIN = 2.0
"""The layout taken has a residual at most 1 / MIDPOINT_MARGIN of every other candidate's (2.3-3.1 on those files;
random points give about 1.3)."""
MIN_CONFIDENCE = 0.3
"""Keypoints below this confidence are left out of the anatomy test."""


def layouts_with(num_keypoints: int) -> list[str]:
    """The layout names whose `pose_keypoints_2d` holds `num_keypoints` points."""
    return [name for name, layout in LAYOUTS.items() if layout.num_keypoints == num_keypoints]


def layout_from_pose_model(pose_model: str, where: str) -> str:
    """The layout name for Pose2Sim's `[pose] pose_model`; ValueError naming the models read."""
    name = POSE2SIM_MODELS.get(str(pose_model).upper())
    if name is None:
        raise ValueError(f"{where}: [pose] pose_model = {pose_model!r}: not a layout read here; expected one of "
                         f"{sorted(POSE2SIM_MODELS)} (case-insensitive), or pass the layout (--keypoint-layout)")
    return name


def midpoint_residual(poses: np.ndarray, tests) -> float:
    """Median over people and `tests` of |point - midpoint(a, b)| / |a - b| for confident points; inf when none."""
    values = []
    for point, a, b in tests:
        p, pa, pb = poses[:, point], poses[:, a], poses[:, b]
        keep = np.minimum(np.minimum(p[:, 2], pa[:, 2]), pb[:, 2]) >= MIN_CONFIDENCE
        span = np.linalg.norm(pa[keep, :2] - pb[keep, :2], axis=-1)
        off = np.linalg.norm(p[keep, :2] - (pa[keep, :2] + pb[keep, :2]) / 2, axis=-1)
        values.append(off[span > 0] / span[span > 0])
    joined = np.concatenate(values) if values else np.zeros(0)
    return float(np.median(joined)) if joined.size else float("inf")


def choose_layout(num_keypoints: int, poses: np.ndarray, *, where: str,
                  pose_model: tuple[str, str] | None = None) -> tuple[KeypointLayout, str]:
    """The layout of a folder whose people hold `num_keypoints` points, and how it was chosen (for the summary).

    Args:
        num_keypoints: points per person in `pose_keypoints_2d`.
        poses: `(N, K, 3)` the people read (x, y, confidence), for the anatomy test.
        where: the folder, for messages.
        pose_model: `(value, Config.toml path)` of Pose2Sim's `[pose] pose_model`, or None.

    Returns:
        `(layout, reason)`; `reason` says whether Config.toml, the count or the anatomy chose it, and any warning
        (a Config.toml model that the files contradict).

    Raises:
        ValueError: no layout has this count, or the anatomy leaves none or several plausible.
    """
    candidates = layouts_with(num_keypoints)
    if not candidates:
        accepted = ", ".join(f"{3 * layout.num_keypoints} ({layout.name})" for layout in LAYOUTS.values())
        raise ValueError(f"{where}: pose_keypoints_2d: {3 * num_keypoints} numbers found, expected {accepted}: x, y, "
                         f"confidence per keypoint")
    note = ""
    if pose_model is not None:
        value, config = pose_model
        named = layout_from_pose_model(value, config)
        if named in candidates:
            return LAYOUTS[named], f"{config} pose_model"
        note = (f"; {config} says pose_model = {value!r} ({LAYOUTS[named].num_keypoints} keypoints), but the files "
                f"hold {num_keypoints}: ignored")
    if len(candidates) == 1:
        return LAYOUTS[candidates[0]], f"{num_keypoints} keypoints{note}"
    residuals = {name: midpoint_residual(poses, MIDPOINT_TESTS[name]) for name in candidates}
    plausible = [name for name in candidates if residuals[name] <= MIDPOINT_TOLERANCE
                 and all(MIDPOINT_MARGIN * residuals[name] <= residuals[other] for other in candidates if other != name)]
    measured = ", ".join(f"{LAYOUTS[name].name} {residuals[name]:.2f}" for name in candidates)
    if len(plausible) != 1:
        verdict = f"none is under {MIDPOINT_TOLERANCE} and {MIDPOINT_MARGIN:g} times below the other"
        raise ValueError(f"{where}: {num_keypoints} keypoints per person fit layouts "
                         f"{[LAYOUTS[name].name for name in candidates]} and the anatomy cannot tell them apart "
                         f"(neck-between-shoulders residual {measured}: {verdict}); "
                         f"name it: --keypoint-layout {' or '.join(candidates)} (layout= in load_openpose), or "
                         f"[pose] pose_model in the project's Config.toml{note}")
    return LAYOUTS[plausible[0]], f"anatomy (neck-between-shoulders residual {measured}){note}"
