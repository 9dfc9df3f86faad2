"""One animated, skinned glTF binary (GLB) of a posed SMPL-X sequence, for Blender and web viewers.

Structure: two scene roots, the skinned mesh node `body` (at the root, as glTF asks of skinned meshes: its own
transform would be ignored) and a `world` node (turning a Z-up world into glTF's Y-up when `up_axis="z"`) holding the
skeleton of 55 joint nodes; the skinning carries the mesh with the skeleton's world node. Each joint node's rest translation is its offset from its parent's rest joint (the
root's is the rest root joint); the animation sets every joint's local rotation per frame (the SMPL-X pose,
quaternions, linear interpolation) and the root's translation (rest root joint + `transl`). Inverse bind matrices
are translations by minus the rest joints, so the glTF skinning reproduces SMPL-X's linear blend skinning exactly,
except for the pose-corrective blend shapes (which glTF cannot express: a few millimetres at bent elbows and knees)
and the weights beyond the 8 largest per vertex. Optional morph targets (the expression directions) are applied
before skinning, as SMPL-X's blend shapes are, and animated per frame by a `weights` channel on the mesh node (their
names in the mesh's `extras.targetNames`, which Blender reads as shape-key names). The frame rate and frame count are
recorded in `asset.extras`, the scene's and the animation's `extras` (`fps`, `num_frames`); the animation's times are
frame / fps seconds, as glTF defines them. Blender's importer (glTF-Blender-IO, `blender/imp/animation_node.py`) reads
no frame rate from the file: it puts a key at time t on frame t × the scene's frame rate (24 by default, so a 60 fps
fit's 100 frames span 0-39.6); set the scene's Frame Rate to the fit's fps before importing and keys land on frames
0 .. F-1 (checked with bpy 5.0.1). Blender imports the scene's `extras` as custom properties of its scene (`fps`).
`asset.extras` also carries the caller's `metadata` (a fit's body model: `model_name`, `model_sha256`, `gender`).
"""

from __future__ import annotations

import numpy as np

from smplx_jax.io._atomic import atomic_write
from smplx_jax.io._glb import TARGET_ARRAY, TARGET_ELEMENTS, GltfBuffer, glb_bytes

MAX_INFLUENCES = 8  # two JOINTS_n / WEIGHTS_n sets; Blender and three.js read both
WEIGHT_EPS = 1e-8  # skinning weights at or below this count as zero
Z_UP_TO_Y_UP = [-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)]  # quaternion (x, y, z, w) of -90° about x


def quaternions_from_axis_angle(axis_angle: np.ndarray) -> np.ndarray:
    """`(..., 3)` axis-angle -> `(..., 4)` unit quaternions (x, y, z, w); exact at zero angle."""
    angle = np.linalg.norm(axis_angle, axis=-1, keepdims=True)
    # sin(angle / 2) / angle = 0.5 sinc(angle / (2 pi)), with numpy's normalised sinc (finite at 0)
    xyz = axis_angle * 0.5 * np.sinc(angle / (2 * np.pi))
    return np.concatenate([xyz, np.cos(angle / 2)], axis=-1)


def _continuous(quaternions: np.ndarray) -> np.ndarray:
    """Flip signs along the frame axis 0 so consecutive quaternions lie in one hemisphere (no interpolation flips)."""
    out = quaternions.copy()
    for f in range(1, len(out)):
        flip = np.sum(out[f] * out[f - 1], axis=-1) < 0
        out[f][flip] *= -1
    return out


