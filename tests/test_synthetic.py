"""The synthetic sequence generator: exact reprojection, noise, outliers, dropouts, the swap, motion and cameras.

Reference values come from independent code: OpenCV's ``projectPoints`` for the pixels, the library's jitted forward
pass for the NumPy twin, and geometry of the 3D joints (angles, heights) for the motion.
"""

from __future__ import annotations

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fixtures_models
import smplx_jax
from fixtures_models import model_folder, npz_path  # noqa: F401 (model_folder: npz_path's fixture)
from smplx_jax.cameras import project
from smplx_jax.evaluation import _synthetic as synthetic
from smplx_jax.evaluation import _synthetic_motion as synthetic_motion
from smplx_jax.landmarks import BODY_LANDMARK_NAMES, mediapipe_keypoints, mediapipe_vertex_ids
from smplx_jax.model import FIELDS, tables

FORWARD_TOL_M = 1e-9  # NumPy twin vs the jitted forward, float64
PIXEL_TOL = 2e-3  # detections are stored as float32: ~1e-4 px at 2000 px, plus OpenCV's float64 round-off
NUM_FRAMES = 60
FPS = 30.0
HANDS = ("left_hand", "right_hand")
LIMBS = ("body",) + HANDS


@pytest.fixture(scope="module")
def model(npz_path):  # noqa: F811
    """The synthetic official-layout model (SMPL-X topology: MediaPipe face landmarks only where iBUG ones exist)."""
    return fixtures_models.load(npz_path, "float64")


@pytest.fixture(scope="module")
def clean(model):
    """A noiseless sequence without outliers or swap (hand dropout kept)."""
    return synthetic.synthetic_sequence(model, num_frames=NUM_FRAMES, fps=FPS, noise_px=0.0, outlier_rate=0.0,
                                        swap_view=None, seed=1)


@pytest.fixture(scope="module")
def noisy(model):
    """The default corruptions of the fitting issue's quality bars."""
    return synthetic.synthetic_sequence(model, num_frames=NUM_FRAMES, fps=FPS, seed=2)


def opencv_projection(cameras, points: np.ndarray) -> np.ndarray:
    """``(C, F, N, 2)`` pixels of world points ``(F, N, 3)`` by ``cv2.projectPoints`` (NaN points give NaN)."""
    out = []
    for c in range(cameras.num_cameras):
        rvec, _ = cv2.Rodrigues(np.asarray(cameras.R[c], np.float64))
        flat = np.nan_to_num(points.reshape(-1, 3))
        pixels, _ = cv2.projectPoints(flat, rvec, np.asarray(cameras.t[c], np.float64),
                                      np.asarray(cameras.K[c], np.float64), np.asarray(cameras.dist[c], np.float64))
        pixels = pixels.reshape(points.shape[:-1] + (2,))
        out.append(np.where(np.isnan(points[..., :1]), np.nan, pixels))
    return np.stack(out)


def test_numpy_forward_matches_library_forward(model):
    params = synthetic.synthetic_motion(model, 7, seed=5)
    joints, landmarks = synthetic.keypoints_np(model, {k: np.asarray(getattr(params, k)) for k in FIELDS})[:2]
    ids = mediapipe_vertex_ids(model)
    output = jax.jit(lambda p: smplx_jax.forward_keypoints(model, p, ids))(params)
    reference = mediapipe_keypoints(model, output)
    reference = np.concatenate([np.asarray(reference[p]) for p in ("body", "left_hand", "right_hand", "face")], 1)
    np.testing.assert_allclose(joints, np.asarray(output.joints), atol=FORWARD_TOL_M, err_msg="joints")
    np.testing.assert_array_equal(np.isnan(landmarks), np.isnan(reference), err_msg="NaN landmarks")
    np.testing.assert_allclose(landmarks, reference, atol=FORWARD_TOL_M, err_msg="landmarks")


def test_numpy_projection_matches_library_projection(clean):
    points = np.nan_to_num(clean.mediapipe_3d["body"])
    pixels, depth = synthetic._project_np(clean.cameras, points)
    ref_pixels, ref_depth = jax.jit(project)(clean.cameras, jnp.asarray(points))
    np.testing.assert_allclose(pixels, np.moveaxis(np.asarray(ref_pixels), 1, 0), atol=1e-8, err_msg="pixels")
    np.testing.assert_allclose(depth, np.moveaxis(np.asarray(ref_depth), 1, 0), atol=1e-10, err_msg="depth")


