"""The fit as a differentiable function: fitted parameters, joints and keypoints of the joint stage as functions of
the 2D keypoints, their confidences, the cameras and the continuous :class:`FitConfig` weights.

:func:`prepare_differentiable` takes a prepared problem (:func:`~smplx_jax.fitting.prepare`) and runs everything
that is not differentiated, once, in NumPy and the ordinary solver: the swap repair, the rejected views, the
triangulation, the bone-length shape and the placement (``prepare``'s discrete steps), then the start stage against
the triangulated skeleton. Those are constants of the derivative: a change of the inputs moves the joint stage's
minimiser, not the basin the start chose, nor which detections are counted (confidence thresholds: the set of
detections seen, and the count of views seeing each, are fixed at the prepared values). :func:`fit_outputs` then
solves the joint stage over the whole sequence (one window, whatever ``FitConfig.window`` says; the shape is solved
with the frames, not first on a sample) from that start, to the differentiable path's own tolerances
(:class:`DifferentiableSettings`), and differentiates the minimiser by the implicit function theorem
(:func:`~smplx_jax.solvers.implicit_minimiser`: the exact Hessian of the cost, preconditioned by the structured
Gauss-Newton PCG of the forward solve). ``jax.grad``, ``jax.vjp``, ``jax.jvp`` and ``jax.vmap`` (over sequences of
the same shape, :func:`stack_fits`) work.

The robust scale sigma is a traced input: the solver's robust loss has a fixed scale, so the joint stage is written
with unit scale on pixels measured in sigma (the rows of error e / sigma, weight w sigma^2, and the intrinsics'
first two rows divided by sigma), which is the same cost and the same Gauss-Newton model exactly.

At a budget-limited stop (``FitOutputs.converged`` False) the derivative is that of the point reached, not of a
minimiser: it is approximate, off by about the size of the remaining gradient (``FitOutputs.gradient_max``).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from smplx_jax._records import check_record
from smplx_jax.cameras import Cameras
from smplx_jax.fitting._config import FitConfig
from smplx_jax.fitting._fit import run_stage
from smplx_jax.fitting._posing import NUM_SMOOTHED_JOINTS, FrameConstants, pose_frame
from smplx_jax.fitting._problem import PRIOR_GROUPS, FitProblem
from smplx_jax.fitting._stages import StageFunction
from smplx_jax.fitting._terms import L1_EPSILON, KeypointTerm, PosePrior, Reprojection, RobustLoss, ShapePrior
from smplx_jax.fitting._variables import ROTATION_FIELDS
from smplx_jax.landmarks import NUM_BODY_LANDMARKS, PART_SLICES
from smplx_jax.model import BodyParams
from smplx_jax.solvers import (AdjointSettings, NormalEquations, SequenceProblem, SequenceVariables, Smoothing, SolveSettings,
                               implicit_minimiser, newton_polish, normal_equations, second_difference,
                               solve_sequence)

WEIGHT_FIELDS = ("body_weight", "hand_weight", "face_weight", "robust_scale_px", "reg_l2_weight", "reg_l1_weight",
                 "pose_reg_scale", "hand_reg_scale", "shape_reg_scale", "expression_reg_scale",
                 "smooth_joints_weight", "smooth_pose_weight", "smooth_expression_scale", "landmark_offset_sigma_m",
                 "landmark_offset_prior_weight")
"""The continuous scalar FitConfig fields that :class:`FitWeights` carries (with ``body_keypoint_weights``)."""


class FitWeights(eqx.Module):
    """The continuous :class:`FitConfig` weights as arrays (each field as documented on FitConfig)."""

    body_weight: Float[Array, ""]
    hand_weight: Float[Array, ""]
    face_weight: Float[Array, ""]
    robust_scale_px: Float[Array, ""]
    reg_l2_weight: Float[Array, ""]
    reg_l1_weight: Float[Array, ""]
    pose_reg_scale: Float[Array, ""]
    hand_reg_scale: Float[Array, ""]
    shape_reg_scale: Float[Array, ""]
    expression_reg_scale: Float[Array, ""]
    smooth_joints_weight: Float[Array, ""]
    smooth_pose_weight: Float[Array, ""]
    smooth_expression_scale: Float[Array, ""]
    landmark_offset_sigma_m: Float[Array, ""]
    landmark_offset_prior_weight: Float[Array, ""]
    body_keypoint_weights: Float[Array, "33"]

    @classmethod
    def from_config(cls, config: FitConfig, dtype=jnp.float32) -> "FitWeights":
        values = {name: jnp.asarray(getattr(config, name), dtype) for name in WEIGHT_FIELDS}
        return cls(**values, body_keypoint_weights=jnp.asarray(config.body_keypoint_weights, dtype))

    def to_config(self, config: FitConfig) -> FitConfig:
        """``config`` with these (concrete) values: what ``smplx_jax.fit`` would run with them."""
        values: dict = {name: float(getattr(self, name)) for name in WEIGHT_FIELDS}
        return dataclasses.replace(config, **values,
                                   body_keypoint_weights=tuple(float(w) for w in self.body_keypoint_weights))


class FitInputs(eqx.Module):
    """What the fit is differentiated with respect to (every leaf a float array; K = the fitted landmarks,
    ``FitProblem.chosen``, in that order)."""

    pixels: Float[Array, "C F K 2"]
    """Detected keypoints, pixels (after the swap repair)."""
    confidence: Float[Array, "C F K"]
    """Their confidences (the weights' factor; which ones count is fixed, see the module docstring)."""
    K: Float[Array, "C 3 3"]
    """Camera intrinsics, pixels."""
    dist: Float[Array, "C 5"]
    """OpenCV distortion k1 k2 p1 p2 k3."""
    R: Float[Array, "C 3 3"]
    """World-to-camera rotations, as matrices (a gradient is with respect to the 9 entries; project it on the
    rotation's tangent space, e.g. R^T G - G^T R, for an update that stays a rotation)."""
    t: Float[Array, "C 3"]
    """World-to-camera translations, metres."""
    weights: FitWeights


@dataclasses.dataclass(frozen=True)
class DifferentiableSettings:
    """The differentiable path's stopping and adjoint solve (static).

    The solve is Levenberg-Marquardt as in the fit (more steps, more CG iterations), then ``newton_steps`` exact
    Newton steps (:func:`~smplx_jax.solvers.newton_polish`), which converge quadratically where the IRLS model
    converges linearly. It has converged when the last Newton decrement is at most ``decrement_rtol`` (1 + C). The
    defaults suit float64; :meth:`for_dtype` gives float32's (tolerances a float32 solve can meet)."""

    solve: SolveSettings = SolveSettings(iterations=20, cg_iterations=40, rtol=1e-10, atol=1e-12)
    """The Levenberg-Marquardt part (the fit's default stops on its budget of 6 steps)."""
    newton_steps: int = 3
    decrement_rtol: float = 1e-12
    """Converged: grad C . H^-1 grad C <= decrement_rtol (1 + C) at the last Newton step."""
    adjoint: AdjointSettings = AdjointSettings()

    def __post_init__(self):
        check_record(self, {"newton_steps": (0, None), "decrement_rtol": (0.0, None)})

    @classmethod
    def for_dtype(cls, dtype) -> "DifferentiableSettings":
        """The defaults for float64; for float32, tolerances 1e-5 to 1e-7 (its roundoff is about 1e-7)."""
        if jnp.dtype(dtype) == jnp.float64:
            return cls()
        return cls(solve=SolveSettings(iterations=20, cg_iterations=40, rtol=1e-6, atol=1e-8), decrement_rtol=1e-7,
                   adjoint=AdjointSettings(rtol=1e-5, inner_rtol=1e-6, inner_iterations=100))


class FitOutputs(eqx.Module):
    """The differentiable fit's result (leading F on per-frame fields)."""

    frames: Float[Array, "F N"]
    """Every per-frame variable (``Layout`` order: global_orient, transl, body_pose, ...)."""
    betas: Float[Array, "B"]
    offsets: Float[Array, "L 3"]
    """The landmark offsets (``FitProblem.offset_landmarks``), metres in their joints' frames."""
    joints: Float[Array, "F 127 3"]
    keypoints: Float[Array, "F K 3"]
    """The fitted landmarks (``FitProblem.chosen``), world metres, offsets included."""
    cost: Float[Array, ""]
    """The joint stage's cost at the solution (its pixels in units of the robust scale, times sigma^2: px^2)."""
    steps: Int[Array, ""]
    """Levenberg-Marquardt steps run (the first evaluates the start)."""
    decrement: Float[Array, ""]
    """The last Newton step's decrement grad C . H^-1 grad C (about twice the cost left above the minimum before
    that step)."""
    converged: Bool[Array, ""]
    """decrement <= decrement_rtol (1 + C): the derivative is the minimiser's. False: a budget-limited stop, the
    derivative is that of the point reached (module docstring)."""
    gradient_max: Float[Array, ""]
    """Max norm of the exact cost's gradient at the solution (0 at a minimiser)."""


class DifferentiableFit(eqx.Module):
    """A prepared problem's constants for :func:`fit_outputs` (a pytree: stack several of one shape with
    :func:`stack_fits` to ``jax.vmap`` over sequences)."""

    frame: StageFunction = eqx.field(static=True)
    camera_names: tuple[str, ...] = eqx.field(static=True)
    settings: DifferentiableSettings = eqx.field(static=True)
    solve_offsets: bool = eqx.field(static=True)
    image_size: Int[Array, "C 2"]
    frame_constants: FrameConstants
    """The joint stage's frame constants (their cameras are replaced by the inputs')."""
    base: Float[Array, "F N"]
    """Per-frame values after the start stage (the fields the joint stage does not solve keep them)."""
    start: SequenceVariables
    seen: Bool[Array, "C F K"]
    views: Float[Array, "F K"]
    """Views that see each keypoint (at least 1)."""
    body_index: Int[Array, "K"]
    """Each keypoint's body landmark (its body weight), the last one for hand and face keypoints."""
    is_body: Bool[Array, "K"]
    is_hand: Bool[Array, "K"]
    prior_groups: Float[Array, "3 P"]
    """1 where a free variable's pose prior is scaled by pose_reg_scale, hand_reg_scale, expression_reg_scale."""
    smooth_groups: Float[Array, "2 P"]
    """1 where a free variable's second differences weigh smooth_pose_weight (rotations), or that times
    smooth_expression_scale (expression)."""

    @property
    def num_frames(self) -> int:
        return self.base.shape[-2]

    def params(self, outputs: FitOutputs) -> BodyParams:
        """BodyParams (leading F) of a result."""
        values = self.frame.layout.unpack(outputs.frames)
        return BodyParams(betas=jnp.broadcast_to(outputs.betas, outputs.frames.shape[:-1] + outputs.betas.shape),
                          **values)


def _unit_scale_stage_terms(terms):
    """The joint stage's terms with robust losses of unit scale (pixels in units of sigma, module docstring)."""
    return tuple(eqx.tree_at(lambda t: t.loss, t, RobustLoss(t.loss.kind, 1.0)) if isinstance(t, KeypointTerm)
                 else t for t in terms)


def prepare_differentiable(problem: FitProblem, settings: DifferentiableSettings | None = None
                           ) -> tuple[DifferentiableFit, FitInputs]:
    """Run the start stage once and gather the constants of :func:`fit_outputs`; returns (prepared, inputs at the
    problem's values). The problem's last stage must be the joint 2D stage (``fit_stages``); ``settings`` default
    to :meth:`DifferentiableSettings.for_dtype` of the model's dtype."""
    if not isinstance(problem, FitProblem):
        raise TypeError(f"prepare_differentiable: problem is {type(problem).__name__}, expected a FitProblem "
                        "(smplx_jax.fitting.prepare)")
    dtype, layout, config = problem.model.dtype, problem.layout, problem.config
    settings = DifferentiableSettings.for_dtype(dtype) if settings is None else settings
    joint = problem.stages[-1]
    if joint.body_only or not any(isinstance(t, Reprojection) for t in joint.terms):
        raise ValueError(f"prepare_differentiable: the last stage '{joint.name}' has no reprojection term; expected "
                         "the joint 2D stage of fit_stages")
    base, shared = problem.base.copy(), problem.shared_start
    for stage in problem.stages[:-1]:
        base, shared, _ = run_stage(problem, stage, base, shared)
    stage = dataclasses.replace(joint, terms=_unit_scale_stage_terms(joint.terms))
    template = problem.sequence_problem(stage, base, shared)
    frame = problem.frame_function(stage)
    free = np.asarray(stage.free(layout))
    offsets = layout.offsets()
    prior_groups = np.zeros((3, layout.size))
    for name, group in PRIOR_GROUPS.items():
        prior_groups[("pose_reg_scale", "hand_reg_scale", "expression_reg_scale").index(group), offsets[name]] = 1.0
    smooth_groups = np.zeros((2, layout.size))
    for name in ROTATION_FIELDS:
        smooth_groups[0, offsets[name]] = 1.0
    smooth_groups[1, offsets["expression"]] = 1.0
    chosen = problem.chosen
    confidence = problem.stacked[:, :, chosen, 2]
    is_body = chosen < NUM_BODY_LANDMARKS
    is_hand = (chosen >= PART_SLICES["left_hand"].start) & (chosen < PART_SLICES["right_hand"].stop)
    threshold = np.where(is_body, config.body_confidence_threshold, config.part_confidence_threshold)
    seen = confidence > threshold
    prepared = DifferentiableFit(
        frame=frame, camera_names=tuple(problem.cameras.names), settings=settings,
        solve_offsets=bool(stage.solve_shape and problem.solve_offsets),
        image_size=jnp.asarray(problem.cameras.image_size), frame_constants=template.constants["frame"],
        base=jnp.asarray(base, dtype), start=problem.start(stage, base, shared), seen=jnp.asarray(seen),
        views=jnp.asarray(np.maximum(seen.sum(0), 1), dtype),
        body_index=jnp.asarray(np.minimum(chosen, NUM_BODY_LANDMARKS - 1), jnp.int32), is_body=jnp.asarray(is_body),
        is_hand=jnp.asarray(is_hand), prior_groups=jnp.asarray(prior_groups[:, free], dtype),
        smooth_groups=jnp.asarray(smooth_groups[:, free], dtype))
    cameras = problem.cameras
    inputs = FitInputs(pixels=jnp.asarray(problem.stacked[:, :, chosen, :2], dtype),
                       confidence=jnp.asarray(confidence, dtype), K=jnp.asarray(cameras.K, dtype),
                       dist=jnp.asarray(cameras.dist, dtype), R=jnp.asarray(cameras.R, dtype),
                       t=jnp.asarray(cameras.t, dtype), weights=FitWeights.from_config(config, dtype))
    return prepared, inputs


def stack_fits(trees):
    """Stack prepared problems (or inputs, or outputs) of one shape along a new leading axis, for ``jax.vmap``."""
    return jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *trees)


