"""Nielsen's damping rule as an ``optimistix`` search.

The ratio rho of actual to predicted decrease (the Gauss-Newton model of the accepted point, as optimistix's
``ClassicalTrustRegion`` computes it) decides: a step that lowers the cost is accepted and the damping scaled by
max(1/3, 1 - (2 rho - 1)^3) (step size divided by it); a rejected step multiplies the damping by nu, which doubles
after each rejection in a row (Nielsen 1999; Madsen, Nielsen and Tingleff, "Methods for non-linear least squares
problems", 2004, section 3.2). Step size and damping are inverse: the descent takes lambda = scale / step size.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float

from smplx_jax.solvers._problem import sum_squares

MIN_STEP_SIZE = 1e-9
MAX_STEP_SIZE = 1e9


class _NielsenState(eqx.Module):
    step_size: Float[Array, ""]
    nu: Float[Array, ""]


def predicted_reduction(y_diff, f_info: Any) -> Float[Array, ""]:
    """0.5 |J d + r|^2 - 0.5 |r|^2 of a step d: the change of the Gauss-Newton model (negative for a descent)."""
    moved = jax.tree_util.tree_map(jnp.add, f_info.jac.mv(y_diff), f_info.residual)
    return 0.5 * (sum_squares(moved) - sum_squares(f_info.residual))


class NielsenSearch(optx.AbstractSearch[Any, Any, Any, _NielsenState]):
    """Accept any step that lowers the cost; adapt the damping by Nielsen's rule (module docstring)."""

    def init(self, y, f_info_struct) -> _NielsenState:
        del y, f_info_struct
        return _NielsenState(jnp.array(1.0), jnp.array(2.0))

    def step(self, first_step: Bool[Array, ""], y, y_eval, f_info, f_eval_info, state: _NielsenState):
        y_diff = jax.tree_util.tree_map(jnp.subtract, y_eval, y)
        predicted = predicted_reduction(y_diff, f_info)
        actual = f_eval_info.as_min() - f_info.as_min()
        finite = jnp.isfinite(actual)
        accept = first_step | (finite & (actual < 0) & (predicted < 0))
        rho = jnp.where(predicted < 0, actual / jnp.where(predicted < 0, predicted, -1.0), 0.0)
        shrink = jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        step_size = jnp.where(first_step, state.step_size,
                              jnp.where(accept, state.step_size / shrink, state.step_size / state.nu))
        nu = jnp.where(accept, 2.0, 2.0 * state.nu)
        step_size = jnp.clip(step_size, MIN_STEP_SIZE, MAX_STEP_SIZE)
        return step_size, accept, optx.RESULTS.successful, _NielsenState(step_size, nu)
