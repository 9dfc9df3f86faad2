"""The start of a fit: Procrustes, global placement, left/right swap detection and repair, shape from bone lengths.

References: rotations from OpenCV's Rodrigues, the synthetic generator's own record of where it swapped labels
(``SyntheticSequence.swapped``) and a sequence generated without the swap, and the ground-truth betas.
"""

from __future__ import annotations

import cv2
import jax.numpy as jnp
import numpy as np
import pytest

import smplx_jax
from smplx_jax.fitting._start import (
    BODY_SWAP,
    SWAP_GROUPS,
    BONES,
    TORSO,
    chirality,
    detect_swaps,
    fit_shape_to_bones,
    place_globally,
    procrustes,
    repair_swaps,
    rest_landmarks_affine,
)
from smplx_jax.evaluation import synthetic_sequence
from smplx_jax.landmarks import KIND_POINT, KeypointTable, keypoint_map

RIGID_TOL = 1e-9
"""Procrustes and placement on exact data (float64)."""
NUM_FRAMES = 40
SEED = 3
SWAP_VIEW = 1
MAX_MISSED_SWAP_FRAMES = 2
"""The median filter may trim a frame at each end of a swapped stretch."""
MAX_FALSE_SWAP_FRAMES = 0
BONE_IMPROVEMENT = 0.5
"""The fitted shape's bone-length error is at most this fraction of the mean shape's."""
BONE_TOL_M = 0.01
"""Mean bone-length error after the fit, metres (triangulated from 2.5 px detections)."""
PARTS = ("body", "left_hand", "right_hand")


def rotation(rvec) -> np.ndarray:
    matrix, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
    return matrix


@pytest.fixture(scope="module")
def model():
    return smplx_jax.load_model(dtype=jnp.float64)


@pytest.fixture(scope="module")
def swapped_sequence(model):
    """The issue's corruptions (2.5 px noise, 5% outliers, hand dropout) and view 1 swapped for 20 frames."""
    return synthetic_sequence(model, num_cameras=4, num_frames=NUM_FRAMES, swap_view=SWAP_VIEW, swap_frames=20,
                              seed=SEED)


@pytest.fixture(scope="module")
def clean_sequence(model):
    """The same sequence (same seed: same motion, cameras, noise and outliers) without the swap."""
    return synthetic_sequence(model, num_cameras=4, num_frames=NUM_FRAMES, swap_view=None, seed=SEED)


# --------------------------------------------------------------------------------------------------------------------
# Procrustes and placement


def test_procrustes_recovers_rotation_and_translation():
    rng = np.random.default_rng(SEED)
    source = rng.normal(size=(9, 3))
    true_rotation = rotation([0.4, -2.1, 0.7])
    true_offset = np.array([0.3, -1.2, 0.9])
    target = source @ true_rotation.T + true_offset
    weights = rng.uniform(0.2, 1.0, 9)
    weights[4] = 0.0
    target[4] += 5.0  # a point with no weight may be anywhere
    found_rotation, found_offset = procrustes(source, target, weights)
    np.testing.assert_allclose(found_rotation, true_rotation, atol=RIGID_TOL, err_msg="rotation")
    np.testing.assert_allclose(found_offset, true_offset, atol=RIGID_TOL, err_msg="translation")


def test_procrustes_returns_a_rotation_for_mirrored_data():
    """A mirror image is not a rotation: the result must still have det = +1 (Kabsch's reflection guard)."""
    rng = np.random.default_rng(SEED + 1)
    source = rng.normal(size=(6, 3))
    found_rotation, _ = procrustes(source, source * np.array([-1.0, 1.0, 1.0]), np.ones(6))
    assert np.linalg.det(found_rotation) == pytest.approx(1.0, abs=RIGID_TOL)
    np.testing.assert_allclose(found_rotation @ found_rotation.T, np.eye(3), atol=RIGID_TOL)