def sequence_problem(inputs: FitInputs, prepared: DifferentiableFit) -> SequenceProblem:
    """The joint stage's solver problem built from the inputs (traceable)."""
    w = inputs.weights
    sigma = w.robust_scale_px
    per_keypoint = jnp.where(prepared.is_body, w.body_keypoint_weights[prepared.body_index] * w.body_weight,
                             jnp.where(prepared.is_hand, w.hand_weight, w.face_weight))  # (K,)
    weights = jnp.where(prepared.seen, inputs.confidence * per_keypoint[None, None, :] / prepared.views[None], 0.0)
    pixels = jnp.transpose(inputs.pixels, (1, 2, 0, 3)) / sigma  # (F, K, C, 2) in units of sigma
    weights = jnp.transpose(weights, (1, 2, 0)) * sigma**2  # (F, K, C)
    data: dict = {"base": prepared.base}
    for term in prepared.frame.terms:
        if isinstance(term, Reprojection):
            data[term.name] = {"pixels": pixels[:, term.start:term.stop], "weights": weights[:, term.start:term.stop]}
    intrinsics = inputs.K.at[:, :2, :].divide(sigma)
    cameras = Cameras(prepared.camera_names, prepared.image_size, intrinsics, inputs.dist, inputs.R, inputs.t)
    frame_constants = eqx.tree_at(lambda c: c.cameras, prepared.frame_constants, cameras)
    scale = (prepared.prior_groups[0] * w.pose_reg_scale + prepared.prior_groups[1] * w.hand_reg_scale
             + prepared.prior_groups[2] * w.expression_reg_scale)
    constants: dict = {"frame": frame_constants,
                       "pose_prior": {"l2": w.reg_l2_weight * scale, "l1": w.reg_l1_weight * scale}}
    if any(isinstance(t, ShapePrior) for t in prepared.frame.terms):
        num_betas = frame_constants.betas.shape[0]
        prior = jnp.full((num_betas,), w.reg_l2_weight * w.shape_reg_scale)
        if prepared.solve_offsets:
            num_offsets = prepared.start.shared.shape[0] - num_betas
            per_frame = w.landmark_offset_prior_weight / w.landmark_offset_sigma_m**2 / prepared.num_frames
            prior = jnp.concatenate([prior, jnp.full((num_offsets,), per_frame)])
        constants["shape_prior"] = {"weight": prior}
    smoothing = Smoothing(variables=w.smooth_pose_weight * (prepared.smooth_groups[0]
                                                            + w.smooth_expression_scale * prepared.smooth_groups[1]),
                          features=w.smooth_joints_weight)
    return SequenceProblem(frame=prepared.frame, data=data, constants=constants, smoothing=smoothing)


