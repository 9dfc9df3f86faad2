"""Levenberg-Marquardt for whole sequences: per-frame variables coupled by temporal smoothness, plus shared variables.

The problem: frames f = 0..F-1 with variables x_f (P,) and one shared vector s (S,) (the body shape). The cost is

    C = sum_f |r_f(x_f, s)|^2                                  (per-frame residuals: data, priors)
      + sum_f |a * (x_{f-1} - 2 x_f + x_{f+1})|^2              (second differences of the variables)
      + sum_f |b * (g_{f-1} - 2 g_f + g_{f+1})|^2              (second differences of features, e.g. joints)

with g_f = g(x_f, s) computed by the same per-frame function. Each step linearises every frame at once (vmapped
forward-mode Jacobians: frames are independent, so P + S JVPs serve the whole sequence), then solves the damped
normal equations (H + lambda D) d = -grad for all frames and the shared vector together with conjugate gradients,
preconditioned by the exact per-frame blocks and their coupling to the shared variables (batched Cholesky,
then a Schur complement on the shared variables). H is never formed across frames:
the temporal terms are applied as second-difference operators along the frame axis. With no temporal terms that
preconditioner is the exact system, and one CG iteration is the exact step.

Damping is Marquardt's lambda * diag(H) (scale-free), updated by Nielsen's rule from the ratio of actual to
predicted decrease; a step that does not decrease the cost is rejected.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

FrameFunction = Callable[[Array, Array, Any, Any], tuple[Array, Array]]
"""(x_f (P,), s (S,), data_f, constants) -> (residuals (R,), features (G,)); constants are shared by all frames."""

MIN_DIAGONAL = 1e-6
"""Floor of the damping diagonal relative to its mean, so that variables with no data stay well posed."""


class SolverStats(NamedTuple):
    """What the solver did."""

    cost: Array
    """Final cost (sum of squared residuals, including temporal terms)."""
    initial_cost: Array
    iterations: Array
    """Iterations run (accepted and rejected steps)."""
    accepted: Array
    """Accepted steps."""
    cost_history: Array
    """Cost after each iteration, (iterations,)."""


def second_difference(y: Float[Array, "F ..."]) -> Float[Array, "F-2 ..."]:
    """D2 y: y_{f-1} - 2 y_f + y_{f+1} for the interior frames."""
    return y[:-2] - 2.0 * y[1:-1] + y[2:]


def second_difference_transpose(z: Float[Array, "F-2 ..."]) -> Float[Array, "F ..."]:
    """D2^T z, the adjoint of :func:`second_difference`."""
    pad = jnp.zeros((2,) + z.shape[1:], z.dtype)
    return jnp.concatenate([z, pad]) - 2.0 * jnp.concatenate([pad[:1], z, pad[:1]]) + jnp.concatenate([pad, z])


def _second_difference_gram_diagonal(num_frames: int, dtype) -> Float[Array, "F"]:
    """Diagonal of D2^T D2: the sum of squared coefficients (1, -2, 1) that touch each frame."""
    ones = jnp.ones((num_frames - 2,), dtype)
    zero = jnp.zeros((1,), dtype)
    return (jnp.concatenate([ones, zero, zero]) + 4.0 * jnp.concatenate([zero, ones, zero])
            + jnp.concatenate([zero, zero, ones]))


class _Linearisation(NamedTuple):
    r: Array  # (F, R)
    g: Array  # (F, G)
    jx: Array  # (F, R, P)
    js: Array  # (F, R, S)
    gx: Array  # (F, G, P)
    gs: Array  # (F, G, S)
    h_diag: Array  # (F, P) diagonal Gauss-Newton terms (elementwise residuals such as priors)
    g_diag: Array  # (F, P)
    hs_diag: Array  # (F, S)
    gs_diag: Array  # (F, S)


def linearize_by_autodiff(frame_fn: FrameFunction, x_f: Float[Array, "P"], s: Float[Array, "S"], data_f: Any,
                          constants: Any) -> tuple[Array, ...]:
    """One frame's residuals, features and their Jacobians by forward-mode automatic differentiation (P + S JVPs),
    in the order of a frame function's own ``linearize`` (the prior diagonals are zero: priors are rows of r)."""
    num_p = x_f.shape[-1]

    def stacked(z):
        return frame_fn(z[:num_p], z[num_p:], data_f, constants)

    z = jnp.concatenate([x_f, s])
    (r, g), pushforward = jax.linearize(stacked, z)
    jr, jg = jax.vmap(pushforward, in_axes=1, out_axes=-1)(jnp.eye(z.shape[0], dtype=z.dtype))
    zeros_x, zeros_s = jnp.zeros_like(x_f), jnp.zeros_like(s)
    return r, g, jr[:, :num_p], jr[:, num_p:], jg[:, :num_p], jg[:, num_p:], zeros_x, zeros_x, zeros_s, zeros_s


