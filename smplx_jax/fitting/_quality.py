"""The quality gate of a fit: what a careful user checks after the solve, turned into a verdict with named warnings.

A solve always ends with some body; garbage in (a camera's rotation swapped with another's, every landmark on one
pixel, keypoints whose image size is wrong) ends with a garbage body and no error. `assess_fit` looks at the fit's
outputs and says so:

- **Reprojection, per view**: the median over frames of the view's mean body error, as a fraction of the body's size
  in that view (the median box diagonal of its confident body detections), so the limits do not depend on the
  resolution. A view far above the others, or above `QualityLimits.reprojection_unusable`, is named, and called
  probably mis-calibrated or paired with the wrong video while the median view is within the limit; the median view
  above it means the calibration does not fit the keypoints at all (units, image sizes, camera pairing), and then no
  single camera is blamed (the fit may have followed a wrong majority).
- **Detections**: a view whose confident body detections span less than `QualityLimits.min_body_px` (every landmark
  on one pixel, a scale bug) is named.
- **Body**: its height along the bones (`bone_height`: ankle, knee and hip, then pelvis up the spine to the head;
  about 0.86 of the standing height, whatever the pose) within a human range (a collapsed or exploded body); each
  limb bone's share of it against people's (`LIMB_FRACTIONS`).
- **Shape**: the betas against the model's population (its shape coefficients have unit variance: a shape whose
  |beta|^2 lies beyond the 99.9 % quantile of a chi-square with B degrees of freedom, or one coefficient beyond
  `QualityLimits.beta_component_poor`, is outside it), with the chest, waist and hip girths and the stature of the
  zero-pose body against the population's (`smplx_jax.model.assess_shape`) to say what is off.
- **Detections against the fit**: the view-frames where a third or more of the confident body landmarks lie beyond
  `QualityLimits.disagree_scale` robust scales from the fit (the robust loss has let them go: a detector that
  mirrored part of the body, followed someone else or lost a limb), listed as stretches per view, whatever a median
  over the frames says: a note (the robust loss has already let them go; a view out of agreement in most frames is
  judged by the check above, and a view whose error is large throughout by the reprojection check).
- **Frames**: the fraction of frames interpolated because too few views saw the torso, and non-finite joints.

Each check gives a `QualityWarning` with a code from `WARNING_CODES` and a severity, "poor" (usable with care) or
"unusable"; the verdict is the worst severity, "good" without warnings. All limits are the documented fields of
`QualityLimits`.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Callable

import numpy as np

from smplx_jax._records import check_record
from smplx_jax.model import ShapeAssessment, tables

GOOD, POOR, UNUSABLE = "good", "poor", "unusable"
VERDICTS = (GOOD, POOR, UNUSABLE)
"""Verdicts from best to worst."""
NOTE = "note"
"""The severity of a warning that does not change the verdict (what the fit already handled, worth knowing)."""
WARNING_CODES = ("view_reprojection", "reprojection", "detections_collapsed", "view_unseen", "body_size",
                 "proportions", "betas", "interpolated", "non_finite", "view_disagrees", "detections_disagree")
"""The names of the checks (`QualityWarning.code`)."""

_J = tables.JOINT_INDEX
LEG_BONES = tuple((f"{side}_ankle", f"{side}_knee", f"{side}_hip") for side in ("left", "right"))
"""Chains whose lengths give the leg (the mean of both sides)."""
SPINE_CHAIN = ("pelvis", "spine1", "spine2", "spine3", "neck", "head")
"""Chain from the pelvis up to the head joint."""
BONE_HEIGHT_PER_STATURE = 0.86
"""`bone_height` / standing height of the bundled model (0.83-0.87 over its shape range)."""
LIMB_FRACTIONS = {
    "thigh": (("left_hip", "left_knee"), ("right_hip", "right_knee"), 0.245),
    "shank": (("left_knee", "left_ankle"), ("right_knee", "right_ankle"), 0.246),
    "upper arm": (("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow"), 0.186),
    "forearm": (("left_elbow", "left_wrist"), ("right_elbow", "right_wrist"), 0.146),
}
"""Limb bones (left, right) and their length as a fraction of standing height in people (D. A. Winter, Biomechanics
and Motor Control of Human Movement, segment lengths after Drillis and Contini); the check divides by
`BONE_HEIGHT_PER_STATURE` to compare with `bone_height`."""


@dataclasses.dataclass(frozen=True)
class QualityLimits:
    """Limits of the quality gate (module docstring). Fractions are of the body's size in a view, in pixels."""

    reprojection_poor: float = 0.04
    """A view whose median reprojection error exceeds this fraction of the body's size is poor. Measured on clean
    fits: synthetic with 2.5 px noise and 5 % outliers 0.013-0.017, with 10 px noise 0.020-0.029; the real Pose2Sim
    sequence 0.012-0.014."""
    reprojection_unusable: float = 0.06
    """... and above this it is unusable (measured: two cameras' rotations swapped 0.05-0.10 in the synthetic and
    0.12-0.56 in the real sequence; image size halved 0.12-0.65)."""
    view_outlier_factor: float = 3.0
    """A view whose relative error is this many times the median of the other views' (and above
    `reprojection_poor`) is named as probably mis-calibrated or mis-paired."""
    min_body_px: float = 20.0
    """Confident body detections spanning less than this many pixels (median box diagonal) in a view: collapsed."""
    bone_height_m: tuple[float, float] = (0.7, 2.1)
    """Plausible height along the bones, metres (standing heights of about 0.8 to 2.4 m)."""
    limb_ratio: tuple[float, float] = (0.6, 1.67)
    """A limb bone (mean of both sides) over `bone_height`, divided by people's (`LIMB_FRACTIONS`), outside this
    range: proportions no person has (unusable). The bundled model at its mean shape: 0.82-1.04."""
    betas_quantile: float = 0.999
    """A shape whose |beta|^2 exceeds this quantile of the population's (chi-square, B degrees of freedom: 29.6 for
    10 betas, |beta| 5.4) lies outside the model's population (poor)."""
    beta_component_poor: float = 4.0
    """... as does one with a coefficient beyond this many standard deviations."""
    girth_z_poor: float = 2.5
    """A girth or the stature this many population standard deviations from the mean is named in that warning."""
    disagree_scale: float = 3.0
    """A detected body landmark farther from the fit than this many robust scales (`FitConfig.robust_scale_px`)
    has been let go by the robust loss (Cauchy weight 0.1 or less) ..."""
    disagree_share: float = 1.0 / 3.0
    """... and a view-frame where this share of its confident body landmarks (11-32) are let go disagrees with the
    fit. Measured on the shared real sequence (4 views): cam02 frames 10, 36-37, 60-65, 67-68 (its partly mirrored
    stretch), cam03 81-89 (5 frames); no other view-frame reaches 0.28."""
    interpolated_poor: float = 0.2
    """Fraction of frames interpolated (torso seen by fewer than two views) above which the fit is poor."""
    interpolated_unusable: float = 0.5
    """... and above which it is unusable."""
    left_out_poor: float = 0.2
    """Fraction of a view's frames left out because it disagrees with the other views (a bystander followed, see
    `FitConfig.reject_other_subject`) above which the fit is poor ..."""
    left_out_unusable: float = 0.5
    """... and above which it is unusable: a view that disagrees most of the time is mis-calibrated or paired with
    the wrong video, unless it agrees with the fit in some frames (`other_subject_frames`)."""
    other_subject_frames: int = 3
    """A view left out in most frames that agrees with the other views in at least this many frames (or
    ``other_subject_share`` of them, whichever is more) is calibrated: where it disagrees it follows someone else
    (poor, the fit rests on the other views). A mis-placed camera or a video paired with the wrong camera agrees in
    none (on the synthetic and real cases of tests/test_fit_quality.py, two cameras' rotations swapped: 0). Tried
    first and dropped: whether another pose of the camera puts the subject on its detections (RANSAC PnP) - a
    bystander's body is a body too, and a fit that followed a wrong majority is no reference (shares 0.45-0.94 for
    the mis-placed views, 0.55 for a bystander)."""
    other_subject_share: float = 0.1
    """... or this share of the frames."""

    def __post_init__(self):
        fractions = ("left_out_poor", "left_out_unusable", "interpolated_poor", "interpolated_unusable",
                     "disagree_share", "other_subject_share", "reprojection_poor",
                     "reprojection_unusable")
        check_record(self, {**{name: (0.0, 1.0) for name in fractions}, "betas_quantile": (0.5, 1.0 - 1e-12)})