def test_place_globally_recovers_pose_and_interpolates_unseen_frames():
    rng = np.random.default_rng(SEED + 2)
    rest = rng.normal(scale=0.3, size=(33, 3))
    pelvis = np.array([0.0, 0.1, 0.02])
    rvecs = np.array([[0.1, 0.2, 0.3], [0.2, 0.2, 0.3], [0.3, 0.25, 0.3], [0.4, 0.3, 0.3]])
    transl = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.2, 0.0, 1.0], [0.3, 0.0, 1.0]])
    # posed = R (p - J0) + J0 + transl
    points = np.stack([(rest - pelvis) @ rotation(r).T + pelvis + t for r, t in zip(rvecs, transl)])
    points[2, TORSO[:2]] = np.nan  # frame 2: two torso points left, not enough
    orient, found_transl, placed = place_globally(rest, pelvis, points, np.ones((4, 33)))
    np.testing.assert_array_equal(placed, [True, True, False, True])
    for f in (0, 1, 3):
        np.testing.assert_allclose(orient[f], rvecs[f], atol=1e-7, err_msg=f"global_orient of frame {f}")
        np.testing.assert_allclose(found_transl[f], transl[f], atol=1e-7, err_msg=f"transl of frame {f}")
    np.testing.assert_allclose(found_transl[2], (transl[1] + transl[3]) / 2, atol=1e-7,
                               err_msg="an unplaced frame's translation is interpolated from its neighbours")
    assert np.all(np.isfinite(orient)) and np.all(np.isfinite(found_transl))


# --------------------------------------------------------------------------------------------------------------------
# Left/right swaps


def test_detect_swaps_finds_the_swapped_view_frames(swapped_sequence):
    seq = swapped_sequence
    parts = detect_swaps(seq.cameras, seq.keypoints.body)
    assert parts.shape == seq.swapped.shape + (len(SWAP_GROUPS),)
    np.testing.assert_array_equal(parts.all(-1), parts.any(-1), err_msg="a whole-body swap repaired in part only")
    found = parts.any(-1)
    missed = int(np.sum(seq.swapped & ~found))
    false = int(np.sum(found & ~seq.swapped))
    assert missed <= MAX_MISSED_SWAP_FRAMES, f"{missed} of {seq.swapped.sum()} swapped view-frames missed"
    assert false <= MAX_FALSE_SWAP_FRAMES, f"{false} view-frames wrongly flagged, in views {np.flatnonzero(found.any(1) & ~seq.swapped.any(1))}"


def test_detect_swaps_on_real_three_views_blames_the_swapped_view():
    """Real detections (Pose2Sim demo, tests/data): cam02 is swapped in frames 67-74 (the four views agree on it);
    with three views its swap spoils the references of cam01 and cam04, which must not be blamed instead (they were,
    for 3-11 frames, before the repair chose the candidate that makes all views agree and the labelling that swaps
    fewer views)."""
    from pathlib import Path

    from smplx_jax.io import load_cameras, load_keypoints
    from smplx_jax.io._matching import rescale_cameras

    data = Path(__file__).parent / "data" / "pose2sim_demo"
    keypoints = load_keypoints(data / "keypoints_swap_3views_18frames.npz")  # frames 60-77
    cameras = load_cameras(data / "Calib_scene.toml")
    cameras = cameras.select([f"int_{name}_img" for name in keypoints.camera_names])
    cameras = rescale_cameras(smplx_jax.Cameras(keypoints.camera_names, cameras.image_size, cameras.K, cameras.dist,
                                                cameras.R, cameras.t), keypoints.image_size)
    swapped = detect_swaps(cameras, np.asarray(keypoints.body, np.float64)).any(-1)
    assert not swapped[0].any() and not swapped[2].any(), "cam01 or cam04 blamed for cam02's swap"
    frames = np.flatnonzero(swapped[1]) + 60
    # and the arms of frame 60 and the single frames 61 and 65 (test_part_swaps_on_real_detections)
    assert set(range(68, 74)) | {60, 61, 65} <= set(frames) <= set(range(60, 76)), frames


def _real_extract(name: str):
    """Keypoints of a tests/data extract of the Pose2Sim demo and its cameras, paired and rescaled as fit does."""
    from pathlib import Path

    from smplx_jax.io import load_cameras, load_keypoints
    from smplx_jax.io._matching import rescale_cameras

    data = Path(__file__).parent / "data" / "pose2sim_demo"
    keypoints = load_keypoints(data / name)
    cameras = load_cameras(data / "Calib_scene.toml")
    cameras = cameras.select([f"int_{camera}_img" for camera in keypoints.camera_names])
    cameras = rescale_cameras(smplx_jax.Cameras(keypoints.camera_names, cameras.image_size, cameras.K, cameras.dist,
                                                cameras.R, cameras.t), keypoints.image_size)
    return keypoints, cameras


