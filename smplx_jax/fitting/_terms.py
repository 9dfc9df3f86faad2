"""The terms of the fitting cost: each a small immutable module with a per-frame residual and, where it has one, an
analytic linearisation.

``residual(frame, data, constants, shared)`` gives rows whose 0.5 |.|^2 is the term's cost for one frame (a robust
term adds constant rows so that the value is exact while its Gauss-Newton model is the IRLS majoriser, see
:class:`RobustLoss`). ``linearise(frame, data, constants, shared)`` gives the rows and their Jacobians with respect
to the free variables and the shared betas, or None: the stage then linearises that term by forward-mode autodiff.
``data`` is the term's slice of one frame's data, ``constants`` what the term shares across frames, ``shared`` the
stage's :class:`~smplx_jax.fitting._posing.FrameConstants` (model, cameras).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from smplx_jax.cameras import project
from smplx_jax.fitting._posing import FrameConstants, PosedDerivatives, PosedFrame
from smplx_jax.solvers import Diagonal, Linearisation, Rows

MIN_DEPTH_M = 0.05
"""Model keypoints closer to a camera than this (or behind it) do not count in that view."""
MM_PER_M = 1000.0
"""3D residuals (the start against triangulated points) are in millimetres, comparable to pixels."""
L1_EPSILON = 1e-3
"""Smoothing of |x| in the L1 prior: sqrt(x^2 + eps^2) - eps."""


class RobustLoss(eqx.Module):
    """rho(s) of a squared error s, applied per keypoint and view: 'l2' rho = s; 'cauchy' rho = sigma^2 log(1 + u);
    'geman_mcclure' rho = sigma^2 u / (1 + u); u = s / sigma^2.

    The term's rows are sqrt(w rho'(s)) e with rho' held fixed (``stop_gradient``) plus one constant row
    sqrt(w (rho(s) - rho'(s) s)) per error: their 0.5 |.|^2 is 0.5 w rho(s) exactly, and their Gauss-Newton model is
    the majorise-minimise (IRLS) model of the robust cost (rho is concave in s), which lets Levenberg-Marquardt take
    full steps from a far start.
    """

    kind: str = eqx.field(static=True)
    scale: float = eqx.field(static=True)

    def rho(self, squared: Array) -> Array:
        if self.kind == "l2":
            return squared
        u = squared / self.scale**2
        if self.kind == "cauchy":
            return self.scale**2 * jnp.log1p(u)
        return self.scale**2 * u / (1.0 + u)

    def weight(self, squared: Array) -> Array:
        """rho'(s): 1, 1 / (1 + u) or 1 / (1 + u)^2."""
        if self.kind == "l2":
            return jnp.ones_like(squared)
        u = squared / self.scale**2
        return 1.0 / (1.0 + u) if self.kind == "cauchy" else 1.0 / (1.0 + u) ** 2

    def rows(self, error: Float[Array, "*n D"], weight: Float[Array, "*n"]) -> tuple[Array, Array]:
        """(IRLS rows (*n, D), constant rows (*n,)) of errors e with weights w (module docstring)."""
        squared = jnp.sum(error**2, axis=-1)
        rho_prime = jax.lax.stop_gradient(self.weight(squared))
        gap = jax.lax.stop_gradient(jnp.maximum(self.rho(squared) - rho_prime * squared, 0.0))
        return jnp.sqrt(weight * rho_prime)[..., None] * error, jax.lax.stop_gradient(jnp.sqrt(weight * gap))


def _compress(jacobian_rows: Float[Array, "K R 3"], residuals: Float[Array, "K R"]) -> tuple[Array, Array]:
    """Per keypoint, 3 rows with the same J^T J and J^T r as its R rows: U (K, 3, 3) with U^T U = D^T D + eps I and
    r' (K, 3) with U^T r' = D^T r (closed-form 3 x 3 Cholesky; eps, a few units of roundoff relative to the trace,
    keeps keypoints seen by one view (rank 2) or none well defined)."""
    h = jnp.sum(jacobian_rows[..., :, None] * jacobian_rows[..., None, :], axis=1)  # (K, 3, 3)
    g = jnp.sum(jacobian_rows * residuals[..., None], axis=1)  # (K, 3)
    eps = 10.0 * jnp.finfo(h.dtype).eps
    ridge = eps * (h[:, 0, 0] + h[:, 1, 1] + h[:, 2, 2]) + jnp.finfo(h.dtype).tiny ** 0.5
    h = h + ridge[:, None, None] * jnp.eye(3, dtype=h.dtype)[None]

    def root(value):
        return jnp.sqrt(jnp.maximum(value, ridge))

    l11 = root(h[:, 0, 0])
    l21, l31 = h[:, 1, 0] / l11, h[:, 2, 0] / l11
    l22 = root(h[:, 1, 1] - l21**2)
    l32 = (h[:, 2, 1] - l31 * l21) / l22
    l33 = root(h[:, 2, 2] - l31**2 - l32**2)
    y1 = g[:, 0] / l11
    y2 = (g[:, 1] - l21 * y1) / l22
    y3 = (g[:, 2] - l31 * y1 - l32 * y2) / l33
    zero = jnp.zeros_like(l11)
    factor = jnp.stack([jnp.stack([l11, l21, l31], -1), jnp.stack([zero, l22, l32], -1),
                        jnp.stack([zero, zero, l33], -1)], axis=1)
    return factor, jnp.stack([y1, y2, y3], axis=-1)


class Term(eqx.Module):
    """One term of the cost (module docstring). ``name`` keys its data and constants."""

    name: str = eqx.field(static=True)

    def residual(self, frame: PosedFrame, data, constants, shared: FrameConstants) -> Array:
        raise NotImplementedError

    def linearise(self, frame: PosedDerivatives, data, constants, shared: FrameConstants) -> Linearisation | None:
        return None


class KeypointTerm(Term):
    """A robust term on a run [start, stop) of the K fitted keypoints, one keypoint at a time. Its data has the
    keypoint axis first. The analytic linearisation differentiates each keypoint's rows with respect to its 3D
    position (forward mode, 3 columns), compresses them to 3 rows and chains them with the keypoints' Jacobians."""

    start: int = eqx.field(static=True)
    stop: int = eqx.field(static=True)
    loss: RobustLoss

    def point_errors(self, point: Float[Array, "3"], data_k, shared: FrameConstants) -> tuple[Array, Array]:
        """(errors (..., D), weights (...)) of one keypoint from its position and its slice of the data."""
        raise NotImplementedError

    def _point_rows(self, point, data_k, shared):
        error, weight = self.point_errors(point, data_k, shared)
        return self.loss.rows(error, weight)

    def residual(self, frame, data, constants, shared):
        rows, constant = jax.vmap(lambda p, d: self._point_rows(p, d, shared))(
            frame.keypoints[self.start:self.stop], data)
        return jnp.concatenate([rows.reshape(-1), constant.reshape(-1)])

    def linearise(self, frame, data, constants, shared):
        points = frame.keypoints[self.start:self.stop]

        def one(point, data_k):
            return self._point_rows(point, data_k, shared)[0].reshape(-1)

        values = jax.vmap(one)(points, data)  # (K, R_k)
        rows = jax.vmap(jax.jacfwd(one))(points, data)  # (K, R_k, 3)
        factor, reduced = _compress(rows, values)
        d_x = frame.d_keypoints[self.start:self.stop]
        # (K, 3 rows, 3) x (K, 3, P): products and a sum over the small axis, which XLA fuses
        wrt_x = jnp.sum(factor[..., None] * d_x[:, None], axis=2)
        # one Rows per run of keypoints with the same shared columns (only those with offsets carry the offsets')
        out = []
        for a, b, d_s in frame.shared_jacobian(self.start, self.stop):
            k = slice(a - self.start, b - self.start)
            wrt_s = jnp.sum(factor[k, ..., None] * d_s[:, None], axis=2).reshape(3 * (b - a), d_s.shape[-1])
            out.append(Rows(reduced[k].reshape(-1), wrt_x[k].reshape(3 * (b - a), -1), wrt_s))
        return Linearisation(rows=tuple(out), on_x=(), on_s=(), features=None)


class Reprojection(KeypointTerm):
    """Reprojection of keypoints into every view against the detections, pixels: data ``pixels (K, C, 2)`` and
    ``weights (K, C)`` (part weight x keypoint weight x confidence over its threshold / number of views that see
    it). A keypoint behind or too close to a camera does not count there."""

    def point_errors(self, point, data_k, shared):
        pixels, depth = project(shared.cameras, point[None])  # (C, 1, 2), (C, 1)
        weight = jnp.where(depth[:, 0] > MIN_DEPTH_M, data_k["weights"], 0.0)
        return pixels[:, 0] - data_k["pixels"], weight


class Skeleton(KeypointTerm):
    """Keypoints against the triangulated 3D skeleton, millimetres: data ``points (K, 3)`` metres and ``weights
    (K,)`` (triangulation confidence x keypoint weight)."""

    def point_errors(self, point, data_k, shared):
        return (point - data_k["points"]) * MM_PER_M, data_k["weights"]


class PosePrior(Term):
    """L2 + smoothed L1 on the free variables: rows sqrt(l2) x and sqrt(l1 (sqrt(x^2 + eps^2) - eps)), with per
    variable weights ``constants = {"l2": (P,), "l1": (P,)}`` (pose, hands, jaw and expression each scaled)."""

    def _rows(self, x, constants):
        l2 = jnp.sqrt(constants["l2"]) * x
        l1 = jnp.sqrt(constants["l1"]) * x / jnp.sqrt(jnp.sqrt(x**2 + L1_EPSILON**2) + L1_EPSILON)
        return l2, l1

    def residual(self, frame, data, constants, shared):
        return jnp.concatenate(self._rows(frame.variables, constants))

    def linearise(self, frame, data, constants, shared):
        x = frame.variables
        (l2, l1), (dl2, dl1) = jax.jvp(lambda v: self._rows(v, constants), (x,), (jnp.ones_like(x),))
        return Linearisation(rows=(), on_x=(Diagonal(l2, dl2), Diagonal(l1, dl1)), on_s=(), features=None)


class ShapePrior(Term):
    """L2 on the shared variables about their prior's centre, in every frame: rows sqrt(weight) (s - mean), with
    ``constants = {"weight": (S,), "mean": (S,)}`` (mean 0 when absent). The betas' centre is 0 and their weight is
    per frame, so their prior does not fade with the sequence's length; the landmark offsets' prior is for the whole
    sequence, already divided by F, and centred on the model map or on the detector's measured gap."""

    def residual(self, frame, data, constants, shared):
        return jnp.sqrt(constants["weight"]) * (frame.shared - constants.get("mean", 0.0))

    def linearise(self, frame, data, constants, shared):
        root = jnp.sqrt(constants["weight"])
        centred = frame.shared - constants.get("mean", 0.0)
        return Linearisation(rows=(), on_x=(), on_s=(Diagonal(root * centred, root),), features=None)
