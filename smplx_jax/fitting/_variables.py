"""The per-frame variable vector of a fit: every BodyParams field but the shared betas, in one order (one owner).

A stage solves a subset of it (its free fields); the rest stays at the per-frame base values.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Array

from smplx_jax.model import BodyParams, SMPLXModel, tables

FRAME_FIELDS = ("global_orient", "transl", "body_pose", "jaw_pose", "leye_pose", "reye_pose", "left_hand_pose",
                "right_hand_pose", "expression")
"""Per-frame fields in vector order (betas are shared by the sequence, not per frame)."""
ROTATION_FIELDS = ("global_orient", "body_pose", "jaw_pose", "leye_pose", "reye_pose", "left_hand_pose",
                   "right_hand_pose")


@dataclasses.dataclass(frozen=True)
class Layout:
    """Order and shapes of the per-frame variables: (field name, shape) pairs."""

    fields: tuple[tuple[str, tuple[int, ...]], ...]

    @classmethod
    def of(cls, model: SMPLXModel) -> "Layout":
        """The layout of ``model``'s parameters (hand poses are PCA coefficients when the model uses them)."""
        shapes = {name: np.shape(value)[1:] for name, value in BodyParams.zeros(model, (1,)).as_dict().items()}
        return cls(tuple((name, tuple(int(n) for n in shapes[name])) for name in FRAME_FIELDS))

    @property
    def size(self) -> int:
        return sum(int(np.prod(shape)) for _, shape in self.fields)

    def offsets(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, shape in self.fields:
            size = int(np.prod(shape))
            out[name] = slice(start, start + size)
            start += size
        return out

    def indices(self, names: tuple[str, ...]) -> tuple[int, ...]:
        """Positions in the vector of the named fields, in layout order."""
        offsets = self.offsets()
        return tuple(int(i) for name, _ in self.fields if name in names
                     for i in range(offsets[name].start, offsets[name].stop))

    def pack(self, values: dict[str, np.ndarray], batch: tuple[int, ...]) -> np.ndarray:
        return np.concatenate([np.reshape(values[name], batch + (-1,)) for name, _ in self.fields], axis=-1)

    def unpack(self, vector: Array) -> dict[str, Array]:
        batch = vector.shape[:-1]
        return {name: vector[..., s].reshape(batch + shape) for (name, shape), s in
                zip(self.fields, self.offsets().values())}


def is_pca_hand(layout: Layout, name: str) -> bool:
    return name.endswith("hand_pose") and len(dict(layout.fields)[name]) == 1


FIRST_JOINT = {"global_orient": 0, "body_pose": 1, "jaw_pose": tables.JOINT_INDEX["jaw"],
               "leye_pose": tables.JOINT_INDEX["left_eye_smplhf"], "reye_pose": tables.JOINT_INDEX["right_eye_smplhf"],
               "left_hand_pose": tables.LEFT_HAND_JOINTS[0], "right_hand_pose": tables.RIGHT_HAND_JOINTS[0]}
"""Full-pose joint of each rotation field's first axis-angle."""
