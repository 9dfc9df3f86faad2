"""Body parameters of SMPL-X as a pytree: shape, expression, and axis-angle poses."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from smplx_jax.model import _tables

POSE_FIELDS = (
    "global_orient", "body_pose", "jaw_pose", "leye_pose", "reye_pose", "left_hand_pose", "right_hand_pose",
)
"""Pose fields in the order of SMPL-X's full pose (55 joints)."""
FIELDS = ("betas", "expression", "global_orient", "transl") + POSE_FIELDS[1:]


class BodyParams(eqx.Module):
    """SMPL-X parameters; every field has the same leading batch shape ``*b``. Rotations are axis-angle (radians)."""

    betas: Float[Array, "*b B"]
    """Identity (shape) coefficients."""
    expression: Float[Array, "*b E"]
    """Expression coefficients."""
    global_orient: Float[Array, "*b 3"]
    """Rotation of the pelvis about its joint."""
    transl: Float[Array, "*b 3"]
    """Translation added to every vertex and joint, metres."""
    body_pose: Float[Array, "*b 21 3"]
    """Rotations of the 21 body joints relative to their parents."""
    jaw_pose: Float[Array, "*b 3"]
    leye_pose: Float[Array, "*b 3"]
    reye_pose: Float[Array, "*b 3"]
    left_hand_pose: Float[Array, "*b 15 3"]
    """15 finger joints (index, middle, pinky, ring, thumb x 3), or ``(*b, P)`` PCA coefficients with PCA hands."""
    right_hand_pose: Float[Array, "*b 15 3"]

    @classmethod
    def zeros(cls, model, batch_shape: tuple[int, ...] = (), dtype=None) -> "BodyParams":
        """All-zero parameters for ``model`` (its rest pose and mean shape) with the given batch shape."""
        dtype = model.dtype if dtype is None else dtype
        hand = (model.num_hand_pose,) if model.use_pca else (_tables.NUM_HAND_JOINTS, 3)

        def z(*shape):
            return jnp.zeros(tuple(batch_shape) + shape, dtype=dtype)

        return cls(
            betas=z(model.num_betas),
            expression=z(model.num_expression),
            global_orient=z(3),
            transl=z(3),
            body_pose=z(_tables.NUM_BODY_JOINTS, 3),
            jaw_pose=z(3),
            leye_pose=z(3),
            reye_pose=z(3),
            left_hand_pose=z(*hand),
            right_hand_pose=z(*hand),
        )

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.global_orient.shape[:-1]

    def as_dict(self) -> dict[str, Array]:
        return {name: getattr(self, name) for name in FIELDS}
