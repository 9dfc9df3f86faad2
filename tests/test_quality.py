"""The quality gate's pure checks (`smplx_jax.fitting.assess_fit`) on constructed fit outputs: each check fires on
what it is for, names the camera or measure, and nothing fires on a clean fit's numbers."""

from __future__ import annotations

import numpy as np
import pytest

import smplx_jax
from smplx_jax.fitting import (FitQuality, QualityLimits, assess_fit, bone_height, detection_size_px, limb_ratios)
from smplx_jax.fitting._quality import BONE_HEIGHT_PER_STATURE, LIMB_FRACTIONS
from smplx_jax.model import tables

NUM_FRAMES, NAMES = 10, ("cam0", "cam1", "cam2", "cam3")
BODY_PX = np.array([800.0, 750.0, 820.0, 950.0])
"""Body sizes in the views, pixels (the real Pose2Sim views)."""
CLEAN_PX = np.array([9.5, 10.3, 10.8, 11.4])
"""Median reprojection errors of a clean real fit, pixels."""
J = tables.JOINT_INDEX


def human_skeleton(stature: float = 1.75) -> np.ndarray:
    """(127, 3) joints of a person standing in a T-pose, limbs with Winter's shares of `stature`, the spine and
    legs along y: every bone length is known."""
    joints = np.zeros((tables.NUM_OUTPUT_JOINTS, 3))
    thigh, shank = (LIMB_FRACTIONS[name][2] * stature for name in ("thigh", "shank"))
    upper, fore = (LIMB_FRACTIONS[name][2] * stature for name in ("upper arm", "forearm"))
    spine = BONE_HEIGHT_PER_STATURE * stature - thigh - shank  # so that bone_height is 0.86 stature
    for side, x in (("left", 0.1), ("right", -0.1)):
        joints[J[f"{side}_hip"]] = [x, 0.0, 0.0]
        joints[J[f"{side}_knee"]] = [x, -thigh, 0.0]
        joints[J[f"{side}_ankle"]] = [x, -thigh - shank, 0.0]
        shoulder = np.array([2 * x, 0.8 * spine, 0.0])
        joints[J[f"{side}_shoulder"]] = shoulder
        joints[J[f"{side}_elbow"]] = shoulder + [np.sign(x) * upper, 0, 0]
        joints[J[f"{side}_wrist"]] = shoulder + [np.sign(x) * (upper + fore), 0, 0]
    for index, name in enumerate(("spine1", "spine2", "spine3", "neck", "head")):
        joints[J[name]] = [0.0, spine * (index + 1) / 5, 0.0]
    return joints


def fit_outputs(**changes) -> dict:
    rng = np.random.default_rng(0)
    error = CLEAN_PX * rng.uniform(0.8, 1.2, (NUM_FRAMES, len(NAMES)))
    outputs = {"reprojection_error_px": error, "body_size_px": BODY_PX.copy(), "betas": np.full(10, 0.5),
               "joints": np.tile(human_skeleton(), (NUM_FRAMES, 1, 1)), "interpolated": np.zeros(NUM_FRAMES, bool),
               "camera_names": NAMES}
    outputs.update(changes)
    return outputs


def codes(quality: FitQuality) -> list[tuple[str, str]]:
    return [(w.code, w.severity) for w in quality.warnings]


def test_measures_of_a_known_skeleton():
    joints = np.tile(human_skeleton(1.75), (3, 1, 1))
    assert bone_height(joints) == pytest.approx(BONE_HEIGHT_PER_STATURE * 1.75)
    for limb, ratio in limb_ratios(joints).items():
        assert ratio == pytest.approx(1.0), limb
    body = np.zeros((2, 4, 33, 3))
    body[0, :, 0] = [100, 100, 0.9]
    body[0, :, 1] = [400, 500, 0.9]  # a 3-4-5 triangle: diagonal 500
    body[0, :, 2] = [900, 900, 0.1]  # not confident: ignored
    body[1, :, 0] = [1, 1, 0.9]  # one confident landmark: no size
    np.testing.assert_allclose(detection_size_px(body, 0.5), [500.0, np.nan])


def test_a_clean_fit_is_good():
    quality = assess_fit(**fit_outputs())
    assert quality.verdict == "good" and quality.warnings == () and quality.usable
    assert str(quality).startswith("fit quality: good")
    assert quality.measures["views"]["cam2"]["reprojection_px"] == pytest.approx(
        np.median(fit_outputs()["reprojection_error_px"][:, 2]))