def frame_cost(frame: StageFunction, x, s, data_f, constants) -> tuple[Float[Array, ""], Float[Array, "G"]]:
    """One frame's exact cost (robust terms as 0.5 w rho(|e|^2), no IRLS weights held fixed) and its features."""
    shared = constants["frame"]
    posed = pose_frame(frame.layout, frame.free, x, s, data_f["base"], shared)
    total = jnp.zeros((), x.dtype)
    for term in frame.terms:
        data, term_constants = data_f.get(term.name), constants.get(term.name)
        if isinstance(term, KeypointTerm):
            def point_cost(point, data_k, term=term):
                error, weight = term.point_errors(point, data_k, shared)
                return jnp.sum(weight * term.loss.rho(jnp.sum(error**2, axis=-1)))

            total = total + 0.5 * jnp.sum(jax.vmap(point_cost)(posed.keypoints[term.start:term.stop], data))
        elif isinstance(term, PosePrior):  # its rows' squares, written without sqrt(weight): the weights are
            # inputs, some of them 0 (no prior on the placement), where sqrt has no derivative
            x = posed.variables
            total = total + 0.5 * jnp.sum(term_constants["l2"] * x**2 + term_constants["l1"]
                                          * (jnp.sqrt(x**2 + L1_EPSILON**2) - L1_EPSILON))
        elif isinstance(term, ShapePrior):
            total = total + 0.5 * jnp.sum(term_constants["weight"] * posed.shared**2)
        else:
            total = total + 0.5 * jnp.sum(term.residual(posed, data, term_constants, shared) ** 2)
    return total, posed.joints[:NUM_SMOOTHED_JOINTS].ravel()


