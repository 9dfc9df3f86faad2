"""Baselines for the fit-speed benchmark, all on the same :class:`smplx_jax.FitProblem` as the fitter.

Every baseline minimises the per-frame part of the fitter's objective: the joint stage's frame function
(``problem.frame_function(problem.stage("joint"))``: robust reprojection of body, hand and face keypoints in every
view, L1 + L2 pose priors, the shape prior), 0.5 |r|^2 per frame, with the betas fixed at the problem's start
(``problem.betas``, from bone lengths) and no temporal term. Its rows are already in IRLS form (sqrt(w rho') e with
rho' under ``stop_gradient``, plus constant rows), so the gradient is the robust cost's and a Gauss-Newton model from
autodiff Jacobians is the fitter's majoriser. The start is either ``problem.base`` (global placement from the torso,
every other variable zero: a T-pose) or, by default, the fitter's own staged start (:func:`staged_start`: the start
stage, body against the triangulated skeleton, run like ``fit`` runs it): the state the joint stage starts from. From
the T-pose every per-frame method stays about 1 m off (the Cauchy loss, sigma 10 px, ignores the arms' residuals of
hundreds of pixels), which says nothing about speed; the staged start makes the comparison one of solvers. The
fitter also refines the betas and couples frames in time; the baselines do not, as the tools they stand for do not
either.

- :func:`scipy_least_squares`: ``scipy.optimize.least_squares`` (``method='lm'``, MINPACK's Levenberg-Marquardt)
  frame by frame, with the residual and its Jacobian (``jax.jacfwd``) jit-compiled once. ('trf', scipy's default,
  reached the same cost 13x slower here: its SVD of the Jacobian took 1.8 s per call on the loaded 2-core machine.)
- :func:`adam_fit`: gradient descent in the style of SMPLify-X / EasyMocap: Adam on the objective summed over all
  frames, a fixed iteration budget, in one jit-compiled ``lax.scan``.
- :func:`optimistix_lm`: ``optimistix.least_squares`` with its ``LevenbergMarquardt`` at its best settings here
  (normal equations by Cholesky, ``lineax.Normal(lineax.Cholesky())``, rather than the default QR), vmapped over
  frames.
- :func:`independent_lm`: this project's :func:`smplx_jax.solvers.solve_sequence` vmapped over single frames (no
  temporal term, betas fixed), the like-for-like comparison with :func:`optimistix_lm`.

Costs: :func:`frame_costs` evaluates every method's result with the same function (the joint stage's frame function
at the given betas), so the reached objectives compare directly. ``PUBLISHED`` holds the reference points quoted in
the project's issues (not re-measured here).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import _common  # noqa: E402  (benchmarks/ is on sys.path: the scripts run from it)
from smplx_jax.evaluation import mpjpe
from smplx_jax.fitting import posed_keypoints
from smplx_jax.fitting import run_stage, solve_settings
from smplx_jax.solvers import SequenceProblem, SequenceVariables, solve_sequence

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
"""rtol and atol of optimistix's Levenberg-Marquardt (its test is per residual element, max norm)."""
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


@dataclasses.dataclass(frozen=True)
class FrameObjective:
    """The joint stage's per-frame objective over some frames, betas fixed: what every baseline minimises.

    ``sequence.frame.residuals(x_f, s, data_f, constants)`` gives the rows; their 0.5 |.|^2 is the frame's cost.
    """

    sequence: SequenceProblem
    """The joint stage's problem over the chosen frames (its smoothing is not used)."""
    x0: np.ndarray
    """(F', P) start of the free variables."""
    shared: jax.Array
    """(S,) the frame function's shared variables, held constant: the betas when the joint stage solves them (S = B),
    else empty (the betas then sit in the constants)."""
    frames: np.ndarray
    """(F',) the chosen frames."""
    free: np.ndarray
    """(P,) positions of the free variables in the per-frame vector (N,)."""
    base: np.ndarray
    """(F, N) every frame's vector at the start (the fixed fields keep these values)."""


def joint_stage(problem):
    return problem.stage("joint")


