"""The structured Gauss-Newton system of a sequence and its damped solve.

H = J^T J of the sequence cost (see :mod:`smplx_jax.solvers._problem`) is never formed across frames. It is kept as
per-frame blocks A_f (P, P), their coupling B_f (P, S) to the shared variables, the shared block C (S, S), and the
feature Jacobians G_f (G, P), G^s_f (G, S); the temporal terms act through the second-difference operator D2 along
the frame axis. The damped system (H + lambda D) d = -grad (D = diag H floored, Marquardt's scale-free damping) is
solved by conjugate gradients, preconditioned by the exact inverse of its arrowhead part (per-frame blocks with the
temporal terms' diagonal blocks, their coupling to the shared variables, the shared block), eliminating the frames
first (Schur complement on the shared variables). Without temporal terms that preconditioner is the exact system,
so one iteration gives the exact step.

Rows that only the leading T < S shared variables move (a face landmark and the betas, when the shared variables are
[betas, body landmark offsets]) carry only those T columns (:class:`~smplx_jax.solvers.Rows`); their products are
accumulated into the leading block, so the zero columns cost nothing.
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from smplx_jax.solvers._linearisation import Linearisation
from smplx_jax.solvers._problem import Smoothing, second_difference, second_difference_transpose

MIN_DIAGONAL = 1e-6
"""Floor of the damping diagonal relative to its mean, so that variables with no data stay well posed."""


class NormalEquations(eqx.Module):
    """H and the gradient of a sequence at one point, in the structured form of the module docstring."""

    frame_blocks: Float[Array, "F P P"]
    """A_f: the per-frame rows' J_x^T J_x (data and priors)."""
    coupling: Float[Array, "F P S"]
    """B_f = J_x^T J_s."""
    shared_block: Float[Array, "S S"]
    """C = sum_f J_s^T J_s."""
    gradient_x: Float[Array, "F P"]
    gradient_s: Float[Array, "S"]
    features_x: Float[Array, "F G P"]
    features_s: Float[Array, "F G T"]
    """The features' Jacobian with respect to the leading T <= S shared variables (the rest do not move them)."""
    preconditioner_x: Float[Array, "F P P"]
    """A_f plus the temporal terms' diagonal blocks: what the preconditioner inverts per frame."""
    preconditioner_s: Float[Array, "S S"]
    """C plus the temporal terms' shared block (exact: diag of the two preconditioner blocks is diag H)."""
    smoothing: Smoothing

    @property
    def coupled(self) -> bool:
        return self.frame_blocks.shape[0] >= 3

    def matvec(self, vx: Float[Array, "F P"], vs: Float[Array, "S"]) -> tuple[Array, Array]:
        """H v, undamped."""
        hx = jnp.einsum("fpq,fq->fp", self.frame_blocks, vx) + jnp.einsum("fps,s->fp", self.coupling, vs)
        hs = jnp.einsum("fps,fp->s", self.coupling, vx) + self.shared_block @ vs
        if self.coupled:
            t = self.features_s.shape[-1]
            hx = hx + self.smoothing.variables[None, :] * second_difference_transpose(second_difference(vx))
            dg = jnp.einsum("fgp,fp->fg", self.features_x, vx) + jnp.einsum("fgt,t->fg", self.features_s, vs[:t])
            q = self.smoothing.features * second_difference_transpose(second_difference(dg))
            hx = hx + jnp.einsum("fgp,fg->fp", self.features_x, q)
            hs = hs + _pad_last(jnp.einsum("fgt,fg->t", self.features_s, q), hs.shape[0])
        return hx, hs


def _pad_last(a: Array, size: int, axes: int = 1) -> Array:
    """``a`` with its last ``axes`` axes zero-padded at the end to ``size`` (a leading block into the full one)."""
    pad = [(0, 0)] * (a.ndim - axes) + [(0, size - n) for n in a.shape[a.ndim - axes:]]
    return jnp.pad(a, pad) if any(p for _, p in pad) else a


def _gram_diagonal(num_frames: int, dtype) -> Float[Array, "F"]:
    """Diagonal of D2^T D2: the sum of squared coefficients (1, -2, 1) that touch each frame (1, 5, 6, ..., 6, 5, 1)."""
    ones = jnp.ones((num_frames - 2,), dtype)
    zero = jnp.zeros((1,), dtype)
    return (jnp.concatenate([ones, zero, zero]) + 4.0 * jnp.concatenate([zero, ones, zero])
            + jnp.concatenate([zero, zero, ones]))