def exact_cost(y: SequenceVariables, problem: SequenceProblem) -> Float[Array, ""]:
    """The sequence cost C at ``y`` written without the solver's IRLS rows (same value as
    :func:`~smplx_jax.solvers.sequence_cost`; exact first and second derivatives in y and in the data)."""
    frame = problem.frame
    if not isinstance(frame, StageFunction):
        raise TypeError(f"exact_cost: the problem's frame function is {type(frame).__name__}, expected a "
                        "StageFunction")
    costs, features = jax.vmap(lambda x_f, d_f: frame_cost(frame, x_f, y.shared, d_f, problem.constants))(
        y.frames, problem.data)
    total = jnp.sum(costs)
    if y.frames.shape[0] >= 3:
        total = total + 0.5 * jnp.sum(problem.smoothing.variables[None, :] * second_difference(y.frames) ** 2)
        total = total + 0.5 * problem.smoothing.features * jnp.sum(second_difference(features) ** 2)
    return total


def _solve(inputs: FitInputs, prepared: DifferentiableFit):
    settings = prepared.settings
    problem = sequence_problem(inputs, prepared)
    y, stats = solve_sequence(problem, prepared.start, settings.solve)
    y, decrement = newton_polish(lambda yy: exact_cost(yy, problem), lambda yy: _normal(yy, inputs, prepared), y,
                                 settings.newton_steps, settings.adjoint)
    cost = exact_cost(y, problem)
    converged = decrement <= settings.decrement_rtol * (1.0 + cost)
    gradient = jax.grad(exact_cost)(y, problem)
    gradient_max = jnp.maximum(jnp.max(jnp.abs(gradient.frames)), jnp.max(jnp.abs(gradient.shared), initial=0.0))
    return y, {"cost": cost, "steps": stats.steps, "decrement": decrement, "converged": converged,
               "gradient_max": gradient_max}


