"""Fit SMPL-X to multi-view keypoints: prepare, then run the stages of the recipe, window by window."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

from smplx_jax._records import check_arguments
from smplx_jax.cameras import Cameras, project_np
from smplx_jax.fitting._cache import enable_compilation_cache
from smplx_jax.fitting._config import FitConfig
from smplx_jax.fitting._posing import FrameConstants, offset_contribution
from smplx_jax.fitting._problem import FitProblem, prepare
from smplx_jax.fitting._quality import FitQuality, QualityLimits, assess_fit, detection_size_px
from smplx_jax.fitting._sharded import solve_windows, stack_windows, window_devices, window_mesh
from smplx_jax.fitting._stages import Stage
from smplx_jax.fitting._start import quiet_nanmedian
from smplx_jax.fitting._variables import Layout
from smplx_jax.landmarks import NUM_BODY_LANDMARKS, NUM_LANDMARKS, Keypoints
from smplx_jax.model import BodyParams, SMPLXModel, assess_shape, pose_points
from smplx_jax.solvers import SequenceProblem, SolveSettings, SolveStats, solve_sequence

SHAPE_SAMPLE_FRAMES = 128
"""Sequences longer than one window solve the shared betas first on this many evenly spread frames."""

Progress = Callable[[str, int, int], None]
"""(stage, frames done, frames total)."""


@dataclasses.dataclass(frozen=True)
class StageStats:
    """What one stage did, summed over its windows."""

    name: str
    seconds: float
    windows: int
    initial_cost: float
    """0.5 |r|^2 at the stage's start (the solver's cost)."""
    cost: float
    steps: tuple[int, ...]
    """optimistix steps per window (the first of each evaluates its start)."""
    accepted: tuple[int, ...]
    results: tuple[str, ...]
    """optimistix's outcome per window: 'successful' (stopped by rtol/atol) or 'nonlinear_max_steps_reached'."""


@dataclasses.dataclass(frozen=True)
class FitStats:
    """Solver statistics and timings of a fit."""

    stages: tuple[StageStats, ...]
    timings: dict[str, float]
    """Seconds: triangulate_s, initialise_s, one per stage (stage_<name>_s), total_s."""

    def stage(self, name: str) -> StageStats:
        return next(s for s in self.stages if s.name == name)


@dataclasses.dataclass(frozen=True)
class FitResult:
    """A fitted sequence.

    Attributes:
        params: BodyParams with a leading F axis (betas repeated per frame; the shared value is ``betas``).
        betas: (B,) the body shape shared by the sequence.
        joints: (F, 127, 3) world metres.
        landmarks: (F, 553, 3) the fitted MediaPipe Holistic landmarks, world metres, with the learnt offsets (what
            the fit reprojects into the views); NaN for landmarks it did not fit.
        landmark_offsets: (33, 3) where each body landmark sits relative to the model map, metres in the frame of
            the joint it is attached to (FitConfig.landmark_offsets); NaN where none was learnt or used.
        reprojection_error_px: (F, C) mean pixel error of the body keypoints used in each view, NaN where the view
            saw none.
        robust_error_px: (F, C) median pixel error of the confident body landmarks 11-32 in each view (what the
            robust fit answers to; the mean above includes the points it let go), NaN where the view saw none.
        disagreeing: (C, F) view-frames whose detections disagree with the fit (a third or more of their
            confident body landmarks beyond ``QualityLimits.disagree_scale`` robust scales: let go by the robust
            loss); the quality gate lists them.
        interpolated: (F,) frames without enough detections, filled from their neighbours.
        swapped: (C, F) view-frames whose left/right labels were found swapped (in any part) and repaired.
        swapped_parts: (C, F, G) which parts (``fitting._start.SWAP_GROUPS``: upper body, legs) were repaired.
        rejected: (C, F) view-frames left out because their detections follow someone else.
        camera_names, fps, model_name, model_sha256: provenance.
        stats: :class:`FitStats`.
        quality: :class:`~smplx_jax.fitting.FitQuality`, the quality gate's verdict (``print(result.quality)``;
            ``result.quality.to_json()`` is what ``fit.npz`` stores as ``extra/quality``).
    """

    params: BodyParams
    betas: np.ndarray
    joints: np.ndarray
    landmarks: np.ndarray
    landmark_offsets: np.ndarray
    reprojection_error_px: np.ndarray
    interpolated: np.ndarray
    swapped: np.ndarray
    rejected: np.ndarray
    camera_names: tuple[str, ...]
    fps: float
    model_name: str
    model_sha256: str
    stats: FitStats
    quality: FitQuality | None = None
    robust_error_px: np.ndarray | None = None
    disagreeing: np.ndarray | None = None
    swapped_parts: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return self.joints.shape[0]


