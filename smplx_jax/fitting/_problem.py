"""A prepared fit: repaired detections, the triangulated skeleton, the start, and each stage's data.

:func:`prepare` runs everything before the solves (swap repair, triangulation, shape from bone lengths, placement
from the torso); :class:`FitProblem` then builds, for any stage, the solver's :class:`~smplx_jax.solvers.
SequenceProblem` pieces (frame function, per-frame data, constants, smoothing), so that baselines and tests
minimise exactly the cost the fit does.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import jax.numpy as jnp
import numpy as np

from smplx_jax._records import check_arguments
from smplx_jax.cameras import Cameras, Triangulation, triangulate
from smplx_jax.fitting._config import FitConfig
from smplx_jax.fitting._posing import FrameConstants
from smplx_jax.fitting._stages import Stage, StageFunction, fit_stages
from smplx_jax.fitting._terms import Reprojection
from smplx_jax.fitting._start import (SWAP_GROUPS, detect_other_subject, detect_swaps, fit_shape_to_bones,
                                     place_globally, repair_swaps, rest_landmarks_affine)
from smplx_jax.fitting._variables import Layout
from smplx_jax.landmarks import (KIND_NONE, KIND_POINT, MEDIAPIPE_FOR_IBUG_17_67, NUM_BODY_LANDMARKS, KeypointTable,
                                 attachment_joints, detector_gap,
                                 PART_NAMES, PART_SLICES, Keypoints, keypoint_map,
                                 stack_parts)
from smplx_jax.model import BodyParams, PointModel, SMPLXModel, ancestors_inclusive, select_points
from smplx_jax.solvers import SequenceProblem, SequenceVariables, Smoothing

Frames = slice | np.ndarray
"""A range of frames, or an index array of frames."""
PRIOR_GROUPS = {"body_pose": "pose_reg_scale", "left_hand_pose": "hand_reg_scale", "right_hand_pose": "hand_reg_scale",
                "jaw_pose": "expression_reg_scale", "leye_pose": "expression_reg_scale",
                "reye_pose": "expression_reg_scale", "expression": "expression_reg_scale"}
"""FitConfig scale of the pose prior of each per-frame field (global placement has none)."""


def selected_landmarks(model: SMPLXModel, config: FitConfig) -> np.ndarray:
    """Indices (into the 553 stacked Holistic landmarks) that the fit uses, in order: body, hands, face."""
    table = keypoint_map(model)
    landmarks = list(range(NUM_BODY_LANDMARKS))
    if config.fit_hands:
        landmarks += list(range(PART_SLICES["left_hand"].start, PART_SLICES["right_hand"].stop))
    if config.fit_face:
        face = PART_SLICES["face"].start
        landmarks += ([face + i for i in MEDIAPIPE_FOR_IBUG_17_67] if config.face_landmarks == "ibug"
                      else list(range(face, PART_SLICES["face"].stop)))
    chosen = np.array(landmarks)
    missing_body = [i for i in range(NUM_BODY_LANDMARKS) if table.kind[i] == KIND_NONE]
    if missing_body:
        raise ValueError(f"model {model.name}: its MediaPipe map has no entry for body landmarks {missing_body}")
    return chosen[table.kind[chosen] != KIND_NONE]


def part_runs(chosen: np.ndarray) -> dict[str, tuple[int, int]]:
    """The [start, stop) run of each Holistic part among the chosen landmarks (parts with none left out)."""
    runs = {}
    for name in PART_NAMES:
        inside = np.flatnonzero((chosen >= PART_SLICES[name].start) & (chosen < PART_SLICES[name].stop))
        if len(inside):
            runs[name] = (int(inside[0]), int(inside[-1]) + 1)
    return runs


def observation_weights(stacked: np.ndarray, chosen: np.ndarray, config: FitConfig) -> np.ndarray:
    """(C, F, K) weights: part weight x per-keypoint weight x confidence (over its threshold) / views seeing it."""
    confidence = stacked[:, :, chosen, 2].astype(np.float64)
    is_body = chosen < NUM_BODY_LANDMARKS
    is_hand = (chosen >= PART_SLICES["left_hand"].start) & (chosen < PART_SLICES["right_hand"].stop)
    threshold = np.where(is_body, config.body_confidence_threshold, config.part_confidence_threshold)
    seen = confidence > threshold
    body_weights = np.asarray(config.body_keypoint_weights)[np.minimum(chosen, NUM_BODY_LANDMARKS - 1)]
    per_keypoint = np.where(is_body, body_weights * config.body_weight,
                            np.where(is_hand, config.hand_weight, config.face_weight))
    views = np.maximum(seen.sum(0, keepdims=True), 1)
    return np.where(seen, confidence * per_keypoint / views, 0.0)


@dataclasses.dataclass(frozen=True, eq=False)
class FitProblem:
    """A prepared fit (module docstring)."""

    model: SMPLXModel
    cameras: Cameras
    config: FitConfig
    layout: Layout
    stages: tuple[Stage, ...]
    """The recipe (:func:`~smplx_jax.fitting._stages.fit_stages`): start, then the joint solve."""
    chosen: np.ndarray
    """(K,) indices of the fitted landmarks among the 553 Holistic ones."""
    stacked: np.ndarray
    """(C, F, 553, 3) detections after the swap repair."""
    swapped: np.ndarray
    """(C, F) view-frames found swapped (in any part) and repaired."""
    swapped_parts: np.ndarray
    """(C, F, G) which parts (``fitting._start.SWAP_GROUPS``: upper body, legs) were found mirrored and repaired."""
    rejected: np.ndarray
    """(C, F) view-frames left out because they follow someone else (their detections weigh nothing)."""
    placed: np.ndarray
    """(F,) frames whose torso was triangulated (the others are interpolated)."""
    triangulation: Triangulation
    betas: np.ndarray
    """(B,) start shape from the bone lengths."""
    offset_landmarks: np.ndarray
    """(L,) the Holistic landmarks that carry a learnt offset (FitConfig.landmark_offsets; empty without)."""
    offset_joints: np.ndarray
    """(L,) the kinematic joint each offset turns with."""
    offsets: np.ndarray
    """(L, 3) offsets at the start (the prior's centre, or given), metres in their joints' frames."""
    offset_prior_mean: np.ndarray
    """(L, 3) the centre of the offsets' prior (zeros, or ``FitConfig.landmark_offset_prior`` 'detector')."""
    solve_offsets: bool
    """The joint stage solves the offsets with the betas (else they stay at ``offsets``)."""
    base: np.ndarray
    """(F, N) start of every per-frame variable (global placement from the torso, the rest zero)."""
    points_model: PointModel
    vertex_ids: np.ndarray
    """Vertices that the fitted landmarks use (the points model skins only these)."""
    fps: float
    timings: dict[str, float]

    @property
    def num_frames(self) -> int:
        return self.base.shape[0]

    @property
    def solves_shape(self) -> bool:
        return self.config.fit_shape and self.model.num_betas > 0

    def stage(self, name: str) -> Stage:
        return next(s for s in self.stages if s.name == name)

    def frame_function(self, stage: Stage, analytic: bool | None = None) -> StageFunction:
        """The stage's per-frame function; analytic Jacobians unless the model has pose correctives."""
        analytic = self.points_model.posedirs is None if analytic is None else analytic
        return StageFunction(layout=self.layout, free=stage.free(self.layout), terms=stage.terms, analytic=analytic)

    def landmarks(self, stage: Stage) -> np.ndarray:
        return self.chosen[:NUM_BODY_LANDMARKS] if stage.body_only else self.chosen

    @property
    def shared_start(self) -> np.ndarray:
        """The shared variables at the start: betas, then the offsets when they are solved (what stages pass on)."""
        return np.concatenate([self.betas, self.offsets.ravel()]) if self.solve_offsets else self.betas.copy()

    def split_shared(self, shared: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(betas (B,), offsets (L, 3)) of a shared vector (see ``shared_start``); betas alone keep the start offsets."""
        num_betas = self.model.num_betas
        offsets = (np.asarray(shared[num_betas:]).reshape(-1, 3) if len(shared) > num_betas else self.offsets)
        return np.asarray(shared[:num_betas]), offsets

    def constants(self, stage: Stage, shared: np.ndarray) -> dict:
        dtype, config, layout = self.model.dtype, self.config, self.layout
        landmarks = self.landmarks(stage)
        table = KeypointTable.build(keypoint_map(self.model), self.vertex_ids, landmarks, dtype)
        betas, offsets = self.split_shared(shared)
        select = (landmarks[:, None] == self.offset_landmarks[None, :]).astype(np.float64)  # (K, L)
        offset_joint = np.where(select.any(1), self.offset_joints[select.argmax(1)] if len(self.offset_joints)
                                else 0, 0)
        free = np.asarray(stage.free(layout))
        scale = np.zeros(layout.size)
        for name, field in PRIOR_GROUPS.items():
            scale[layout.offsets()[name]] = getattr(config, field)
        constants = {
            "frame": FrameConstants(points_model=self.points_model, cameras=self.cameras, keypoints=table,
                                    betas=jnp.asarray(betas, dtype), offsets=jnp.asarray(offsets, dtype),
                                    offset_select=jnp.asarray(select, dtype),
                                    offset_joint=jnp.asarray(offset_joint, jnp.int32),
                                    ancestors=jnp.asarray(ancestors_inclusive(self.model.parents), dtype),
                                    offset_span=int(np.flatnonzero(select.any(1)).max(initial=-1)) + 1),
            "pose_prior": {"l2": jnp.asarray(config.reg_l2_weight * scale[free], dtype),
                           "l1": jnp.asarray(config.reg_l1_weight * scale[free], dtype)},
        }
        if stage.solve_shape:
            # the betas' prior is paid in every frame, as the pose prior is: what pulls the shape away from it
            # (where the detector puts a landmark against where the model map does) repeats in every frame, so more
            # frames bring no new evidence about it (FitConfig.shape_reg_scale)
            weight = config.reg_l2_weight * config.shape_reg_scale
            weights = np.full(self.model.num_betas, weight)
            if self.solve_offsets:  # the Gaussian prior of the offsets toward the model map, split over the frames
                offset_weight = config.landmark_offset_prior_weight / config.landmark_offset_sigma_m**2
                weights = np.concatenate([weights, np.full(offsets.size, offset_weight / self.num_frames)])
            mean = np.zeros(len(weights))
            if self.solve_offsets:
                mean[self.model.num_betas:] = self.offset_prior_mean.ravel()
            constants["shape_prior"] = {"weight": jnp.asarray(weights, dtype), "mean": jnp.asarray(mean, dtype)}
        return constants

    def data(self, stage: Stage, base: np.ndarray | None = None) -> dict:
        """Per-frame data of a stage (leading F axis on every leaf)."""
        dtype, config = self.model.dtype, self.config
        data: dict[str, Any] = {"base": jnp.asarray(self.base if base is None else base, dtype)}
        if stage.body_only:
            tri = self.triangulation
            weights = (np.where(np.isfinite(tri.points[..., 0]), tri.confidence, 0.0)
                       * np.asarray(config.body_keypoint_weights))
            data["skeleton"] = {"points": jnp.asarray(np.nan_to_num(tri.points), dtype),
                                "weights": jnp.asarray(weights, dtype)}
            return data
        pixels = np.transpose(self.stacked[:, :, self.chosen, :2], (1, 2, 0, 3))  # (F, K, C, 2)
        weights = np.transpose(observation_weights(self.stacked, self.chosen, config), (1, 2, 0))  # (F, K, C)
        for term in stage.terms:
            if isinstance(term, Reprojection):
                data[term.name] = {"pixels": jnp.asarray(pixels[:, term.start:term.stop], dtype),
                                   "weights": jnp.asarray(weights[:, term.start:term.stop], dtype)}
        return data

    def sequence_problem(self, stage: Stage, base: np.ndarray, betas: np.ndarray, frames: Frames = slice(None),
                         analytic: bool | None = None) -> SequenceProblem:
        """The solver's problem of a stage over a range of frames, from per-frame base values (F, N) of the whole
        sequence and betas."""
        if base.shape != self.base.shape:
            raise ValueError(f"FitProblem.sequence_problem: base has shape {base.shape}, expected {self.base.shape} "
                             "(every frame of the sequence; pick frames with `frames`)")
        dtype = self.model.dtype
        smoothing = Smoothing(variables=jnp.asarray(stage.smoothing_weights(self.layout), dtype),
                              features=jnp.asarray(stage.smooth_joints, dtype))
        whole = SequenceProblem(frame=self.frame_function(stage, analytic), data=self.data(stage, base),
                                constants=self.constants(stage, betas), smoothing=smoothing)
        return whole if isinstance(frames, slice) and frames == slice(None) else whole.select_frames(frames)

    def start(self, stage: Stage, base: np.ndarray, shared: np.ndarray, frames: Frames = slice(None)
              ) -> SequenceVariables:
        """The solver's start: the stage's free variables of ``frames`` and, when it solves the shape, the shared
        vector (``shared_start`` layout)."""
        dtype = self.model.dtype
        solved = jnp.asarray(shared, dtype) if stage.solve_shape else jnp.zeros((0,), dtype)
        return SequenceVariables(jnp.asarray(base[frames][:, np.asarray(stage.free(self.layout))], dtype), solved)

    def params(self, base: np.ndarray, shared: np.ndarray) -> BodyParams:
        """BodyParams (leading F) from per-frame variables and the shared vector."""
        dtype = self.model.dtype
        betas, _ = self.split_shared(shared)
        values = self.layout.unpack(jnp.asarray(base, dtype))
        return BodyParams(betas=jnp.broadcast_to(jnp.asarray(betas, dtype), (base.shape[0], self.model.num_betas)),
                          **values)


def offset_plan(model: SMPLXModel, chosen: np.ndarray, config: FitConfig, given: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Which body landmarks carry an offset, their joints, their start values (the prior's centre: zeros, or with
    ``FitConfig.landmark_offset_prior`` 'detector' the model's measured detector gap) and whether they are solved.

    ``given`` (33, 3), NaN where none (a previous fit's ``landmark_offsets``): those offsets are kept fixed.
    Otherwise, with ``FitConfig.landmark_offsets`` and a solved shape, every fitted landmark of
    ``FitConfig.landmark_offset_landmarks`` gets one, from 0.
    """
    table = keypoint_map(model)
    body = chosen[np.isin(chosen, np.asarray(config.landmark_offset_landmarks, np.int64))]
    body = body[table.kind[body] != KIND_NONE]
    if given is not None:
        given = np.asarray(given, np.float64)
        if given.shape != (NUM_BODY_LANDMARKS, 3):
            raise ValueError(f"landmark offsets: shape {given.shape}, expected ({NUM_BODY_LANDMARKS}, 3) "
                             "(one per MediaPipe body landmark, NaN where none)")
        body = body[np.isfinite(given[body]).all(-1)]
        return body, attachment_joints(model, table)[body], given[body], False
    if not (config.landmark_offsets and config.fit_shape and model.num_betas > 0):
        body = body[:0]
    gap = detector_gap(model) if config.landmark_offset_prior == "detector" else None
    start = np.zeros((len(body), 3)) if gap is None else gap[body]
    return body, attachment_joints(model, table)[body], start, len(body) > 0


def prepare(model: SMPLXModel, cameras: Cameras, keypoints: Keypoints, config: FitConfig | None = None, *,
            landmark_offsets: np.ndarray | None = None) -> FitProblem:
    """Repair swaps, triangulate, and find the start of a fit (shape from bone lengths, placement from the torso).

    ``landmark_offsets``: (33, 3) offsets of the body landmarks learnt by an earlier fit of the same person (its
    ``FitResult.landmark_offsets``; NaN where none), kept fixed; None learns them when the config asks for it."""
    check_arguments("prepare", model=(model, SMPLXModel, "smplx_jax.load_model()"),
                    cameras=(cameras, Cameras, "smplx_jax.Cameras (smplx_jax.io.load_cameras)"),
                    keypoints=(keypoints, Keypoints, "smplx_jax.Keypoints (smplx_jax.io.load_keypoints)"),
                    config=(config, (FitConfig, type(None)), "smplx_jax.FitConfig or None"))
    config = FitConfig() if config is None else config
    timings = {}
    t_start = time.perf_counter()
    cameras = cameras.select(keypoints.camera_names)
    num_frames = keypoints.num_frames
    if num_frames < 1:
        raise ValueError("keypoints: 0 frames; expected at least one frame to fit")
    chosen = selected_landmarks(model, config)
    table = keypoint_map(model)

    stacked = stack_parts(keypoints.parts())
    hands = PART_SLICES["left_hand"].start, PART_SLICES["right_hand"].stop
    parts = {name: stacked[:, :, PART_SLICES[name]] for name in ("body", "left_hand", "right_hand")}
    swapped_parts = (detect_swaps(cameras, parts["body"]) if config.swap_repair
                     else np.zeros((len(cameras.names), num_frames, len(SWAP_GROUPS)), bool))
    swapped = np.asarray(swapped_parts.any(-1), bool)
    if swapped.any():
        repaired = repair_swaps(parts, swapped_parts)
        stacked = np.concatenate([repaired["body"], repaired["left_hand"], repaired["right_hand"],
                                  stacked[:, :, hands[1]:]], axis=2)
    rejected = (detect_other_subject(cameras, stacked[:, :, :NUM_BODY_LANDMARKS]) if config.reject_other_subject
                else np.zeros((len(cameras.names), num_frames), bool))
    if rejected.any():  # every part of those view-frames: their detections are of someone else
        stacked = np.where(rejected[:, :, None, None], stacked * np.array([1.0, 1.0, 0.0]), stacked)
    tri = triangulate(cameras, stacked[:, :, :NUM_BODY_LANDMARKS], min_confidence=config.body_confidence_threshold)
    timings["triangulate_s"] = time.perf_counter() - t_start

    # only the vertices of the chosen landmarks are skinned
    t0 = time.perf_counter()
    vertex_ids = np.unique(table.vertices[chosen[table.kind[chosen] == KIND_POINT]].reshape(-1))
    points_model = select_points(model, vertex_ids)
    layout = Layout.of(model)
    # the zero-pose body is affine in the betas: shape from bone lengths and placement need no compiled program
    body_table = KeypointTable.build(table, vertex_ids, np.arange(NUM_BODY_LANDMARKS), model.dtype)
    rest_a, rest_d = rest_landmarks_affine(points_model, body_table)
    betas = fit_shape_to_bones((rest_a, rest_d), tri.points)
    pelvis = (np.asarray(points_model.joint_template[0], np.float64)
              + np.asarray(points_model.joint_dirs[0], np.float64)[:, :len(betas)] @ betas)
    orient, transl, placed = place_globally(rest_a + rest_d @ betas, pelvis, tri.points, tri.confidence)
    if not placed.any():
        raise ValueError(
            "keypoints: no frame has the torso (shoulders and hips) seen by two or more views with confidence above "
            f"{config.body_confidence_threshold}; nothing to fit (check that the calibration matches the videos)"
        )
    base = {**{name: np.zeros((num_frames,) + shape) for name, shape in layout.fields},
            "global_orient": orient, "transl": transl}
    timings["initialise_s"] = time.perf_counter() - t0
    solve_shape = config.fit_shape and model.num_betas > 0
    offset_landmarks, offset_joints, offsets, solve_offsets = offset_plan(model, chosen, config, landmark_offsets)
    return FitProblem(
        model=model, cameras=cameras, config=config, layout=layout,
        stages=fit_stages(config, part_runs(chosen), solve_shape), chosen=chosen,
        stacked=np.nan_to_num(stacked), swapped=swapped, swapped_parts=swapped_parts, rejected=rejected, placed=placed, triangulation=tri, betas=betas,
        offset_landmarks=offset_landmarks, offset_joints=offset_joints, offsets=offsets, solve_offsets=solve_offsets,
        offset_prior_mean=offsets if solve_offsets else np.zeros_like(offsets),
        base=layout.pack(base, (num_frames,)), points_model=points_model, vertex_ids=vertex_ids,
        fps=float(keypoints.fps), timings=timings,
    )
