"""The descent of the sequence solver: the structured Levenberg-Marquardt step as an ``optimistix`` descent.

``query`` linearises every frame at an accepted point (analytic Jacobians where the frame function has them) and
assembles the structured normal equations once; ``step`` solves them for one damping, so every trial damping of the
search reuses that linearisation. The damping is lambda = damping_scale / step_size, applied to diag(H) (Marquardt).

optimistix's loop ends a step by asking the descent for the next trial point, also in its last step, whose trial is
never evaluated. The descent knows the step budget and counts its queries (one per accepted step): when every step
was accepted, the budget-th query comes in the last step, so it skips that linearisation and the solve after it (a
saving of one in ``budget`` steps, 1/7 of a six-iteration stage). After a rejection the last step is computed as
usual.
"""

from __future__ import annotations

from typing import Any, cast

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from smplx_jax.solvers._normal import NormalEquations, damped_step, normal_equations
from smplx_jax.solvers._problem import SequenceProblem, SequenceVariables


class _DescentState(eqx.Module):
    normal: NormalEquations
    queries: Int[Array, ""]
    """Accepted points queried so far."""
    final: Bool[Array, ""]
    """The last query came in optimistix's last step: no trial point is needed."""
    first_cost: Float[Array, ""]
    """0.5 |r|^2 at the first point queried (the start), for the solver's statistics."""


def linearised_normal_equations(problem: SequenceProblem, y: SequenceVariables) -> NormalEquations:
    """The structured H and gradient of ``problem`` at ``y``."""
    return normal_equations(problem.linearise(y), y.frames, problem.smoothing, y.shared.shape[0])


class SequenceDescent(optx.AbstractDescent[SequenceVariables, Any, _DescentState]):
    """Damped Gauss-Newton steps of a :class:`SequenceProblem` from its structured normal equations."""

    problem: SequenceProblem
    cg_iterations: int = eqx.field(static=True, default=15)
    """Preconditioned conjugate-gradient iterations per step when frames are coupled (one when they are not)."""
    damping_scale: float = 1e-3
    """lambda at step size 1."""
    budget: int | None = eqx.field(static=True, default=None)
    """optimistix's ``max_steps``: the last step's trial point is skipped (module docstring); None computes it."""
    coupled_shared: int | None = eqx.field(static=True, default=None)
    """Shared variables solved with the frames by PCG (the leading ones; the rest in one sweep after them, see
    :func:`~smplx_jax.solvers._normal.damped_step`); None: all."""

    def init(self, y: SequenceVariables, f_info_struct) -> _DescentState:
        del f_info_struct
        shapes = eqx.filter_eval_shape(linearised_normal_equations, self.problem, y)
        zeros = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
        return _DescentState(zeros, jnp.array(0), jnp.array(False), jnp.array(0.0, y.frames.dtype))

    def query(self, y: SequenceVariables, f_info, state: _DescentState) -> _DescentState:
        queries = state.queries + 1
        final = jnp.array(False) if self.budget is None else queries >= self.budget
        normal = jax.lax.cond(final, lambda: state.normal, lambda: linearised_normal_equations(self.problem, y))
        first_cost = jnp.where(state.queries == 0, f_info.as_min(), state.first_cost)
        return _DescentState(normal, queries, final, first_cost)

    def step(self, step_size: Float[Array, ""], state: _DescentState) -> tuple[SequenceVariables, optx.RESULTS]:
        damping = self.damping_scale / jnp.maximum(step_size, 1e-30)
        dx, ds = jax.lax.cond(state.final,
                              lambda: (jnp.zeros_like(state.normal.gradient_x), jnp.zeros_like(state.normal.gradient_s)),
                              lambda: damped_step(state.normal, damping, self.cg_iterations, self.coupled_shared))
        return SequenceVariables(dx, ds), cast(optx.RESULTS, optx.RESULTS.successful)  # an Enumeration item
