"""A sequence least-squares problem: per-frame residuals, temporal second differences, shared variables.

Frames f = 0..F-1 carry variables x_f (P,); one vector s (S,) is shared by all of them (a body shape, say). The cost is

    C = 0.5 sum_f |r_f(x_f, s)|^2                                (per-frame rows: data, priors)
      + 0.5 sum_f |sqrt(a) * (x_{f-1} - 2 x_f + x_{f+1})|^2      (second differences of the variables)
      + 0.5 sum_f  b |g_{f-1} - 2 g_f + g_{f+1}|^2               (second differences of features, e.g. joints)

with g_f = g(x_f, s) computed by the same per-frame function. :func:`sequence_residuals` is that cost as the pytree
of residuals that ``optimistix.least_squares`` takes; the frame function's ``linearise`` feeds the structured step
(:mod:`smplx_jax.solvers._normal`).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, PyTree

from smplx_jax.solvers._linearisation import Linearisation, Rows


class SequenceVariables(eqx.Module):
    """The unknowns of a sequence problem (the ``y`` of ``optimistix.least_squares``)."""

    frames: Float[Array, "F P"]
    shared: Float[Array, "S"]


class FrameFunction(eqx.Module):
    """One frame's residuals; subclasses give :meth:`residuals` and may give an analytic :meth:`linearise`.

    Instances are static (hashable, no arrays): what varies lives in ``data_f`` (one frame's slice of the per-frame
    data) and ``constants`` (shared by all frames: the model, the cameras).
    """

    def residuals(self, x_f: Float[Array, "P"], s: Float[Array, "S"], data_f: PyTree, constants: PyTree
                  ) -> tuple[PyTree[Array], Float[Array, "G"]]:
        """(rows, features): a pytree of residual arrays whose 0.5 |.|^2 is the frame's cost, and the features g_f."""
        raise NotImplementedError

    def linearise(self, x_f: Float[Array, "P"], s: Float[Array, "S"], data_f: PyTree, constants: PyTree
                  ) -> Linearisation:
        """The Gauss-Newton model of :meth:`residuals` at (x_f, s); by default forward-mode autodiff."""
        return linearise_by_autodiff(self, x_f, s, data_f, constants)


def linearise_by_autodiff(frame: FrameFunction, x_f: Float[Array, "P"], s: Float[Array, "S"], data_f: PyTree,
                          constants: PyTree) -> Linearisation:
    """One frame's rows and features with their Jacobians by forward-mode automatic differentiation (P + S JVPs)."""
    num_x = x_f.shape[-1]

    def stacked(z):
        rows, features = frame.residuals(z[:num_x], z[num_x:], data_f, constants)
        return jnp.concatenate([jnp.ravel(leaf) for leaf in jax.tree_util.tree_leaves(rows)]), features

    z = jnp.concatenate([x_f, s])
    (r, g), pushforward = jax.linearize(stacked, z)
    jr, jg = jax.vmap(pushforward, in_axes=1, out_axes=-1)(jnp.eye(z.shape[0], dtype=z.dtype))
    return Linearisation(rows=(Rows(r, jr[:, :num_x], jr[:, num_x:]),), on_x=(), on_s=(),
                         features=Rows(g, jg[:, :num_x], jg[:, num_x:]))


class Smoothing(eqx.Module):
    """Weights of the temporal terms (module docstring): a (P,) on the variables' and b on the features' second
    differences."""

    variables: Float[Array, "P"]
    features: Float[Array, ""]


class SequenceProblem(eqx.Module):
    """Everything that defines one sequence solve except the start: the frame function, its data, the smoothing."""

    frame: FrameFunction = eqx.field(static=True)
    data: PyTree
    """Per-frame data, every leaf with a leading F axis."""
    constants: PyTree
    """Shared by all frames (no frame axis)."""
    smoothing: Smoothing

    def select_frames(self, frames: slice | np.ndarray | Int[Array, "F2"]) -> "SequenceProblem":
        """The same problem over some of its frames (a window, a sample): the per-frame data sliced."""
        return SequenceProblem(frame=self.frame, data=jax.tree_util.tree_map(lambda a: a[frames], self.data),
                               constants=self.constants, smoothing=self.smoothing)

    def frame_residuals(self, y: SequenceVariables) -> tuple[PyTree[Array], Float[Array, "F G"]]:
        """Every frame's rows (leading F) and features (F, G)."""
        return jax.vmap(lambda x_f, d_f: self.frame.residuals(x_f, y.shared, d_f, self.constants))(y.frames, self.data)

    def linearise(self, y: SequenceVariables) -> Linearisation:
        """Every frame's :class:`Linearisation` (leading F axis)."""
        return jax.vmap(lambda x_f, d_f: self.frame.linearise(x_f, y.shared, d_f, self.constants))(y.frames, self.data)


def second_difference(y: Float[Array, "F *rest"]) -> Float[Array, "F-2 *rest"]:
    """D2 y: y_{f-1} - 2 y_f + y_{f+1} for the interior frames."""
    return y[:-2] - 2.0 * y[1:-1] + y[2:]


def second_difference_transpose(z: Float[Array, "F-2 *rest"]) -> Float[Array, "F *rest"]:
    """D2^T z, the adjoint of :func:`second_difference`."""
    pad = jnp.zeros((2,) + z.shape[1:], z.dtype)
    return jnp.concatenate([z, pad]) - 2.0 * jnp.concatenate([pad[:1], z, pad[:1]]) + jnp.concatenate([pad, z])


def sequence_residuals(y: SequenceVariables, problem: SequenceProblem) -> dict[str, Any]:
    """The whole sequence's residuals, ``fn(y, args)`` of ``optimistix.least_squares``: 0.5 |.|^2 is the cost C."""
    rows, features = problem.frame_residuals(y)
    out = {"frames": rows}
    if y.frames.shape[0] >= 3:
        out["smooth_variables"] = jnp.sqrt(problem.smoothing.variables)[None, :] * second_difference(y.frames)
        out["smooth_features"] = jnp.sqrt(problem.smoothing.features) * second_difference(features)
    return out


def sequence_cost(y: SequenceVariables, problem: SequenceProblem) -> Float[Array, ""]:
    """C at y: 0.5 times the sum of squares of :func:`sequence_residuals`."""
    return 0.5 * sum_squares(sequence_residuals(y, problem))


def sum_squares(tree: PyTree[Array]) -> Float[Array, ""]:
    """Sum of the squares of every leaf."""
    return jnp.sum(jnp.stack([jnp.sum(leaf**2) for leaf in jax.tree_util.tree_leaves(tree)]))