def test_noiseless_detections_are_the_projected_landmarks(clean):
    for part in ("body", "left_hand", "right_hand", "face"):
        detections = getattr(clean.keypoints, part)
        truth = opencv_projection(clean.cameras, clean.mediapipe_3d[part])
        seen = detections[..., 2] > 0
        assert seen.any(), part
        error = np.abs(detections[..., :2] - truth)[seen]
        assert error.max() < PIXEL_TOL, f"{part}: max reprojection difference {error.max():.3g} px"
        np.testing.assert_array_equal(detections[~seen][:, :2], 0.0, err_msg=f"{part}: missing must be (0, 0, 0)")
        # Landmarks without a counterpart on the model (NaN) are never detected.
        nan = np.isnan(clean.mediapipe_3d[part]).any(-1)
        assert not seen[:, nan].any(), f"{part}: a NaN landmark has a confidence"
    assert np.isnan(clean.mediapipe_3d["face"]).any(), "the SMPL-X topology maps only 51 face landmarks"
    assert (clean.keypoints.face[..., 2][clean.keypoints.face[..., 2] > 0] == pytest.approx(0.9))


def test_points_outside_the_image_or_behind_the_camera_are_missing(model):
    cameras = synthetic.ring_cameras(2, radius=1.2, height=1.0, focal_range=(2500, 2500), seed=0, jitter=0.0)
    seq = synthetic.synthetic_sequence(model, cameras=cameras, num_frames=10, noise_px=0.0, outlier_rate=0.0,
                                       hand_dropout=0.0, swap_view=None, seed=0)
    truth = opencv_projection(cameras, seq.mediapipe_3d["body"])
    size = np.asarray(cameras.image_size)[:, None, None, :]
    outside = ((truth < 0) | (truth > size - 1)).any(-1)
    assert outside.any(), "the close, long-lens cameras should cut off part of the body"
    assert not (seq.keypoints.body[..., 2] > 0)[outside].any()
    behind = synthetic.ring_cameras(1, radius=0.05, height=1.0, seed=0, jitter=0.0)  # inside the subject
    seq = synthetic.synthetic_sequence(model, cameras=behind, num_frames=3, noise_px=0.0, outlier_rate=0.0,
                                       hand_dropout=0.0, swap_view=None, seed=0)
    _, depth = synthetic._project_np(behind, np.nan_to_num(seq.mediapipe_3d["body"]))
    assert (depth <= 0).any()
    assert not (seq.keypoints.body[..., 2] > 0)[depth <= 0].any()


def test_noise_matches_noise_px(model):
    noise_px = 2.5
    seq = synthetic.synthetic_sequence(model, num_frames=NUM_FRAMES, noise_px=noise_px, outlier_rate=0.0,
                                       swap_view=None, seed=3)
    residuals = []
    for part in LIMBS:
        detections = getattr(seq.keypoints, part)
        truth = opencv_projection(seq.cameras, seq.mediapipe_3d[part])
        residuals.append((detections[..., :2] - truth)[detections[..., 2] > 0])
    residuals = np.concatenate(residuals)
    assert residuals.shape[0] > 5000
    np.testing.assert_allclose(residuals.std(axis=0), noise_px, rtol=0.05, err_msg="per-axis noise std")
    np.testing.assert_allclose(residuals.mean(axis=0), 0.0, atol=0.1, err_msg="noise mean")


def test_outliers_are_gross_confident_and_as_frequent_as_asked(noisy):
    detected = np.concatenate([(getattr(noisy.keypoints, p)[..., 2] > 0).ravel() for p in LIMBS])
    outliers = np.concatenate([noisy.outliers[p].ravel() for p in LIMBS])
    assert not outliers[~detected].any(), "an outlier must be a detection"
    assert outliers[detected].mean() == pytest.approx(0.05, abs=0.01)
    for part in LIMBS:
        detections = getattr(noisy.keypoints, part)
        truth = opencv_projection(noisy.cameras, noisy.mediapipe_3d[part])
        unswapped = ~noisy.swapped[..., None] & noisy.outliers[part]
        distance = np.linalg.norm(detections[..., :2] - truth, axis=-1)[unswapped]
        assert np.median(distance) > 60, f"{part}: outliers should be tens to hundreds of pixels off"
        assert np.quantile(distance, 0.1) > 15, part
        assert detections[..., 2][noisy.outliers[part]].min() >= 0.7, f"{part}: outliers keep a high confidence"