def _linearise(frame_fn: FrameFunction, x, s, data, constants) -> _Linearisation:
    """Residuals and Jacobians of every frame: the function's own ``linearize`` when it has one (analytic
    derivatives, or residuals in another form such as IRLS), else :func:`linearize_by_autodiff`."""
    if hasattr(frame_fn, "linearize"):
        one = lambda x_f, d_f: frame_fn.linearize(x_f, s, d_f, constants)  # noqa: E731
    else:
        one = lambda x_f, d_f: linearize_by_autodiff(frame_fn, x_f, s, d_f, constants)  # noqa: E731
    return _Linearisation(*jax.vmap(one)(x, data))


def _cost(frame_fn: FrameFunction, x, s, data, constants, pose_weight, feature_weight):
    r, g = jax.vmap(lambda x_f, d_f: frame_fn(x_f, s, d_f, constants))(x, data)
    total = jnp.sum(r**2)
    if x.shape[0] >= 3:
        total = total + jnp.sum(pose_weight[None, :] * second_difference(x) ** 2)
        total = total + feature_weight * jnp.sum(second_difference(g) ** 2)
    return total


def _solve_step(lin: _Linearisation, x, pose_weight, feature_weight, damping, cg_iterations):
    """Solve (H + damping * D) d = -grad by block-Jacobi preconditioned CG; returns d_x, d_s, predicted decrease."""
    num_frames = x.shape[0]
    coupled = num_frames >= 3
    jx, js, gx, gs = lin.jx, lin.js, lin.gx, lin.gs
    # Per-frame Gauss-Newton blocks. a: (F,P,P), b: (F,P,S), c: (S,S)
    a = jnp.einsum("frp,frq->fpq", jx, jx) + jax.vmap(jnp.diag)(lin.h_diag)
    b = jnp.einsum("frp,frs->fps", jx, js)
    c = jnp.einsum("frs,frt->st", js, js) + jnp.diag(jnp.sum(lin.hs_diag, axis=0))
    grad_x = jnp.einsum("frp,fr->fp", jx, lin.r) + lin.g_diag
    grad_s = jnp.einsum("frs,fr->s", js, lin.r) + jnp.sum(lin.gs_diag, axis=0)
    # Diagonal weight of the temporal terms on each frame: D2^T D2 has 1, 5, 6, ..., 6, 5, 1 on its diagonal.
    if coupled:
        diag_count = _second_difference_gram_diagonal(num_frames, x.dtype)
        smooth_g = feature_weight * second_difference_transpose(second_difference(lin.g))
        grad_x = grad_x + pose_weight[None, :] * second_difference_transpose(second_difference(x))
        grad_x = grad_x + jnp.einsum("fgp,fg->fp", gx, smooth_g)
        grad_s = grad_s + jnp.einsum("fgs,fg->s", gs, smooth_g)
        block_x = a + feature_weight * diag_count[:, None, None] * jnp.einsum("fgp,fgq->fpq", gx, gx)
        block_x = block_x + jax.vmap(jnp.diag)(diag_count[:, None] * pose_weight[None, :])
        block_s = c + feature_weight * jnp.einsum("f,fgs,fgt->st", diag_count, gs, gs)
    else:
        block_x, block_s = a, c

    diag_x = jnp.diagonal(block_x, axis1=-2, axis2=-1)
    diag_s = jnp.diagonal(block_s)
    floor = MIN_DIAGONAL * (jnp.mean(diag_x) + 1e-12)
    damp_x = damping * jnp.maximum(diag_x, floor)
    damp_s = damping * jnp.maximum(diag_s, floor)

    def matvec(vx, vs):
        hx = jnp.einsum("fpq,fq->fp", a, vx) + jnp.einsum("fps,s->fp", b, vs) + damp_x * vx
        hs = jnp.einsum("fps,fp->s", b, vx) + c @ vs + damp_s * vs
        if coupled:
            hx = hx + pose_weight[None, :] * second_difference_transpose(second_difference(vx))
            dg = jnp.einsum("fgp,fp->fg", gx, vx) + jnp.einsum("fgs,s->fg", gs, vs)
            q = feature_weight * second_difference_transpose(second_difference(dg))
            hx = hx + jnp.einsum("fgp,fg->fp", gx, q)
            hs = hs + jnp.einsum("fgs,fg->s", gs, q)
        return hx, hs

    # Preconditioner: the exact inverse of the arrowhead part (per-frame blocks, their coupling to the shared
    # variables, the shared block), by eliminating the frames first (Schur complement on the shared variables).
    # Without temporal terms this is the exact system, so one CG iteration solves it.
    # The frame blocks are inverted explicitly (Cholesky, then its solve with the identity), once per step: CG then
    # applies them as batched matrix products, which XLA's CPU backend runs far faster than triangular solves.
    chol_x = jnp.linalg.cholesky(block_x + jax.vmap(jnp.diag)(damp_x))
    eye = jnp.eye(chol_x.shape[-1], dtype=chol_x.dtype)
    inverse_x = jax.vmap(lambda l: jax.scipy.linalg.cho_solve((l, True), eye))(chol_x)
    inverse_x = 0.5 * (inverse_x + jnp.swapaxes(inverse_x, -1, -2))
    num_s = block_s.shape[0]
    if num_s:
        w_shared = inverse_x @ b  # (F, P, S): (A_f + D)^-1 B_f
        schur = block_s + jnp.diag(damp_s) - jnp.einsum("fps,fpt->st", b, w_shared)
        chol_s = jnp.linalg.cholesky(schur)

    def precondition(rx, rs):
        wx = jnp.einsum("fpq,fq->fp", inverse_x, rx)
        if not num_s:
            return wx, rs
        zs = jax.scipy.linalg.cho_solve((chol_s, True), rs - jnp.einsum("fps,fp->s", b, wx))
        return wx - jnp.einsum("fps,s->fp", w_shared, zs), zs

    def dot(ux, us, vx, vs):
        return jnp.sum(ux * vx) + jnp.sum(us * vs)

    # PCG on H d = -grad, starting at d = 0.
    rx, rs = -grad_x, -grad_s
    zx, zs = precondition(rx, rs)
    px, ps = zx, zs
    rz = dot(rx, rs, zx, zs)
    dx, ds = jnp.zeros_like(rx), jnp.zeros_like(rs)

    def body(_, state):
        dx, ds, rx, rs, px, ps, rz = state
        hx, hs = matvec(px, ps)
        denom = dot(px, ps, hx, hs)
        alpha = jnp.where(denom > 0, rz / jnp.where(denom > 0, denom, 1.0), 0.0)
        dx, ds = dx + alpha * px, ds + alpha * ps
        rx, rs = rx - alpha * hx, rs - alpha * hs
        zx, zs = precondition(rx, rs)
        rz_new = dot(rx, rs, zx, zs)
        beta = jnp.where(rz > 0, rz_new / jnp.where(rz > 0, rz, 1.0), 0.0)
        return dx, ds, rx, rs, zx + beta * px, zs + beta * ps, rz_new

    iterations = cg_iterations if coupled else 1
    dx, ds, *_ = jax.lax.fori_loop(0, iterations, body, (dx, ds, rx, rs, px, ps, rz))
    # Predicted decrease of the Gauss-Newton model: -2 g.d - d.H d (H without damping).
    hx, hs = matvec(dx, ds)
    hx, hs = hx - damp_x * dx, hs - damp_s * ds
    predicted = -2.0 * dot(grad_x, grad_s, dx, ds) - dot(dx, ds, hx, hs)
    return dx, ds, predicted


