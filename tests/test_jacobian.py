"""The analytic kinematic Jacobian and the compressed normal equations against automatic differentiation."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import smplx_jax
from smplx_jax.evaluation import synthetic_sequence
from smplx_jax.model import full_pose, pose_points_jacobian, right_jacobian, rodrigues
from smplx_jax.fitting._posing import pose_frame_derivatives
from smplx_jax.solvers import Linearisation, Rows, normal_equations

NORMAL_PARTS = ("A", "B", "C", "g_x", "g_s", "G_x", "G_s")
"""Frame blocks, their coupling to the betas, the betas' block, both gradients, both feature Jacobians."""
JACOBIAN_TOLERANCE = 1e-9
"""Relative agreement of analytic and automatic derivatives in float64."""


@pytest.fixture(scope="module")
def model():
    return smplx_jax.load_model(dtype=jnp.float64)


def test_right_jacobian_matches_exponential_map():
    """exp(w + d) = exp(w) exp(J_r(w) d) to first order, at zero, tiny, ordinary angles and at pi."""
    rng = np.random.default_rng(0)
    for w in [np.zeros(3), rng.normal(size=3) * 1e-5, rng.normal(size=3), np.array([np.pi, 0.0, 0.0])]:
        w = jnp.asarray(w)
        direct = jax.jacfwd(lambda d: rodrigues(w + d))(jnp.zeros(3))
        composed = jax.jacfwd(lambda d: rodrigues(w) @ rodrigues(right_jacobian(w) @ d))(jnp.zeros(3))
        np.testing.assert_allclose(np.asarray(composed), np.asarray(direct), atol=1e-9)


def test_pose_points_jacobian_matches_autodiff(model):
    rng = np.random.default_rng(1)
    points_model = smplx_jax.select_points(model, np.arange(0, model.num_vertices, 311))
    zeros = smplx_jax.BodyParams.zeros(model)
    params = smplx_jax.BodyParams(**{**zeros.as_dict(),
                                     "global_orient": jnp.asarray(rng.normal(size=3)),
                                     "body_pose": jnp.asarray(rng.normal(size=(21, 3)) * 0.6),
                                     "left_hand_pose": jnp.asarray(rng.normal(size=(15, 3)) * 0.4),
                                     "right_hand_pose": jnp.asarray(rng.normal(size=(15, 3)) * 0.4),
                                     "betas": jnp.asarray(rng.normal(size=10)),
                                     "expression": jnp.asarray(rng.normal(size=10)),
                                     "transl": jnp.asarray(rng.normal(size=3))})
    joints, points, d_joints, d_points = pose_points_jacobian(points_model, params)
    reference = smplx_jax.pose_points(points_model, params)
    np.testing.assert_allclose(np.asarray(joints), np.asarray(reference.joints), atol=1e-12)
    np.testing.assert_allclose(np.asarray(points), np.asarray(reference.points), atol=1e-12)

    def posed(pose):
        hands_l = pose[25:40] - model.hand_mean_left.reshape(15, 3)
        hands_r = pose[40:55] - model.hand_mean_right.reshape(15, 3)
        moved = smplx_jax.BodyParams(**{**params.as_dict(), "global_orient": pose[0], "body_pose": pose[1:22],
                                        "jaw_pose": pose[22], "leye_pose": pose[23], "reye_pose": pose[24],
                                        "left_hand_pose": hands_l, "right_hand_pose": hands_r})
        out = smplx_jax.pose_points(points_model, moved)
        return out.joints, out.points

    auto_joints, auto_points = jax.jacfwd(posed)(full_pose(points_model, params))
    scale = float(jnp.abs(auto_points).max())
    assert float(jnp.abs(d_joints - auto_joints).max()) < JACOBIAN_TOLERANCE * scale
    assert float(jnp.abs(d_points - auto_points).max()) < JACOBIAN_TOLERANCE * scale


@pytest.fixture(scope="module")
def pca_model():
    return smplx_jax.load_model(dtype=jnp.float64, use_pca=True, num_pca_comps=6)


def _normal(lin: Linearisation, frames, smoothing, num_shared: int):
    """The pieces of the structured normal equations (what the solver uses of a linearisation)."""
    n = normal_equations(lin, frames, smoothing, num_shared)
    features_s = jnp.pad(n.features_s, [(0, 0), (0, 0), (0, num_shared - n.features_s.shape[-1])])
    return (n.frame_blocks, n.coupling, n.shared_block, n.gradient_x, n.gradient_s, n.features_x, features_s)


def _close(got, want, label):
    if not want.size:
        return
    scale = float(jnp.abs(want).max()) + 1e-30
    assert float(jnp.abs(got - want).max()) <= JACOBIAN_TOLERANCE * scale, label


@pytest.mark.parametrize("stage_name, hands", [("joint", "full"), ("start", "full"), ("joint", "pca"),
                                               ("joint", "offsets")])
def test_analytic_linearisations_match_autodiff(model, pca_model, stage_name, hands):
    """Every term's analytic linearisation (compressed keypoint rows, diagonal priors) gives the same J^T J and J^T r
    as forward-mode autodiff of its residual through the pose, and so does the whole stage, with full and PCA hands,
    and with the body landmarks' offsets solved among the shared variables (5 cm each after the shift below)."""
    model = pca_model if hands == "pca" else model
    seq = synthetic_sequence(model, num_cameras=3, num_frames=3, seed=2)
    config = smplx_jax.FitConfig(landmark_offsets=hands == "offsets")
    problem = smplx_jax.prepare(model, seq.cameras, seq.keypoints, config)
    assert problem.solve_offsets == (hands == "offsets")
    stage = problem.stage(stage_name)
    shared = problem.shared_start
    analytic = problem.sequence_problem(stage, problem.base, shared, analytic=True)
    automatic = problem.sequence_problem(stage, problem.base, shared, analytic=False)
    y = problem.start(stage, problem.base, shared)
    if hands == "offsets":
        assert y.shared.shape == (model.num_betas + 3 * len(problem.offset_landmarks),)
    y = jax.tree_util.tree_map(lambda a: a + 0.05, y)
    S = y.shared.shape[0]
    frame, constants = analytic.frame, analytic.constants

    def per_term(x_f, d_f):  # every term's (analytic, autodiff) pair, in one compiled program
        posed = pose_frame_derivatives(frame.layout, frame.free, x_f, y.shared, d_f["base"], constants["frame"])
        no_features = Rows(posed.features * 0.0, posed.d_features * 0.0, posed.d_features_s * 0.0)
        pairs = []
        for term in stage.terms:
            lin = term.linearise(posed, d_f.get(term.name), constants.get(term.name), constants["frame"])
            auto = frame._autodiff_term(term, x_f, y.shared, d_f, constants)
            pairs.append((Linearisation(lin.rows, lin.on_x, lin.on_s, no_features),
                          Linearisation(auto.rows, (), (), no_features)))
        return pairs

    for term, (got, want) in zip(stage.terms, jax.jit(jax.vmap(per_term))(y.frames, analytic.data)):
        for a, b, label in zip(_normal(got, y.frames, analytic.smoothing, S), _normal(want, y.frames, analytic.smoothing, S),
                               NORMAL_PARTS):
            _close(a, b, f"{stage_name} {hands}: term {term.name}, {label}")
    for a, b, label in zip(_normal(eqx.filter_jit(analytic.linearise)(y), y.frames, analytic.smoothing, S),
                           _normal(eqx.filter_jit(automatic.linearise)(y), y.frames, automatic.smoothing, S),
                           NORMAL_PARTS):
        _close(a, b, f"{stage_name} {hands}: whole stage, {label}")