def _cost(y: SequenceVariables, inputs: FitInputs, prepared: DifferentiableFit):
    return exact_cost(y, sequence_problem(inputs, prepared))


def _normal(y: SequenceVariables, inputs: FitInputs, prepared: DifferentiableFit) -> NormalEquations:
    """The Gauss-Newton system at y with the pose prior's exact curvature on the diagonal: its smoothed L1 rows'
    Gauss-Newton curvature l1 / (4 |x|) (far from 0) is far above the exact one (about 0), which would make the
    Gauss-Newton solve a poor preconditioner of the exact Hessian."""
    problem = sequence_problem(inputs, prepared)
    normal = normal_equations(problem.linearise(y), y.frames, problem.smoothing, y.shared.shape[0])
    for term in prepared.frame.terms:
        if isinstance(term, PosePrior):
            weights = problem.constants[term.name]

            def prior_cost(x):
                return 0.5 * jnp.sum(jnp.concatenate(term._rows(x, weights)) ** 2)

            def prior_gauss_newton(x):
                (l2, l1), (d2, d1) = jax.jvp(lambda v: term._rows(v, weights), (x,), (jnp.ones_like(x),))
                return d2**2 + d1**2

            # the prior is elementwise: H e (e all ones) is its Hessian's diagonal
            exact = jax.vmap(lambda x: jax.jvp(jax.grad(prior_cost), (x,), (jnp.ones_like(x),))[1])(y.frames)
            change = jax.vmap(jnp.diag)(exact - jax.vmap(prior_gauss_newton)(y.frames))
            normal = eqx.tree_at(lambda n: (n.frame_blocks, n.preconditioner_x), normal,
                                 (normal.frame_blocks + change, normal.preconditioner_x + change))
    return normal


