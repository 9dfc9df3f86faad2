"""The fitter (`smplx_jax.fit`) on synthetic multi-view sequences with known ground truth.

The bars are the fitting issue's ("Quality bars", "Degenerate input"): on detections with 2.5 px noise, 5% gross
outliers, hands missing in a third of the frames and one view swapped left/right for 20 frames, MPJPE <= 20 mm and
PA-MPJPE <= 15 mm on the 55 joints, hands <= 15 mm after wrist alignment, half the jitter of per-frame triangulation,
the swap reported; the sequence solver reaches a direct joint solve's objective (optimistix) to within 1%; degenerate
input never gives NaN or a crash.

CI time: every distinct problem shape costs a JAX compile, so the tests share few shapes. One 40-frame 4-view fit
with the default configuration serves the quality tests and, with its detections damaged, the degenerate-input test
(same shapes, no new compile). The body-only objective and window tests (marked slow) compile their own shapes.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
import pytest

import smplx_jax
from smplx_jax.fitting._start import repair_swaps
from smplx_jax.evaluation import acceleration_error, evaluate, mpjpe, synthetic_sequence
from smplx_jax.landmarks import KIND_JOINT, keypoint_map
from smplx_jax.fitting import run_stage, solve_settings
from smplx_jax.solvers import sequence_cost, sequence_residuals, solve_sequence

# The quality bars.
MPJPE_BAR_MM = 20.0
PA_MPJPE_BAR_MM = 15.0
HAND_BAR_MM = 15.0
"""Hand joints (wrist, 15 finger joints, 5 tips) after wrist alignment, each hand."""
JITTER_RATIO_BAR = 0.5
"""Fitted mean acceleration error / per-frame triangulation's."""
OBJECTIVE_GAP = 0.01
"""Our final cost <= (1 + gap) x the direct joint solve's."""

# Our own tolerances.
COST_CHECK_RTOL = 1e-9
"""The solver's reported cost reproduces `sequence_cost` at its solution (float64)."""
MAX_SWAP_MISSES = 2
"""Swapped view-frames not reported (the temporal median filter may trim the ends of a stretch)."""
MAX_SWAP_FALSE = 0
REPROJECTION_EXCESS_PX = 1.0
"""Median over frames and views of the mean body reprojection error, above the ground truth's own (which the noise
and the confident outliers set: about 11 px here)."""
INTERPOLATED_MPJPE_MM = 60.0
"""Frames with no detection at all, bridged by the temporal terms (three frames of ordinary motion)."""
DEGENERATE_MPJPE_MM = 30.0
"""Body MPJPE of the damaged sequence (one view blind, no hands, three empty frames), frames with data."""
SEAM_FACTOR = 1.5
"""At a window seam, the velocity error (and the step) is at most this times that of the frames around it."""

SEED = 0
NUM_FRAMES = 40
NUM_CAMERAS = 4
SWAP_VIEW = 1
BLANK_FRAMES = slice(15, 18)
BLIND_VIEW = 3
SHORT_FRAMES = 6
"""Frames of the direct-solve comparison."""
SHORT_ITERATIONS = 30
WINDOW_FRAMES = 24
WINDOW_SIZE = 12
WINDOW_OVERLAP = 5
DIRECT_MAX_STEPS = 40
"""Steps of the direct solve (float64 Cholesky on the normal equations): converged to ~1e-10 relative here."""
BODY_ONLY = dict(fit_hands=False, fit_face=False)
PARTS = ("body", "left_hand", "right_hand", "face")


@pytest.fixture(scope="module")
def model():
    return smplx_jax.load_model(dtype=jnp.float64)


@pytest.fixture(scope="module")
def sequence(model):
    """The issue's synthetic sequence: 4 views, 2.5 px noise, 5% outliers, hands missing in a third of the frames,
    view 1 swapped for 20 frames."""
    return synthetic_sequence(model, num_cameras=NUM_CAMERAS, num_frames=NUM_FRAMES, noise_px=2.5, outlier_rate=0.05,
                              hand_dropout=1 / 3, swap_view=SWAP_VIEW, swap_frames=20, seed=SEED)