@functools.partial(jax.jit, static_argnames=("frame_fn", "iterations", "cg_iterations"))
def solve_sequence(
    frame_fn: FrameFunction,
    x0: Float[Array, "F P"],
    s0: Float[Array, "S"],
    data: Any,
    constants: Any,
    pose_weight: Float[Array, "P"],
    feature_weight: float,
    *,
    iterations: int = 10,
    cg_iterations: int = 40,
    initial_damping: float = 1e-3,
) -> tuple[Array, Array, SolverStats]:
    """Minimise the sequence cost (module docstring) from (x0, s0).

    Args:
        frame_fn: per-frame residuals and features; must be a hashable static function (e.g. a module-level
            function or a `functools.partial` of one with hashable arguments, or an equinox Module).
        x0: per-frame variables (F, P).
        s0: shared variables (S,) (may be empty).
        data: per-frame data, a pytree with a leading F axis.
        constants: data shared by all frames (a pytree: the model, the cameras).
        pose_weight: squared weights a^2 of the second differences of each variable (P,).
        feature_weight: squared weight b^2 of the second differences of the features.
        iterations: Levenberg-Marquardt iterations (fixed count: jit-friendly, predictable time).
        cg_iterations: conjugate-gradient iterations per step when frames are coupled.
    Returns:
        (x, s, stats).
    """
    pose_weight = jnp.asarray(pose_weight, x0.dtype)
    feature_weight = jnp.asarray(feature_weight, x0.dtype)
    cost0 = _cost(frame_fn, x0, s0, data, constants, pose_weight, feature_weight)

    def step(carry, _):
        x, s, cost, damping, nu, accepted = carry
        lin = _linearise(frame_fn, x, s, data, constants)
        dx, ds, predicted = _solve_step(lin, x, pose_weight, feature_weight, damping, cg_iterations)
        x_new, s_new = x + dx, s + ds
        cost_new = _cost(frame_fn, x_new, s_new, data, constants, pose_weight, feature_weight)
        cost_new = jnp.where(jnp.isfinite(cost_new), cost_new, jnp.inf)
        rho = (cost - cost_new) / jnp.maximum(predicted, 1e-30)
        ok = (cost_new < cost) & (predicted > 0)
        factor = jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        damping = jnp.where(ok, damping * factor, damping * nu)
        nu = jnp.where(ok, 2.0, nu * 2.0)
        damping = jnp.clip(damping, 1e-9, 1e9)
        x = jnp.where(ok, x_new, x)
        s = jnp.where(ok, s_new, s)
        cost = jnp.where(ok, cost_new, cost)
        return (x, s, cost, damping, nu, accepted + ok.astype(jnp.int32)), cost

    init = (x0, s0, cost0, jnp.asarray(initial_damping, x0.dtype), jnp.asarray(2.0, x0.dtype), jnp.asarray(0))
    (x, s, cost, _, _, accepted), history = jax.lax.scan(step, init, None, length=iterations)
    stats = SolverStats(cost=cost, initial_cost=cost0, iterations=jnp.asarray(iterations), accepted=accepted,
                        cost_history=history)
    return x, s, stats


@functools.partial(jax.jit, static_argnames=("frame_fn",))
def sequence_cost(frame_fn: FrameFunction, x: Float[Array, "F P"], s: Float[Array, "S"], data: Any, constants: Any,
                  pose_weight: Float[Array, "P"], feature_weight: float) -> Array:
    """The cost that :func:`solve_sequence` minimises, at (x, s): for baselines and checks on the same objective."""
    return _cost(frame_fn, x, s, data, constants, jnp.asarray(pose_weight, x.dtype), jnp.asarray(feature_weight, x.dtype))
