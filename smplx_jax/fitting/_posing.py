"""One frame of a stage posed from its variables: the fitted keypoints and the smoothed joints, with their
derivatives with respect to the stage's free variables (analytic, through the kinematic tree; see
:mod:`smplx_jax.model._jacobian`).

Terms consume a :class:`PosedFrame` (values) or a :class:`PosedDerivatives` (values and Jacobians), so the forward
pass runs once per frame however many terms read it.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from smplx_jax.fitting._variables import FIRST_JOINT, Layout, is_pca_hand
from smplx_jax.landmarks import KeypointTable
from smplx_jax.model import BodyParams, PointModel, pose_points, pose_points_levers, rotation_jacobian, tables

NUM_SMOOTHED_JOINTS = 55
"""The temporal term's features: the 55 kinematic joints."""


class FrameConstants(eqx.Module):
    """What every frame of a stage shares: the keypoints-only model, the cameras, the keypoint table, betas, and the
    landmark offsets (L of them; L = 0 without them)."""

    points_model: PointModel
    cameras: object
    keypoints: KeypointTable
    betas: Float[Array, "B"]
    """The body shape when it is not solved for (S = 0)."""
    offsets: Float[Array, "L 3"]
    """Landmark offsets in their joints' frames, metres, when they are not solved for."""
    offset_select: Float[Array, "K L"]
    """1 where keypoint k carries offset l (each keypoint at most one)."""
    offset_joint: Int[Array, "K"]
    """The kinematic joint whose frame keypoint k's offset turns with (0 where it has none)."""
    ancestors: Float[Array, "55 55"]
    """[a, j] = 1 when joint j is a or an ancestor of a (the joints whose rotation moves a's frame)."""
    offset_span: int = eqx.field(static=True, default=0)
    """Only keypoints [0, offset_span) carry offsets: the others' rows need no offset columns."""

    @property
    def num_offsets(self) -> int:
        return self.offset_select.shape[1]


def split_shared(s: Float[Array, "S"], constants: FrameConstants) -> tuple[Array, Array]:
    """(betas (B,), offsets (L, 3)) from the shared variables: s = [betas, offsets] when the shape and offsets are
    solved, [betas] when only the shape is, [] when neither (then the constants' values)."""
    num_betas = constants.betas.shape[0]
    betas = s[:num_betas] if s.shape[0] else constants.betas
    offsets = (s[num_betas:].reshape(-1, 3) if s.shape[0] > num_betas else constants.offsets)
    return betas, offsets


def offset_contribution(constants: FrameConstants, rotations: Float[Array, "55 3 3"], offsets: Float[Array, "L 3"]
                        ) -> tuple[Float[Array, "K 3"], Float[Array, "K 3 3"]]:
    """Each keypoint's offset in world coordinates (K, 3), R_a(k) offset_l(k), and the rotation R_a(k) (K, 3, 3)."""
    rotation = rotations[constants.offset_joint]
    local = constants.offset_select @ offsets  # (K, 3): zero for keypoints without an offset
    return jnp.einsum("kab,kb->ka", rotation, local), rotation


class PosedFrame(eqx.Module):
    variables: Float[Array, "P"]
    """The stage's free variables."""
    shared: Float[Array, "S"]
    """The shared variables being solved (the betas; empty when the shape is fixed)."""
    keypoints: Float[Array, "K 3"]
    joints: Float[Array, "127 3"]


class PosedDerivatives(eqx.Module):
    variables: Float[Array, "P"]
    shared: Float[Array, "S"]
    keypoints: Float[Array, "K 3"]
    d_keypoints: Float[Array, "K 3 P"]
    d_keypoints_s: Float[Array, "K 3 T"]
    """With respect to the solved betas, the leading T shared variables (T = 0 when the shape is fixed)."""
    d_offsets: Float[Array, "K_o 3 O"]
    """Keypoints [0, K_o) with respect to the solved landmark offsets, the O = S - T shared variables after the betas
    (K_o = FrameConstants.offset_span; 0 x 3 x 0 when the offsets are not solved). The other keypoints and the
    features do not move with the offsets."""
    features: Float[Array, "G"]
    d_features: Float[Array, "G P"]
    d_features_s: Float[Array, "G T"]
    """With respect to the solved betas."""

    def shared_jacobian(self, start: int, stop: int) -> tuple[tuple[int, int, Array], ...]:
        """Keypoints [start, stop) with respect to the shared variables, in runs (a, b, (b - a, 3, T_run)): the
        runs that carry offsets have the betas' and the offsets' columns, the others only the betas'."""
        cut = min(max(self.d_offsets.shape[0], start), stop)
        runs = []
        if cut > start:
            runs.append((start, cut, jnp.concatenate([self.d_keypoints_s[start:cut], self.d_offsets[start:cut]], -1)))
        if stop > cut:
            runs.append((cut, stop, self.d_keypoints_s[cut:stop]))
        return tuple(runs)