def _top_influences(weights: np.ndarray, max_influences: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Up to `max_influences` largest weights per vertex, renormalised, as 4-wide JOINTS_n / WEIGHTS_n sets."""
    used = int(np.max(np.sum(weights > WEIGHT_EPS, axis=1)))
    width = 4 * int(np.ceil(min(max(used, 1), max_influences) / 4))
    order = np.argsort(-weights, axis=1, kind="stable")[:, :width]
    top = np.take_along_axis(weights, order, axis=1)
    top = np.where(top > WEIGHT_EPS, top, 0.0)
    top = top / np.sum(top, axis=1, keepdims=True)
    order = np.where(top > 0, order, 0)
    index_type = np.uint8 if weights.shape[1] <= 256 else np.uint16
    joints = [order[:, i:i + 4].astype(index_type) for i in range(0, width, 4)]
    values = [top[:, i:i + 4].astype(np.float32) for i in range(0, width, 4)]
    return joints, values


def _check(name: str, array, shape: tuple) -> np.ndarray:
    array = np.asarray(array)
    if array.ndim != len(shape) or any(s is not None and a != s for a, s in zip(array.shape, shape)):
        expected = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"save_animated_glb: {name}: shape {array.shape} found, expected {expected}")
    if np.issubdtype(array.dtype, np.floating) and not np.all(np.isfinite(array)):
        raise ValueError(f"save_animated_glb: {name}: non-finite values; expected finite numbers")
    return array


def save_animated_glb(path, *, rest_vertices, faces, rest_joints, parents, weights, poses, transl, fps: float,
                      joint_names=None, up_axis: str = "z", max_influences: int = MAX_INFLUENCES,
                      morph_targets=None, morph_weights=None, morph_names=None, metadata=None) -> None:
    """Write a skinned, animated GLB (atomically).

    Args:
        path: output `.glb`.
        rest_vertices: `(V, 3)` the shaped rest mesh (template + shape and expression blend shapes), metres.
        faces: `(Fc, 3)` triangle indices.
        rest_joints: `(J, 3)` rest joint positions of that shape (`BodyOutput.rest_joints`), metres.
        parents: `(J,)` parent index per joint, -1 for the root (joint 0).
        weights: `(V, J)` skinning weights.
        poses: `(F, J, 3)` local axis-angle rotations (absolute, see `full_pose`).
        transl: `(F, 3)` root translation, metres.
        fps: frames per second.
        joint_names: `J` names for the joint nodes (default `joint_<i>`).
        up_axis: "z" if the world is Z-up (converted to glTF's Y-up by the world node), "y" if already Y-up.
        max_influences: most skinning influences kept per vertex (4 or 8).
        morph_targets: `(T, V, 3)` rest-pose vertex offsets per unit weight (e.g. the expression directions), or None.
        morph_weights: `(F, T)` weight of each target per frame (e.g. the expression coefficients); with targets.
        morph_names: `T` target names (default `target_<i>`).
        metadata: JSON-serialisable values added to `asset.extras` (e.g. the body model's name and gender), or None.
    """
    vertices = _check("rest_vertices", rest_vertices, (None, 3)).astype(np.float32)
    faces = _check("faces", faces, (None, 3))
    joints = _check("rest_joints", rest_joints, (None, 3)).astype(np.float64)
    num_joints = len(joints)
    parents = [int(p) for p in _check("parents", parents, (num_joints,))]
    weights = _check("weights", weights, (len(vertices), num_joints)).astype(np.float64)
    if np.any(weights < 0) or np.any(np.sum(weights, axis=1) <= WEIGHT_EPS):
        raise ValueError("save_animated_glb: weights: negative weights or a vertex without weights found; expected "
                         "non-negative weights with a positive sum per vertex")
    poses = _check("poses", poses, (None, num_joints, 3)).astype(np.float64)
    transl = _check("transl", transl, (len(poses), 3)).astype(np.float64)
    if parents[0] != -1 or any(not 0 <= p < j for j, p in enumerate(parents) if j > 0):
        raise ValueError(f"save_animated_glb: parents: {parents} found, expected -1 for joint 0 and a smaller "
                         f"joint index for every other joint")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"save_animated_glb: faces: indices outside [0, {len(vertices)})")
    if up_axis not in ("y", "z"):
        raise ValueError(f"save_animated_glb: up_axis: {up_axis!r} found, expected 'y' or 'z'")
    if max_influences not in (4, 8):
        raise ValueError(f"save_animated_glb: max_influences: {max_influences} found, expected 4 or 8")
    if not (np.isfinite(fps) and fps > 0) or len(poses) == 0:
        raise ValueError(f"save_animated_glb: fps {fps} and {len(poses)} frames found, expected fps > 0 and "
                         f"at least one frame")
    names = [f"joint_{j}" for j in range(num_joints)] if joint_names is None else [str(n) for n in joint_names]
    if (morph_targets is None) != (morph_weights is None):
        raise ValueError("save_animated_glb: morph_targets and morph_weights: one given without the other; expected "
                         "both or neither")
    targets = (np.zeros((0, len(vertices), 3)) if morph_targets is None
               else _check("morph_targets", morph_targets, (None, len(vertices), 3)).astype(np.float32))
    target_weights = (np.zeros((len(poses), 0)) if morph_weights is None
                      else _check("morph_weights", morph_weights, (len(poses), len(targets))).astype(np.float32))
    target_names = ([f"target_{t}" for t in range(len(targets))] if morph_names is None
                    else [str(n) for n in morph_names])
    if len(target_names) != len(targets):
        raise ValueError(f"save_animated_glb: morph_names: {len(target_names)} names found, expected {len(targets)}")

    buffer = GltfBuffer()
    attributes = {"POSITION": buffer.add(vertices, target=TARGET_ARRAY, with_bounds=True)}
    skin_joints, skin_weights = _top_influences(weights, max_influences)
    for i, (joint_set, weight_set) in enumerate(zip(skin_joints, skin_weights)):
        attributes[f"JOINTS_{i}"] = buffer.add(joint_set, target=TARGET_ARRAY)
        attributes[f"WEIGHTS_{i}"] = buffer.add(weight_set, target=TARGET_ARRAY)
    indices = buffer.add(faces.astype(np.uint32).reshape(-1), target=TARGET_ELEMENTS)
    morph = [{"POSITION": buffer.add(np.ascontiguousarray(target), target=TARGET_ARRAY, with_bounds=True)}
             for target in targets]
    inverse_bind = np.tile(np.eye(4), (num_joints, 1, 1))
    inverse_bind[:, :3, 3] = -joints
    # glTF matrices are column-major: store the transpose of each row-major matrix
    inverse_bind_accessor = buffer.add(np.transpose(inverse_bind, (0, 2, 1)).reshape(num_joints, 16)
                                       .astype(np.float32), accessor_type="MAT4")

    first_joint_node = 2
    offsets = joints - np.where(np.array(parents)[:, None] >= 0, joints[np.maximum(parents, 0)], 0.0)
    offsets[0] = joints[0]
    joint_nodes = [{"name": names[j], "translation": offsets[j].tolist(),
                    "children": [first_joint_node + k for k in range(num_joints) if parents[k] == j]}
                   for j in range(num_joints)]
    for node in joint_nodes:
        if not node["children"]:
            del node["children"]
    world = {"name": "world", "children": [first_joint_node]}
    if up_axis == "z":
        world["rotation"] = Z_UP_TO_Y_UP
    nodes = [{"name": "body", "mesh": 0, "skin": 0}, world, *joint_nodes]

    times = buffer.add((np.arange(len(poses)) / fps).astype(np.float32), with_bounds=True)
    rotations = _continuous(quaternions_from_axis_angle(poses)).astype(np.float32)
    samplers, channels = [], []
    for j in range(num_joints):
        samplers.append({"input": times, "output": buffer.add(rotations[:, j]), "interpolation": "LINEAR"})
        channels.append({"sampler": j, "target": {"node": first_joint_node + j, "path": "rotation"}})
    root_positions = (joints[0] + transl).astype(np.float32)
    samplers.append({"input": times, "output": buffer.add(root_positions), "interpolation": "LINEAR"})
    channels.append({"sampler": num_joints, "target": {"node": first_joint_node, "path": "translation"}})
    if len(targets):  # one scalar per target per frame, frame-major
        samplers.append({"input": times, "output": buffer.add(target_weights.reshape(-1)), "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": 0, "path": "weights"}})
    primitive: dict = {"attributes": attributes, "indices": indices, "mode": 4}
    mesh: dict = {"name": "body", "primitives": [primitive]}
    if len(targets):
        primitive["targets"] = morph
        mesh["weights"] = [0.0] * len(targets)
        mesh["extras"] = {"targetNames": target_names}
    timing = {"fps": float(fps), "num_frames": len(poses)}

    document = {
        "asset": {"version": "2.0", "generator": "smplx-jax", "extras": {**(metadata or {}), **timing}},
        "scene": 0, "scenes": [{"nodes": [0, 1], "extras": timing}], "nodes": nodes,
        "meshes": [mesh],
        "skins": [{"joints": list(range(first_joint_node, first_joint_node + num_joints)),
                   "inverseBindMatrices": inverse_bind_accessor, "skeleton": first_joint_node}],
        "animations": [{"name": "fit", "samplers": samplers, "channels": channels, "extras": timing}],
        "buffers": [{"byteLength": buffer.size}],
        "bufferViews": buffer.buffer_views, "accessors": buffer.accessors,
    }
    with atomic_write(path) as temp:
        temp.write_bytes(glb_bytes(document, buffer.binary()))