PART_SWAP_FIRST_FRAME = 56
"""keypoints_partswap_4views_29frames.npz holds frames 56-84 of the demo's four views."""


@pytest.fixture(scope="module")
def part_swaps():
    keypoints, cameras = _real_extract("keypoints_partswap_4views_29frames.npz")
    body = np.asarray(keypoints.body, np.float64)
    return cameras, body, detect_swaps(cameras, body)


def test_part_swaps_on_real_detections(part_swaps):
    """Real detections (Pose2Sim demo, frames 56-84, four views): MediaPipe mirrors cam02's whole body in frames
    56-59 and 67-74, only its arms in frame 60 (the legs are right), and its whole body for the single frames 61
    and 65 (the other views agree on each, by a wide margin). A whole-body repair flipped the good legs of frame 60
    and dropped the one-frame swaps."""
    _, _, swapped = part_swaps
    upper, lower = list(SWAP_GROUPS).index("upper"), list(SWAP_GROUPS).index("lower")
    others = np.delete(swapped, 1, axis=0)
    assert not others.any(), f"views other than cam02 flagged: {np.argwhere(others).tolist()}"
    frames = {name: set((np.flatnonzero(swapped[1, :, g]) + PART_SWAP_FIRST_FRAME).tolist())
              for name, g in (("upper", upper), ("lower", lower))}
    whole = set(range(56, 60)) | set(range(67, 75))
    assert whole | {60, 61, 65} <= frames["upper"] <= whole | {60, 61, 62, 63, 64, 65, 66}, frames["upper"]
    assert whole | {61, 65} <= frames["lower"] <= whole | {61, 62, 63, 64, 65, 66}, frames["lower"]
    assert 60 not in frames["lower"], "frame 60's legs are right: only the arms are mirrored"


def test_part_swap_repair_makes_no_view_worse(part_swaps):
    """Only cam02's labels change, and against the triangulation of the other three views (which the repair leaves
    as they are) its body fits the repaired labels at least as well as the detector's in every frame, and far
    better over the extract."""
    from smplx_jax.cameras import triangulate_leave_one_out
    from smplx_jax.fitting._start import _view_error

    cameras, body, swapped = part_swaps
    hands = body[:, :, :0]
    repaired = repair_swaps({"body": body, "left_hand": hands, "right_hand": hands}, swapped)["body"]
    np.testing.assert_array_equal(np.delete(repaired, 1, axis=0), np.delete(body, 1, axis=0))
    reference = triangulate_leave_one_out(cameras, body, min_confidence=0.5)[1]  # cam01, cam03, cam04
    camera = cameras.select(["cam02"])
    before, after = _view_error(camera, reference, body[1]), _view_error(camera, reference, repaired[1])
    worse = np.flatnonzero(after > before + 0.5)
    assert not len(worse), (f"cam02 worse after the repair in frames {(worse + PART_SWAP_FIRST_FRAME).tolist()}: "
                            f"{before[worse].round(1).tolist()} -> {after[worse].round(1).tolist()} px")
    assert np.nanmean(after) < 0.4 * np.nanmean(before), (np.nanmean(before), np.nanmean(after))


def test_repair_swaps_mirrors_only_the_flagged_part():
    rng = np.random.default_rng(SEED)
    body = rng.normal(size=(2, 3, 33, 3))
    left, right = rng.normal(size=(2, 3, 21, 3)), rng.normal(size=(2, 3, 21, 3))
    flags = np.zeros((2, 3, len(SWAP_GROUPS)), bool)
    flags[1, 2, list(SWAP_GROUPS).index("lower")] = True  # legs only: hands stay
    flags[0, 1, list(SWAP_GROUPS).index("upper")] = True  # arms and head: hands exchange
    out = repair_swaps({"body": body, "left_hand": left, "right_hand": right}, flags)
    np.testing.assert_array_equal(out["body"][1, 2, 23:], body[1, 2, BODY_SWAP[23:]])
    np.testing.assert_array_equal(out["body"][1, 2, :23], body[1, 2, :23])
    np.testing.assert_array_equal(out["left_hand"][1, 2], left[1, 2])
    np.testing.assert_array_equal(out["body"][0, 1, :23], body[0, 1, BODY_SWAP[:23]])
    np.testing.assert_array_equal(out["body"][0, 1, 23:], body[0, 1, 23:])
    np.testing.assert_array_equal(out["left_hand"][0, 1], right[0, 1])
    untouched = np.ones((2, 3), bool)
    untouched[1, 2] = untouched[0, 1] = False
    np.testing.assert_array_equal(out["body"][untouched], body[untouched])