def frame_params(layout: Layout, free: tuple[int, ...], x: Float[Array, "P"], s: Float[Array, "S"],
                 base: Float[Array, "N"], constants: FrameConstants) -> tuple[Array, BodyParams]:
    """The full vector and the BodyParams of one frame from its free variables and the shared betas (or the fixed
    ones when S = 0)."""
    full = base.at[np.asarray(free, dtype=np.int32)].set(x)
    betas, _ = split_shared(s, constants)
    return full, BodyParams(betas=betas, **layout.unpack(full))


def pose_frame(layout: Layout, free: tuple[int, ...], x, s, base, constants: FrameConstants) -> PosedFrame:
    """Keypoints and joints of one frame."""
    full, params = frame_params(layout, free, x, s, base, constants)
    out = pose_points(constants.points_model, params)
    keypoints = constants.keypoints.gather(out.joints, out.points)
    if constants.num_offsets:
        keypoints = keypoints + offset_contribution(constants, out.rotations, split_shared(s, constants)[1])[0]
    return PosedFrame(x, s, keypoints, out.joints)


def _variable_runs(layout: Layout, free: tuple[int, ...]) -> tuple[tuple, ...]:
    """How the free variables move the points, as runs of consecutive variables (static): ('pose', a, b) full-pose
    coordinates a..b one to one; ('transl', a, b) translation axes; ('pca', right, a, b) hand PCA coefficients;
    ('none', a, b) variables whose derivative is added separately (expression)."""
    offsets = layout.offsets()
    targets: list[tuple] = []
    for column in free:
        name = next(n for n, sl in offsets.items() if sl.start <= column < sl.stop)
        k = column - offsets[name].start
        if name == "transl":
            targets.append(("transl", k))
        elif name == "expression":
            targets.append(("none", k))
        elif is_pca_hand(layout, name):
            targets.append(("pca", name.startswith("right"), k))
        else:
            targets.append(("pose", 3 * FIRST_JOINT[name] + k))
    runs: list[list] = []
    for target in targets:
        kind, key, index = target[0], target[1:-1], target[-1]
        if runs and runs[-1][0] == kind and tuple(runs[-1][1:-2]) == key and runs[-1][-1] == index:
            runs[-1][-1] = index + 1
        else:
            runs.append([kind, *key, index, index + 1])
    return tuple(tuple(run) for run in runs)


def _variable_jacobian(d_pose: Float[Array, "N 3 55 3"], points_model: PointModel, runs: tuple[tuple, ...]
                       ) -> Float[Array, "N 3 P"]:
    """From derivatives with respect to the 55 joint rotations to the free variables, run by run."""
    d = d_pose.reshape(d_pose.shape[:2] + (-1,))  # (N, 3, 165)
    pieces = []
    for run in runs:
        kind, start, stop = run[0], run[-2], run[-1]
        if kind == "pose":
            pieces.append(d[..., start:stop])
        elif kind == "transl":
            pieces.append(jnp.broadcast_to(jnp.eye(3, dtype=d.dtype)[:, start:stop], d.shape[:2] + (stop - start,)))
        elif kind == "none":
            pieces.append(jnp.zeros(d.shape[:2] + (stop - start,), d.dtype))
        else:
            right = run[1]
            components = points_model.hand_components_right if right else points_model.hand_components_left
            first = 3 * (tables.RIGHT_HAND_JOINTS[0] if right else tables.LEFT_HAND_JOINTS[0])
            hand = slice(first, first + 3 * tables.NUM_HAND_JOINTS)
            pieces.append(jnp.einsum("nia,ha->nih", d[..., hand], components[start:stop]))
    return jnp.concatenate(pieces, axis=-1)