def test_hand_dropout_fraction_and_stretches(noisy):
    expected = round(NUM_FRAMES / 3) / NUM_FRAMES
    for part in HANDS:
        missing = noisy.hand_missing[part]
        assert missing.shape == (4, NUM_FRAMES)
        np.testing.assert_allclose(missing.mean(axis=1), expected, err_msg=part)
        starts = np.diff(missing.astype(int), axis=1, prepend=0) == 1
        assert starts.sum(axis=1).max() <= synthetic.MAX_DROPOUT_STRETCHES, f"{part}: stretches should be few"
        assert not (getattr(noisy.keypoints, part)[..., 2] > 0)[missing].any(), f"{part}: a dropped hand is seen"


def test_shared_hand_dropout(model):
    seq = synthetic.synthetic_sequence(model, num_frames=30, hand_dropout=0.5, hand_dropout_shared=True,
                                       swap_view=None, seed=4)
    for part in HANDS:
        missing = seq.hand_missing[part]
        assert (missing == missing[:1]).all() and missing.mean() == 0.5, part


def test_swap_is_where_asked(model):
    seq = synthetic.synthetic_sequence(model, num_frames=NUM_FRAMES, noise_px=0.0, outlier_rate=0.0,
                                       hand_dropout=0.0, swap_view=2, swap_frames=20, seed=6)
    rows = np.flatnonzero(seq.swapped.any(axis=1))
    assert rows.tolist() == [2]
    frames = np.flatnonzero(seq.swapped[2])
    assert len(frames) == 20 and np.all(np.diff(frames) == 1), "one stretch of 20 consecutive frames"
    truth = {p: opencv_projection(seq.cameras, seq.mediapipe_3d[p]) for p in LIMBS}
    left, right = BODY_LANDMARK_NAMES.index("left_wrist"), BODY_LANDMARK_NAMES.index("right_wrist")
    nose = BODY_LANDMARK_NAMES.index("nose")
    body = seq.keypoints.body

    def close(a, b):
        return np.abs(a - b).max() < PIXEL_TOL

    swapped, kept = seq.swapped[2], ~seq.swapped[2]
    assert close(body[2, swapped, left, :2], truth["body"][2, swapped, right])
    assert close(body[2, swapped, right, :2], truth["body"][2, swapped, left])
    assert close(body[2, swapped, nose, :2], truth["body"][2, swapped, nose])
    assert close(body[2, kept, left, :2], truth["body"][2, kept, left])
    assert close(seq.keypoints.left_hand[2, swapped, :, :2], truth["right_hand"][2, swapped])
    assert close(seq.keypoints.right_hand[2, kept, :, :2], truth["right_hand"][2, kept])
    assert close(body[1, :, left, :2], truth["body"][1, :, left])
    with pytest.raises(ValueError, match="swap_view is 4"):
        synthetic.synthetic_sequence(model, num_frames=10, swap_view=4)
    with pytest.raises(ValueError, match="swap_frames is -1"):
        synthetic.synthetic_sequence(model, num_frames=10, swap_frames=-1)
    short = synthetic.synthetic_sequence(model, num_frames=8, swap_frames=20, seed=0)
    assert short.swapped[1].all() and short.swapped.sum() == 8


def test_face_is_seen_only_from_the_front(noisy):
    # The head's world rotation from the kinematic chain pelvis -> spine1..3 -> neck -> head (axis-angles composed).
    params = noisy.params
    chain = [np.asarray(params.global_orient)] + [np.asarray(params.body_pose)[:, tables.JOINT_INDEX[n] - 1]
                                                  for n in ("spine1", "spine2", "spine3", "neck", "head")]
    head = np.broadcast_to(np.eye(3), (noisy.num_frames, 3, 3))
    for rotation in chain:
        head = head @ np.stack([cv2.Rodrigues(r)[0] for r in rotation])
    facing = head[..., 2]  # the model's forward +z
    to_camera = np.asarray(noisy.cameras.centers)[:, None] - noisy.joints[None, :, tables.JOINT_INDEX["head"]]
    cosine = np.sum(to_camera * facing[None], -1) / np.linalg.norm(to_camera, axis=-1)
    seen = (noisy.keypoints.face[..., 2] > 0).any(-1)  # (C, F)
    assert seen[cosine > 0.5].mean() > 0.95, "a camera in front of the face sees it"
    assert not seen[cosine < 0.2].any(), "a camera beside or behind the head sees no face"