def windows(num_frames: int, size: int, overlap: int) -> list[tuple[int, int]]:
    """Overlapping [start, stop) windows of equal size covering the frames (the last one aligned to the end)."""
    if num_frames <= size:
        return [(0, num_frames)]
    starts = list(range(0, num_frames - size, size - overlap)) + [num_frames - size]
    return [(s, s + size) for s in sorted(set(starts))]


def blend_windows(results: list[tuple[int, int, np.ndarray]], num_frames: int) -> np.ndarray:
    """Average overlapping windows with linear ramps, so that the seams are continuous."""
    total = np.zeros((num_frames,) + results[0][2].shape[1:])
    weight = np.zeros(num_frames)
    for start, stop, values in results:
        length = stop - start
        ramp = np.minimum(np.arange(1, length + 1), np.arange(length, 0, -1)).astype(np.float64)
        total[start:stop] += ramp[:, None] * values
        weight[start:stop] += ramp
    return total / weight[:, None]


def solve_settings(problem: FitProblem, stage: Stage, cg_iterations: int | None = None) -> SolveSettings:
    """The solver settings of a stage: its step budget, the config's CG iterations (or these), tolerances, damping,
    and whether the landmark offsets follow the frames and betas in each step (FitConfig.landmark_offsets_in_pcg)."""
    config = problem.config
    sweep = stage.solve_shape and problem.solve_offsets and not config.landmark_offsets_in_pcg
    return SolveSettings(iterations=stage.iterations, cg_iterations=config.cg_iterations if cg_iterations is None
                         else cg_iterations, rtol=config.solver_rtol, atol=config.solver_atol,
                         initial_damping=config.initial_damping,
                         coupled_shared=problem.model.num_betas if sweep else None)


def run_stage(problem: FitProblem, stage: Stage, base: np.ndarray, betas: np.ndarray,
              progress: Progress | None = None, devices: Sequence[jax.Device] | None = None
              ) -> tuple[np.ndarray, np.ndarray, StageStats]:
    """Solve one stage over the sequence, in overlapping windows when it is long; returns (base, betas, stats).

    With k > 1 ``devices`` (default: JAX's local devices, :func:`~smplx_jax.fitting._sharded.window_devices`), the
    windows are solved k at a time, one per device (``jax.shard_map`` over the stacked windows); each window's
    solution is the one the single-device loop finds.
    """
    t0 = time.perf_counter()
    config, num_frames = problem.config, problem.num_frames
    free = np.asarray(stage.free(problem.layout))
    spans = windows(num_frames, config.window, config.window_overlap)
    if stage.solve_shape and len(spans) > 1:
        # one shape for the whole sequence: solve it on evenly spread frames, then keep it fixed. Without temporal
        # terms the preconditioner is the exact system, so one CG iteration is the exact step.
        sample = np.linspace(0, num_frames - 1, min(config.window, SHAPE_SAMPLE_FRAMES)).round().astype(int)
        sampled = problem.sequence_problem(stage, base, betas, sample)
        sampled = eqx.tree_at(lambda p: p.smoothing, sampled, jax.tree_util.tree_map(jnp.zeros_like, sampled.smoothing))
        y, _ = solve_sequence(sampled, problem.start(stage, base, betas, sample), solve_settings(problem, stage, 1))
        betas = np.asarray(y.shared)
        stage = stage.with_fixed_shape()
    results: list[tuple[int, int, np.ndarray]] = []
    stats: list[SolveStats] = []
    whole = problem.sequence_problem(stage, base, betas)  # data and constants built once, sliced per window
    spread = window_devices(devices)[:len(spans)]
    if len(spread) > 1:  # independent windows (the shape is fixed when there are several), k at a time
        results, stats = _solve_spread(problem, stage, whole, base, betas, spans, spread, progress)
    else:
        for start, stop in spans:
            frames = slice(start, stop)
            y, st = solve_sequence(whole.select_frames(frames), problem.start(stage, base, betas, frames),
                                   solve_settings(problem, stage))
            results.append((start, stop, np.asarray(y.frames)))
            stats.append(st)
            if stage.solve_shape:
                betas = np.asarray(y.shared)
            if progress is not None:
                progress(stage.name, stop, num_frames)
    base = base.copy()
    base[:, free] = blend_windows(results, num_frames) if len(results) > 1 else results[0][2]
    summary = StageStats(
        name=stage.name, seconds=time.perf_counter() - t0, windows=len(stats),
        initial_cost=float(sum(float(s.initial_cost) for s in stats)), cost=float(sum(float(s.cost) for s in stats)),
        steps=tuple(int(s.steps) for s in stats), accepted=tuple(int(s.accepted) for s in stats),
        results=tuple(_result_name(s.result) for s in stats))
    return base, betas, summary


