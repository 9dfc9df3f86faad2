"""Stages of a fit: each names its free variables, its terms and its smoothing; the fit is a short list of them.

:func:`fit_stages` is the recipe (read it as one): the start against the triangulated skeleton, then the joint 2D
solve of every part in all views with the shared body shape. :class:`StageFunction` turns a stage into the solver's
per-frame function: it poses the frame once and hands the posed keypoints to every term.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from smplx_jax.fitting._config import FitConfig
from smplx_jax.fitting._posing import NUM_SMOOTHED_JOINTS, pose_frame, pose_frame_derivatives
from smplx_jax.fitting._terms import PosePrior, Reprojection, RobustLoss, ShapePrior, Skeleton, Term
from smplx_jax.fitting._variables import ROTATION_FIELDS, Layout
from smplx_jax.solvers import Diagonal, FrameFunction, Linearisation, Rows, linearise_by_autodiff

BODY_FIELDS = ("global_orient", "transl", "body_pose")
HAND_FIELDS = ("left_hand_pose", "right_hand_pose")
FACE_FIELDS = ("jaw_pose", "expression")


@dataclasses.dataclass(frozen=True)
class Stage:
    """One solve of the fit."""

    name: str
    free_fields: tuple[str, ...]
    """Per-frame fields solved in this stage (the rest keep their values)."""
    terms: tuple[Term, ...]
    """The cost's terms (their names key the stage's data and constants)."""
    body_only: bool
    """The terms read only the 33 body landmarks (the fitted keypoints are then those, not every landmark used)."""
    solve_shape: bool
    """Solve the shared betas too (through the Schur complement of the step)."""
    iterations: int
    smooth_joints: float
    """Weight of the joints' second differences (see FitConfig.smooth_joints_weight)."""
    smooth_pose: tuple[tuple[str, float], ...] = ()
    """(field, weight) of the free fields' second differences."""

    def __post_init__(self):
        names = [t.name for t in self.terms]
        if len(set(names)) != len(names):
            raise ValueError(f"stage {self.name}: term names {names} repeat; each term needs its own name")

    def with_fixed_shape(self) -> "Stage":
        """The same stage with the betas held at the value it is given (no shared variables, no shape prior)."""
        return dataclasses.replace(self, solve_shape=False, terms=tuple(t for t in self.terms
                                                                        if not isinstance(t, ShapePrior)))

    def free(self, layout: Layout) -> tuple[int, ...]:
        return layout.indices(self.free_fields)

    def smoothing_weights(self, layout: Layout) -> np.ndarray:
        """(P,) weights of the free variables' second differences."""
        offsets, weights = layout.offsets(), np.zeros(layout.size)
        for name, value in self.smooth_pose:
            weights[offsets[name]] = value
        return weights[np.asarray(self.free(layout))]


def fit_stages(config: FitConfig, parts: dict[str, tuple[int, int]], solve_shape: bool) -> tuple[Stage, Stage]:
    """The fit's recipe: (start, joint).

    start: global placement and body pose against the triangulated skeleton (robust, millimetres), pose prior,
    temporal smoothing of joints and pose; the betas stay at the bone-length estimate.
    joint: body, hands (if fitted) and face (if fitted) against the detections in every view (robust, pixels, per
    keypoint weights), pose prior, shape prior, the same smoothing, and the shared betas.

    ``parts``: the [start, stop) run of each fitted part ('body', 'left_hand', 'right_hand', 'face') among the
    fitted keypoints; ``solve_shape``: the joint stage solves the betas."""
    smooth = tuple((name, config.smooth_pose_weight) for name in ROTATION_FIELDS)
    smooth += (("expression", config.smooth_expression_scale * config.smooth_pose_weight),)
    start = Stage(
        name="start", free_fields=BODY_FIELDS, body_only=True, solve_shape=False, iterations=config.init_iterations,
        smooth_joints=config.smooth_joints_weight, smooth_pose=smooth,
        terms=(Skeleton("skeleton", 0, 33, RobustLoss(config.robust_loss, config.start_robust_scale_mm)),
               PosePrior("pose_prior")))
    pixels = RobustLoss(config.robust_loss, config.robust_scale_px)
    free = BODY_FIELDS + (HAND_FIELDS if config.fit_hands else ()) + (FACE_FIELDS if config.fit_face else ())
    # one reprojection term over every fitted keypoint: the body, hand and face weights are per keypoint in its data
    # (FitConfig.body_weight, hand_weight, face_weight, body_keypoint_weights), and one term compiles once
    terms: list[Term] = [Reprojection("reprojection", 0, max(stop for _, stop in parts.values()), pixels)]
    terms.append(PosePrior("pose_prior"))
    if solve_shape:
        terms.append(ShapePrior("shape_prior"))
    joint = Stage(name="joint", free_fields=free, body_only=False, solve_shape=solve_shape,
                  iterations=config.iterations, smooth_joints=config.smooth_joints_weight, smooth_pose=smooth,
                  terms=tuple(terms))
    return start, joint


class StageFunction(FrameFunction):
    """A stage as the solver's per-frame function (static: layout, free variables, terms)."""

    layout: Layout
    free: tuple[int, ...]
    terms: tuple[Term, ...]
    analytic: bool
    """Analytic keypoint Jacobians (models without pose correctives); else forward-mode autodiff throughout."""

    def _pose(self, x, s, data_f, constants):
        return pose_frame(self.layout, self.free, x, s, data_f["base"], constants["frame"])

    def residuals(self, x, s, data_f, constants):
        posed = self._pose(x, s, data_f, constants)
        rows = {t.name: t.residual(posed, data_f.get(t.name), constants.get(t.name), constants["frame"])
                for t in self.terms}
        return rows, posed.joints[:NUM_SMOOTHED_JOINTS].ravel()

    def linearise(self, x, s, data_f, constants) -> Linearisation:
        if not self.analytic:
            return linearise_by_autodiff(self, x, s, data_f, constants)
        posed = pose_frame_derivatives(self.layout, self.free, x, s, data_f["base"], constants["frame"])
        rows: list[Rows] = []
        on_x: list[Diagonal] = []
        on_s: list[Diagonal] = []
        for term in self.terms:
            lin = term.linearise(posed, data_f.get(term.name), constants.get(term.name), constants["frame"])
            if lin is None:
                lin = self._autodiff_term(term, x, s, data_f, constants)
            rows += lin.rows
            on_x += lin.on_x
            on_s += lin.on_s
        return Linearisation(rows=tuple(rows), on_x=tuple(on_x), on_s=tuple(on_s),
                             features=Rows(posed.features, posed.d_features, posed.d_features_s))

    def _autodiff_term(self, term: Term, x, s, data_f, constants) -> Linearisation:
        """A term without an analytic linearisation, by forward-mode autodiff through the pose (P + S JVPs)."""
        num_x = x.shape[0]

        def rows(z):
            posed = self._pose(z[:num_x], z[num_x:], data_f, constants)
            return term.residual(posed, data_f.get(term.name), constants.get(term.name), constants["frame"])

        z = jnp.concatenate([x, s])
        r, push = jax.linearize(rows, z)
        jac = jax.vmap(push, in_axes=1, out_axes=-1)(jnp.eye(z.shape[0], dtype=z.dtype))
        return Linearisation(rows=(Rows(r, jac[:, :num_x], jac[:, num_x:]),), on_x=(), on_s=(), features=None)
