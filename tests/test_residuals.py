"""The robust losses of the fit: the rows reproduce rho exactly, and their IRLS weight is rho'."""

import jax.numpy as jnp
import numpy as np
import pytest

import jax

from smplx_jax.fitting import RobustLoss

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
def test_rows_give_rho_exactly(loss):
    """0.5 |IRLS rows|^2 + 0.5 constant^2 = 0.5 w rho(|e|^2): the value optimistix sees is the robust cost."""
    with jax.enable_x64(True):
        error = jnp.stack([jnp.sqrt(jnp.asarray(SQUARED)), jnp.zeros(len(SQUARED))], axis=-1)
        weight = jnp.full(len(SQUARED), 0.7)
        rows, constant = RobustLoss(loss, SCALE).rows(error, weight)
        total = np.sum(np.asarray(rows) ** 2, axis=-1) + np.asarray(constant) ** 2
    np.testing.assert_allclose(total, 0.7 * rho(SQUARED, loss), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("loss", ["cauchy", "geman_mcclure", "l2"])
def test_rows_linearise_to_the_irls_model(loss):
    """The rows' derivative is sqrt(w rho') times the error's (the weight held fixed), the constant row's zero: so
    their Gauss-Newton gradient sum J^T r = w rho'(s) e de/dx is the robust cost's own."""
    with jax.enable_x64(True):
        error = jnp.asarray([3.0, -4.0])
        loss_fn = RobustLoss(loss, SCALE)
        jac_rows, jac_constant = jax.jacfwd(lambda e: loss_fn.rows(e, jnp.asarray(0.5)))(error)
        weight = float(loss_fn.weight(jnp.asarray(25.0)))
    np.testing.assert_allclose(np.asarray(jac_rows), np.sqrt(0.5 * weight) * np.eye(2), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(jac_constant), 0.0)


@pytest.mark.parametrize("loss", ["cauchy", "geman_mcclure", "l2"])
def test_irls_weight_is_the_derivative_of_rho(loss):
    """Central differences of rho in s (the formulas extend smoothly just below s = 0); the IRLS weight must be
    rho'(s) for its gradient to be the cost's."""
    step = 1e-4 * np.maximum(SQUARED, 1.0)
    numeric = (rho(SQUARED + step, loss) - rho(SQUARED - step, loss)) / (2.0 * step)
    with jax.enable_x64(True):
        weight = np.asarray(RobustLoss(loss, SCALE).weight(jnp.asarray(SQUARED)))
    np.testing.assert_allclose(weight, numeric, rtol=1e-6)
    assert np.all(weight <= 1.0 + 1e-12), "robust weights never exceed the least-squares weight"
