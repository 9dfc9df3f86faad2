"""Baselines for the fit-speed benchmark, all on the same :class:`smplx_jax.FitProblem` as the fitter.

Every baseline minimises the per-frame part of the fitter's objective: ``problem.frame_function('full')`` (robust
reprojection of body, hand and face keypoints in every view, L1 + L2 priors), with the betas fixed at the problem's
start (``problem.betas``, from bone lengths) and no temporal term. The start is either ``problem.base`` (global
placement from the torso, every other variable zero: a T-pose) or, by default, the fitter's own staged start
(:func:`staged_start`: the body fitted to the triangulated skeleton, the state the fitter's full stage starts from).
From the T-pose every per-frame method stays about 1 m off (the fitter's Cauchy loss, sigma 10 px, ignores the
arms' residuals of hundreds of pixels), which says nothing about speed; the staged start makes the comparison one of
solvers. The fitter also refines the betas and couples frames in time; the baselines do not, as the tools they
stand for do not either.

- :func:`scipy_least_squares`: ``scipy.optimize.least_squares`` (``method='lm'``, MINPACK's Levenberg-Marquardt)
  frame by frame, with the residual and its Jacobian (``jax.jacfwd``) jit-compiled once. ('trf', scipy's default,
  reached the same cost 13x slower here: its SVD of the 1364 x 172 Jacobian took 1.8 s on the loaded 2-core machine.)
- :func:`adam_fit`: gradient descent in the style of SMPLify-X / EasyMocap: Adam on the squared residuals summed over
  all frames, a fixed iteration budget, in one jit-compiled ``lax.scan``.
- :func:`optimistix_lm`: ``optimistix.least_squares`` with its ``LevenbergMarquardt``, vmapped over frames.
- :func:`independent_lm`: this project's :func:`smplx_jax.solvers.solve_sequence` vmapped over single frames (no
  temporal term), the like-for-like comparison with :func:`optimistix_lm`.

``PUBLISHED`` holds the reference points quoted in the project's issues (not re-measured here).
"""

from __future__ import annotations

import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import _common  # noqa: E402  (benchmarks/ is on sys.path: the scripts run from it)
from smplx_jax.evaluation import mpjpe
from smplx_jax._residuals import model_keypoints
from smplx_jax.solvers import solve_sequence

NUM_BODY_JOINTS_EVALUATED = 55
"""MPJPE is over the 55 kinematic joints (0..54), world coordinates, no alignment."""

ADAM_ITERATIONS = 500
"""Adam's budget: SMPLify-X runs 5 stages of up to 30 L-BFGS iterations (each up to 20 evaluations); EasyMocap's
multi-view SMPL fit runs a few stages of a few hundred optimiser iterations. 500 gradient steps is in that range."""
ADAM_LEARNING_RATE = 0.01
"""Adam step (about radians per iteration for poses, metres for translation), the usual PyTorch-fitter value."""
ADAM_BETAS = (0.9, 0.999)
ADAM_EPSILON = 1e-8

SCIPY_TOLERANCE = 1e-6
"""ftol, xtol and gtol of ``least_squares``: the residuals are float32, so scipy's 1e-8 defaults sit below their
rounding noise."""
SCIPY_MAX_EVALUATIONS = 200
"""Guard on residual evaluations per frame (scipy's default is 100 x the number of variables)."""

OPTIMISTIX_TOLERANCE = 1e-5
"""rtol and atol of optimistix's Levenberg-Marquardt (its test is per residual element)."""
OPTIMISTIX_MAX_STEPS = 256

PUBLISHED = (
    {"method": "seed method (published)", "seconds_per_frame": 0.59 * 60.0,
     "source": "0.59 min per frame, as quoted in issues 6 and 7; its own hardware"},
    {"method": "Zhang et al. 2021 (published)", "seconds_per_frame": 0.95 * 60.0,
     "source": "0.95 min per frame, as quoted in issue 7; its own hardware"},
    {"method": "SMPLify-X (published)", "seconds_per_frame": 60.0,
     "source": "about 1 min per image (Pavlakos et al. 2019), as quoted in issue 7; single image, its own hardware"},
)
"""Reference points printed as fixed rows: figures from the papers, not measured here."""