def pose_frame_derivatives(layout: Layout, free: tuple[int, ...], x, s, base, constants: FrameConstants
                           ) -> PosedDerivatives:
    """Keypoints and smoothed joints of one frame with their Jacobians: rotations through the levers of the
    kinematic tree, shape and expression (linear in the rest pose, posed nonlinearly) by forward mode over only the
    coefficients that are solved for. Needs a model without pose correctives."""
    full, params = frame_params(layout, free, x, s, base, constants)
    table = constants.keypoints
    joints, points, joint_levers, point_levers, axes, world_r = pose_points_levers(constants.points_model, params)
    keypoints = table.gather(joints, points)
    keypoint_levers = table.gather(joint_levers, point_levers)  # (K, 55, 3): levers combine linearly
    if constants.num_offsets:
        # an offset turns rigidly with its joint's frame: every rotation that moves the frame adds it to the lever
        offset, offset_rotation = offset_contribution(constants, world_r, split_shared(s, constants)[1])
        keypoints = keypoints + offset
        keypoint_levers = keypoint_levers + constants.ancestors[constants.offset_joint][..., None] * offset[:, None]
    runs = _variable_runs(layout, free)
    d_keypoints = _variable_jacobian(rotation_jacobian(keypoint_levers, axes), constants.points_model, runs)
    d_features = _variable_jacobian(rotation_jacobian(joint_levers[:NUM_SMOOTHED_JOINTS], axes),
                                    constants.points_model, runs)
    num_betas = params.betas.shape[0]
    num_shared = num_betas if s.shape[0] else 0  # the betas among the shared variables (the offsets follow them)
    offsets = layout.offsets()["expression"]
    expression_free = [i for i, column in enumerate(free) if offsets.start <= column < offsets.stop]
    d_keypoints_s = jnp.zeros(keypoints.shape + (num_shared,), x.dtype)
    d_features_s = jnp.zeros((NUM_SMOOTHED_JOINTS, 3, num_shared), x.dtype)
    solved_offsets = s.shape[0] > num_betas
    if num_shared or expression_free:
        def coefficient_points(coefficients):
            shaped = BodyParams(**{**params.as_dict(), "betas": coefficients[:num_betas],
                                   "expression": coefficients[num_betas:]})
            out = pose_points(constants.points_model, shaped)
            return table.gather(out.joints, out.points), out.joints[:NUM_SMOOTHED_JOINTS]

        coefficients = jnp.concatenate([params.betas, params.expression])
        chosen = list(range(num_shared)) + [num_betas + (free[i] - offsets.start) for i in expression_free]
        _, push = jax.linearize(coefficient_points, coefficients)
        directions = jnp.eye(coefficients.shape[0], dtype=x.dtype)[:, np.asarray(chosen, np.int32)]
        dk, df = jax.vmap(push, in_axes=1, out_axes=-1)(directions)
        d_keypoints_s, d_features_s = dk[..., :num_shared], df[..., :num_shared]
        if expression_free:
            columns = np.asarray(expression_free, np.int32)
            d_keypoints = d_keypoints.at[..., columns].add(dk[..., num_shared:])
            d_features = d_features.at[..., columns].add(df[..., num_shared:])
    d_offsets = jnp.zeros((0, 3, 0), x.dtype)
    if solved_offsets:
        # d keypoint_k / d offset_l = R_a(k) where k carries l: columns (l, b) of the offsets after the betas, for the
        # keypoints that may carry one
        span = constants.offset_span
        d_offsets = jnp.einsum("kab,kl->kalb", offset_rotation[:span], constants.offset_select[:span])
        d_offsets = d_offsets.reshape(span, 3, -1)
    return PosedDerivatives(
        variables=x, shared=s, keypoints=keypoints, d_keypoints=d_keypoints, d_keypoints_s=d_keypoints_s,
        d_offsets=d_offsets, features=joints[:NUM_SMOOTHED_JOINTS].ravel(),
        d_features=d_features.reshape(3 * NUM_SMOOTHED_JOINTS, -1),
        d_features_s=d_features_s.reshape(3 * NUM_SMOOTHED_JOINTS, num_shared))
