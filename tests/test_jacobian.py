"""The analytic kinematic Jacobian and the compressed normal equations against automatic differentiation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import smplx_jax
from smplx_jax.evaluation import synthetic_sequence
from smplx_jax.model import full_pose, pose_points_jacobian, right_jacobian, rodrigues
from smplx_jax.solvers._levenberg import _linearise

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


@pytest.mark.parametrize("stage, hands", [("full", "full"), ("body", "full"), ("full", "pca")])
def test_analytic_normal_equations_match_autodiff(model, pca_model, stage, hands):
    """Compressed rows + diagonal priors give the same J^T J and J^T r as differentiating the residual vector (the
    latter also in IRLS form), with full and PCA hands."""
    model = pca_model if hands == "pca" else model
    seq = synthetic_sequence(model, num_cameras=3, num_frames=3, seed=2)
    problem = smplx_jax.prepare(model, seq.cameras, seq.keypoints)
    free = np.asarray(problem.free(stage))
    x = jnp.asarray(problem.base[:, free]) + 0.05
    s = jnp.asarray(problem.betas) + 0.1
    data, constants = problem.data(), problem.constants(problem.betas)
    analytic = _linearise(problem.frame_function(stage, True), x, s, data, constants)
    automatic = _linearise(problem.frame_function(stage, False), x, s, data, constants)

    def normal(lin):
        h = jnp.einsum("frp,frq->fpq", lin.jx, lin.jx) + jax.vmap(jnp.diag)(lin.h_diag)
        g = jnp.einsum("frp,fr->fp", lin.jx, lin.r) + lin.g_diag
        c = jnp.einsum("frs,frt->st", lin.js, lin.js) + jnp.diag(lin.hs_diag.sum(0))
        b = jnp.einsum("frp,frs->fps", lin.jx, lin.js)
        return h, g, c, b, lin.gx, lin.g

    for got, want in zip(normal(analytic), normal(automatic)):
        assert float(jnp.abs(got - want).max()) <= JACOBIAN_TOLERANCE * (float(jnp.abs(want).max()) + 1e-30)