@pytest.fixture(scope="module")
def progress_calls():
    return []


@pytest.fixture(scope="module")
def fitted(model, sequence, progress_calls):
    return smplx_jax.fit(model, sequence.cameras, sequence.keypoints,
                         progress=lambda *args: progress_calls.append(args))


@pytest.fixture(scope="module")
def metrics(fitted, sequence):
    return evaluate(fitted.joints, sequence.joints, fps=sequence.keypoints.fps)["groups"]


# --------------------------------------------------------------------------------------------------------------------
# Quality bars


def test_body_accuracy(metrics):
    body = metrics["body"]
    print(f"body: MPJPE {body['mpjpe_mm']:.2f} mm, PA-MPJPE {body['pa_mpjpe_mm']:.2f} mm")
    assert body["mpjpe_mm"] <= MPJPE_BAR_MM, f"MPJPE {body['mpjpe_mm']:.1f} mm on the 55 joints"
    assert body["pa_mpjpe_mm"] <= PA_MPJPE_BAR_MM, f"PA-MPJPE {body['pa_mpjpe_mm']:.1f} mm on the 55 joints"


@pytest.mark.parametrize("hand", ["left_hand", "right_hand"])
def test_hand_accuracy(metrics, hand):
    value = metrics[hand]["mpjpe_mm"]
    print(f"{hand}: {value:.2f} mm after wrist alignment, PA-MPJPE {metrics[hand]['pa_mpjpe_mm']:.2f} mm")
    assert value <= HAND_BAR_MM, f"{hand}: {value:.1f} mm after wrist alignment"


def body_joint_landmarks(model) -> tuple[np.ndarray, np.ndarray]:
    """The MediaPipe body landmarks that are model joints (shoulders, elbows, wrists, hips, knees, ankles, feet,
    hand knuckles, nose, ears) and their index among the 127 output joints: the same point in the triangulation and
    the fit, with one ground truth."""
    table = keypoint_map(model)
    landmarks = np.flatnonzero(table.kind[:33] == KIND_JOINT)
    return landmarks, table.joint[landmarks]


def test_jitter_is_half_of_per_frame_triangulation(model, sequence, fitted):
    """Mean acceleration error against the ground truth on the body landmarks that are joints.

    The baseline triangulates each frame on its own (`smplx_jax.triangulate`, the fitter's confidence threshold)
    from the detections with the swap undone by the generator's own record: the strongest per-frame baseline.
    """
    seq = sequence
    landmarks, joints = body_joint_landmarks(model)
    parts = {part: getattr(seq.keypoints, part) for part in ("body", "left_hand", "right_hand")}
    body = repair_swaps(parts, seq.swapped)["body"]
    tri = smplx_jax.triangulate(seq.cameras, body, min_confidence=smplx_jax.FitConfig().body_confidence_threshold)
    truth = seq.mediapipe_3d["body"][:, landmarks]
    np.testing.assert_allclose(truth, seq.joints[:, joints], atol=1e-9, err_msg="landmarks that are joints")
    triangulated = acceleration_error(tri.points[:, landmarks], truth)
    fit = acceleration_error(fitted.joints[:, joints], truth)
    assert np.isfinite(triangulated) and np.isfinite(fit)
    ratio = fit / triangulated
    print(f"jitter: acceleration error {1000 * fit:.2f} mm/frame² fitted, {1000 * triangulated:.2f} triangulated, "
          f"ratio {ratio:.3f}")
    assert ratio <= JITTER_RATIO_BAR, (f"acceleration error {1000 * fit:.2f} mm/frame² fitted, "
                                       f"{1000 * triangulated:.2f} per-frame triangulation: ratio {ratio:.2f}")


