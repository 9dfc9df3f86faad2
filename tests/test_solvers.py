"""The sequence solver inside optimistix: structured normal equations, damped step, descent, search, full solve.

References are independent of the structured code: the dense Jacobian of the whole-sequence residuals by
``jax.jacfwd``, dense linear solves, and optimistix's own ``LevenbergMarquardt`` on the same residuals.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

from smplx_jax.solvers import (
    Diagonal,
    FrameFunction,
    Linearisation,
    SequenceProblem,
    SequenceVariables,
    Smoothing,
    SolveSettings,
    damped_step,
    linearise_by_autodiff,
    normal_equations,
    sequence_cost,
    sequence_residuals,
    solve_sequence,
)

TOLERANCE = 1e-8
"""float64 agreement of the structured algebra with its dense reference."""


class ToyData(FrameFunction):
    """The data rows of a small nonlinear frame: x_f (3,), shared s (2,); features on x and s."""

    def residuals(self, x, s, data, constants):
        rows = {"fit": jnp.sin(x) * (1.0 + s[0]) + x[::-1] * s[1] - data["target"],
                "pair": constants["scale"] * (x[0] * x[1] - data["target"][2])}
        return rows, jnp.concatenate([x**2, jnp.cos(x) + s[0]])


class ToyFrame(ToyData):
    """Data rows plus priors on x and s, all linearised by autodiff."""

    def residuals(self, x, s, data, constants):
        rows, features = super().residuals(x, s, data, constants)
        return {"rows": rows, "prior": 0.3 * x, "shape": 0.5 * s}, features


class AnalyticToyFrame(ToyFrame):
    """The same frame with the prior rows handed over as diagonals (as the fit's priors are)."""

    def linearise(self, x, s, data, constants):
        rows = linearise_by_autodiff(ToyData(), x, s, data, constants)
        return Linearisation(rows=rows.rows, on_x=(Diagonal(0.3 * x, jnp.full_like(x, 0.3)),),
                             on_s=(Diagonal(0.5 * s, jnp.full_like(s, 0.5)),), features=rows.features)


def _problem(num_frames: int, frame=ToyFrame(), seed: int = 0):
    rng = np.random.default_rng(seed)
    data = {"target": jnp.asarray(rng.normal(size=(num_frames, 3)))}
    smoothing = Smoothing(variables=jnp.asarray([2.0, 0.5, 1.0]), features=jnp.asarray(3.0))
    problem = SequenceProblem(frame=frame, data=data, constants={"scale": jnp.asarray(0.7)}, smoothing=smoothing)
    y = SequenceVariables(jnp.asarray(rng.normal(size=(num_frames, 3))), jnp.asarray(rng.normal(size=2) * 0.3))
    return problem, y


def _dense(problem, y):
    """Flattened residuals' Jacobian and residuals at y (the reference for H = J^T J, grad = J^T r)."""
    flat, unravel = jax.flatten_util.ravel_pytree(y)

    def residual(v):
        return jax.flatten_util.ravel_pytree(sequence_residuals(unravel(v), problem))[0]

    return np.asarray(jax.jacfwd(residual)(flat)), np.asarray(residual(flat)), unravel


@pytest.fixture(autouse=True)
def _float64():
    with jax.enable_x64(True):
        yield


@pytest.mark.parametrize("num_frames", [2, 7])
@pytest.mark.parametrize("frame", [ToyFrame(), AnalyticToyFrame()], ids=["autodiff", "diagonal-priors"])
def test_normal_equations_equal_dense_jacobian(num_frames, frame):
    problem, y = _problem(num_frames, frame)
    normal = normal_equations(problem.linearise(y), y.frames, problem.smoothing, y.shared.shape[0])
    jac, r, _ = _dense(problem, y)
    gradient = jac.T @ r
    np.testing.assert_allclose(np.concatenate([np.ravel(normal.gradient_x), normal.gradient_s]), gradient,
                               atol=TOLERANCE, err_msg="gradient")
    # H v for a few random v against the dense J^T J v
    h = jac.T @ jac
    rng = np.random.default_rng(1)
    for _ in range(3):
        v = rng.normal(size=h.shape[0])
        hx, hs = normal.matvec(jnp.asarray(v[: y.frames.size].reshape(y.frames.shape)), jnp.asarray(v[y.frames.size:]))
        np.testing.assert_allclose(np.concatenate([np.ravel(hx), hs]), h @ v, atol=TOLERANCE, err_msg="H v")


@pytest.mark.parametrize("num_frames", [2, 9])
def test_damped_step_solves_the_damped_system(num_frames):
    problem, y = _problem(num_frames)
    normal = normal_equations(problem.linearise(y), y.frames, problem.smoothing, y.shared.shape[0])
    damping = 0.3
    # enough CG iterations to converge on this size; with F < 3 one iteration is exact by construction
    dx, ds = damped_step(normal, jnp.asarray(damping), cg_iterations=60)
    jac, r, _ = _dense(problem, y)
    h = jac.T @ jac
    diag = np.maximum(np.diag(h), 1e-6 * np.mean(np.diag(h)[: y.frames.size]))
    expected = np.linalg.solve(h + damping * np.diag(diag), -jac.T @ r)
    np.testing.assert_allclose(np.concatenate([np.ravel(dx), ds]), expected, atol=1e-7)


def test_sweep_step_solves_the_rest_after_the_lead():
    """damped_step(coupled_shared=1): the frames and s[0] solve the damped system with s[1] held, then s[1] solves
    its own rows of the damped system given them, so the damped model drops at least as much as with s[1] held."""
    problem, y = _problem(9)  # the toy's features move s[0] only, as the fit's joints move the betas, not offsets
    normal = normal_equations(problem.linearise(y), y.frames, problem.smoothing, y.shared.shape[0])
    damping = 0.3
    dx, ds = damped_step(normal, jnp.asarray(damping), cg_iterations=60, coupled_shared=1)
    jac, r, _ = _dense(problem, y)
    h, g = jac.T @ jac, jac.T @ r
    damped = h + damping * np.diag(np.maximum(np.diag(h), 1e-6 * np.mean(np.diag(h)[: y.frames.size])))
    step = np.concatenate([np.ravel(dx), ds])
    lead, rest = np.arange(h.shape[0] - 1), np.array([h.shape[0] - 1])
    expected_lead = np.linalg.solve(damped[np.ix_(lead, lead)], -g[lead])
    np.testing.assert_allclose(step[lead], expected_lead, atol=1e-7, err_msg="frames and s[0] with s[1] held")
    np.testing.assert_allclose(damped[rest] @ step, -g[rest], atol=1e-7, err_msg="s[1] given the others")

    def model(d):
        return g @ d + 0.5 * d @ damped @ d

    held = np.concatenate([expected_lead, [0.0]])
    assert model(step) < model(held) - 1e-9, (model(step), model(held))
    exact = np.linalg.solve(damped, -g)
    assert model(exact) <= model(step) + 1e-12  # the coupled step is the model's minimum
    assert not np.allclose(step, exact, atol=1e-6)  # and the sweep is a different step on this toy


def test_solve_matches_optimistix_levenberg_marquardt():
    """The assembled solver reaches a stationary point at least as low as optimistix's stock LM (dense QR steps) on
    the same cost."""
    problem, y0 = _problem(8, AnalyticToyFrame(), seed=3)
    settings = SolveSettings(iterations=120, cg_iterations=60, rtol=1e-14, atol=1e-14)
    y, stats = solve_sequence(problem, y0, settings)
    reference = optx.least_squares(sequence_residuals, optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12), y0,
                                   args=problem, max_steps=400, throw=False).value
    ours, theirs = float(sequence_cost(y, problem)), float(sequence_cost(reference, problem))
    assert ours <= theirs * (1 + 1e-9) + 1e-12, (ours, theirs)
    # a stationary point of the cost (the toy has several minima, so the points themselves may differ)
    gradient = jax.grad(sequence_cost)(y, problem)
    assert max(float(jnp.max(jnp.abs(g))) for g in jax.tree_util.tree_leaves(gradient)) < 1e-5
    np.testing.assert_allclose(float(stats.cost), ours, rtol=1e-10)
    assert float(stats.initial_cost) > 2 * ours
    assert int(stats.accepted) >= 2
    assert int(stats.steps) <= settings.iterations + 1


