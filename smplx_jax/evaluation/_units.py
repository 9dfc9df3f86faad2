"""What an evaluation may take: a fit without non-finite values, ground truth in metres (or converted to them).

A ground truth written in millimetres and read as metres gives an MPJPE of a kilometre without complaint, so its
scale is checked against the size of a person: the median over frames of the diagonal of the box around the 55
kinematic joints must lie in `BODY_EXTENT_RANGE_M`. Millimetres are 1000 times larger, so the two never overlap.
"""

from __future__ import annotations

import numpy as np

from smplx_jax.model import tables

UNIT_SCALE = {"m": 1.0, "mm": 1e-3}
"""Metres per unit of each accepted ground-truth unit."""
BODY_EXTENT_RANGE_M = (0.25, 4.0)
"""Plausible size of a person, metres: the box diagonal of the 55 kinematic joints (a standing adult is about 1.8;
crouching children and arms spread stay inside)."""
MIN_EXTENT_JOINTS = 2
"""A frame counts towards the size with at least this many finite joints."""


def body_extent(joints: np.ndarray) -> float:
    """Median over frames of the diagonal of the box around the finite kinematic joints of (F, J, 3); NaN if no
    frame has `MIN_EXTENT_JOINTS` finite joints."""
    body = np.asarray(joints, dtype=np.float64)[:, :tables.NUM_JOINTS]
    finite = np.asarray(np.isfinite(body).all(axis=-1))  # (F, J)
    frames: np.ndarray = finite.sum(axis=1) >= MIN_EXTENT_JOINTS
    if not frames.any():
        return float("nan")
    low = np.where(finite[..., None], body, np.inf).min(axis=1)[frames]
    high = np.where(finite[..., None], body, -np.inf).max(axis=1)[frames]
    return float(np.median(np.linalg.norm(high - low, axis=-1)))


def check_finite(array: np.ndarray, *, source: str, field: str) -> np.ndarray:
    """`array` as float64, or ValueError naming the file and field and where its non-finite values are."""
    array = np.asarray(array, dtype=np.float64)
    bad = ~np.isfinite(array)
    if bad.any():
        frames = np.flatnonzero(bad.reshape(len(array), -1).any(axis=1)) if array.ndim else np.array([], int)
        shown = ", ".join(map(str, frames[:5])) + (" ..." if len(frames) > 5 else "")
        raise ValueError(f"{source}: {field}: {int(bad.sum())} non-finite values (NaN or inf) in frames {shown}; "
                         f"expected finite values (a fit has a value for every frame)")
    return array


def ground_truth_in_metres(joints: np.ndarray, vertices: np.ndarray | None = None, *, units: str = "m",
                           source: str = "ground truth") -> tuple[np.ndarray, np.ndarray | None]:
    """(F, J, 3) ground-truth joints (and optional (F, V, 3) vertices) in `units` ('m' or 'mm') -> metres, the
    joints checked to be the size of a person.

    NaN marks a missing point and stays NaN; infinite values are refused.

    Raises:
        ValueError: unknown units, infinite values, no finite joint, or a body whose size (`body_extent`) in
            metres is outside `BODY_EXTENT_RANGE_M`; the message names the file and field, and says when the file
            looks like it is in other units.
    """
    if units not in UNIT_SCALE:
        raise ValueError(f"ground-truth units {units!r}: expected one of {sorted(UNIT_SCALE)}")
    arrays = {"joints": np.asarray(joints, dtype=np.float64)}
    if vertices is not None:
        arrays["vertices"] = np.asarray(vertices, dtype=np.float64)
    for field, points in arrays.items():
        infinite = np.isinf(points)
        if infinite.any():
            raise ValueError(f"{source}: {field}: {int(infinite.sum())} infinite values; expected finite positions "
                             f"(NaN marks a missing point)")
    raw = body_extent(arrays["joints"])
    if not np.isfinite(raw):
        raise ValueError(f"{source}: joints: no frame has {MIN_EXTENT_JOINTS} finite kinematic joints; expected "
                         f"ground-truth positions")
    extent = raw * UNIT_SCALE[units]
    low, high = BODY_EXTENT_RANGE_M
    if not low <= extent <= high:
        others = [name for name, scale in UNIT_SCALE.items() if name != units and low <= raw * scale <= high]
        hint = (f"; it looks like {others[0]} (then the body is {raw * UNIT_SCALE[others[0]]:.3g} m across): give "
                f"the units (--gt-units {others[0]})") if others else ""
        raise ValueError(f"{source}: joints: read as {units}, the body is {extent:.4g} m across (box diagonal of the "
                         f"kinematic joints, median over frames); expected a person, {low}-{high} m{hint}")
    scale = UNIT_SCALE[units]
    return arrays["joints"] * scale, (arrays["vertices"] * scale if vertices is not None else None)