def test_confidences_look_like_mediapipe(noisy):
    body = noisy.keypoints.body[..., 2]
    seen = body[body > 0]
    assert np.mean(seen >= 0.6) > 0.9 and np.mean(seen < 0.5) > 0.01
    for part in HANDS:
        hand = getattr(noisy.keypoints, part)[..., 2]
        assert hand.max() <= 1.0 and hand[hand > 0].min() >= 0.7


def test_motion_is_smooth(model):
    for fps in (30.0, 60.0):
        params = synthetic.synthetic_motion(model, int(3 * fps), fps=fps, seed=7)
        joints, _ = synthetic.keypoints_np(model, {k: np.asarray(getattr(params, k)) for k in FIELDS})[:2]
        acceleration = np.linalg.norm(np.diff(joints[:, :55], 2, axis=0), axis=-1) * fps**2  # m/s^2
        assert acceleration.max() < 40.0, f"fps {fps}: peak joint acceleration {acceleration.max():.1f} m/s^2"
        jerk = np.linalg.norm(np.diff(joints[:, :55], 3, axis=0), axis=-1) * fps**3
        assert jerk.max() < 1500.0, f"fps {fps}: peak jerk {jerk.max():.0f} m/s^3 (a kink in the motion)"


def _angle(a, b, c):
    """Angle at b (degrees) between b->a and b->c, per frame."""
    u, v = a - b, c - b
    cosine = np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
    return np.degrees(np.arccos(np.clip(cosine, -1, 1)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_motion_is_human(model, seed):
    params = synthetic.synthetic_motion(model, 90, seed=seed)
    joints, _ = synthetic.keypoints_np(model, {k: np.asarray(getattr(params, k)) for k in FIELDS})[:2]

    def joint(name):
        return joints[:, tables.JOINT_INDEX[name]]

    for side in ("left", "right"):
        knee = 180 - _angle(joint(f"{side}_hip"), joint(f"{side}_knee"), joint(f"{side}_ankle"))
        elbow = 180 - _angle(joint(f"{side}_shoulder"), joint(f"{side}_elbow"), joint(f"{side}_wrist"))
        assert 0 <= knee.min() and knee.max() < 120, f"{side} knee flexion {knee.min():.0f}..{knee.max():.0f} deg"
        assert knee.max() > 30, f"{side} knee: the subject should step"
        assert 5 < elbow.min() and elbow.max() < 120, f"{side} elbow flexion {elbow.min():.0f}..{elbow.max():.0f}"
        # The knee bends backwards: the ankle lies behind the thigh's line, seen along the body's forward direction.
        forward = np.cross(joint("left_hip") - joint("right_hip"), [0.0, 0.0, 1.0])
        forward /= np.linalg.norm(forward, axis=-1, keepdims=True)
        hip, knee_p, ankle = joint(f"{side}_hip"), joint(f"{side}_knee"), joint(f"{side}_ankle")
        thigh = (knee_p - hip) / np.linalg.norm(knee_p - hip, axis=-1, keepdims=True)
        shank = ankle - knee_p
        bent = knee > 20
        assert np.all(np.sum((shank - np.sum(shank * thigh, -1, keepdims=True) * thigh) * forward, -1)[bent] < 0)
        # Arms hang below the shoulders most of the time.
        assert np.mean(joint(f"{side}_wrist")[:, 2] < joint(f"{side}_shoulder")[:, 2]) > 0.9
    # Upright in a Z-up world, feet on the ground.
    z = {name: joint(name)[:, 2] for name in ("head", "neck", "pelvis", "left_knee", "left_ankle")}
    assert np.all(z["head"] > z["neck"]) and np.all(z["neck"] > z["pelvis"]) and np.all(z["pelvis"] > z["left_knee"])
    assert np.all(z["left_knee"] > z["left_ankle"])
    spine = joint("neck") - joint("pelvis")
    tilt = np.degrees(np.arccos(spine[:, 2] / np.linalg.norm(spine, axis=-1)))
    assert tilt.max() < 25, f"torso tilt {tilt.max():.0f} deg"
    feet = joints[:, synthetic_motion.FOOT_JOINTS, 2].min(axis=1)
    assert np.abs(feet).max() < 0.03, f"lowest foot point {feet.min():.3f}..{feet.max():.3f} m, expected ~0"
    # Heading turns about the world vertical; the subject stays near the origin.
    facing = np.cross(joint("left_hip") - joint("right_hip"), [0.0, 0.0, 1.0])
    heading = np.unwrap(np.arctan2(facing[:, 1], facing[:, 0]))
    assert np.ptp(heading) > 0.3, "the heading should turn"
    assert np.linalg.norm(joint("pelvis")[:, :2], axis=-1).max() < 0.8
    # Joint angles (axis-angle magnitudes) within human ranges; hands, jaw and expression move.
    assert np.linalg.norm(np.asarray(params.body_pose), axis=-1).max() < 1.6
    jaw = np.linalg.norm(np.asarray(params.jaw_pose), axis=-1)
    assert 0 <= jaw.min() and jaw.max() < 0.45 and np.ptp(jaw) > 0.05
    assert np.ptp(np.asarray(params.expression), axis=0).min() > 0.1
    fingertip, knuckle = joint("left_index"), joint("left_index1")
    reach = np.linalg.norm(fingertip - knuckle, axis=-1)
    assert np.ptp(reach) > 0.2 * reach.max(), "fingers should open and close"
    betas = np.asarray(params.betas)
    assert np.all(betas == betas[:1]) and 0.2 < betas.std() < 2.0


def test_cameras_see_the_subject(noisy):
    cameras = noisy.cameras
    rotation = np.asarray(cameras.R)
    np.testing.assert_allclose(rotation @ np.swapaxes(rotation, 1, 2), np.broadcast_to(np.eye(3), rotation.shape),
                               atol=1e-12)
    assert np.allclose(np.linalg.det(rotation), 1.0)
    centers = np.asarray(cameras.centers)
    assert np.allclose(np.linalg.norm(centers[:, :2], axis=1), 3.5, atol=0.25)
    assert np.allclose(centers[:, 2], 1.5, atol=0.25)
    body = noisy.keypoints.body
    seen = (body[..., 2] > 0).mean(axis=(1, 2))
    assert seen.min() > 0.9, f"fraction of body landmarks inside each image: {seen}"
    truth = opencv_projection(cameras, noisy.joints[:, [tables.JOINT_INDEX["head"], tables.JOINT_INDEX["left_ankle"]]])
    assert np.all(truth[..., 0, 1] < truth[..., 1, 1]), "the head must be above the feet in the image (y down)"
    assert tuple(np.asarray(cameras.image_size)[0]) == (1080, 1920)
    landscape = synthetic.ring_cameras(3, image_size=(1920, 1080), seed=1)
    assert tuple(np.asarray(landscape.image_size)[0]) == (1920, 1080)
    focal = np.asarray(cameras.K)[:, 0, 0]
    assert np.all((1400 <= focal) & (focal <= 1700))
    assert np.abs(np.asarray(cameras.dist)).max() < 0.2


def test_seeded(model):
    a = synthetic.synthetic_sequence(model, num_frames=10, seed=11)
    b = synthetic.synthetic_sequence(model, num_frames=10, seed=11)
    c = synthetic.synthetic_sequence(model, num_frames=10, seed=12)
    for part in ("body", "left_hand", "right_hand", "face"):
        np.testing.assert_array_equal(getattr(a.keypoints, part), getattr(b.keypoints, part))
    assert not np.array_equal(a.keypoints.body, c.keypoints.body)
    np.testing.assert_array_equal(a.joints, b.joints)


def test_float32_and_pca_models(npz_path):  # noqa: F811
    float32 = fixtures_models.load(npz_path, "float32")
    seq = synthetic.synthetic_sequence(float32, num_frames=8, seed=0)
    assert seq.params.body_pose.dtype == jnp.float32 and seq.cameras.K.dtype == jnp.float32
    pca = fixtures_models.load(npz_path, "float64", use_pca=True, num_pca_comps=12)
    params = synthetic.synthetic_motion(pca, 8, seed=0)
    assert params.left_hand_pose.shape == (8, 12)
    flat = fixtures_models.load(npz_path, "float64", flat_hand_mean=True)
    seq = synthetic.synthetic_sequence(flat, num_frames=8, seed=0)
    assert np.isfinite(seq.joints).all()


def test_save_ground_truth(tmp_path, model):
    seq = synthetic.synthetic_sequence(model, num_frames=5, seed=0)
    path = synthetic.save_ground_truth(tmp_path / "gt.npz", seq, model=model)
    with np.load(path) as data:
        np.testing.assert_array_equal(data["joints"], seq.joints)
        assert data["betas"].shape == (model.num_betas,)
        assert data["body_pose"].shape == (5, 21, 3)
        assert data["vertices"].shape == (5, model.num_vertices, 3)
        # The vertex joints are mesh vertices: the saved mesh must carry them (float32 storage).
        extra = np.asarray(model.extra_vertex_ids)
        np.testing.assert_allclose(data["vertices"][:, extra], seq.joints[:, 55:76], atol=1e-5)
        assert data["mediapipe_body"].shape == (5, 33, 3)
        assert list(data["camera_names"]) == list(seq.keypoints.camera_names)
    assert [p.name for p in tmp_path.iterdir()] == ["gt.npz"]
    with pytest.raises(FileNotFoundError, match="does not exist"):
        synthetic.save_ground_truth(tmp_path / "missing" / "gt.npz", seq)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"noise_px": -1.0}, "noise_px is -1.0"),
        ({"outlier_rate": 1.5}, "outlier_rate is 1.5"),
        ({"hand_dropout": -0.1}, "hand_dropout is -0.1"),
        ({"num_cameras": 0}, "num_cameras is 0"),
        ({"num_frames": 0, "swap_view": None}, "num_frames is 0"),
        ({"fps": 0.0}, "fps is 0.0"),
    ],
)
def test_bad_arguments(model, kwargs, match):
    with pytest.raises(ValueError, match=match):
        synthetic.synthetic_sequence(model, **kwargs)