@dataclasses.dataclass(frozen=True)
class QualityWarning:
    """One failed check."""

    code: str
    """Which check (one of `WARNING_CODES`)."""
    severity: str
    """"poor" or "unusable", or "note" (`NOTE`: no effect on the verdict)."""
    message: str
    """What was found, with the value, the limit and the likely cause."""


@dataclasses.dataclass(frozen=True)
class FitQuality:
    """The verdict of the quality gate on one fit (`assess_fit`)."""

    verdict: str
    """"good", "poor" or "unusable" (the worst severity among the warnings)."""
    warnings: tuple[QualityWarning, ...]
    measures: dict
    """What the checks measured: per view (by camera name) `reprojection_px`, `body_px`, `relative`; and
    `bone_height_m`, `limb_ratios` (by limb), `max_abs_beta`, `betas_norm`, `interpolated_fraction`, `shape`
    (measured and mean measurements and z-scores, when the shape was flagged)."""

    @property
    def usable(self) -> bool:
        return self.verdict != UNUSABLE

    def __str__(self) -> str:
        """A short verdict for the terminal: one line, then one indented line per warning."""
        head = f"fit quality: {self.verdict}"
        if not any(w.severity != NOTE for w in self.warnings):
            head += " (reprojection, detections, body size, shape and interpolated frames within limits)"
        return "\n".join([head] + [f"  {w.severity}: {w.message}" for w in self.warnings])

    def to_json(self) -> str:
        """The verdict, warnings and measures as JSON (what `fit.npz` stores as `extra/quality`)."""
        return json.dumps({"verdict": self.verdict, "warnings": [dataclasses.asdict(w) for w in self.warnings],
                           "measures": _finite_or_none(self.measures)}, sort_keys=True)

    @classmethod
    def from_json(cls, text) -> FitQuality:
        """Read back `to_json` (also from the 0-d string array that `load_fit` returns)."""
        data = json.loads(str(np.asarray(text)))
        return cls(verdict=data["verdict"], warnings=tuple(QualityWarning(**w) for w in data["warnings"]),
                   measures=data["measures"])


