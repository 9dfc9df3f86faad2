"""What a frame's residuals hand the solver: rows with their Jacobians, elementwise rows, and the smoothed features.

One frame has per-frame variables x_f (P,) and the shared variables s (S,). Every type here describes one frame; a
sequence holds the same types with a leading F axis on every array (``jax.vmap`` over frames).
"""

from __future__ import annotations

import equinox as eqx
from jaxtyping import Array, Float


class Rows(eqx.Module):
    """Dense residual rows of one frame and their Jacobians (the Gauss-Newton model r + J_x dx + J_s ds)."""

    residual: Float[Array, "R"]
    wrt_x: Float[Array, "R P"]
    """d residual / d x_f."""
    wrt_s: Float[Array, "R T"]
    """d residual / d s[:T]: the leading T <= S shared variables, those that move these rows (the rest have zero
    derivative and no columns; T = S when every shared variable may move them, T = 0 when S = 0)."""


class Diagonal(eqx.Module):
    """Elementwise rows r_i(v_i), one per variable (priors): their values and derivatives d r_i / d v_i."""

    residual: Float[Array, "N"]
    derivative: Float[Array, "N"]


class Linearisation(eqx.Module):
    """Everything the structured Levenberg-Marquardt step needs from one frame at the current point.

    The frame's cost is 0.5 (sum over ``rows`` |r|^2 + sum over ``on_x``, ``on_s`` |r|^2) plus rows of zero
    derivative (such as the constant rows of a robust loss), which the step does not need. ``features`` are not
    residuals: they are the per-frame quantities g_f (joint positions, say) whose second differences the temporal term
    of the sequence penalises, with their Jacobians.
    """

    rows: tuple[Rows, ...]
    on_x: tuple[Diagonal, ...]
    """Elementwise rows on x_f (length P each)."""
    on_s: tuple[Diagonal, ...]
    """Elementwise rows on s (length S each)."""
    features: Rows | None
    """g_f (G,) and its Jacobians (the ``residual`` field holds g_f itself); None in one term's part of a frame's
    linearisation, which the frame function completes."""
