"""Gradients through a sequence solve by the implicit function theorem, with the forward solve's structure.

At a minimiser y* of a cost C(y, theta), grad_y C(y*, theta) = 0, so a change d theta moves it by

    d y* = -H^-1 (d/d theta grad_y C) d theta,        H = grad^2_yy C (y*, theta),

and the gradient of a loss L(y*) is -(d/d theta grad_y C)^T H^-1 dL/dy. :func:`implicit_minimiser` wraps a solve
``theta -> y*`` in a ``jax.custom_jvp`` whose tangent rule is that formula: its linear solve is a
``jax.lax.custom_linear_solve`` (symmetric), so JAX transposes it for reverse mode and ``jax.jvp``, ``jax.grad``,
``jax.vjp`` and ``jax.vmap`` all work. (A ``jax.custom_vjp`` would give no ``jax.jvp``; optimistix's
``ImplicitAdjoint`` differentiates 0.5 |r|^2 of the residuals the solver sees, whose robust rows hold their IRLS
weights under ``stop_gradient``, and hands its linear solver an opaque operator without the sequence's structure.)

H is never formed. The system H v = b is solved by conjugate gradients on H-vector products of the exact cost
(forward over reverse automatic differentiation), preconditioned by an inner solve of the structured Gauss-Newton
normal equations at y* (:class:`~smplx_jax.solvers.NormalEquations`: per-frame blocks, the temporal operator, the
shared variables through a Schur complement) by the same block-Jacobi + Schur PCG the forward descent uses
(:func:`~smplx_jax.solvers._normal.arrowhead_preconditioner`), run to a tolerance. When the Gauss-Newton matrix is
close to H (small residuals, few outliers) the outer iterations are few. ``AdjointSettings.hessian =
"gauss_newton"`` skips the outer iterations: the Gauss-Newton answer, cheaper and approximate.

Assumptions: y* is a minimiser (the forward solve converged, H positive definite there). At a budget-limited stop
the formula is evaluated at the point reached, which is the derivative of no minimiser: callers report it (the
fitting floor's ``FitOutputs.converged``) and use the differentiable path's own tolerance-based stopping.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int, PyTree

from smplx_jax._records import check_record
from smplx_jax.solvers._normal import NormalEquations, arrowhead_preconditioner
from smplx_jax.solvers._problem import SequenceVariables

Pair = tuple[Array, Array]
"""(frames part (F, P), shared part (S,)) of a vector in the space of :class:`SequenceVariables`."""


@dataclasses.dataclass(frozen=True)
class AdjointSettings:
    """How the adjoint system H v = b is solved (static: each distinct value compiles its own program)."""

    rtol: float = 1e-9
    """Stop the outer conjugate gradients once |H v - b| <= rtol |b| (Euclidean norms)."""
    iterations: int = 100
    """Most outer iterations (one exact H-vector product each; 26-29 reach 1e-10 on the small test problem without
    the prior's curvature in the preconditioner)."""
    inner_rtol: float = 1e-10
    """Relative residual of each inner Gauss-Newton solve (the preconditioner; tight, so that it is a fixed linear
    operator for the outer iterations)."""
    inner_iterations: int = 300
    """Most inner PCG iterations per preconditioner application (cheap structured products)."""
    hessian: str = "exact"
    """'exact': H of the cost, outer CG preconditioned by the Gauss-Newton solve; 'gauss_newton': the Gauss-Newton
    matrix in place of H (one inner solve; approximate where residuals or robust curvature are large)."""

    def __post_init__(self):
        check_record(self, {"rtol": (0.0, 1.0), "iterations": (1, None), "inner_rtol": (0.0, 1.0),
                            "inner_iterations": (1, None)})
        if self.hessian not in ("exact", "gauss_newton"):
            raise ValueError(f"AdjointSettings.hessian: '{self.hessian}', expected 'exact' or 'gauss_newton'")


def _dot(u: Pair, v: Pair) -> Array:
    return jnp.sum(u[0] * v[0]) + jnp.sum(u[1] * v[1])


def conjugate_gradients(matvec: Callable[[Pair], Pair], precondition: Callable[[Pair], Pair], b: Pair,
                        rtol: float, iterations: int) -> tuple[Pair, Int[Array, ""], Float[Array, ""]]:
    """Preconditioned CG for A v = b (A symmetric positive definite) from v = 0, stopped once |b - A v| <=
    rtol |b| or after ``iterations``; returns (v, iterations run, relative residual)."""
    b_norm = jnp.sqrt(_dot(b, b))
    z = precondition(b)
    zero = (jnp.zeros_like(b[0]), jnp.zeros_like(b[1]))
    state = (zero, b, z, _dot(b, z), jnp.array(0), jnp.sqrt(_dot(b, b)))

    def running(state):
        *_, k, r_norm = state
        return (k < iterations) & (r_norm > rtol * b_norm)

    def body(state):
        v, r, p, rz, k, _ = state
        ap = matvec(p)
        denom = _dot(p, ap)
        alpha = jnp.where(denom > 0, rz / jnp.where(denom > 0, denom, 1.0), 0.0)
        v = (v[0] + alpha * p[0], v[1] + alpha * p[1])
        r = (r[0] - alpha * ap[0], r[1] - alpha * ap[1])
        z = precondition(r)
        rz_new = _dot(r, z)
        beta = jnp.where(rz > 0, rz_new / jnp.where(rz > 0, rz, 1.0), 0.0)
        p = (z[0] + beta * p[0], z[1] + beta * p[1])
        return v, r, p, rz_new, k + 1, jnp.sqrt(_dot(r, r))

    v, _, _, _, k, r_norm = jax.lax.while_loop(running, body, state)
    return v, k, r_norm / jnp.where(b_norm > 0, b_norm, 1.0)


def solve_normal_equations(normal: NormalEquations, b: Pair, rtol: float, iterations: int
                           ) -> tuple[Pair, Int[Array, ""], Float[Array, ""]]:
    """Solve H_GN v = b (the undamped structured Gauss-Newton system) by the block-Jacobi + Schur PCG of the forward
    descent, to a relative residual ``rtol``; returns (v, iterations, relative residual)."""
    zero_x, zero_s = jnp.zeros_like(normal.gradient_x), jnp.zeros_like(normal.gradient_s)
    precondition = arrowhead_preconditioner(normal, zero_x, zero_s)
    return conjugate_gradients(lambda v: normal.matvec(*v), lambda r: precondition(*r), b, rtol,
                               iterations if normal.coupled else 1)


def _pair(y: SequenceVariables) -> Pair:
    return y.frames, y.shared


def _variables(v: Pair) -> SequenceVariables:
    return SequenceVariables(v[0], v[1])


def _zero_tangent(leaf: Any) -> Any:
    """A zero tangent of an output leaf (float0 for integer and boolean leaves)."""
    if jnp.issubdtype(leaf.dtype, jnp.inexact):
        return jnp.zeros_like(leaf)
    return jax.numpy.zeros(leaf.shape, dtype=jax.dtypes.float0)


def implicit_minimiser(solve: Callable[[PyTree, PyTree], tuple[SequenceVariables, PyTree]],
                       cost: Callable[[SequenceVariables, PyTree, PyTree], Float[Array, ""]],
                       normal_equations: Callable[[SequenceVariables, PyTree, PyTree], NormalEquations],
                       settings: AdjointSettings = AdjointSettings(),
                       ) -> Callable[[PyTree, PyTree], tuple[SequenceVariables, PyTree]]:
    """``(theta, constants) -> (y*, aux)`` from ``solve``, differentiable in ``theta`` by the implicit function
    theorem (module docstring); ``constants`` (any pytree: starts, masks, models) are constants of the derivative.

    Args:
        solve: ``(theta, constants) -> (y*, aux)``, a minimiser of ``cost`` and anything else (``aux``, whose
            derivative is taken as zero: statistics, flags).
        cost: ``(y, theta, constants) -> C``, the exact cost the solve minimises (its second derivatives are used:
            no ``stop_gradient`` inside).
        normal_equations: ``(y, theta, constants) ->`` the structured Gauss-Newton system at y (the preconditioner).
        settings: tolerances and iteration limits of the adjoint solve.
    """

    @jax.custom_jvp
    def minimiser(theta, constants):
        return _solved(solve, theta, constants)

    @minimiser.defjvp
    def minimiser_jvp(primals, tangents):
        theta, constants = primals
        d_theta, _ = tangents  # the constants' tangent is ignored: they are constants of the derivative
        y, aux = _solved(solve, theta, constants)
        dy = _implicit_tangent(cost, normal_equations, settings, jax.lax.stop_gradient(y), theta, constants, d_theta)
        return (y, aux), (dy, jax.tree_util.tree_map(_zero_tangent, aux))

    return minimiser


@eqx.filter_jit
def _solved(solve, theta, constants):
    """The forward solve, compiled once per shape and shared by the value, forward- and reverse-mode calls."""
    return solve(theta, constants)


@eqx.filter_jit
def _implicit_tangent(cost, normal_equations, settings: AdjointSettings, y: SequenceVariables, theta, constants,
                      d_theta) -> SequenceVariables:
    """d y* = -H^-1 (d/d theta grad_y C) d theta (module docstring); linear in ``d_theta`` (JAX transposes it for
    reverse mode: the mixed product's transpose and the symmetric solve)."""

    def gradient(yy, th):
        return _pair(jax.grad(cost)(yy, th, constants))

    _, mixed = jax.jvp(lambda th: gradient(y, th), (theta,), (d_theta,))
    rhs = (-mixed[0], -mixed[1])
    dy = hessian_solve(lambda v: jax.jvp(lambda yy: gradient(yy, theta), (y,), (_variables(v),))[1],
                       normal_equations(y, theta, constants), rhs, settings)
    return _variables(dy)


def hessian_solve(hvp: Callable[[Pair], Pair], normal: NormalEquations, b: Pair, settings: AdjointSettings) -> Pair:
    """v = H^-1 b as a ``custom_linear_solve`` (transposable, H symmetric): outer CG on ``hvp`` preconditioned by
    the Gauss-Newton solve, or that solve alone (``settings.hessian``)."""
    normal = jax.lax.stop_gradient(normal)

    def gauss_newton(r: Pair) -> Pair:
        return solve_normal_equations(normal, r, settings.inner_rtol, settings.inner_iterations)[0]

    def solve(matvec, rhs):
        if settings.hessian == "gauss_newton":
            return gauss_newton(rhs)
        return conjugate_gradients(matvec, gauss_newton, rhs, settings.rtol, settings.iterations)[0]

    matvec: Callable[[Pair], Pair] = (lambda v: normal.matvec(*v)) if settings.hessian == "gauss_newton" else hvp
    return jax.lax.custom_linear_solve(matvec, b, solve, symmetric=True)


def newton_polish(cost: Callable[[SequenceVariables], Float[Array, ""]],
                  normal_of: Callable[[SequenceVariables], NormalEquations], y: SequenceVariables, steps: int,
                  settings: AdjointSettings = AdjointSettings()) -> tuple[SequenceVariables, Float[Array, ""]]:
    """``steps`` Newton steps y <- y - H^-1 grad C on the exact cost, each solved as the adjoint system is (outer CG
    on H-vector products, preconditioned by the Gauss-Newton PCG at the current point); a step that does not lower
    the cost is not taken. Near a minimiser they converge quadratically where Levenberg-Marquardt on the IRLS model
    converges linearly. Returns (y, the Newton decrement grad C . H^-1 grad C of the last step's start point: twice
    the cost above the minimum that the quadratic model predicts)."""

    def step(_, carry):
        y, _ = carry
        g = _pair(jax.grad(cost)(y))

        def hvp(v: Pair) -> Pair:
            return _pair(jax.jvp(jax.grad(cost), (y,), (_variables(v),))[1])

        normal = normal_of(y)

        def gauss_newton(r: Pair) -> Pair:
            return solve_normal_equations(normal, r, settings.inner_rtol, settings.inner_iterations)[0]

        if settings.hessian == "gauss_newton":
            v = gauss_newton(g)
        else:
            v = conjugate_gradients(hvp, gauss_newton, g, settings.rtol, settings.iterations)[0]
        decrement = _dot(g, v)
        candidate = SequenceVariables(y.frames - v[0], y.shared - v[1])
        now, then = cost(y), cost(candidate)
        better = jnp.isfinite(then) & (then <= now) & (decrement > 0)
        y = jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), candidate, y)
        return y, decrement

    return jax.lax.fori_loop(0, steps, step, (y, jnp.array(jnp.inf, y.frames.dtype)))


class AdjointReport(eqx.Module):
    """How well the adjoint system of one right-hand side was solved (for checks and benchmarks)."""

    outer_iterations: Int[Array, ""]
    relative_residual: Float[Array, ""]
    """|H v - b| / |b| with the exact H."""


def adjoint_report(hvp: Callable[[Pair], Pair], normal: NormalEquations, b: Pair, settings: AdjointSettings
                   ) -> AdjointReport:
    """Solve H v = b as :func:`hessian_solve` does and report the iterations and the exact relative residual."""

    def gauss_newton(r: Pair) -> Pair:
        return solve_normal_equations(normal, r, settings.inner_rtol, settings.inner_iterations)[0]

    if settings.hessian == "gauss_newton":
        v, k = gauss_newton(b), jnp.array(0)
    else:
        v, k, _ = conjugate_gradients(hvp, gauss_newton, b, settings.rtol, settings.iterations)
    hv = hvp(v)
    r = (b[0] - hv[0], b[1] - hv[1])
    return AdjointReport(k, jnp.sqrt(_dot(r, r) / jnp.maximum(_dot(b, b), jnp.finfo(b[0].dtype).tiny)))