def test_swapped_view_frames_are_reported(sequence, fitted):
    assert fitted.swapped.shape == (NUM_CAMERAS, NUM_FRAMES)
    missed = int(np.sum(sequence.swapped & ~fitted.swapped))
    false = int(np.sum(fitted.swapped & ~sequence.swapped))
    print(f"swaps: {int(sequence.swapped.sum())} swapped view-frames, {missed} missed, {false} wrongly reported")
    assert missed <= MAX_SWAP_MISSES, f"{missed} of {sequence.swapped.sum()} swapped view-frames not reported"
    assert false <= MAX_SWAP_FALSE, f"{false} view-frames wrongly reported as swapped"


def ground_truth_reprojection_error(seq) -> np.ndarray:
    """(F, C) mean pixel distance between the true body landmarks and the confident (swap-repaired) detections:
    what FitResult.reprojection_error_px would be for a perfect fit."""
    parts = {part: getattr(seq.keypoints, part) for part in ("body", "left_hand", "right_hand")}
    body = repair_swaps(parts, seq.swapped)["body"]  # (C, F, 33, 3)
    pixels, _ = smplx_jax.project(seq.cameras, jnp.asarray(seq.mediapipe_3d["body"]))  # (F, C, 33, 2)
    error = np.linalg.norm(np.asarray(pixels) - np.moveaxis(body[..., :2], 0, 1), axis=-1)
    seen = np.moveaxis(body[..., 2], 0, 1) > smplx_jax.FitConfig().body_confidence_threshold
    return np.where(seen, error, 0.0).sum(-1) / np.maximum(seen.sum(-1), 1)


def test_result_is_complete_and_finite(model, sequence, fitted, progress_calls):
    result = fitted
    assert result.num_frames == NUM_FRAMES
    assert result.joints.shape == (NUM_FRAMES, 127, 3) and np.all(np.isfinite(result.joints))
    assert result.betas.shape == (model.num_betas,) and np.all(np.isfinite(result.betas))
    for name, value in result.params.as_dict().items():
        assert value.shape[0] == NUM_FRAMES, name
        assert np.all(np.isfinite(np.asarray(value))), f"params.{name} has non-finite values"
    np.testing.assert_allclose(np.asarray(result.params.betas), np.broadcast_to(result.betas, (NUM_FRAMES, 10)))
    assert result.camera_names == sequence.keypoints.camera_names
    assert result.fps == sequence.keypoints.fps
    assert result.model_sha256 == model.sha256
    assert not result.interpolated.any(), "every frame has detections"
    error = result.reprojection_error_px
    assert error.shape == (NUM_FRAMES, NUM_CAMERAS) and np.all(np.isfinite(error))
    truth = ground_truth_reprojection_error(sequence)
    print(f"reprojection: median {np.median(error):.2f} px fitted, {np.median(truth):.2f} px ground truth")
    assert np.median(error) <= np.median(truth) + REPROJECTION_EXCESS_PX, (
        f"median reprojection error {np.median(error):.2f} px, the ground truth's {np.median(truth):.2f} px")
    for stage in result.stats.stages:
        assert stage.cost < stage.initial_cost, f"stage {stage.name} lowers its cost"
        assert all(1 <= a <= s for a, s in zip(stage.accepted, stage.steps)), stage
        assert set(stage.results) <= {"successful", "nonlinear_max_steps_reached"}, stage.results
    assert [stage.name for stage in result.stats.stages] == ["start", "joint"]
    assert result.stats.timings["total_s"] >= result.stats.timings["stage_joint_s"] > 0
    assert progress_calls and progress_calls[-1][1:] == (NUM_FRAMES, NUM_FRAMES), "progress reaches the last frame"