def fit_outputs(inputs: FitInputs, prepared: DifferentiableFit) -> FitOutputs:
    """The joint stage's minimiser and what it poses, differentiable in ``inputs`` (module docstring).

    The forward solve and the derivative's linear solve are compiled once per shape each and shared by plain calls,
    ``jax.jvp`` and ``jax.grad`` (wrapping the whole call in ``jax.jit`` also works, as one larger program).

    Args:
        inputs: pixels, confidences, cameras and weights (:func:`prepare_differentiable` gives them at the
            problem's values).
        prepared: the constants from :func:`prepare_differentiable`.
    Returns:
        :class:`FitOutputs`.
    """
    minimiser = implicit_minimiser(_solve, _cost, _normal, prepared.settings.adjoint)
    y, aux = minimiser(inputs, prepared)
    frames, betas, offsets, joints, keypoints = _posed(y, prepared)
    return FitOutputs(frames=frames, betas=betas, offsets=offsets, joints=joints, keypoints=keypoints,
                      cost=aux["cost"], steps=aux["steps"], decrement=aux["decrement"], converged=aux["converged"],
                      gradient_max=aux["gradient_max"])


@eqx.filter_jit
def _posed(y: SequenceVariables, prepared: DifferentiableFit):
    """(frames, betas, offsets, joints, keypoints) of a solution."""
    frame, constants = prepared.frame, prepared.frame_constants
    frames = prepared.base.at[:, np.asarray(frame.free, np.int32)].set(y.frames)
    posed = jax.vmap(lambda x_f, b_f: pose_frame(frame.layout, frame.free, x_f, y.shared, b_f, constants))(
        y.frames, prepared.base)
    num_betas = constants.betas.shape[0]
    betas = y.shared[:num_betas] if y.shared.shape[0] else constants.betas
    offsets = y.shared[num_betas:].reshape(-1, 3) if y.shared.shape[0] > num_betas else constants.offsets
    return frames, betas, offsets, posed.joints, posed.keypoints
