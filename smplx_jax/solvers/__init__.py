"""Solvers: Levenberg-Marquardt over whole sequences (frames coupled by temporal terms, shared body shape)."""

from smplx_jax.solvers._levenberg import (
    SolverStats,
    second_difference,
    second_difference_transpose,
    sequence_cost,
    solve_sequence,
)

__all__ = ["SolverStats", "second_difference", "second_difference_transpose", "sequence_cost", "solve_sequence"]