def test_detect_swaps_flags_nothing_on_a_clean_sequence(clean_sequence):
    found = detect_swaps(clean_sequence.cameras, clean_sequence.keypoints.body)
    assert not found.any(), f"flagged view-frames {np.argwhere(found).tolist()} in a sequence without a swap"


@pytest.mark.parametrize("swap_view", [0, 1])
def test_detect_swaps_with_two_views_finds_the_swapped_view(model, swap_view):
    """With two views there is no majority: the swap shows in the triangulation, and the anatomy (face and toes in
    front) says which of the two views it is."""
    seq = synthetic_sequence(model, num_cameras=4, num_frames=NUM_FRAMES, swap_view=swap_view, swap_frames=20,
                             seed=SEED)
    two = seq.cameras.select(seq.cameras.names[:2])
    parts = detect_swaps(two, seq.keypoints.body[:2])
    truth = seq.swapped[:2]
    assert parts.shape == (2, NUM_FRAMES, len(SWAP_GROUPS))
    found = parts.any(-1)
    missed, false = int(np.sum(truth & ~found)), int(np.sum(found & ~truth))
    assert missed <= MAX_MISSED_SWAP_FRAMES, f"{missed} of {truth.sum()} swapped view-frames missed (view {swap_view})"
    assert false <= MAX_FALSE_SWAP_FRAMES, f"{false} view-frames wrongly flagged, per view {found.sum(1).tolist()}"


def test_detect_swaps_with_two_views_flags_nothing_on_a_clean_sequence(clean_sequence):
    for pair in [(0, 1), (1, 2), (0, 2), (2, 3)]:
        cameras = clean_sequence.cameras.select([clean_sequence.cameras.names[i] for i in pair])
        found = detect_swaps(cameras, clean_sequence.keypoints.body[list(pair)])
        assert not found.any(), f"views {pair}: flagged view-frames {np.argwhere(found).tolist()} without a swap"


def test_chirality_tells_mirrored_labels_apart(clean_sequence):
    """Positive on the true 3D landmarks (face and toes in front of the torso), negative with left and right
    exchanged."""
    body = np.asarray(clean_sequence.mediapipe_3d["body"])
    assert np.all(chirality(body) > 0.05)
    assert np.all(chirality(body[:, BODY_SWAP]) < -0.05)
    for name, part in SWAP_GROUPS.items():  # each part judged on its own: its labels mirrored alone face backward
        mirrored = body.copy()
        mirrored[:, part] = body[:, BODY_SWAP[part]]
        assert np.all(chirality(body, part) > 0.02), name
        assert np.all(chirality(mirrored, part) < -0.02), name


def test_repair_swaps_undoes_the_swap(swapped_sequence, clean_sequence):
    swapped = {part: getattr(swapped_sequence.keypoints, part) for part in PARTS}
    clean = {part: getattr(clean_sequence.keypoints, part) for part in PARTS}
    assert not np.array_equal(swapped["body"], clean["body"]), "the two sequences must differ by the swap"
    repaired = repair_swaps(swapped, swapped_sequence.swapped)
    for part in PARTS:
        np.testing.assert_array_equal(repaired[part], clean[part], err_msg=f"{part} after the repair")


def test_repair_swaps_is_its_own_inverse(swapped_sequence):
    parts = {part: getattr(swapped_sequence.keypoints, part) for part in PARTS}
    twice = repair_swaps(repair_swaps(parts, swapped_sequence.swapped), swapped_sequence.swapped)
    for part in PARTS:
        np.testing.assert_array_equal(twice[part], parts[part], err_msg=part)


# --------------------------------------------------------------------------------------------------------------------
# Shape from bone lengths


