"""Solvers: Levenberg-Marquardt over whole sequences inside optimistix (frames coupled by temporal terms, shared
variables through a Schur complement), and its derivative by the implicit function theorem (``implicit_minimiser``,
the adjoint system solved with the same structure). Imports nothing else of smplx_jax."""

from smplx_jax.solvers._adjoint import (AdjointReport, AdjointSettings, adjoint_report, conjugate_gradients,
                                        hessian_solve, implicit_minimiser, newton_polish,
                                        solve_normal_equations)
from smplx_jax.solvers._descent import SequenceDescent
from smplx_jax.solvers._linearisation import Diagonal, Linearisation, Rows
from smplx_jax.solvers._normal import NormalEquations, arrowhead_preconditioner, damped_step, normal_equations
from smplx_jax.solvers._problem import (
    FrameFunction,
    SequenceProblem,
    SequenceVariables,
    Smoothing,
    linearise_by_autodiff,
    second_difference,
    second_difference_transpose,
    sequence_cost,
    sequence_residuals,
)
from smplx_jax.solvers._search import NielsenSearch
from smplx_jax.solvers._solve import SequenceLevenbergMarquardt, SolveSettings, SolveStats, solve_sequence

__all__ = [
    "AdjointReport",
    "AdjointSettings",
    "Diagonal",
    "FrameFunction",
    "Linearisation",
    "NielsenSearch",
    "NormalEquations",
    "Rows",
    "SequenceDescent",
    "SequenceLevenbergMarquardt",
    "SequenceProblem",
    "SequenceVariables",
    "SolveSettings",
    "SolveStats",
    "Smoothing",
    "adjoint_report",
    "arrowhead_preconditioner",
    "conjugate_gradients",
    "damped_step",
    "hessian_solve",
    "implicit_minimiser",
    "newton_polish",
    "linearise_by_autodiff",
    "normal_equations",
    "second_difference",
    "second_difference_transpose",
    "solve_normal_equations",
    "sequence_cost",
    "sequence_residuals",
    "solve_sequence",
]
