"""The robust losses of the fit: the square-rooted residual reproduces rho, and the IRLS weight is rho'."""

import jax.numpy as jnp
import numpy as np
import pytest

from smplx_jax._residuals import robust_factor, robust_weight

SCALE = 10.0
SQUARED = np.array([0.0, 1e-6, 0.3, 4.0, 99.0, 100.0, 2500.0, 1e6])
"""Squared errors (px^2) from zero through the Taylor branch to far beyond the scale."""


def rho(squared: np.ndarray, loss: str) -> np.ndarray:
    """FitConfig.robust_loss's documented formulas, in float64 NumPy."""
    if loss == "cauchy":
        return SCALE**2 * np.log1p(squared / SCALE**2)
    if loss == "geman_mcclure":
        return SCALE**2 * squared / (SCALE**2 + squared)
    return squared


@pytest.mark.parametrize("loss", ["cauchy", "geman_mcclure", "l2"])
def test_square_rooted_residual_gives_rho(loss):
    factor = np.asarray(robust_factor(jnp.asarray(SQUARED), loss, SCALE))
    np.testing.assert_allclose(factor**2 * SQUARED, rho(SQUARED, loss), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("loss", ["cauchy", "geman_mcclure", "l2"])
def test_irls_weight_is_the_derivative_of_rho(loss):
    """Central differences of rho in s (the formulas extend smoothly just below s = 0); the IRLS weight must be
    rho'(s) for its gradient to be the cost's."""
    step = 1e-4 * np.maximum(SQUARED, 1.0)
    numeric = (rho(SQUARED + step, loss) - rho(SQUARED - step, loss)) / (2.0 * step)
    weight = np.asarray(robust_weight(jnp.asarray(SQUARED), loss, SCALE))
    np.testing.assert_allclose(weight, numeric, rtol=1e-6)
    assert np.all(weight <= 1.0 + 1e-12), "robust weights never exceed the least-squares weight"