def _finite_or_none(value):
    if isinstance(value, dict):
        return {key: _finite_or_none(item) for key, item in value.items()}
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def detection_size_px(body: np.ndarray, threshold: float) -> np.ndarray:
    """(C, F, K, 3) body detections -> (C,) the median over frames of the box diagonal of the landmarks with
    confidence above `threshold`, pixels; NaN for a view with no frame of two such landmarks."""
    body = np.asarray(body, dtype=np.float64)
    seen = body[..., 2] > threshold  # (C, F, K)
    xy = body[..., :2]
    low = np.where(seen[..., None], xy, np.inf).min(axis=2)
    high = np.where(seen[..., None], xy, -np.inf).max(axis=2)
    size = np.linalg.norm(high - low, axis=-1)  # (C, F)
    size = np.where(seen.sum(axis=2) >= 2, size, np.nan)
    sizes = np.full(len(body), np.nan)
    for c in range(len(body)):
        if np.isfinite(size[c]).any():
            sizes[c] = np.nanmedian(size[c])
    return sizes


def bone_height(joints: np.ndarray) -> float:
    """(F, 127 or 55, 3) joints -> the median over frames of the leg (ankle-knee-hip, mean of both sides) plus the
    spine (pelvis-spine1-spine2-spine3-neck-head), metres; pose-invariant for an LBS body."""
    joints = np.asarray(joints, dtype=np.float64)

    def chain(names) -> np.ndarray:
        points = joints[:, [_J[name] for name in names]]
        return np.linalg.norm(np.diff(points, axis=1), axis=-1).sum(axis=1)

    leg = np.mean([chain(names) for names in LEG_BONES], axis=0)
    return float(np.median(leg + chain(SPINE_CHAIN)))