def test_joints_match_the_forward_pass(model, fitted):
    """FitResult.joints are the model's joints for FitResult.params (a few frames through the full forward)."""
    frames = [0, NUM_FRAMES // 2, NUM_FRAMES - 1]
    for f in frames:
        params = jax.tree_util.tree_map(lambda a: a[f], fitted.params)
        joints = np.asarray(smplx_jax.forward(model, params).joints)
        np.testing.assert_allclose(fitted.joints[f], joints, atol=1e-6, err_msg=f"frame {f}")


# --------------------------------------------------------------------------------------------------------------------
# Degenerate input


def damaged(keypoints, *, blank_frames=None, blind_view=None, no_hands=False):
    """A copy of the detections with frames where nobody is detected, a view that never sees the person, no hands."""
    arrays = {part: getattr(keypoints, part).copy() for part in PARTS}
    for part, value in arrays.items():
        if blank_frames is not None:
            value[:, blank_frames] = 0.0
        if blind_view is not None:
            value[blind_view] = 0.0
        if no_hands and part in ("left_hand", "right_hand"):
            value[:] = 0.0
    return dataclasses.replace(keypoints, **arrays)


@pytest.fixture(scope="module")
def degenerate(model, sequence):
    """The quality sequence (same shapes: no new compile) with frames 15-17 empty in every view, view 3 blind
    throughout and no hand detected anywhere."""
    keypoints = damaged(sequence.keypoints, blank_frames=BLANK_FRAMES, blind_view=BLIND_VIEW, no_hands=True)
    return smplx_jax.fit(model, sequence.cameras, keypoints)


def test_degenerate_input_gives_finite_results(degenerate):
    assert np.all(np.isfinite(degenerate.joints)), "joints"
    for name, value in degenerate.params.as_dict().items():
        assert np.all(np.isfinite(np.asarray(value))), f"params.{name}"
    assert np.all(np.isfinite(degenerate.betas))


def test_frames_without_detections_are_interpolated_and_flagged(sequence, degenerate):
    expected = np.zeros(NUM_FRAMES, bool)
    expected[BLANK_FRAMES] = True
    np.testing.assert_array_equal(degenerate.interpolated, expected)
    assert np.isnan(degenerate.reprojection_error_px[BLANK_FRAMES]).all(), "no error where nothing was seen"
    error = 1000 * mpjpe(degenerate.joints[BLANK_FRAMES, :55], sequence.joints[BLANK_FRAMES, :55])
    print(f"interpolated frames: MPJPE {error:.2f} mm")
    assert error <= INTERPOLATED_MPJPE_MM, f"interpolated frames are {error:.1f} mm from the truth"


def test_blind_view_and_missing_hands_still_fit(sequence, degenerate):
    error = degenerate.reprojection_error_px
    assert np.isnan(error[:, BLIND_VIEW]).all(), "a view that saw nothing has no reprojection error"
    seen = ~degenerate.interpolated
    others = [c for c in range(NUM_CAMERAS) if c != BLIND_VIEW]
    assert np.all(np.isfinite(error[seen][:, others]))
    assert not degenerate.swapped[BLIND_VIEW].any()
    body = 1000 * mpjpe(degenerate.joints[seen, :55], sequence.joints[seen, :55])
    print(f"degenerate (view {BLIND_VIEW} blind, no hands): body MPJPE {body:.2f} mm on the frames with data")
    assert body <= DEGENERATE_MPJPE_MM, f"body MPJPE {body:.1f} mm with three views and no hands"


def test_single_view_is_a_clear_error(model, sequence):
    """Triangulation, which starts the fit, needs two views: one view is refused with a message saying so."""
    name = sequence.keypoints.camera_names[0]
    with pytest.raises(ValueError, match="two or more views"):
        smplx_jax.fit(model, sequence.cameras, sequence.keypoints.select_cameras([name]))


def test_a_sequence_nobody_is_seen_in_is_a_clear_error(model, sequence):
    keypoints = damaged(sequence.keypoints, blank_frames=slice(None))
    with pytest.raises(ValueError, match="no frame has the torso"):
        smplx_jax.prepare(model, sequence.cameras, keypoints)


# --------------------------------------------------------------------------------------------------------------------
# The sequence solver against a direct joint solve, and windows


@pytest.fixture(scope="module")
def body_sequence(model):
    """A short body-only sequence for the solver comparison and the window test (no swap, the other corruptions)."""
    return synthetic_sequence(model, num_cameras=NUM_CAMERAS, num_frames=WINDOW_FRAMES, swap_view=None, seed=SEED + 1)


@pytest.mark.slow
def test_sequence_solver_reaches_the_direct_joint_optimum(model, body_sequence):
    """The joint stage solved by our descent inside optimistix against optimistix's own LevenbergMarquardt with a
    dense Cholesky of the normal equations of the whole flattened sequence, on the same residuals."""
    config = smplx_jax.FitConfig(**BODY_ONLY, iterations=SHORT_ITERATIONS)
    keypoints = body_sequence.keypoints.select_frames(0, SHORT_FRAMES)
    problem = smplx_jax.prepare(model, body_sequence.cameras, keypoints, config)
    start, joint = problem.stages
    base, betas, _ = run_stage(problem, start, problem.base.copy(), problem.shared_start)  # as fit() does
    sequence_problem = problem.sequence_problem(joint, base, betas)
    y0 = problem.start(joint, base, betas)
    y_ours, stats = solve_sequence(sequence_problem, y0, solve_settings(problem, joint))
    ours = float(sequence_cost(y_ours, sequence_problem))
    start_cost = float(sequence_cost(y0, sequence_problem))
    solver = optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10, linear_solver=lx.Normal(lx.Cholesky()))

    @jax.jit
    def direct_solve(y):
        solution = optx.least_squares(sequence_residuals, solver, y, args=sequence_problem,
                                      max_steps=DIRECT_MAX_STEPS, throw=False)
        return solution.value, solution.stats["num_steps"]

    y_direct, steps = direct_solve(y0)
    direct = float(sequence_cost(y_direct, sequence_problem))
    print(f"objective: start {start_cost:.8g}, sequence solver {ours:.8g} ({int(stats.accepted)} accepted steps), "
          f"direct {direct:.8g} ({int(steps)} steps), gap {100 * (ours / direct - 1):.2e}%")
    assert float(stats.cost) == pytest.approx(ours, rel=COST_CHECK_RTOL), "the solver reports the cost it reached"
    assert ours < start_cost, "the solver must lower the cost"
    assert ours <= (1 + OBJECTIVE_GAP) * direct, (
        f"sequence solver cost {ours:.6g}, direct joint solve {direct:.6g} (gap {100 * (ours / direct - 1):.2f}%, "
        f"start {start_cost:.6g}, optimistix steps {int(steps)})")