def normal_equations(lin: Linearisation, frames: Float[Array, "F P"], smoothing: Smoothing, num_shared: int
                     ) -> NormalEquations:
    """Assemble the structured H and gradient from every frame's linearisation (leading F) at ``frames``, with S =
    ``num_shared`` shared variables."""
    if lin.features is None:
        raise ValueError("normal_equations: the linearisation has no features; a frame function's linearise must "
                         "give them (Linearisation.features)")
    num_frames, num_x = frames.shape
    num_s = num_shared
    for rows in lin.rows + (lin.features,):
        if rows.wrt_s.shape[-1] > num_s:
            raise ValueError(f"normal_equations: rows with {rows.wrt_s.shape[-1]} shared columns, but the problem "
                             f"has {num_s} shared variables; expected at most {num_s}")
    dtype = frames.dtype
    a = jnp.zeros((num_frames, num_x, num_x), dtype)
    b = jnp.zeros((num_frames, num_x, num_s), dtype)
    c = jnp.zeros((num_s, num_s), dtype)
    grad_x = jnp.zeros((num_frames, num_x), dtype)
    grad_s = jnp.zeros((num_s,), dtype)
    for rows in lin.rows:
        a = a + jnp.einsum("frp,frq->fpq", rows.wrt_x, rows.wrt_x)
        b = b + _pad_last(jnp.einsum("frp,frs->fps", rows.wrt_x, rows.wrt_s), num_s)
        c = c + _pad_last(jnp.einsum("frs,frt->st", rows.wrt_s, rows.wrt_s), num_s, axes=2)
        grad_x = grad_x + jnp.einsum("frp,fr->fp", rows.wrt_x, rows.residual)
        grad_s = grad_s + _pad_last(jnp.einsum("frs,fr->s", rows.wrt_s, rows.residual), num_s)
    diag_x = jnp.zeros((num_frames, num_x), dtype)
    for d in lin.on_x:
        diag_x = diag_x + d.derivative**2
        grad_x = grad_x + d.derivative * d.residual
    diag_s = jnp.zeros((num_s,), dtype)
    for d in lin.on_s:
        diag_s = diag_s + jnp.sum(d.derivative**2, axis=0)
        grad_s = grad_s + jnp.sum(d.derivative * d.residual, axis=0)
    a = a + jax.vmap(jnp.diag)(diag_x)
    c = c + jnp.diag(diag_s)
    gx, gs = lin.features.wrt_x, lin.features.wrt_s
    block_x, block_s = a, c
    if num_frames >= 3:
        count = _gram_diagonal(num_frames, dtype)
        smooth_g = smoothing.features * second_difference_transpose(second_difference(lin.features.residual))
        grad_x = grad_x + smoothing.variables[None, :] * second_difference_transpose(second_difference(frames))
        grad_x = grad_x + jnp.einsum("fgp,fg->fp", gx, smooth_g)
        grad_s = grad_s + _pad_last(jnp.einsum("fgs,fg->s", gs, smooth_g), num_s)
        block_x = a + smoothing.features * count[:, None, None] * jnp.einsum("fgp,fgq->fpq", gx, gx)
        block_x = block_x + jax.vmap(jnp.diag)(count[:, None] * smoothing.variables[None, :])
        moved_s = second_difference(gs)  # the shared variables move every frame at once: exact H_ss
        block_s = c + smoothing.features * _pad_last(jnp.einsum("fgs,fgt->st", moved_s, moved_s), num_s, axes=2)
    return NormalEquations(frame_blocks=a, coupling=b, shared_block=c, gradient_x=grad_x, gradient_s=grad_s,
                           features_x=gx, features_s=gs, preconditioner_x=block_x, preconditioner_s=block_s,
                           smoothing=smoothing)


def _damping_floor(normal: NormalEquations) -> Float[Array, ""]:
    """The floor of the damping diagonal: MIN_DIAGONAL times the mean of the frames' diagonal."""
    return MIN_DIAGONAL * (jnp.mean(jnp.diagonal(normal.preconditioner_x, axis1=-2, axis2=-1)) + 1e-12)


def _dot(ux, us, vx, vs):
    return jnp.sum(ux * vx) + jnp.sum(us * vs)


def arrowhead_preconditioner(normal: NormalEquations, damp_x: Float[Array, "F P"], damp_s: Float[Array, "S"]
                             ) -> Callable[[Array, Array], tuple[Array, Array]]:
    """The exact inverse of the arrowhead part of H + diag(damp) (module docstring) as a function (r_x, r_s) ->
    (z_x, z_s): per-frame blocks with the temporal terms' diagonal blocks, their coupling to the shared variables,
    the Schur complement on the shared block. Factorised once; each application is batched products and one small
    Cholesky solve."""
    num_s = normal.gradient_s.shape[0]
    # The frame blocks are inverted explicitly once per step (Cholesky, then the inverse of its triangle): CG then
    # applies them as batched matrix products, which XLA's CPU backend runs far faster than triangular solves.
    chol_x = jnp.linalg.cholesky(normal.preconditioner_x + jax.vmap(jnp.diag)(damp_x))
    eye = jnp.broadcast_to(jnp.eye(chol_x.shape[-1], dtype=chol_x.dtype), chol_x.shape)
    chol_inverse = jax.scipy.linalg.solve_triangular(chol_x, eye, lower=True)
    inverse_x = jnp.einsum("frp,frq->fpq", chol_inverse, chol_inverse)
    if num_s:
        w_shared = inverse_x @ normal.coupling  # (F, P, S): (A_f + D)^-1 B_f
        schur = normal.preconditioner_s + jnp.diag(damp_s) - jnp.einsum("fps,fpt->st", normal.coupling, w_shared)
        chol_s = jnp.linalg.cholesky(schur)

    def precondition(rx, rs):
        wx = jnp.einsum("fpq,fq->fp", inverse_x, rx)
        if not num_s:
            return wx, rs
        zs = jax.scipy.linalg.cho_solve((chol_s, True), rs - jnp.einsum("fps,fp->s", normal.coupling, wx))
        return wx - jnp.einsum("fps,s->fp", w_shared, zs), zs

    return precondition