def limb_ratios(joints: np.ndarray) -> dict[str, float]:
    """(F, 127 or 55, 3) joints -> per limb of `LIMB_FRACTIONS`, its length (median over frames, mean of both
    sides) over `bone_height`, divided by people's share; 1 for human proportions."""
    joints = np.asarray(joints, dtype=np.float64)
    height = bone_height(joints)
    ratios = {}
    for limb, (left, right, fraction) in LIMB_FRACTIONS.items():
        length = np.mean([np.median(np.linalg.norm(joints[:, _J[a]] - joints[:, _J[b]], axis=-1))
                          for a, b in (left, right)])
        ratios[limb] = float(length / height / (fraction / BONE_HEIGHT_PER_STATURE)) if height > 0 else float("nan")
    return ratios


def chi_square_quantile(quantile: float, dof: int) -> float:
    """The ``quantile`` of a chi-square distribution with ``dof`` degrees of freedom (Wilson-Hilferty; within 1 %
    for dof >= 3 at the 99.9 % quantile)."""
    from statistics import NormalDist

    z = NormalDist().inv_cdf(quantile)
    a = 2.0 / (9.0 * dof)
    return float(dof * (1.0 - a + z * np.sqrt(a)) ** 3)


def frame_runs_text(frames: np.ndarray) -> str:
    """'10, 36-37, 60-65' for sorted frame numbers."""
    frames = np.asarray(frames, int)
    if not len(frames):
        return ""
    breaks = np.flatnonzero(np.diff(frames) > 1)
    starts, stops = np.r_[frames[0], frames[breaks + 1]], np.r_[frames[breaks], frames[-1]]
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in zip(starts.tolist(), stops.tolist()))