@pytest.mark.slow
def test_windows_are_continuous_at_the_seams(model, body_sequence):
    """A 24-frame sequence solved in 12-frame windows overlapping by 5 frames: the seams must not show.

    A seam would show as a jump: a step between two frames that differs from the true motion's step more than the
    steps elsewhere do. So the velocity error (|step - true step|, mean over the 55 joints) at every seam is compared
    with its median over the frames away from the seams. For scale: two independent 12-frame fits joined end to end
    give 3.4 x the median at the join, 6-frame windows overlapping by 2 give 2.2 x, these windows 1.2 x.
    """
    seq = body_sequence
    config = smplx_jax.FitConfig(**BODY_ONLY, window=WINDOW_SIZE, window_overlap=WINDOW_OVERLAP)
    result = smplx_jax.fit(model, seq.cameras, seq.keypoints, config)
    assert result.stats.stage("joint").windows >= 3, "the sequence must be split into several windows"
    assert np.all(np.isfinite(result.joints))
    body = 1000 * mpjpe(result.joints[:, :55], seq.joints[:, :55])
    print(f"windows: {result.stats.stage('joint').windows} windows, body-only MPJPE {body:.2f} mm")
    assert body <= MPJPE_BAR_MM, f"windowed body-only MPJPE {body:.1f} mm"
    # Where windows start and stop inside the sequence (FitConfig.window, window_overlap; the last one ends at F).
    starts = list(range(0, WINDOW_FRAMES - WINDOW_SIZE, WINDOW_SIZE - WINDOW_OVERLAP)) + [WINDOW_FRAMES - WINDOW_SIZE]
    seams = sorted({s for s in starts if s > 0} | {s + WINDOW_SIZE for s in starts if s + WINDOW_SIZE < WINDOW_FRAMES})
    fitted, truth = result.joints[:, :55], seq.joints[:, :55]
    # step f: from frame f to f + 1; the step into frame `seam` is step seam - 1
    velocity_error = np.linalg.norm(np.diff(fitted, axis=0) - np.diff(truth, axis=0), axis=-1).mean(-1)
    into_seam = np.asarray(seams) - 1
    elsewhere = np.median(np.delete(velocity_error, into_seam))
    ratios = velocity_error[into_seam] / elsewhere
    print(f"seams at frames {seams}: velocity error {np.round(1000 * velocity_error[into_seam], 2).tolist()} mm/frame, "
          f"median elsewhere {1000 * elsewhere:.2f}: ratios {np.round(ratios, 2).tolist()}")
    assert ratios.max() <= SEAM_FACTOR, (
        f"seam at frame {seams[int(np.argmax(ratios))]}: velocity error {ratios.max():.2f} x the median elsewhere")
    # and, literally, no step at a seam is larger than the neighbouring steps
    step = np.linalg.norm(np.diff(fitted, axis=0), axis=-1).mean(-1)
    for seam in seams:
        neighbours = [step[i] for i in (seam - 3, seam - 2, seam, seam + 1) if 0 <= i < len(step)]
        assert step[seam - 1] <= SEAM_FACTOR * max(neighbours), (
            f"seam at frame {seam}: step {1000 * step[seam - 1]:.1f} mm, neighbours "
            f"{[round(1000 * n, 1) for n in neighbours]} mm")