# --------------------------------------------------------------------------------------------------------------------
# Shared pieces


def staged_start(problem) -> tuple[np.ndarray, float]:
    """The fitter's staged start: (F, P_all) variables after its body-against-3D stage, and the seconds it took
    (its first call, so compile included)."""
    from smplx_jax._fit import _solve_windows

    config, dtype = problem.config, problem.model.dtype
    base = problem.base.copy()
    free = np.asarray(problem.free("body"))
    t0 = time.perf_counter()
    x, _, _ = _solve_windows(problem.frame_function("body"), base[:, free], jnp.zeros((0,), dtype), problem.data(base),
                             problem.constants(problem.betas), problem.smooth_weights("body"),
                             config.smooth_joints_weight, config, config.init_iterations)
    base[:, free] = x
    return base, time.perf_counter() - t0


def start(problem, base: np.ndarray | None = None) -> tuple[np.ndarray, Any, Any, jax.Array]:
    """(x0 (F, P) the full stage's free variables at ``base`` (default ``problem.base``), data, constants at the
    start betas, empty shared vector)."""
    base = problem.base if base is None else base
    free = np.asarray(problem.free("full"))
    dtype = problem.model.dtype
    return (np.asarray(base[:, free], np.float64), problem.data(base), problem.constants(problem.betas),
            jnp.zeros((0,), dtype))