def test_a_view_far_above_the_others_is_named():
    error = fit_outputs()["reprojection_error_px"]
    error[:, 1] *= 4.0  # 41 px on a 750 px body: 5.5 %, four times the others
    quality = assess_fit(**fit_outputs(reprojection_error_px=error))
    assert codes(quality) == [("view_reprojection", "poor")]
    assert "camera 'cam1'" in quality.warnings[0].message and "mis-calibrated" in quality.warnings[0].message
    error[:, 1] *= 3.0  # 16 %: unusable on its own
    quality = assess_fit(**fit_outputs(reprojection_error_px=error))
    assert codes(quality) == [("view_reprojection", "unusable")] and quality.verdict == "unusable"
    assert not quality.usable


def test_every_view_off_is_a_calibration_that_does_not_fit():
    quality = assess_fit(**fit_outputs(reprojection_error_px=fit_outputs()["reprojection_error_px"] * 10))
    assert ("reprojection", "unusable") in codes(quality)
    assert [w.code for w in quality.warnings].count("view_reprojection") == len(NAMES)
    assert quality.verdict == "unusable"
    error = fit_outputs()["reprojection_error_px"]
    error[:, :3] *= 10  # three of four views off: the good one is the odd one out, and is not blamed
    quality = assess_fit(**fit_outputs(reprojection_error_px=error))
    assert ("reprojection", "unusable") in codes(quality) and "mis-calibrated" not in str(quality)


def test_collapsed_detections_and_body():
    quality = assess_fit(**fit_outputs(body_size_px=np.zeros(len(NAMES)),
                                       joints=fit_outputs()["joints"] * 0.1))
    found = codes(quality)
    assert found.count(("detections_collapsed", "unusable")) == len(NAMES)
    assert ("body_size", "unusable") in found and "collapsed" in str(quality)
    quality = assess_fit(**fit_outputs(joints=fit_outputs()["joints"] * 2.0))
    assert codes(quality) == [("body_size", "unusable")] and "exploded: 3.01 m" in str(quality)


def test_proportions_betas_interpolation_and_non_finite():
    joints = fit_outputs()["joints"].copy()
    for side in ("left", "right"):  # forearms three times too long
        wrist, elbow = J[f"{side}_wrist"], J[f"{side}_elbow"]
        joints[:, wrist] = joints[:, elbow] + 3 * (joints[:, wrist] - joints[:, elbow])
    quality = assess_fit(**fit_outputs(joints=joints))
    assert codes(quality) == [("proportions", "unusable")] and "forearm 3.00" in str(quality)
    assert codes(assess_fit(**fit_outputs(betas=np.r_[11.0, np.zeros(9)]))) == [("betas", "poor")]
    interpolated = np.arange(NUM_FRAMES) < 3
    assert codes(assess_fit(**fit_outputs(interpolated=interpolated))) == [("interpolated", "poor")]
    assert codes(assess_fit(**fit_outputs(interpolated=np.arange(NUM_FRAMES) < 6))) == [("interpolated", "unusable")]
    joints = fit_outputs()["joints"].copy()
    joints[3, 5, 0] = np.nan
    assert codes(assess_fit(**fit_outputs(joints=joints))) == [("non_finite", "unusable")]


def test_a_view_without_confident_keypoints():
    error = fit_outputs()["reprojection_error_px"]
    error[:, 3] = np.nan
    size = BODY_PX.copy()
    size[3] = np.nan
    assert codes(assess_fit(**fit_outputs(reprojection_error_px=error, body_size_px=size))) == [("view_unseen", "poor")]


def test_limits_are_the_config():
    """Every check reads its limit from QualityLimits."""
    strict = QualityLimits(reprojection_poor=0.005, reprojection_unusable=0.5)
    assert codes(assess_fit(**fit_outputs(), limits=strict)) == [("reprojection", "poor")]
    loose = QualityLimits(bone_height_m=(0.01, 10.0), min_body_px=0.0)
    assert assess_fit(**fit_outputs(joints=fit_outputs()["joints"] * 0.3), limits=loose).verdict == "good"


def test_json_round_trip():
    quality = assess_fit(**fit_outputs(betas=np.r_[11.0, np.zeros(9)], body_size_px=np.r_[BODY_PX[:3], np.nan]))
    back = FitQuality.from_json(np.array(quality.to_json()))  # as load_fit returns extra/quality
    assert back.verdict == quality.verdict == "poor" and back.warnings == quality.warnings
    assert back.measures["views"]["cam3"]["body_px"] is None  # NaN is written as null
    assert back.measures["max_abs_beta"] == pytest.approx(11.0)