# --------------------------------------------------------------------------------------------------------------------
# Configuration


@pytest.mark.parametrize("options,match", [
    (dict(body_keypoint_weights=(1.0,) * 32), r"body_keypoint_weights: 32 values, expected 33"),
    (dict(face_landmarks="dense"), r"face_landmarks: 'dense', expected 'ibug' or 'all'"),
    (dict(robust_loss="huber"), r"robust_loss: 'huber', expected cauchy, geman_mcclure or l2"),
    (dict(iterations=0), r"iterations: 0 found, expected a finite whole number >= 1"),
    (dict(init_iterations=-1), r"init_iterations: -1 found, expected a finite whole number >= 1"),
    (dict(cg_iterations=0), r"cg_iterations: 0 found, expected a finite whole number >= 1"),
    (dict(window=0), r"window: 0 found, expected a finite whole number >= 2"),
    (dict(window=8, window_overlap=4), r"window_overlap: 4, expected 0\.\.3"),
    (dict(window_overlap=-1), r"window_overlap: -1"),
    (dict(hand_weight=-0.5), r"hand_weight: -0\.5 found, expected a finite number >= 0"),
    (dict(robust_scale_px=-1.0), r"robust_scale_px: -1\.0 found, expected a finite number >= 1e-06"),
])
def test_config_validation(options, match):
    with pytest.raises(ValueError, match=match):
        smplx_jax.FitConfig(**options)


def test_config_defaults_are_valid_and_frozen():
    config = smplx_jax.FitConfig()
    assert len(config.body_keypoint_weights) == 33
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.iterations = 3  # type: ignore[misc]


# --------------------------------------------------------------------------------------------------------------------
# Compilation


def test_second_fit_of_the_same_shapes_compiles_nothing(model, sequence, fitted, caplog):
    """A second fit of a sequence of the same shapes reuses every compiled program: JAX logs no tracing and no
    compilation (``jax_log_compiles``) while it runs."""
    import logging

    previous = jax.config.jax_log_compiles
    jax.config.update("jax_log_compiles", True)
    try:
        with caplog.at_level(logging.DEBUG, logger="jax"):
            smplx_jax.fit(model, sequence.cameras, sequence.keypoints)
    finally:
        jax.config.update("jax_log_compiles", previous)
    compiled = [r.getMessage() for r in caplog.records if "Compiling" in r.getMessage()
                or "Finished tracing" in r.getMessage() or "XLA compilation" in r.getMessage()]
    assert not compiled, f"the second fit traced or compiled {len(compiled)} programs, e.g. {compiled[:3]}"
