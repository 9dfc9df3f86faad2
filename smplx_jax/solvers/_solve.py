"""The sequence solver assembled from optimistix's parts, and the one entry point that runs it.

:class:`SequenceLevenbergMarquardt` is optimistix's stock Gauss-Newton loop (``optx.AbstractGaussNewton``: evaluate,
search, query the descent at accepted points, step) with :class:`~smplx_jax.solvers._descent.SequenceDescent` and
:class:`~smplx_jax.solvers._search.NielsenSearch`; :func:`solve_sequence` calls ``optimistix.least_squares`` on the
whole-sequence residuals (:func:`~smplx_jax.solvers._problem.sequence_residuals`) with it.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import equinox as eqx
import optimistix as optx
from jaxtyping import Array, Float, Int

from smplx_jax._records import check_record
from smplx_jax.solvers._descent import SequenceDescent
from smplx_jax.solvers._problem import SequenceProblem, SequenceVariables, sequence_residuals, sum_squares
from smplx_jax.solvers._search import NielsenSearch


def _quiet(**_: Any) -> None:
    return None


class SequenceLevenbergMarquardt(optx.AbstractGaussNewton):
    """optimistix's Gauss-Newton loop with the structured sequence descent and Nielsen's damping rule."""

    rtol: float
    atol: float
    norm: Callable = eqx.field(static=True)
    descent: SequenceDescent
    search: optx.AbstractSearch
    verbose: Callable = eqx.field(static=True)


@dataclasses.dataclass(frozen=True)
class SolveSettings:
    """How :func:`solve_sequence` runs (static: each distinct value compiles its own program)."""

    iterations: int = 6
    """Budget of trial steps (accepted or rejected) after the start; optimistix runs iterations + 1 steps, the first
    of which only evaluates the start."""
    cg_iterations: int = 15
    """Preconditioned CG iterations per step when frames are coupled."""
    rtol: float = 1e-5
    """optimistix's relative tolerance: stop early once both the step and the change of the residuals are below
    atol + rtol * |value| (max norm)."""
    atol: float = 1e-7
    """optimistix's absolute tolerance (see ``rtol``)."""
    initial_damping: float = 1e-3
    """Marquardt damping lambda (relative to diag H) of the first step."""
    coupled_shared: int | None = None
    """Shared variables solved with the frames in each step (the leading ones; the rest follow in one block
    Gauss-Seidel sweep); None: all of them."""

    def __post_init__(self):
        check_record(self, {"iterations": (1, None), "cg_iterations": (1, None), "rtol": (0.0, 1.0)},
                     optional=("coupled_shared",))


class SolveStats(eqx.Module):
    """What one sequence solve did."""

    initial_cost: Float[Array, ""]
    """C at the start (0.5 |r|^2, the cost of :func:`~smplx_jax.solvers.sequence_cost`)."""
    cost: Float[Array, ""]
    """C at the solution."""
    steps: Int[Array, ""]
    """optimistix steps run (the first evaluates the start)."""
    accepted: Int[Array, ""]
    """Accepted steps (the first included)."""
    result: optx.RESULTS
    """optimistix's outcome: ``successful`` when rtol/atol stopped it, ``nonlinear_max_steps_reached`` when the step
    budget did (the usual case: a fixed budget keeps the time predictable)."""


@eqx.filter_jit
def solve_sequence(problem: SequenceProblem, y0: SequenceVariables, settings: SolveSettings = SolveSettings()
                   ) -> tuple[SequenceVariables, SolveStats]:
    """Minimise the sequence cost of ``problem`` from ``y0`` with ``optimistix.least_squares``.

    Args:
        problem: frame function, per-frame data, shared constants, smoothing weights.
        y0: start (frames (F, P), shared (S,)).
        settings: step budget, CG iterations, tolerances, first damping.
    Returns:
        (solution, stats).
    """
    solver = SequenceLevenbergMarquardt(
        rtol=settings.rtol, atol=settings.atol, norm=optx.max_norm,
        descent=SequenceDescent(problem, cg_iterations=settings.cg_iterations,
                                damping_scale=settings.initial_damping, budget=settings.iterations + 1,
                                coupled_shared=settings.coupled_shared),
        search=NielsenSearch(), verbose=_quiet)
    solution: optx.Solution = optx.least_squares(sequence_residuals, solver, y0, args=problem, max_steps=settings.iterations + 1,
                                  throw=False)
    state = solution.state
    final = 0.5 * sum_squares(state.f_info.residual)
    stats = SolveStats(initial_cost=state.descent_state.first_cost, cost=final, steps=state.num_steps,
                       accepted=state.num_accepted_steps, result=solution.result)
    return solution.value, stats