def test_the_verdict_rides_in_fit_npz(tmp_path):
    """What the CLI is to write: save_fit(..., extra={"quality": np.array(quality.to_json())}) -> extra/quality."""
    from smplx_jax.io import load_fit, save_fit
    from test_io_results import fit_kwargs

    quality = assess_fit(**fit_outputs(interpolated=np.arange(NUM_FRAMES) < 3))
    save_fit(tmp_path / "fit.npz", **fit_kwargs(extra={"quality": np.array(quality.to_json())}))
    with np.load(tmp_path / "fit.npz", allow_pickle=False) as data:
        assert "extra/quality" in data.files
    back = FitQuality.from_json(load_fit(tmp_path / "fit.npz")["extra"]["quality"])
    assert back.verdict == "poor" and back.warnings == quality.warnings


def test_a_view_left_out_everywhere_is_unusable_and_in_most_frames_follows_someone():
    """A view that disagrees with the others in every frame is mis-calibrated; one that agrees in some frames
    follows someone else in the others."""
    from smplx_jax.fitting import assess_fit

    rng = np.random.default_rng(0)
    frames, views = 20, 3
    joints = np.zeros((frames, 127, 3))
    rejected = np.zeros((views, frames), bool)
    common = dict(reprojection_error_px=rng.uniform(2, 3, (frames, views)), body_size_px=np.full(views, 400.0),
                  betas=np.zeros(10), joints=joints, interpolated=np.zeros(frames, bool),
                  camera_names=["a", "b", "c"])
    rejected[1, :3] = True  # a bystander for 3 frames: allowed
    assert "view_disagrees" not in {w.code for w in assess_fit(**common, rejected=rejected).warnings}
    rejected[1, :] = True  # in every frame: it agrees with the others in none, so it is mis-placed
    quality = assess_fit(**common, rejected=rejected)
    warning = next(w for w in quality.warnings if w.code == "view_disagrees")
    assert warning.severity == "unusable" and "'b'" in warning.message and "100 %" in warning.message
    rejected[1, 15:] = False  # agrees in the last 5 frames: its calibration holds, it follows someone else before
    quality = assess_fit(**common, rejected=rejected)
    warning = next(w for w in quality.warnings if w.code == "view_disagrees")
    assert warning.severity == "poor" and "follows someone else" in warning.message and "5 frames" in warning.message
    assert not any(w.severity == "unusable" for w in quality.warnings if w.code == "view_disagrees")


def test_an_implausible_shape_and_a_hidden_stretch_are_flagged():
    """A shape outside the population (|beta| beyond the chi-square quantile, though no coefficient is beyond 4)
    is poor and names the girths that are off; a 12-frame stretch of one view whose detections disagree with the
    fit is listed whatever the median over frames says (a note: the verdict is the view's and the fit's)."""
    from smplx_jax.fitting import assess_fit
    from smplx_jax.model import ShapeAssessment, body_measurements

    model = smplx_jax.load_model()
    betas = np.r_[0.0, 3.0, 3.0, -3.0, 2.5, np.zeros(5)]  # |beta| 5.8, largest 3
    frames, views = 40, 3
    common = dict(reprojection_error_px=np.full((frames, views), 3.0), body_size_px=np.full(views, 400.0),
                  joints=fit_outputs()["joints"][:1].repeat(frames, 0), interpolated=np.zeros(frames, bool),
                  camera_names=["a", "b", "c"])
    measured = body_measurements(model, betas)
    shape = ShapeAssessment(measured=measured, mean=body_measurements(model, np.zeros(10)),
                            spread=np.full(4, 0.01))  # every change is "many standard deviations"
    quality = assess_fit(**common, betas=betas, shape=lambda: shape)
    warning = next(w for w in quality.warnings if w.code == "betas")
    assert warning.severity == "poor" and "outside the model's population" in warning.message
    assert f"chest {measured.chest_m:.2f} m" in warning.message, warning.message
    assert assess_fit(**common, betas=0.9 * betas / np.linalg.norm(betas) * 5.0).verdict == "good"
    disagreeing = np.zeros((views, frames), bool)
    disagreeing[1, [3, 4, 5, 20, 31]] = True
    quality = assess_fit(**common, betas=np.zeros(10), disagreeing=disagreeing, frame_numbers=np.arange(frames) + 60)
    warning = next(w for w in quality.warnings if w.code == "detections_disagree")
    assert warning.severity == "note" and quality.verdict == "good"
    assert "camera 'b' frames 63-65, 80, 91" in warning.message, warning.message
    disagreeing[1, 8:20] = True  # 17 of 40 frames: still a note (the robust loss let them go; the view agrees
    quality = assess_fit(**common, betas=np.zeros(10), disagreeing=disagreeing)  # elsewhere and is never left out)
    assert [w.severity for w in quality.warnings if w.code == "detections_disagree"] == ["note"]
    assert "(17 of 40)" in str(quality) and quality.verdict == "good"
