"""The sequence Levenberg-Marquardt solver against a direct dense solve of the same problem."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

from smplx_jax.solvers import second_difference, second_difference_transpose, solve_sequence
from smplx_jax.solvers._levenberg import _cost, _linearise, _solve_step

RELATIVE_COST_TOLERANCE = 1e-6
OFFSET = jnp.array([1.0, 0.1])


def toy_frame(x, s, data, constants):
    """A nonlinear per-frame problem with a shared scale: residuals (9,), features (2,)."""
    target, weight = data
    offset = constants
    r = jnp.concatenate([
        weight * (jnp.sin(x) * s[0] + x**2 * s[1] - target),
        0.3 * x,
        jnp.array([0.1 * (x[0] * x[1] - 0.2)]),
        0.5 * (s - offset),
    ])
    features = jnp.stack([jnp.cos(x[0]) * s[0], x[1] * x[2]])
    return r, features


def flat_residuals(z, num_frames, data, pose_weight, feature_weight):
    x, s = z[: num_frames * 3].reshape(num_frames, 3), z[num_frames * 3 :]
    r, g = jax.vmap(lambda x_f, d_f: toy_frame(x_f, s, d_f, OFFSET))(x, data)
    parts = [r.ravel()]
    if num_frames >= 3:
        parts += [(jnp.sqrt(pose_weight)[None, :] * second_difference(x)).ravel(), (jnp.sqrt(feature_weight) * second_difference(g)).ravel()]
    return jnp.concatenate(parts)


def make_problem(num_frames, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2, num_frames)[:, None]
    target = np.sin(t + np.array([0.0, 0.5, 1.0])) + rng.normal(scale=0.05, size=(num_frames, 3))
    weight = rng.uniform(0.5, 2.0, size=(num_frames, 3))
    weight[num_frames // 2] = 0.0  # a frame with no data: only the priors and the temporal terms hold it
    return (jnp.asarray(target), jnp.asarray(weight)), jnp.zeros((num_frames, 3)), jnp.array([1.0, 0.1])


@pytest.mark.parametrize("num_frames", [1, 2, 12])
@pytest.mark.parametrize("pose_weight,feature_weight", [(0.0, 0.0), (0.5, 2.0)])
def test_reaches_dense_optimum(num_frames, pose_weight, feature_weight):
    data, x0, s0 = make_problem(num_frames)
    pw = jnp.full((3,), pose_weight)
    x, s, stats = solve_sequence(toy_frame, x0, s0, data, OFFSET, pw, feature_weight, iterations=40, cg_iterations=60)
    fun = functools.partial(flat_residuals, num_frames=num_frames, data=data, pose_weight=pw, feature_weight=feature_weight)
    dense = scipy.optimize.least_squares(
        lambda z: np.asarray(fun(jnp.asarray(z))), np.concatenate([np.ravel(x0), np.asarray(s0)]),
        jac=lambda z: np.asarray(jax.jacfwd(fun)(jnp.asarray(z))), xtol=1e-14, ftol=1e-14, gtol=1e-14,
    )
    optimum = 2.0 * dense.cost
    assert float(stats.cost) <= optimum * (1 + RELATIVE_COST_TOLERANCE) + 1e-12, (float(stats.cost), optimum)
    assert float(stats.cost) == pytest.approx(float(jnp.sum(fun(jnp.concatenate([x.ravel(), s])) ** 2)), rel=1e-9)
    assert np.all(np.diff(np.asarray(stats.cost_history)) <= 1e-12), "the cost must never increase"


def test_step_matches_dense_damped_newton_step():
    """One CG-solved step equals the dense solve of (J^T J + lambda diag) d = -J^T r when CG runs long enough."""
    num_frames = 6
    data, x0, s0 = make_problem(num_frames, seed=3)
    x0 = x0 + 0.1
    pw, fw, damping = jnp.full((3,), 0.7), 1.3, 0.0
    lin = _linearise(toy_frame, x0, s0, data, OFFSET)
    dx, ds, predicted = _solve_step(lin, x0, pw, fw, damping, cg_iterations=200)
    fun = functools.partial(flat_residuals, num_frames=num_frames, data=data, pose_weight=pw, feature_weight=fw)
    z0 = jnp.concatenate([x0.ravel(), s0])
    jac = jax.jacfwd(fun)(z0)
    r = fun(z0)
    step = jnp.linalg.solve(jac.T @ jac, -jac.T @ r)
    np.testing.assert_allclose(np.concatenate([np.ravel(dx), np.asarray(ds)]), np.asarray(step), rtol=1e-6, atol=1e-9)
    linear_model = jnp.sum(r**2) - jnp.sum((r + jac @ step) ** 2)
    assert float(predicted) == pytest.approx(float(linear_model), rel=1e-6)


def test_second_difference_transpose_is_adjoint():
    rng = np.random.default_rng(0)
    y, z = jnp.asarray(rng.normal(size=(9, 2))), jnp.asarray(rng.normal(size=(7, 2)))
    assert float(jnp.sum(second_difference(y) * z)) == pytest.approx(float(jnp.sum(y * second_difference_transpose(z))))


def test_cost_matches_flat_residuals():
    data, x0, s0 = make_problem(5)
    pw = jnp.full((3,), 0.4)
    fun = functools.partial(flat_residuals, num_frames=5, data=data, pose_weight=pw, feature_weight=0.9)
    assert float(_cost(toy_frame, x0 + 0.2, s0, data, OFFSET, pw, 0.9)) == pytest.approx(
        float(jnp.sum(fun(jnp.concatenate([(x0 + 0.2).ravel(), s0])) ** 2))
    )