def damped_step(normal: NormalEquations, damping: Float[Array, ""], cg_iterations: int,
                coupled_shared: int | None = None) -> tuple[Float[Array, "F P"], Float[Array, "S"]]:
    """Solve (H + damping D) d = -grad by preconditioned conjugate gradients (module docstring); returns d.

    ``coupled_shared`` = T < S: only the leading T shared variables are solved with the frames; the others (which the
    features must not move: their feature columns are not read) follow in one block Gauss-Seidel sweep,
    d_rest = -(H_rr + damping D_rr)^-1 (grad_r + H_r,x d_x + H_r,t d_t). The step then lowers the damped Gauss-Newton
    model at least as much as the frames' and leading variables' step alone, and the PCG iterations carry T shared
    variables instead of S."""
    num_s = normal.gradient_s.shape[0]
    if coupled_shared is not None and coupled_shared < num_s:
        return _sweep_rest(normal, damping, cg_iterations, coupled_shared)
    diag_x = jnp.diagonal(normal.preconditioner_x, axis1=-2, axis2=-1)
    diag_s = jnp.diagonal(normal.preconditioner_s)
    floor = _damping_floor(normal)
    damp_x = damping * jnp.maximum(diag_x, floor)
    damp_s = damping * jnp.maximum(diag_s, floor)

    def matvec(vx, vs):
        hx, hs = normal.matvec(vx, vs)
        return hx + damp_x * vx, hs + damp_s * vs

    precondition = arrowhead_preconditioner(normal, damp_x, damp_s)
    rx, rs = -normal.gradient_x, -normal.gradient_s
    zx, zs = precondition(rx, rs)
    state = (jnp.zeros_like(rx), jnp.zeros_like(rs), rx, rs, zx, zs, _dot(rx, rs, zx, zs))

    def body(_, state):
        dx, ds, rx, rs, px, ps, rz = state
        hx, hs = matvec(px, ps)
        denom = _dot(px, ps, hx, hs)
        alpha = jnp.where(denom > 0, rz / jnp.where(denom > 0, denom, 1.0), 0.0)
        dx, ds = dx + alpha * px, ds + alpha * ps
        rx, rs = rx - alpha * hx, rs - alpha * hs
        zx, zs = precondition(rx, rs)
        rz_new = _dot(rx, rs, zx, zs)
        beta = jnp.where(rz > 0, rz_new / jnp.where(rz > 0, rz, 1.0), 0.0)
        return dx, ds, rx, rs, zx + beta * px, zs + beta * ps, rz_new

    iterations = cg_iterations if normal.coupled else 1
    dx, ds, *_ = jax.lax.fori_loop(0, iterations, body, state)
    return dx, ds


def _sweep_rest(normal: NormalEquations, damping: Float[Array, ""], cg_iterations: int, t: int
                ) -> tuple[Float[Array, "F P"], Float[Array, "S"]]:
    """:func:`damped_step` with only the leading ``t`` shared variables in the PCG and the others swept after
    (its docstring)."""
    # the features (the joints) must not move the rest: their columns there, if any, are not used
    lead = NormalEquations(frame_blocks=normal.frame_blocks, coupling=normal.coupling[..., :t],
                           shared_block=normal.shared_block[:t, :t], gradient_x=normal.gradient_x,
                           gradient_s=normal.gradient_s[:t], features_x=normal.features_x,
                           features_s=normal.features_s[..., :t], preconditioner_x=normal.preconditioner_x,
                           preconditioner_s=normal.preconditioner_s[:t, :t], smoothing=normal.smoothing)
    dx, dt = damped_step(lead, damping, cg_iterations)
    block = normal.preconditioner_s[t:, t:]  # damped as in the whole system
    damped = block + jnp.diag(damping * jnp.maximum(jnp.diagonal(block), _damping_floor(normal)))
    rhs = -(normal.gradient_s[t:] + jnp.einsum("fps,fp->s", normal.coupling[..., t:], dx)
            + normal.shared_block[t:, :t] @ dt)
    rest = jax.scipy.linalg.cho_solve((jnp.linalg.cholesky(damped), True), rhs)
    return dx, jnp.concatenate([dt, rest])