def test_solve_stops_on_tolerance_and_reports_it():
    problem, y0 = _problem(5, seed=4)
    y, stats = solve_sequence(problem, y0, SolveSettings(iterations=200, cg_iterations=40, rtol=1e-6, atol=1e-9))
    assert stats.result == optx.RESULTS.successful
    assert int(stats.steps) < 200
    _, budget = solve_sequence(problem, y0, SolveSettings(iterations=2, cg_iterations=40))
    assert budget.result == optx.RESULTS.nonlinear_max_steps_reached
    assert float(budget.cost) < float(budget.initial_cost)


def test_rejected_steps_do_not_move_the_solution():
    """A step that raises the cost (here: a huge first step size) is rejected and the damping rises until one is
    accepted; the cost never goes up."""
    problem, y0 = _problem(6, seed=5)
    costs = []
    for iterations in range(1, 6):
        y, stats = solve_sequence(problem, y0, SolveSettings(iterations=iterations, initial_damping=1e-9))
        costs.append(float(stats.cost))
        assert float(stats.cost) <= float(stats.initial_cost)
    assert all(b <= a * (1 + 1e-12) for a, b in zip(costs, costs[1:]))


def test_second_solve_of_the_same_shapes_does_not_retrace():
    problem, y0 = _problem(6, seed=6)
    solve_sequence(problem, y0)
    traces = []
    original = ToyFrame.residuals

    def counting(self, *args):
        traces.append(1)
        return original(self, *args)

    ToyFrame.residuals = counting
    try:
        problem2, y2 = _problem(6, seed=7)
        solve_sequence(problem2, y2)
    finally:
        ToyFrame.residuals = original
    assert not traces
