"""Fit SMPL-X to multi-view keypoints: triangulate, initialise, then Levenberg-Marquardt over the whole sequence."""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from smplx_jax._config import FitConfig
from smplx_jax._initialize import detect_swaps, fit_shape_to_bones, place_globally, repair_swaps
from smplx_jax._residuals import FrameConstants, FrameData, Layout, frame_function, model_keypoints
from smplx_jax.cameras import Cameras, project_jit, triangulate
from smplx_jax.landmarks import (KIND_JOINT, KIND_NONE, KIND_POINT, MEDIAPIPE_FOR_IBUG_17_67, PART_OFFSETS,
                                 LandmarkSelector, keypoint_map, stack_parts)
from smplx_jax.model import BodyParams, SMPLXModel, pose_points, select_points
from smplx_jax.model import tables as _tables
from smplx_jax.solvers import solve_sequence

ROTATION_FIELDS = ("global_orient", "body_pose", "jaw_pose", "leye_pose", "reye_pose", "left_hand_pose",
                   "right_hand_pose")
MIN_TORSO_FOR_PLACEMENT = 3
SHAPE_SAMPLE_FRAMES = 128
"""Sequences longer than one window solve the shared betas first on this many evenly spread frames."""


@dataclasses.dataclass(frozen=True)
class FitResult:
    """A fitted sequence.

    Attributes:
        params: BodyParams with a leading F axis (betas repeated per frame; the shared value is ``betas``).
        betas: (B,) the body shape shared by the sequence.
        joints: (F, 127, 3) world metres.
        reprojection_error_px: (F, C) mean pixel error of the body keypoints used in each view, NaN where the view
            saw none.
        interpolated: (F,) frames without enough detections, filled from their neighbours.
        swapped: (C, F) view-frames whose left/right labels were found swapped and repaired.
        camera_names, fps, model_name, model_sha256: provenance.
        stats: solver statistics and timings (seconds) per stage.
    """

    params: BodyParams
    betas: np.ndarray
    joints: np.ndarray
    reprojection_error_px: np.ndarray
    interpolated: np.ndarray
    swapped: np.ndarray
    camera_names: tuple[str, ...]
    fps: float
    model_name: str
    model_sha256: str
    stats: dict

    @property
    def num_frames(self) -> int:
        return self.joints.shape[0]


def _layout(model: SMPLXModel) -> Layout:
    hand = (model.num_hand_pose,) if model.use_pca else (_tables.NUM_HAND_JOINTS, 3)
    return Layout((
        ("global_orient", (3,)), ("transl", (3,)), ("body_pose", (_tables.NUM_BODY_JOINTS, 3)), ("jaw_pose", (3,)),
        ("leye_pose", (3,)), ("reye_pose", (3,)), ("left_hand_pose", hand), ("right_hand_pose", hand),
        ("expression", (model.num_expression,)),
    ))


def _indices(layout: Layout, names: tuple[str, ...]) -> tuple[int, ...]:
    offsets = layout.offsets()
    return tuple(int(i) for name in names for i in range(offsets[name].start, offsets[name].stop))


def _selected_landmarks(model: SMPLXModel, config: FitConfig) -> np.ndarray:
    """Indices (into the 553 stacked Holistic landmarks) that the fit uses, in order: body, hands, face."""
    table = keypoint_map(model)
    chosen = list(range(33))
    if config.fit_hands:
        chosen += list(range(PART_OFFSETS["left_hand"], PART_OFFSETS["face"]))
    if config.fit_face:
        face = PART_OFFSETS["face"]
        if config.face_landmarks == "ibug":
            chosen += [face + i for i in MEDIAPIPE_FOR_IBUG_17_67]
        else:
            chosen += list(range(face, face + 478))
    chosen = np.array(chosen)
    missing_body = [i for i in range(33) if table.kind[i] == KIND_NONE]
    if missing_body:
        raise ValueError(f"model {model.name}: its MediaPipe map has no entry for body landmarks {missing_body}")
    return chosen[table.kind[chosen] != KIND_NONE]


