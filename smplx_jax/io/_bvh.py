"""BVH (Biovision Hierarchy) motion: a skeleton from rest joints and local joint rotations per frame.

Layout: `HIERARCHY` with the root joint (OFFSET 0 0 0, channels `Xposition Yposition Zposition Zrotation Xrotation
Yrotation`) and every other joint (OFFSET = its rest position minus its parent's, channels `Zrotation Xrotation
Yrotation`), an `End Site` under each leaf (half the leaf's own offset further on); `MOTION` with `Frames: F`,
`Frame Time: 1 / fps` and one line per frame: the root position (rest root joint + translation), then each joint's
rotation as intrinsic Z, X, Y Euler angles in degrees (the matrix `Rz Rx Ry`), joints in hierarchy order.

SMPL-X's rest frames are all aligned with the world, so a joint's world transform is its parent's times a
translation by its offset times its local rotation: exactly BVH's forward kinematics. With `up_axis="z"` the Z-up
world (the calibrations') is turned into BVH's usual Y-up by `C = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]`: positions and
offsets `C p`, rotations `C R Cᵀ`.
"""

from __future__ import annotations

import numpy as np

from smplx_jax.io._atomic import atomic_write

Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""(x, y, z) Z-up -> (x, z, -y) Y-up: a rotation of -90 degrees about x."""
UNITS = {"m": 1.0, "cm": 100.0, "mm": 1000.0}
GIMBAL_EPS = 1e-9  # |cos X| below this: the Z-X-Y decomposition puts all of the remaining rotation on Z
END_SITE_FRACTION = 0.5


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    """`(..., 3)` axis-angle -> `(..., 3, 3)` rotation matrices (Rodrigues; exact at zero angle)."""
    angle = np.linalg.norm(axis_angle, axis=-1)
    k = axis_angle / np.where(angle > 0, angle, 1.0)[..., None]  # unit axis, 0 at zero angle
    K = np.zeros(axis_angle.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = k[..., 2], -k[..., 1], k[..., 0]
    angle = angle[..., None, None]
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def matrix_to_euler_zxy(R: np.ndarray) -> np.ndarray:
    """`(..., 3, 3)` -> `(..., 3)` angles (z, x, y) in radians with `R = Rz(z) Rx(x) Ry(y)`.

    R = Rz Rx Ry has R[2, 1] = sin x, R[0, 1] = -sin z cos x, R[1, 1] = cos z cos x, R[2, 0] = -cos x sin y,
    R[2, 2] = cos x cos y. At cos x = 0 only z + y (or z - y) is defined: y is set to 0.
    """
    cos_x = np.sqrt(R[..., 0, 1] ** 2 + R[..., 1, 1] ** 2)
    x = np.arctan2(R[..., 2, 1], cos_x)  # accurate near +-90 degrees, where arcsin is not
    regular = cos_x > GIMBAL_EPS
    z = np.where(regular, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    y = np.where(regular, np.arctan2(-R[..., 2, 0], R[..., 2, 2]), 0.0)
    return np.stack([z, x, y], axis=-1)


def _check(name: str, array, shape: tuple) -> np.ndarray:
    array = np.asarray(array, dtype=np.float64)
    if array.ndim != len(shape) or any(s is not None and a != s for a, s in zip(array.shape, shape)):
        expected = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"save_bvh: {name}: shape {array.shape} found, expected {expected}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"save_bvh: {name}: non-finite values; expected finite numbers")
    return array


def _number(value: float) -> str:
    return f"{value:.6f}"


def bvh_text(*, rest_joints, parents, poses, transl, fps: float, joint_names=None, up_axis: str = "z",
             units: str = "m") -> str:
    """The BVH text of a motion (see the module docstring; arguments as `save_bvh`)."""
    joints = _check("rest_joints", rest_joints, (None, 3))
    num_joints = len(joints)
    parents = [int(p) for p in np.asarray(parents).ravel()]
    if len(parents) != num_joints or parents[0] != -1 or any(not 0 <= p < j for j, p in enumerate(parents) if j):
        raise ValueError(f"save_bvh: parents: {parents} found, expected {num_joints} entries, -1 for joint 0 and a "
                         f"smaller joint index for every other joint")
    poses = _check("poses", poses, (None, num_joints, 3))
    transl = _check("transl", transl, (len(poses), 3))
    if not (np.isfinite(fps) and fps > 0) or len(poses) == 0:
        raise ValueError(f"save_bvh: fps {fps} and {len(poses)} frames found, expected fps > 0 and at least one "
                         f"frame")
    if up_axis not in ("y", "z"):
        raise ValueError(f"save_bvh: up_axis: {up_axis!r} found, expected 'y' or 'z'")
    if units not in UNITS:
        raise ValueError(f"save_bvh: units: {units!r} found, expected one of {list(UNITS)}")
    names = [f"joint_{j}" for j in range(num_joints)] if joint_names is None else [str(n) for n in joint_names]
    if len(names) != num_joints or len(set(names)) != num_joints or any(not n or any(c.isspace() for c in n)
                                                                        for n in names):
        raise ValueError(f"save_bvh: joint_names: expected {num_joints} distinct names without spaces")
    C = Z_UP_TO_Y_UP if up_axis == "z" else np.eye(3)
    scale = UNITS[units]
    rest = joints @ C.T * scale
    offsets = rest - np.where(np.array(parents)[:, None] >= 0, rest[np.maximum(parents, 0)], 0.0)
    offsets[0] = 0.0
    children: dict[int, list[int]] = {j: [] for j in range(num_joints)}
    for j, p in enumerate(parents[1:], start=1):
        children[p].append(j)

    lines = ["HIERARCHY"]
    order: list[int] = []

    def write(j: int, depth: int) -> None:
        pad = "\t" * depth
        order.append(j)
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {' '.join(_number(v) for v in offsets[j])}")
        channels = "6 Xposition Yposition Zposition" if j == 0 else "3"
        lines.append(f"{pad}\tCHANNELS {channels} Zrotation Xrotation Yrotation")
        for child in children[j]:
            write(child, depth + 1)
        if not children[j]:
            tip = offsets[j] * END_SITE_FRACTION if j else np.array([0.0, 0.1 * scale, 0.0])
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{",
                          f"{pad}\t\tOFFSET {' '.join(_number(v) for v in tip)}", f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    write(0, 0)
    rotations = C @ axis_angle_to_matrix(poses) @ C.T  # (F, J, 3, 3) in the BVH axes
    euler = np.degrees(matrix_to_euler_zxy(rotations))[:, order]
    root = (joints[0] + transl) @ C.T * scale
    lines += ["MOTION", f"Frames: {len(poses)}", f"Frame Time: {1.0 / fps:.8f}"]
    for f in range(len(poses)):
        values = np.concatenate([root[f], euler[f].ravel()])
        lines.append(" ".join(_number(v) for v in values))
    return "\n".join(lines) + "\n"


def save_bvh(path, *, rest_joints, parents, poses, transl, fps: float, joint_names=None, up_axis: str = "z",
             units: str = "m") -> None:
    """Write a BVH motion (atomically).

    Args:
        path: output `.bvh`.
        rest_joints: `(J, 3)` rest joint positions of the fitted shape, metres (world axes).
        parents: `(J,)` parent per joint, -1 for the root (joint 0), each parent before its children.
        poses: `(F, J, 3)` local axis-angle rotations (absolute hand rotations, see `full_pose`).
        transl: `(F, 3)` root translation, metres.
        fps: frames per second (`Frame Time` = 1 / fps).
        joint_names: `J` names without spaces (default `joint_<i>`).
        up_axis: "z" when the world is Z-up (turned into BVH's Y-up), "y" when it already is.
        units: "m", "cm" or "mm" for offsets and positions.
    """
    text = bvh_text(rest_joints=rest_joints, parents=parents, poses=poses, transl=transl, fps=fps,
                    joint_names=joint_names, up_axis=up_axis, units=units)
    with atomic_write(path) as temp:
        temp.write_text(text)