def body_model_parts(model):
    """What :func:`smplx_jax.prepare` builds for the bone-length fit: keypoints-only model and body selector."""
    table = keypoint_map(model)
    body = np.arange(33)
    vertex_ids = np.unique(table.vertices[body[table.kind[body] == KIND_POINT]].reshape(-1))
    points_model = smplx_jax.select_points(model, vertex_ids)
    return points_model, KeypointTable.build(table, vertex_ids, body, jnp.float64), smplx_jax.BodyParams.zeros(model)


def body_landmarks_rest(points_model, body_fn, betas, template):
    """The forward pass's body landmarks (33, 3) in the rest pose for these betas (the independent reference)."""
    params = smplx_jax.BodyParams(**{**template.as_dict(), "betas": jnp.asarray(betas)})
    out = smplx_jax.pose_points(points_model, params)
    return np.asarray(body_fn(out.joints, out.points))


def affine_rest(model, points_model):
    table = keypoint_map(model)
    body = np.arange(33)
    vertex_ids = np.unique(table.vertices[body[table.kind[body] == KIND_POINT]].reshape(-1))
    return rest_landmarks_affine(points_model, KeypointTable.build(table, vertex_ids, body, np.float64))


def test_rest_landmarks_are_affine_in_the_betas(model):
    """A + D betas equals the forward pass in the zero pose, at random betas (the bones and torso landmarks; the
    knuckles 17-22 follow the hands' mean pose in the forward pass)."""
    points_model, body_fn, zeros = body_model_parts(model)
    a, d = affine_rest(model, points_model)
    rows = np.setdiff1d(np.arange(33), np.arange(17, 23))
    for seed in range(3):
        betas = np.random.default_rng(seed).normal(size=model.num_betas)
        np.testing.assert_allclose((a + d @ betas)[rows], body_landmarks_rest(points_model, body_fn, betas, zeros)[rows],
                                   atol=1e-8)


def bone_lengths(landmarks) -> np.ndarray:
    landmarks = np.asarray(landmarks)
    return np.linalg.norm(landmarks[BONES[:, 0]] - landmarks[BONES[:, 1]], axis=-1)


@pytest.fixture(scope="module")
def bones(model, clean_sequence):
    """Bone lengths (14,) in the rest pose: the truth, with the betas fitted to the triangulation, with zero betas."""
    seq = clean_sequence
    points_model, body_fn, zeros = body_model_parts(model)
    tri = smplx_jax.triangulate(seq.cameras, seq.keypoints.body, min_confidence=0.5)
    betas = fit_shape_to_bones(affine_rest(model, points_model), tri.points)
    assert betas.shape == (model.num_betas,) and np.all(np.isfinite(betas))
    return {
        "true": bone_lengths(body_landmarks_rest(points_model, body_fn, seq.params.betas[0], zeros)),
        "fitted": bone_lengths(body_landmarks_rest(points_model, body_fn, jnp.asarray(betas), zeros)),
        "zero": bone_lengths(body_landmarks_rest(points_model, body_fn, zeros.betas, zeros)),
    }


def test_fit_shape_to_bones_moves_toward_the_true_shape(bones):
    fitted_error = np.abs(bones["fitted"] - bones["true"]).mean()
    mean_error = np.abs(bones["zero"] - bones["true"]).mean()
    assert fitted_error <= BONE_IMPROVEMENT * mean_error, (
        f"bone-length error {1000 * fitted_error:.1f} mm with the fitted betas, {1000 * mean_error:.1f} mm with zeros")


def test_fit_shape_to_bones_matches_the_bone_lengths(bones):
    """The median triangulated bones are within ~1 mm of the truth here, so the fitted shape should match them."""
    fitted_error = np.abs(bones["fitted"] - bones["true"]).mean()
    assert fitted_error < BONE_TOL_M, f"mean bone-length error {1000 * fitted_error:.1f} mm"


def test_fit_shape_to_bones_without_data_keeps_the_mean_shape(model):
    points_model, body_fn, zeros = body_model_parts(model)
    betas = fit_shape_to_bones(affine_rest(model, points_model), np.full((5, 33, 3), np.nan))
    np.testing.assert_array_equal(betas, np.zeros(model.num_betas))