def full_variables(problem, x: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
    """(F', P_all) per-frame variables: the problem's start with the full stage's free variables set to ``x``."""
    base = np.array(problem.base if frames is None else problem.base[frames])
    base[:, np.asarray(problem.free("full"))] = x
    return base


@jax.jit
def _joints(constants, params):
    return jax.vmap(lambda p: model_keypoints(constants, p)[1])(params)


def joints_of(problem, x: np.ndarray, betas: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
    """(F', 127, 3) model joints of free variables ``x`` (F', P) with shape ``betas``."""
    params = problem.params(full_variables(problem, x, frames), betas)
    return np.asarray(_joints(problem.constants(betas), params))


def body_mpjpe_mm(joints: np.ndarray, gt_joints: np.ndarray) -> float:
    """MPJPE (mm) over the 55 kinematic joints."""
    n = NUM_BODY_JOINTS_EVALUATED
    return 1000.0 * mpjpe(joints[:, :n], gt_joints[:, :n])


@functools.partial(jax.jit, static_argnames=("frame_fn",))
def _frame_costs(frame_fn, x, s, data, constants):
    residuals = jax.vmap(lambda x_f, d_f: frame_fn(x_f, s, d_f, constants)[0])(x, data)
    return jnp.sum(residuals**2, axis=-1)


def frame_costs(problem, x: np.ndarray, betas: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
    """(F',) per-frame objective (data + priors, no temporal term) at ``x`` with ``betas``: what the baselines
    minimise, evaluated the same way for every method."""
    dtype = problem.model.dtype
    data = problem.data()
    if frames is not None:
        data = jax.tree_util.tree_map(lambda a: a[frames], data)
    return np.asarray(_frame_costs(problem.frame_function("full"), jnp.asarray(x, dtype), jnp.zeros((0,), dtype), data,
                                   problem.constants(betas)))


def _slice(tree, frames):
    return jax.tree_util.tree_map(lambda a: a[frames], tree)


# --------------------------------------------------------------------------------------------------------------------
# (a) scipy.optimize.least_squares per frame


def scipy_least_squares(problem, frames: np.ndarray, *, base: np.ndarray | None = None,
                        tolerance: float = SCIPY_TOLERANCE,
                        max_evaluations: int = SCIPY_MAX_EVALUATIONS) -> dict[str, Any]:
    """MINPACK Levenberg-Marquardt (``least_squares(method='lm')``), one frame at a time, JAX residuals and
    forward-mode Jacobians.

    Returns {"x" (F', P), "compile_s" (first residual + Jacobian call), "seconds_per_frame" (solve time without the
    compile, per frame), "evaluations" (mean residual evaluations per frame), "success" (fraction of frames scipy
    reports converged)}.
    """
    from scipy.optimize import least_squares

    x0, data, constants, s = start(problem, base)
    frame_fn = problem.frame_function("full")
    dtype = problem.model.dtype

    def residual(x, d, c):
        return frame_fn(x, s, d, c)[0]

    residual_jit = jax.jit(residual)
    jacobian_jit = jax.jit(jax.jacfwd(residual))
    host = jax.tree_util.tree_map(np.asarray, data)
    t0 = time.perf_counter()
    first = _slice(host, int(frames[0]))
    jax.block_until_ready(residual_jit(jnp.asarray(x0[frames[0]], dtype), first, constants))
    jax.block_until_ready(jacobian_jit(jnp.asarray(x0[frames[0]], dtype), first, constants))
    compile_s = time.perf_counter() - t0

    out, evaluations, success = [], [], []
    t0 = time.perf_counter()
    for f in frames:
        d = _slice(host, int(f))
        solution = least_squares(
            lambda x: np.asarray(residual_jit(jnp.asarray(x, dtype), d, constants), np.float64),
            x0[f], jac=lambda x: np.asarray(jacobian_jit(jnp.asarray(x, dtype), d, constants), np.float64),
            method="lm", ftol=tolerance, xtol=tolerance, gtol=tolerance, max_nfev=max_evaluations)
        out.append(solution.x)
        evaluations.append(solution.nfev)
        success.append(solution.status > 0)
    elapsed = time.perf_counter() - t0
    return {"x": np.stack(out), "compile_s": compile_s, "seconds_per_frame": elapsed / len(frames),
            "evaluations": float(np.mean(evaluations)), "success": float(np.mean(success))}


# --------------------------------------------------------------------------------------------------------------------
# (b) Adam on the summed loss


@functools.partial(jax.jit, static_argnames=("frame_fn", "iterations"))
def _adam(frame_fn, x0, s, data, constants, learning_rate, *, iterations: int):
    b1, b2 = ADAM_BETAS

    def loss(x):
        residuals = jax.vmap(lambda x_f, d_f: frame_fn(x_f, s, d_f, constants)[0])(x, data)
        return jnp.sum(residuals**2)

    def step(state, _):
        x, m, v, t = state
        value, grad = jax.value_and_grad(loss)(x)
        t = t + 1
        m = b1 * m + (1 - b1) * grad
        v = b2 * v + (1 - b2) * grad**2
        m_hat = m / (1 - b1**t)
        v_hat = v / (1 - b2**t)
        x = x - learning_rate * m_hat / (jnp.sqrt(v_hat) + ADAM_EPSILON)
        return (x, m, v, t), value

    zeros = jnp.zeros_like(x0)
    (x, *_), history = jax.lax.scan(step, (x0, zeros, zeros, jnp.asarray(0, x0.dtype)), None, length=iterations)
    return x, history


def adam_fit(problem, frames: np.ndarray, *, base: np.ndarray | None = None, iterations: int = ADAM_ITERATIONS,
             learning_rate: float = ADAM_LEARNING_RATE) -> dict[str, Any]:
    """Adam on sum over frames of |r_f|^2, all frames at once (one vmapped loss, reverse-mode gradient).

    Returns {"x", "compile_s" (first call minus the second), "seconds_per_frame" (second call / F'),
    "iterations", "loss_history" (first and last)}.
    """
    x0, data, constants, s = start(problem, base)
    dtype = problem.model.dtype
    args = (problem.frame_function("full"), jnp.asarray(x0[frames], dtype), s, _slice(data, frames), constants,
            jnp.asarray(learning_rate, dtype))
    timing = _common.time_call(lambda: _adam(*args, iterations=iterations), repeats=1)
    first, steady, (x, history) = timing["first_s"], timing["median_s"], timing["result"]
    history = np.asarray(history)
    return {"x": np.asarray(x, np.float64), "compile_s": max(first - steady, 0.0),
            "seconds_per_frame": steady / len(frames), "iterations": iterations,
            "loss_first_last": [float(history[0]), float(history[-1])]}


# --------------------------------------------------------------------------------------------------------------------
# (c) optimistix's Levenberg-Marquardt, vmapped per frame


@functools.partial(jax.jit, static_argnames=("frame_fn", "tolerance", "max_steps"))
def _optimistix(frame_fn, x0, s, data, constants, *, tolerance: float, max_steps: int):
    import optimistix as optx

    solver = optx.LevenbergMarquardt(rtol=tolerance, atol=tolerance)

    def one(x, d):
        solution = optx.least_squares(lambda z, args: frame_fn(z, s, args, constants)[0], solver, x, args=d,
                                      max_steps=max_steps, throw=False)
        return solution.value, solution.result == optx.RESULTS.successful, solution.stats["num_steps"]

    return jax.vmap(one)(x0, data)


def optimistix_lm(problem, frames: np.ndarray, *, base: np.ndarray | None = None,
                  tolerance: float = OPTIMISTIX_TOLERANCE, max_steps: int = OPTIMISTIX_MAX_STEPS) -> dict[str, Any]:
    """``optx.least_squares(LevenbergMarquardt(rtol, atol))`` (default linear solver: QR) inside ``jax.vmap`` over
    frames: a vmapped while loop, so every frame runs as many steps as the slowest.

    Returns {"x", "compile_s", "seconds_per_frame", "steps" (per frame), "success" (fraction)}.
    """
    x0, data, constants, s = start(problem, base)
    dtype = problem.model.dtype
    args = (problem.frame_function("full"), jnp.asarray(x0[frames], dtype), s, _slice(data, frames), constants)
    timing = _common.time_call(lambda: _optimistix(*args, tolerance=tolerance, max_steps=max_steps), repeats=1)
    first, steady, (x, ok, steps) = timing["first_s"], timing["median_s"], timing["result"]
    return {"x": np.asarray(x, np.float64), "compile_s": max(first - steady, 0.0),
            "seconds_per_frame": steady / len(frames), "steps": np.asarray(steps).tolist(),
            "success": float(np.mean(np.asarray(ok)))}


# --------------------------------------------------------------------------------------------------------------------
# (d) this project's LM on independent frames


@functools.partial(jax.jit, static_argnames=("frame_fn", "iterations"))
def _independent(frame_fn, x0, s, data, constants, *, iterations: int):
    zeros = jnp.zeros((x0.shape[-1],), x0.dtype)

    def one(x, d):
        x_out, _, stats = solve_sequence(frame_fn, x[None], s, jax.tree_util.tree_map(lambda a: a[None], d),
                                         constants, zeros, 0.0, iterations=iterations, cg_iterations=1)
        return x_out[0], stats.cost

    return jax.vmap(one)(x0, data)


def independent_lm(problem, frames: np.ndarray, *, base: np.ndarray | None = None,
                   iterations: int | None = None) -> dict[str, Any]:
    """:func:`smplx_jax.solvers.solve_sequence` on one frame at a time (vmapped; no temporal term, betas fixed):
    a fixed number of LM iterations, forward-mode Jacobians, Marquardt damping, exact per-frame Cholesky step."""
    iterations = problem.config.iterations if iterations is None else iterations
    x0, data, constants, s = start(problem, base)
    dtype = problem.model.dtype
    args = (problem.frame_function("full"), jnp.asarray(x0[frames], dtype), s, _slice(data, frames), constants)
    timing = _common.time_call(lambda: _independent(*args, iterations=iterations), repeats=1)
    first, steady, (x, _) = timing["first_s"], timing["median_s"], timing["result"]
    return {"x": np.asarray(x, np.float64), "compile_s": max(first - steady, 0.0),
            "seconds_per_frame": steady / len(frames), "iterations": iterations}