def assess_fit(*, reprojection_error_px: np.ndarray, body_size_px: np.ndarray, betas: np.ndarray,
               joints: np.ndarray, interpolated: np.ndarray, camera_names, limits: QualityLimits = QualityLimits(),
               rejected: np.ndarray | None = None, disagreeing: np.ndarray | None = None,
               shape: ShapeAssessment | Callable[[], ShapeAssessment] | None = None,
               frame_numbers: np.ndarray | None = None) -> FitQuality:
    """The quality gate's verdict on a fit's outputs (module docstring).

    Args:
        reprojection_error_px: (F, C) mean body reprojection error per frame and view, NaN where a view saw none.
        body_size_px: (C,) the body's size in each view's detections (`detection_size_px`).
        betas: (B,) the fitted shape.
        joints: (F, 127, 3) fitted joints, metres.
        interpolated: (F,) bool, frames filled from their neighbours.
        camera_names: the C camera names.
        limits: the limits of every check.
        rejected: optional (C, F) bool, view-frames the fit left out because they disagree with the other views.
        disagreeing: optional (C, F) bool, view-frames whose detections disagree with the fit
            (`fitting._fit.detection_agreement`). With ``rejected``, they tell a view that follows someone else
            (it agrees with the fit in some frames: `other_subject_frames`) from a mis-placed one (it agrees in none).
        shape: the betas' measurements against the population (`smplx_jax.model.assess_shape`), or a function that
            makes them (called only when the betas are outside the population, to say how).
        frame_numbers: (F,) the frames' numbers in the messages (default 0..F-1).
    Returns:
        :class:`FitQuality`.
    """
    names = [str(name) for name in camera_names]
    error = np.asarray(reprojection_error_px, dtype=np.float64)
    size = np.asarray(body_size_px, dtype=np.float64)
    warnings: list[QualityWarning] = []

    def warn(code: str, severity: str, message: str) -> None:
        warnings.append(QualityWarning(code, severity, message))

    # views out of agreement with the fit: left out (they follow someone else, by the torso) or disagreeing
    # (beyond the robust scale) in most frames. One that agrees in some frames has a calibration that holds and
    # follows someone else in the others; one that agrees in none is mis-placed or paired with the wrong video.
    num_frames = error.shape[0]
    left_out = np.zeros((len(names), num_frames), bool) if rejected is None else np.asarray(rejected, bool)
    out = left_out | (np.zeros_like(left_out) if disagreeing is None else np.asarray(disagreeing, bool))
    seen = np.isfinite(error.T) | left_out
    agreeing = (seen & ~out).sum(axis=1)
    enough = max(limits.other_subject_frames, int(np.ceil(limits.other_subject_share * num_frames)))
    share, out_share = left_out.mean(axis=1), out.sum(axis=1) / np.maximum(seen.sum(axis=1), 1)
    follows_other = np.zeros(len(names), bool)
    for c, name in enumerate(names):
        if out_share[c] > limits.left_out_unusable and agreeing[c] >= enough and share[c] > limits.left_out_poor:
            follows_other[c] = True
            warn("view_disagrees", POOR, f"camera {name!r}: out of agreement with the fit in {100 * out_share[c]:.0f} % "
                 f"of the frames (left out in {100 * share[c]:.0f} %): it follows someone else there (it agrees with "
                 f"the other views in {agreeing[c]} frames, so its calibration holds); the fit rests on the other "
                 "views")
        elif share[c] > limits.left_out_poor:
            head = (f"camera {name!r}: left out in {100 * share[c]:.0f} % of the frames, its body far from where the "
                    "other views put it: ")
            if share[c] > limits.left_out_unusable:
                warn("view_disagrees", UNUSABLE, head + "mis-calibrated or paired with the wrong video (it agrees "
                     f"with the other views in {agreeing[c]} frames, fewer than {enough})")
            else:
                warn("view_disagrees", POOR, head + "a bystander followed, or the calibration is off")
    if follows_other.any():  # such a view is judged by the frames where it follows the subject
        error = np.where(follows_other[None, :] & out.T, np.nan, error)

    # detections and reprojection, per view
    median_px = np.array([np.nanmedian(error[:, c]) if np.isfinite(error[:, c]).any() else np.nan
                          for c in range(len(names))])
    collapsed = np.isfinite(size) & (size < limits.min_body_px)
    relative = np.where(np.isfinite(size) & ~collapsed, median_px / np.where(collapsed, 1.0, size), np.nan)
    for c, name in enumerate(names):
        if collapsed[c]:
            warn("detections_collapsed", UNUSABLE, f"camera {name!r}: its confident body detections span "
                 f"{size[c]:.1f} px (median box diagonal; at least {limits.min_body_px:g} expected): every landmark "
                 f"on one pixel, or keypoints in the wrong units?")
        elif not np.isfinite(relative[c]):
            warn("view_unseen", POOR, f"camera {name!r}: no confident body keypoints, so it did not constrain the fit")
    usable = np.flatnonzero(np.isfinite(relative))
    typical = float(np.median(relative[usable])) if len(usable) else float("nan")
    for view in usable:
        c = int(view)
        others = np.delete(relative, c)
        others = others[np.isfinite(others)]
        reference = float(np.median(others)) if len(others) else float("nan")
        outlier = bool(np.isfinite(reference) and relative[c] > limits.view_outlier_factor * reference)
        if relative[c] > limits.reprojection_unusable or (outlier and relative[c] > limits.reprojection_poor):
            severity = UNUSABLE if relative[c] > limits.reprojection_unusable else POOR
            versus = f", {relative[c] / reference:.1f} times the other views' median" if outlier else ""
            # named as the cause only while the median view is usable: when most views are off, the fit followed
            # a wrong majority and the view furthest from it may be the one good camera
            cause = (": probably mis-calibrated or paired with the wrong video"
                     if typical <= limits.reprojection_unusable else "")
            warn("view_reprojection", severity, f"camera {names[c]!r}: median reprojection error {median_px[c]:.1f} px,"
                 f" {100 * relative[c]:.1f} % of the body's size in that view{versus} (limit "
                 f"{100 * limits.reprojection_unusable:g} %){cause}")
    if len(usable) and typical > limits.reprojection_poor:
        severity = UNUSABLE if typical > limits.reprojection_unusable else POOR
        warn("reprojection", severity, f"the median view reprojects the body {100 * typical:.1f} % of its size "
             f"off (limits {100 * limits.reprojection_poor:g} / {100 * limits.reprojection_unusable:g} %): the "
             f"calibration does not fit the keypoints (units, image sizes, camera order or pairing?)")

    # the body
    joints = np.asarray(joints, dtype=np.float64)
    finite = bool(np.all(np.isfinite(joints)))
    height = bone_height(joints) if finite else float("nan")
    ratios = limb_ratios(joints) if finite else {}
    if not finite:
        warn("non_finite", UNUSABLE, f"{int(np.sum(~np.isfinite(joints)))} non-finite joint coordinates")
    else:
        low, high = limits.bone_height_m
        if not low <= height <= high:
            state = "collapsed" if height < low else "exploded"
            warn("body_size", UNUSABLE, f"the body {state}: {height:.2f} m along the bones from ankle to head "
                 f"(expected {low:g}-{high:g} m for a person)")
        odd = {limb: ratio for limb, ratio in ratios.items()
               if not limits.limb_ratio[0] <= ratio <= limits.limb_ratio[1]}
        if odd:
            shown = ", ".join(f"{limb} {ratio:.2f}" for limb, ratio in odd.items())
            warn("proportions", UNUSABLE, f"limb proportions no person has: {shown} times people's share of the "
                 f"height (expected {limits.limb_ratio[0]:g}-{limits.limb_ratio[1]:g})")
    betas = np.asarray(betas, dtype=np.float64)
    max_beta = float(np.max(np.abs(betas))) if betas.size else 0.0
    norm = float(np.linalg.norm(betas))
    norm_limit = float(np.sqrt(chi_square_quantile(limits.betas_quantile, betas.size))) if betas.size else 0.0
    shape_measures: dict = {}
    if betas.size and (norm > norm_limit or max_beta > limits.beta_component_poor):
        assessment = shape() if callable(shape) else shape
        named = ""
        if assessment is not None:
            shape_measures = {"measured": dataclasses.asdict(assessment.measured),
                              "mean": dataclasses.asdict(assessment.mean), "z": assessment.z_scores}
            off = [f"{name[:-2]} {getattr(assessment.measured, name):.2f} m ({z:+.1f} sd from the population's "
                   f"{getattr(assessment.mean, name):.2f} m)" for name, z in assessment.z_scores.items()
                   if abs(z) >= limits.girth_z_poor]
            named = ("; " + ", ".join(off)) if off else (f"; {assessment.measured}")
        warn("betas", POOR, f"body shape outside the model's population: |beta| {norm:.1f} (99.9 % of the "
             f"population within {norm_limit:.1f}), largest coefficient {max_beta:.1f} (limit "
             f"{limits.beta_component_poor:g}){named}: the shape may have been pushed to fit where the detector "
             f"puts its landmarks rather than the body")

    if disagreeing is not None:
        disagreeing = np.asarray(disagreeing, bool)
        numbers = np.arange(disagreeing.shape[1]) if frame_numbers is None else np.asarray(frame_numbers)
        for c, name in enumerate(names):
            frames = np.flatnonzero(disagreeing[c])
            if not len(frames):
                continue
            warn("detections_disagree", NOTE,
                 f"camera {name!r} frames {frame_runs_text(numbers[frames])} ({len(frames)} of {len(numbers)}): "
                 f"detections disagree with the fit "
                 f"(partly mirrored, another person, or a limb lost?); down-weighted by the robust loss")

    # frames
    interpolated = np.asarray(interpolated, dtype=bool)
    fraction = float(interpolated.mean()) if interpolated.size else 0.0
    if fraction > limits.interpolated_poor:
        severity = UNUSABLE if fraction > limits.interpolated_unusable else POOR
        warn("interpolated", severity, f"{100 * fraction:.0f} % of the frames interpolated (torso seen by fewer than "
             f"two views; limits {100 * limits.interpolated_poor:g} / {100 * limits.interpolated_unusable:g} %)")

    verdict = max((w.severity for w in warnings if w.severity != NOTE), key=VERDICTS.index, default=GOOD)
    measures = {
        "views": {name: {"reprojection_px": float(median_px[c]), "body_px": float(size[c]),
                         "relative": float(relative[c])} for c, name in enumerate(names)},
        "bone_height_m": height, "limb_ratios": ratios, "max_abs_beta": max_beta, "betas_norm": norm,
        "interpolated_fraction": fraction, "shape": shape_measures,
    }
    return FitQuality(verdict=verdict, warnings=tuple(warnings), measures=measures)