def _solve_spread(problem: FitProblem, stage: Stage, whole: SequenceProblem, base: np.ndarray, betas: np.ndarray,
                  spans: list[tuple[int, int]], devices: Sequence[jax.Device], progress: Progress | None
                  ) -> tuple[list[tuple[int, int, np.ndarray]], list[SolveStats]]:
    """The windows ``spans`` solved in groups of len(devices), one window per device (the last group padded with
    copies of its last window, whose solutions are dropped); (start, stop, frames) and stats per window."""
    mesh, size, count = window_mesh(devices), spans[0][1] - spans[0][0], len(devices)
    settings = solve_settings(problem, stage)
    results: list[tuple[int, int, np.ndarray]] = []
    stats: list[SolveStats] = []
    for first in range(0, len(spans), count):
        group = spans[first:first + count]
        padded = group + [group[-1]] * (count - len(group))
        starts = [problem.start(stage, base, betas, slice(a, b)) for a, b in padded]
        y0 = jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *starts)
        y, st = solve_windows(stack_windows(whole, [a for a, _ in padded], size), y0, settings, mesh)
        solved = np.asarray(y.frames)
        for w, (start, stop) in enumerate(group):
            results.append((start, stop, solved[w]))
            stats.append(jax.tree_util.tree_map(lambda leaf: leaf[w], st))
        if progress is not None:
            progress(stage.name, group[-1][1], problem.num_frames)
    return results, stats


def _result_name(result) -> str:
    for name in ("successful", "nonlinear_max_steps_reached", "nonlinear_divergence"):
        if result == getattr(optx.RESULTS, name):
            return name
    return "failed"


def fit(model: SMPLXModel, cameras: Cameras, keypoints: Keypoints, config: FitConfig | None = None, *,
        progress: Progress | None = None, devices: Sequence[jax.Device] | None = None,
        landmark_offsets: np.ndarray | None = None) -> FitResult:
    """Fit the model to a multi-view keypoint sequence.

    Stages (:func:`~smplx_jax.fitting.fit_stages`): swap repair and triangulation; shape from bone lengths and
    placement from the torso; body pose against the triangulated skeleton; then every part against the 2D detections
    in all views, with the shared betas and the temporal terms (Levenberg-Marquardt over the whole sequence inside
    optimistix, in windows when it is long).

    Args:
        model: from :func:`smplx_jax.load_model`.
        cameras: calibrated cameras; those named in ``keypoints.camera_names`` are used, in that order.
        keypoints: :class:`smplx_jax.landmarks.Keypoints` (C views, F frames).
        config: :class:`FitConfig` (defaults if None).
        progress: optional callback ``(stage: str, frames_done: int, frames_total: int)``.
        devices: JAX devices a long sequence's windows are spread over, one window per device at a time (default
            ``jax.local_devices()``; ``[jax.devices()[0]]`` keeps to one device). The result is the single-device
            fit's.
        landmark_offsets: (33, 3) where the body landmarks sit on this person, from an earlier fit of them
            (``FitResult.landmark_offsets``, NaN where none): kept fixed instead of learnt.

    JAX's persistent compilation cache is turned on at the first call (``SMPLX_JAX_CACHE``: its folder, or ``off``).

    Returns:
        :class:`FitResult`.
    """
    check_arguments("fit", model=(model, SMPLXModel, "smplx_jax.load_model()"),
                    cameras=(cameras, Cameras, "smplx_jax.Cameras (smplx_jax.io.load_cameras)"),
                    keypoints=(keypoints, Keypoints, "smplx_jax.Keypoints (smplx_jax.io.load_keypoints)"),
                    config=(config, (FitConfig, type(None)), "smplx_jax.FitConfig or None"))
    enable_compilation_cache()
    t_start = time.perf_counter()
    problem = prepare(model, cameras, keypoints, config, landmark_offsets=landmark_offsets)
    timings = dict(problem.timings)
    base, shared = problem.base.copy(), problem.shared_start
    stage_stats = []
    for stage in problem.stages:
        base, shared, stats = run_stage(problem, stage, base, shared, progress, devices)
        timings[f"stage_{stage.name}_s"] = stats.seconds
        stage_stats.append(stats)
    params = problem.params(base, shared)
    betas, offsets = problem.split_shared(shared)
    last = problem.stages[-1]
    keypoints_3d, joints = posed_keypoints(problem.constants(last, shared)["frame"], problem.layout,
                                           jnp.asarray(base, model.dtype), jnp.asarray(betas, model.dtype))
    landmarks = np.full((problem.num_frames, NUM_LANDMARKS, 3), np.nan)
    landmarks[:, problem.landmarks(last)] = np.asarray(keypoints_3d)
    offsets_33 = np.full((NUM_BODY_LANDMARKS, 3), np.nan)
    offsets_33[problem.offset_landmarks] = offsets
    body_3d, body_2d = np.asarray(keypoints_3d)[:, :NUM_BODY_LANDMARKS], problem.stacked[:, :, :NUM_BODY_LANDMARKS]
    threshold = problem.config.body_confidence_threshold
    error = reprojection_error(problem.cameras, body_3d, body_2d, threshold)
    limits = QualityLimits()
    robust, disagreeing = detection_agreement(problem.cameras, body_3d, body_2d, threshold,
                                              limits.disagree_scale * problem.config.robust_scale_px,
                                              limits.disagree_share)
    disagreeing &= ~problem.rejected  # those are already left out, and named as such
    quality = assess_fit(reprojection_error_px=error, body_size_px=detection_size_px(body_2d, threshold),
                         betas=np.asarray(betas), joints=np.asarray(joints), interpolated=~problem.placed,
                         camera_names=problem.cameras.names, limits=limits, rejected=problem.rejected,
                         disagreeing=disagreeing, shape=lambda: assess_shape(model, np.asarray(betas)))
    timings["total_s"] = time.perf_counter() - t_start
    return FitResult(
        params=params, betas=np.asarray(betas), joints=np.asarray(joints), landmarks=landmarks,
        landmark_offsets=offsets_33, reprojection_error_px=error,
        interpolated=~problem.placed, swapped=problem.swapped, rejected=problem.rejected,
        camera_names=tuple(problem.cameras.names), robust_error_px=robust, disagreeing=disagreeing,
        swapped_parts=problem.swapped_parts,
        fps=problem.fps, model_name=model.name, model_sha256=model.sha256,
        stats=FitStats(stages=tuple(stage_stats), timings=timings), quality=quality,
    )