def shared_of(problem, betas: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
    """The shared vector the joint stage's functions take: the betas, then the landmark offsets (L, 3) when the fit
    learns them (the problem's start offsets by default: the baselines hold them there, as they hold the betas)."""
    if not problem.solve_offsets:
        return np.asarray(betas)
    return np.concatenate([np.asarray(betas), np.ravel(problem.offsets if offsets is None else offsets)])


def objective(problem, base: np.ndarray, betas: np.ndarray, frames: np.ndarray | None = None,
              offsets: np.ndarray | None = None) -> FrameObjective:
    """The joint stage's per-frame objective at per-frame vectors ``base`` (F, N, every frame of the problem), over
    ``frames`` (default all), with the betas fixed at ``betas`` (and the landmark offsets at ``offsets``, see
    :func:`shared_of`)."""
    stage = joint_stage(problem)
    frames = np.arange(problem.num_frames) if frames is None else np.asarray(frames)
    shared = shared_of(problem, betas, offsets)
    sequence = problem.sequence_problem(stage, base, shared, frames)
    start = problem.start(stage, base, shared, frames)
    return FrameObjective(sequence=sequence, x0=np.asarray(start.frames, np.float64), shared=start.shared,
                          frames=frames, free=np.asarray(stage.free(problem.layout)), base=np.asarray(base))


def flat_rows(frame_fn, x, s, data_f, constants):
    """One frame's residual rows as one vector (the frame function gives a pytree of them)."""
    rows, _ = frame_fn.residuals(x, s, data_f, constants)
    return jnp.concatenate([jnp.ravel(leaf) for leaf in jax.tree_util.tree_leaves(rows)])


def staged_start(problem) -> tuple[np.ndarray, float]:
    """The fitter's staged start: (F, N) per-frame vectors after its start stage (``run_stage`` as ``fit`` runs it),
    and the seconds it took (its first call, so compile included)."""
    t0 = time.perf_counter()
    base, _, _ = run_stage(problem, problem.stage("start"), problem.base.copy(), problem.betas)
    return base, time.perf_counter() - t0


def full_variables(goal: FrameObjective, x: np.ndarray) -> np.ndarray:
    """(F, N) per-frame vectors: the objective's start with the free variables of its frames set to ``x`` (F', P)."""
    base = np.array(goal.base)
    base[np.ix_(goal.frames, goal.free)] = x
    return base


def joints_of(problem, base: np.ndarray, betas: np.ndarray) -> np.ndarray:
    """(F', 127, 3) model joints of per-frame vectors ``base`` (F', N, any frames) with shape ``betas``."""
    constants = problem.constants(joint_stage(problem), shared_of(problem, betas))
    dtype = problem.model.dtype
    _, joints = posed_keypoints(constants["frame"], problem.layout, jnp.asarray(base, dtype),
                                jnp.asarray(betas, dtype))
    return np.asarray(joints)


def body_mpjpe_mm(joints: np.ndarray, gt_joints: np.ndarray) -> float:
    """MPJPE (mm) over the 55 kinematic joints."""
    n = NUM_BODY_JOINTS_EVALUATED
    return 1000.0 * mpjpe(joints[:, :n], gt_joints[:, :n])


@functools.partial(jax.jit, static_argnames=("frame_fn",))
def _frame_costs(frame_fn, x, s, data, constants):
    rows = jax.vmap(lambda x_f, d_f: flat_rows(frame_fn, x_f, s, d_f, constants))(x, data)
    return 0.5 * jnp.sum(rows**2, axis=-1)


def frame_costs(problem, base: np.ndarray, betas: np.ndarray, frames: np.ndarray | None = None,
                offsets: np.ndarray | None = None) -> np.ndarray:
    """(F',) per-frame objective 0.5 |r_f|^2 (the joint stage's frame function: data + priors, no temporal term) of
    ``frames`` (default all) at per-frame vectors ``base`` (F, N) with ``betas``: what the baselines minimise,
    evaluated the same way for every method."""
    goal = objective(problem, base, betas, frames, offsets)
    dtype = problem.model.dtype
    return np.asarray(_frame_costs(goal.sequence.frame, jnp.asarray(goal.x0, dtype), goal.shared,
                                   goal.sequence.data, goal.sequence.constants))


def _slice(tree, frame):
    return jax.tree_util.tree_map(lambda a: a[frame], tree)


def _with_base(goal: FrameObjective, out: dict[str, Any]) -> dict[str, Any]:
    """A baseline's output with "base" added: (F, N), its frames solved, the others at the start."""
    return {**out, "base": full_variables(goal, out["x"])}


# --------------------------------------------------------------------------------------------------------------------
# (a) scipy.optimize.least_squares per frame


def scipy_least_squares(problem, frames: np.ndarray, base: np.ndarray, *, tolerance: float = SCIPY_TOLERANCE,
                        max_evaluations: int = SCIPY_MAX_EVALUATIONS) -> dict[str, Any]:
    """MINPACK Levenberg-Marquardt (``least_squares(method='lm')``), one frame at a time, JAX residuals and
    forward-mode Jacobians.

    Returns {"x" (F', P), "base" (F', N), "compile_s" (first residual + Jacobian call), "seconds_per_frame" (solve
    time without the compile, per frame), "evaluations" (mean residual evaluations per frame), "success" (fraction of
    frames scipy reports converged)}.
    """
    from scipy.optimize import least_squares

    goal = objective(problem, base, problem.betas, frames)
    frame_fn, constants, s = goal.sequence.frame, goal.sequence.constants, goal.shared
    dtype = problem.model.dtype

    def residual(x, d):
        return flat_rows(frame_fn, x, s, d, constants)

    residual_jit = jax.jit(residual)
    jacobian_jit = jax.jit(jax.jacfwd(residual))
    host = jax.tree_util.tree_map(np.asarray, goal.sequence.data)
    t0 = time.perf_counter()
    first = _slice(host, 0)
    jax.block_until_ready(residual_jit(jnp.asarray(goal.x0[0], dtype), first))
    jax.block_until_ready(jacobian_jit(jnp.asarray(goal.x0[0], dtype), first))
    compile_s = time.perf_counter() - t0

    out, evaluations, success = [], [], []
    t0 = time.perf_counter()
    for f in range(len(goal.x0)):
        d = _slice(host, f)
        solution = least_squares(
            lambda x, d=d: np.asarray(residual_jit(jnp.asarray(x, dtype), d), np.float64),
            goal.x0[f], jac=lambda x, d=d: np.asarray(jacobian_jit(jnp.asarray(x, dtype), d), np.float64),
            method="lm", ftol=tolerance, xtol=tolerance, gtol=tolerance, max_nfev=max_evaluations)
        out.append(solution.x)
        evaluations.append(solution.nfev)
        success.append(solution.status > 0)
    elapsed = time.perf_counter() - t0
    return _with_base(goal, {
        "x": np.stack(out), "compile_s": compile_s, "seconds_per_frame": elapsed / len(frames),
        "evaluations": float(np.mean(evaluations)), "success": float(np.mean(success))})


# --------------------------------------------------------------------------------------------------------------------
# (b) Adam on the summed objective


@functools.partial(jax.jit, static_argnames=("frame_fn", "iterations"))
def _adam(frame_fn, x0, s, data, constants, learning_rate, *, iterations: int):
    b1, b2 = ADAM_BETAS

    def loss(x):
        rows = jax.vmap(lambda x_f, d_f: flat_rows(frame_fn, x_f, s, d_f, constants))(x, data)
        return 0.5 * jnp.sum(rows**2)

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


def adam_fit(problem, frames: np.ndarray, base: np.ndarray, *, iterations: int = ADAM_ITERATIONS,
             learning_rate: float = ADAM_LEARNING_RATE) -> dict[str, Any]:
    """Adam on sum over frames of 0.5 |r_f|^2, all frames at once (one vmapped loss, reverse-mode gradient).

    Returns {"x", "base", "compile_s" (first call minus the second), "seconds_per_frame" (second call / F'),
    "iterations", "loss_first_last"}.
    """
    goal = objective(problem, base, problem.betas, frames)
    dtype = problem.model.dtype
    args = (goal.sequence.frame, jnp.asarray(goal.x0, dtype), goal.shared, goal.sequence.data,
            goal.sequence.constants, jnp.asarray(learning_rate, dtype))
    timing = _common.time_call(lambda: _adam(*args, iterations=iterations), repeats=1)
    first, steady, (x, history) = timing["first_s"], timing["median_s"], timing["result"]
    history = np.asarray(history)
    return _with_base(goal, {
        "x": np.asarray(x, np.float64), "compile_s": max(first - steady, 0.0),
        "seconds_per_frame": steady / len(frames), "iterations": iterations,
        "loss_first_last": [float(history[0]), float(history[-1])]})


# --------------------------------------------------------------------------------------------------------------------
# (c) optimistix's Levenberg-Marquardt, vmapped per frame


@functools.partial(jax.jit, static_argnames=("frame_fn", "tolerance", "max_steps"))
def _optimistix(frame_fn, x0, s, data, constants, *, tolerance: float, max_steps: int):
    import lineax as lx
    import optimistix as optx

    solver = optx.LevenbergMarquardt(rtol=tolerance, atol=tolerance, linear_solver=lx.Normal(lx.Cholesky()))

    def one(x, d):
        solution = optx.least_squares(lambda z, args: frame_fn.residuals(z, s, args, constants)[0], solver, x,
                                      args=d, max_steps=max_steps, throw=False)
        return solution.value, solution.result == optx.RESULTS.successful, solution.stats["num_steps"]

    return jax.vmap(one)(x0, data)


def optimistix_lm(problem, frames: np.ndarray, base: np.ndarray, *, tolerance: float = OPTIMISTIX_TOLERANCE,
                  max_steps: int = OPTIMISTIX_MAX_STEPS) -> dict[str, Any]:
    """``optx.least_squares(LevenbergMarquardt(rtol, atol, linear_solver=lx.Normal(lx.Cholesky())))`` on the frame
    function's residual pytree, inside ``jax.vmap`` over frames: a vmapped while loop, so every frame runs as many
    steps as the slowest.

    Returns {"x", "base", "compile_s", "seconds_per_frame", "steps" (per frame), "success" (fraction)}.
    """
    goal = objective(problem, base, problem.betas, frames)
    dtype = problem.model.dtype
    args = (goal.sequence.frame, jnp.asarray(goal.x0, dtype), goal.shared, goal.sequence.data,
            goal.sequence.constants)
    timing = _common.time_call(lambda: _optimistix(*args, tolerance=tolerance, max_steps=max_steps), repeats=1)
    first, steady, (x, ok, steps) = timing["first_s"], timing["median_s"], timing["result"]
    return _with_base(goal, {
        "x": np.asarray(x, np.float64), "compile_s": max(first - steady, 0.0),
        "seconds_per_frame": steady / len(frames), "steps": np.asarray(steps).tolist(),
        "success": float(np.mean(np.asarray(ok)))})


# --------------------------------------------------------------------------------------------------------------------
# (d) this project's LM on independent frames


def fixed_shape_stage(problem):
    """The joint stage with the betas held fixed: no shared variables and no shape prior (its rows are constant when
    the betas are), as ``run_stage`` itself does after solving the shape of a long sequence on a sample."""
    stage = joint_stage(problem)
    return stage.with_fixed_shape()


@functools.partial(jax.jit, static_argnames=("settings_",))
def _independent(sequence: SequenceProblem, x0, *, settings_):
    def one(x, d):
        single = SequenceProblem(frame=sequence.frame, data=jax.tree_util.tree_map(lambda a: a[None], d),
                                 constants=sequence.constants, smoothing=sequence.smoothing)
        y, stats = solve_sequence(single, SequenceVariables(x[None], jnp.zeros((0,), x.dtype)), settings_)
        return y.frames[0], stats.steps

    return jax.vmap(one)(x0, sequence.data)


def independent_lm(problem, frames: np.ndarray, base: np.ndarray) -> dict[str, Any]:
    """:func:`smplx_jax.solvers.solve_sequence` on one frame at a time (vmapped; no temporal term, betas fixed),
    with the joint stage's settings (``fitting.solve_settings``): its step budget and tolerances, analytic
    Jacobians, Marquardt damping and Nielsen's rule, the exact per-frame Cholesky step.

    Minimises the joint stage's frame function without the shape prior (:func:`fixed_shape_stage`), whose rows are
    constant with the betas fixed; its result is scored with :func:`frame_costs` like every other method.
    """
    stage = fixed_shape_stage(problem)
    dtype = problem.model.dtype
    sequence = problem.sequence_problem(stage, base, shared_of(problem, problem.betas), np.asarray(frames))
    x0 = problem.start(stage, base, shared_of(problem, problem.betas), np.asarray(frames)).frames
    solve = solve_settings(problem, stage, cg_iterations=1)
    timing = _common.time_call(lambda: _independent(sequence, jnp.asarray(x0, dtype), settings_=solve), repeats=1)
    first, steady, (x, steps) = timing["first_s"], timing["median_s"], timing["result"]
    goal = objective(problem, base, problem.betas, frames)
    return _with_base(goal, {
        "x": np.asarray(x, np.float64), "compile_s": max(first - steady, 0.0),
        "seconds_per_frame": steady / len(frames), "iterations": stage.iterations,
        "steps": np.asarray(steps).tolist()})