def _point_rows(table, vertex_ids: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """(K, 3) rows in ``vertex_ids`` of each landmark's triangle (0 for joint-type landmarks)."""
    if not len(vertex_ids):
        return np.zeros((len(landmarks), 3), np.int64)
    rows = np.searchsorted(vertex_ids, table.vertices[landmarks]).clip(0, len(vertex_ids) - 1)
    return np.where(table.kind[landmarks, None] == KIND_POINT, rows, 0)


def _stack_parts(keypoints) -> np.ndarray:
    """(C, F, 553, 3) from the four Holistic parts."""
    return stack_parts(keypoints.parts())


def _observation_weights(stacked: np.ndarray, chosen: np.ndarray, config: FitConfig) -> np.ndarray:
    """(C, F, K) weights: part weight x per-keypoint weight x confidence (over its threshold) / views seeing it."""
    confidence = stacked[:, :, chosen, 2].astype(np.float64)
    is_body = chosen < 33
    is_hand = (chosen >= 33) & (chosen < PART_OFFSETS["face"])
    threshold = np.where(is_body, config.body_confidence_threshold, config.part_confidence_threshold)
    seen = confidence > threshold
    per_keypoint = np.where(is_body, np.asarray(config.body_keypoint_weights)[np.minimum(chosen, 32)] * config.body_weight,
                            np.where(is_hand, config.hand_weight, config.face_weight))
    views = np.maximum(seen.sum(0, keepdims=True), 1)
    return np.where(seen, confidence * per_keypoint / views, 0.0)


def _prior_weights(layout: Layout, config: FitConfig, fields: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    offsets = layout.offsets()
    scale = np.zeros(layout.size)
    groups = {"body_pose": config.pose_reg_scale, "left_hand_pose": config.hand_reg_scale,
              "right_hand_pose": config.hand_reg_scale, "jaw_pose": config.expression_reg_scale,
              "leye_pose": config.expression_reg_scale, "reye_pose": config.expression_reg_scale,
              "expression": config.expression_reg_scale}
    for name, value in groups.items():
        if name in fields:
            scale[offsets[name]] = value
    return config.reg_l2_weight * scale, config.reg_l1_weight * scale


def _smooth_weights(layout: Layout, config: FitConfig, free: tuple[int, ...]) -> np.ndarray:
    offsets = layout.offsets()
    weight = np.zeros(layout.size)
    for name in ROTATION_FIELDS:
        weight[offsets[name]] = config.smooth_pose_weight
    weight[offsets["expression"]] = 0.1 * config.smooth_pose_weight
    return weight[np.asarray(free)]


def _windows(num_frames: int, size: int, overlap: int) -> list[tuple[int, int]]:
    """Overlapping [start, stop) windows of equal size covering the frames (the last one aligned to the end)."""
    if num_frames <= size:
        return [(0, num_frames)]
    starts = list(range(0, num_frames - size, size - overlap)) + [num_frames - size]
    return [(s, s + size) for s in sorted(set(starts))]


def _blend_windows(results: list[tuple[int, int, np.ndarray]], num_frames: int) -> np.ndarray:
    """Average overlapping windows with linear ramps, so that the seams are continuous."""
    total = np.zeros((num_frames,) + results[0][2].shape[1:])
    weight = np.zeros(num_frames)
    for start, stop, values in results:
        length = stop - start
        ramp = np.minimum(np.arange(1, length + 1), np.arange(length, 0, -1)).astype(np.float64)
        total[start:stop] += ramp[:, None] * values
        weight[start:stop] += ramp
    return total / weight[:, None]


def _solve_windows(frame_fn, x0, s0, data: FrameData, constants, pose_weight, feature_weight, config: FitConfig,
                   iterations: int, progress=None, label: str = ""):
    """Run the solver window by window; returns (x (F,P), s, list of stats)."""
    num_frames = x0.shape[0]
    windows = _windows(num_frames, config.window, config.window_overlap)
    results, stats = [], []
    for start, stop in windows:
        chunk = jax.tree_util.tree_map(lambda a: a[start:stop], data)
        x, s, st = solve_sequence(frame_fn, jnp.asarray(x0[start:stop], s0.dtype), s0, chunk, constants, pose_weight,
                                  feature_weight, iterations=iterations, cg_iterations=config.cg_iterations)
        x = np.asarray(x)
        results.append((start, stop, x))
        stats.append(st)
        if progress is not None:
            progress(label, stop, num_frames)
    return _blend_windows(results, num_frames) if len(results) > 1 else results[0][2], s, stats


@dataclasses.dataclass(frozen=True, eq=False)
class FitProblem:
    """A prepared fit: repaired detections, the triangulated skeleton and the start (shape, global placement).

    Everything a solver needs for the full objective: :meth:`frame_function`, :meth:`data`, :meth:`constants`,
    :meth:`smooth_weights`. Baselines and tests build on it, so that every method minimises the same cost.
    """

    model: SMPLXModel
    cameras: Cameras
    config: FitConfig
    layout: Layout
    chosen: np.ndarray
    """Indices of the fitted landmarks among the 553 Holistic ones."""
    stacked: np.ndarray
    """(C, F, 553, 3) detections after the swap repair."""
    swapped: np.ndarray
    placed: np.ndarray
    """(F,) frames whose torso was triangulated (the others are interpolated)."""
    triangulation: object
    betas: np.ndarray
    """(B,) start shape from the bone lengths."""
    base: np.ndarray
    """(F, P) start of every per-frame variable (global placement from the torso, the rest zero)."""
    points_model: object
    rows: np.ndarray
    fps: float
    timings: dict

    @property
    def num_frames(self) -> int:
        return self.base.shape[0]

    def free(self, stage: str) -> tuple[int, ...]:
        """Per-frame variables solved in a stage: 'body' (the staged start) or 'full'."""
        fields = ["global_orient", "transl", "body_pose"]
        if stage == "full":
            if self.config.fit_hands:
                fields += ["left_hand_pose", "right_hand_pose"]
            if self.config.fit_face:
                fields += ["jaw_pose", "expression"]
        return _indices(self.layout, tuple(fields))

    def frame_function(self, stage: str, analytic: bool | None = None):
        """The per-frame residual function of a stage; analytic Jacobians unless the model has pose correctives."""
        analytic = self.points_model.posedirs is None if analytic is None else analytic
        if stage == "body":
            return frame_function(self.layout, self.free("body"), "3d", self.config.robust_loss, 50.0, analytic)
        return frame_function(self.layout, self.free("full"), "2d", self.config.robust_loss,
                              self.config.robust_scale_px, analytic)

    def smooth_weights(self, stage: str) -> jax.Array:
        return jnp.asarray(_smooth_weights(self.layout, self.config, self.free(stage)), self.model.dtype)

    def constants(self, betas: np.ndarray) -> FrameConstants:
        table, dtype, config = keypoint_map(self.model), self.model.dtype, self.config
        chosen = self.chosen
        l2, l1 = _prior_weights(self.layout, config, tuple(name for name, _ in self.layout.fields))
        return FrameConstants(
            points_model=self.points_model, cameras=self.cameras,
            joint_index=jnp.asarray(np.where(table.kind[chosen] == KIND_JOINT, table.joint[chosen], 0), jnp.int32),
            point_rows=jnp.asarray(self.rows, jnp.int32), point_weights=jnp.asarray(table.weights[chosen], dtype),
            is_joint=jnp.asarray(table.kind[chosen] == KIND_JOINT), body_rows=jnp.arange(33, dtype=jnp.int32),
            reg_l2=jnp.asarray(l2, dtype), reg_l1=jnp.asarray(l1, dtype), betas=jnp.asarray(betas, dtype),
            betas_reg=jnp.full((self.model.num_betas,),
                               config.reg_l2_weight * config.shape_reg_scale / self.num_frames, dtype),
        )

    def data(self, base: np.ndarray | None = None) -> FrameData:
        dtype, config = self.model.dtype, self.config
        tri = self.triangulation
        weights_3d = (np.where(np.isfinite(tri.points[..., 0]), tri.confidence, 0.0)
                      * np.asarray(config.body_keypoint_weights))
        return FrameData(
            base=jnp.asarray(self.base if base is None else base, dtype),
            pixels=jnp.asarray(np.moveaxis(self.stacked[:, :, self.chosen, :2], 0, 1), dtype),
            weights=jnp.asarray(np.moveaxis(_observation_weights(self.stacked, self.chosen, config), 0, 1), dtype),
            target_3d=jnp.asarray(np.nan_to_num(tri.points), dtype),
            weights_3d=jnp.asarray(weights_3d, dtype),
        )

    def params(self, base: np.ndarray, betas: np.ndarray) -> BodyParams:
        """BodyParams (leading F) from per-frame variables and the shared betas."""
        dtype = self.model.dtype
        values = self.layout.unpack(jnp.asarray(base, dtype))
        return BodyParams(betas=jnp.broadcast_to(jnp.asarray(betas, dtype), (base.shape[0], self.model.num_betas)),
                          **values)


def prepare(model: SMPLXModel, cameras: Cameras, keypoints, config: FitConfig | None = None) -> FitProblem:
    """Repair swaps, triangulate, and find the start of a fit (shape from bone lengths, placement from the torso)."""
    config = FitConfig() if config is None else config
    timings = {}
    t_start = time.perf_counter()
    cameras = cameras.select(keypoints.camera_names)
    num_frames = keypoints.num_frames
    if num_frames < 1:
        raise ValueError("keypoints: 0 frames; expected at least one frame to fit")
    chosen = _selected_landmarks(model, config)
    table = keypoint_map(model)

    stacked = _stack_parts(keypoints)
    parts = {"body": stacked[:, :, :33], "left_hand": stacked[:, :, 33:54], "right_hand": stacked[:, :, 54:75]}
    swapped = (detect_swaps(cameras, parts["body"]) if config.swap_repair
               else np.zeros((len(cameras.names), num_frames), bool))
    if swapped.any():
        repaired = repair_swaps(parts, swapped)
        stacked = np.concatenate([repaired["body"], repaired["left_hand"], repaired["right_hand"],
                                  stacked[:, :, 75:]], axis=2)
    tri = triangulate(cameras, stacked[:, :, :33], min_confidence=config.body_confidence_threshold)
    timings["triangulate_s"] = time.perf_counter() - t_start

    # only the vertices of the chosen landmarks are skinned
    t0 = time.perf_counter()
    used_points = chosen[table.kind[chosen] == KIND_POINT]
    body_points = np.arange(33)[table.kind[:33] == KIND_POINT]
    vertex_ids = np.unique(table.vertices[np.concatenate([used_points, body_points])].reshape(-1))
    points_model = select_points(model, vertex_ids)
    layout = _layout(model)
    zeros = BodyParams.zeros(model)
    body_fn = LandmarkSelector.build(table, vertex_ids, np.arange(33))
    betas = fit_shape_to_bones(points_model, body_fn, zeros, tri.points)
    rest_params = BodyParams(**{**zeros.as_dict(), "betas": jnp.asarray(betas, model.dtype)})
    rest_out = jax.jit(pose_points)(points_model, rest_params)
    rest_body = np.asarray(body_fn(rest_out.joints, rest_out.points))
    orient, transl, placed = place_globally(rest_body, np.asarray(rest_out.joints[0]), tri.points, tri.confidence)
    if not placed.any():
        raise ValueError(
            "keypoints: no frame has the torso (shoulders and hips) seen by two or more views with confidence above "
            f"{config.body_confidence_threshold}; nothing to fit (check that the calibration matches the videos)"
        )
    base = {**{name: np.zeros((num_frames,) + shape) for name, shape in layout.fields},
            "global_orient": orient, "transl": transl}
    timings["initialise_s"] = time.perf_counter() - t0
    return FitProblem(
        model=model, cameras=cameras, config=config, layout=layout, chosen=chosen,
        stacked=np.nan_to_num(stacked), swapped=swapped, placed=placed, triangulation=tri, betas=betas,
        base=layout.pack(base, (num_frames,)), points_model=points_model,
        rows=_point_rows(table, vertex_ids, chosen), fps=float(keypoints.fps), timings=timings,
    )


def fit(model: SMPLXModel, cameras: Cameras, keypoints, config: FitConfig | None = None, *, progress=None) -> FitResult:
    """Fit the model to a multi-view keypoint sequence.

    Stages: swap repair and triangulation; shape from bone lengths and placement from the torso; body pose
    against the triangulated skeleton (3D); then every part against the 2D detections in all views, with the shared
    betas and the temporal terms (Levenberg-Marquardt over the whole sequence, in windows when it is long).

    Args:
        model: from :func:`smplx_jax.load_model`.
        cameras: calibrated cameras; those named in ``keypoints.camera_names`` are used, in that order.
        keypoints: :class:`smplx_jax.io.Keypoints` (C views, F frames).
        config: :class:`FitConfig` (defaults if None).
        progress: optional callback ``(stage: str, frames_done: int, frames_total: int)``.
    Returns:
        :class:`FitResult`.
    """
    t_start = time.perf_counter()
    problem = prepare(model, cameras, keypoints, config)
    config, dtype, num_frames = problem.config, model.dtype, problem.num_frames
    timings = dict(problem.timings)
    base, betas = problem.base.copy(), problem.betas

    t0 = time.perf_counter()
    free = np.asarray(problem.free("body"))
    x, _, stats_a = _solve_windows(
        problem.frame_function("body"), base[:, free], jnp.zeros((0,), dtype), problem.data(base),
        problem.constants(betas), problem.smooth_weights("body"), config.smooth_joints_weight, config,
        config.init_iterations, progress, "start")
    base[:, free] = x
    timings["stage_body_3d_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    free = np.asarray(problem.free("full"))
    frame_fn, data = problem.frame_function("full"), problem.data(base)
    fit_betas = config.fit_shape and model.num_betas > 0
    single_window = num_frames <= config.window
    if fit_betas and not single_window:
        # one shape for the whole sequence: solve it on evenly spread frames, then keep it fixed. Without temporal
        # terms the preconditioner is the exact system, so one CG iteration is the exact step.
        sample = np.linspace(0, num_frames - 1, min(config.window, SHAPE_SAMPLE_FRAMES)).round().astype(int)
        sample_data = jax.tree_util.tree_map(lambda a: a[sample], data)
        _, betas_j, _ = solve_sequence(frame_fn, jnp.asarray(base[sample][:, free], dtype),
                                       jnp.asarray(betas, dtype), sample_data, problem.constants(betas),
                                       jnp.zeros(len(free), dtype), 0.0, iterations=config.iterations,
                                       cg_iterations=1)
        betas = np.asarray(betas_j)
    s0 = jnp.asarray(betas, dtype) if (fit_betas and single_window) else jnp.zeros((0,), dtype)
    x, s, stats_b = _solve_windows(
        frame_fn, base[:, free], s0, data, problem.constants(betas),
        problem.smooth_weights("full"), config.smooth_joints_weight, config, config.iterations, progress, "fit")
    base[:, free] = x
    if s.shape[0]:
        betas = np.asarray(s)
    timings["stage_full_2d_s"] = time.perf_counter() - t0

    params = problem.params(base, betas)
    constants = problem.constants(betas)
    keypoints_3d, joints = _all_keypoints(constants, params)
    error = _reprojection_error(problem.cameras, np.asarray(keypoints_3d)[:, :33], problem.stacked[:, :, :33],
                                config.body_confidence_threshold)
    timings["total_s"] = time.perf_counter() - t_start
    stats = {
        "timings": timings,
        "cost_initial": float(sum(float(st.initial_cost) for st in stats_b)),
        "cost_final": float(sum(float(st.cost) for st in stats_b)),
        "iterations": int(config.iterations),
        "accepted_steps": [int(st.accepted) for st in stats_b],
        "windows": len(stats_b),
        "cost_history": [np.asarray(st.cost_history).tolist() for st in stats_b],
        "stage_body_3d_cost": float(sum(float(st.cost) for st in stats_a)),
    }
    return FitResult(
        params=params, betas=np.asarray(betas), joints=np.asarray(joints), reprojection_error_px=error,
        interpolated=~problem.placed, swapped=problem.swapped, camera_names=tuple(problem.cameras.names),
        fps=problem.fps, model_name=model.name, model_sha256=model.sha256, stats=stats,
    )


@jax.jit
def _all_keypoints(constants: FrameConstants, params: BodyParams):
    """Fitted keypoints (F, K, 3) and the 127 joints (F, 127, 3) of every frame."""
    return jax.vmap(model_keypoints, in_axes=(None, 0))(constants, params)


def _reprojection_error(cameras: Cameras, body_3d: np.ndarray, body_2d: np.ndarray, threshold: float) -> np.ndarray:
    """(F, C) mean pixel distance between projected model body keypoints and confident detections."""
    projected, depth = project_jit(cameras, jnp.asarray(body_3d))  # (F, C, 33, 2)
    error = np.linalg.norm(np.asarray(projected) - np.moveaxis(body_2d[..., :2], 0, 1), axis=-1)
    seen = np.moveaxis(body_2d[..., 2], 0, 1) > threshold
    count = seen.sum(-1)
    total = np.where(seen, error, 0.0).sum(-1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)