@eqx.filter_jit
def posed_keypoints(constants: FrameConstants, layout: Layout, base: Float[Array, "F N"], betas: Float[Array, "B"]
                    ) -> tuple[Float[Array, "F K 3"], Float[Array, "F 127 3"]]:
    """Fitted keypoints and the 127 joints of every frame from its per-frame vector and the shared betas."""
    def one(b):
        out = pose_points(constants.points_model, BodyParams(betas=betas, **layout.unpack(b)))
        keypoints = constants.keypoints.gather(out.joints, out.points)
        if constants.num_offsets:
            keypoints = keypoints + offset_contribution(constants, out.rotations, constants.offsets)[0]
        return keypoints, out.joints

    return jax.vmap(one)(base)


def reprojection_error(cameras: Cameras, body_3d: np.ndarray, body_2d: np.ndarray, threshold: float) -> np.ndarray:
    """(F, C) mean pixel distance between projected model body keypoints and confident detections."""
    projected, _ = project_np(cameras, body_3d)  # (F, C, 33, 2)
    error = np.linalg.norm(projected - np.moveaxis(body_2d[..., :2], 0, 1), axis=-1)
    seen = np.moveaxis(body_2d[..., 2], 0, 1) > threshold
    count = seen.sum(-1)
    total = np.where(seen, error, 0.0).sum(-1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


AGREEMENT_LANDMARKS = np.arange(11, NUM_BODY_LANDMARKS)
"""The body landmarks whose agreement with the fit is judged: shoulders to toes (the face points are the face's)."""


def detection_agreement(cameras: Cameras, body_3d: np.ndarray, body_2d: np.ndarray, threshold: float,
                        far_px: float, share: float) -> tuple[np.ndarray, np.ndarray]:
    """How each view-frame's detections agree with the fit.

    Args:
        cameras: C cameras.
        body_3d: (F, 33, 3) fitted body landmarks.
        body_2d: (C, F, 33, 3) detections (after the swap repair), pixels and confidence.
        threshold: confidence above which a detection counts.
        far_px: distance beyond which the robust loss has let a detection go.
        share: the share of a view-frame's confident landmarks that must be that far for it to disagree.
    Returns:
        (F, C) the median pixel error of the confident landmarks ``AGREEMENT_LANDMARKS`` (NaN where none), and
        (C, F) bool, the view-frames that disagree.
    """
    projected, _ = project_np(cameras, body_3d[:, AGREEMENT_LANDMARKS])  # (F, C, L, 2)
    detected = np.moveaxis(body_2d[:, :, AGREEMENT_LANDMARKS], 0, 1)  # (F, C, L, 3)
    error = np.linalg.norm(projected - detected[..., :2], axis=-1)
    seen = detected[..., 2] > threshold
    count = seen.sum(-1)
    median = quiet_nanmedian(np.where(seen, error, np.nan), axis=-1)
    far = (seen & (error > far_px)).sum(-1)
    disagree = (count >= 3) & (far >= share * np.maximum(count, 1))
    return np.where(count > 0, median, np.nan), disagree.T