def test_bad_camera_arguments():
    with pytest.raises(ValueError, match="radius is -1"):
        synthetic.ring_cameras(3, radius=-1)
    with pytest.raises(ValueError, match="image_size is"):
        synthetic.ring_cameras(3, image_size=(0, 100))


def test_bundled_model():
    """The demo's model, when it has been built."""
    try:
        bundled = smplx_jax.load_model()
    except FileNotFoundError:
        pytest.skip("the bundled open model is not built yet (tools/build_open_model.py)")
    seq = synthetic.synthetic_sequence(bundled, num_frames=20, noise_px=0.0, outlier_rate=0.0, swap_view=None)
    seen = seq.keypoints.body[..., 2] > 0
    assert seen.mean() > 0.9
    truth = opencv_projection(seq.cameras, seq.mediapipe_3d["body"])
    assert np.abs(seq.keypoints.body[..., :2] - truth)[seen].max() < 0.01
    assert (seq.keypoints.face[..., 2] > 0).any()


def test_motion_of_given_betas_is_the_seeds_motion_on_the_ground(model):
    from smplx_jax.evaluation._numpy_forward import keypoints_np

    drawn = synthetic.synthetic_motion(model, 12, seed=3)
    betas = np.zeros(model.num_betas)
    betas[0] = 2.0  # a much shorter body than the drawn one
    given = synthetic.synthetic_motion(model, 12, seed=3, betas=betas)
    np.testing.assert_array_equal(np.asarray(given.betas), np.broadcast_to(betas, (12, model.num_betas)))
    for name in ("body_pose", "global_orient", "left_hand_pose", "expression"):  # the same motion
        np.testing.assert_array_equal(np.asarray(getattr(given, name)),
                                      np.asarray(getattr(drawn, name)), err_msg=name)
    joints, _, _ = keypoints_np(model, {k: np.asarray(getattr(given, k), np.float64) for k in FIELDS})
    feet = joints[:, synthetic_motion.FOOT_JOINTS, 2].min(axis=1)
    assert np.abs(feet).max() < 0.03, f"lowest foot point {feet.min():.3f}..{feet.max():.3f} m, expected ~0"
    with pytest.raises(ValueError, match=r"betas have shape \(3,\), expected \(10,\)"):
        synthetic.synthetic_motion(model, 4, seed=0, betas=np.zeros(3))
