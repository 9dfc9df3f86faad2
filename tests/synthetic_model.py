"""Deterministic synthetic SMPL-X model files in the official layout, for tests and benchmarks.

The real SMPL-X files are licensed and never needed: this module writes files with the same keys, shapes and
conventions as the official release (``SMPLX_NEUTRAL.npz`` / ``.pkl``, smplx 0.1.28 layout) and random but plausible
contents:

- a T-pose skeleton about 1.7 m tall (y up, x towards the subject's left, z forward) with SMPL-X's real kinematic tree;
- 10,475 vertices scattered along the bones of that skeleton (the 21 vertices that smplx picks as extra joints sit
  where their names say: nose, eyes, ears, toes, heels, fingertips);
- skinning weights local to each vertex's bone (its joint, the parent, a little of the child), rows summing to one;
- a sparse ``J_regressor`` (12 nearest vertices per joint, positive weights, rows summing to one);
- small smooth blend shapes (centimetres per unit coefficient), expression components on the head only;
- orthonormal hand PCA bases, small hand means, landmark faces on the head with barycentric coordinates.

Skinning weights, regressor rows and barycentric coordinates are multiples of 2**-16 whose rows sum to exactly one
(so "zero pose gives the shaped template" holds to rounding, not to 1e-7). Every float is rounded to float32 and
stored as float64 (as the official files are), so a reader that casts to
float32 (the reference ``smplx`` package does) sees exactly the same numbers as one that keeps float64.

Run ``python tests/synthetic_model.py OUT.npz [--components 400]`` to write one by hand.
"""

from __future__ import annotations

import argparse
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse
import scipy.spatial

NUM_VERTICES = 10475
NUM_FACES = 20908
NUM_JOINTS = 55
NUM_POSE_BASIS = (NUM_JOINTS - 1) * 9  # 486: (R - I) of every joint but the root
NUM_LANDMARKS = 51
NUM_DYNAMIC_ANGLES = 79
NUM_DYNAMIC_LANDMARKS = 17
ROOT_PARENT = 2**32 - 1  # how the official kintree_table stores the root's parent
REGRESSOR_VERTICES_PER_JOINT = 12
DYADIC_BITS = 16
"""Weights, regressor rows and barycentric coordinates are multiples of 2**-16, so their rows sum to exactly 1."""

# SMPL-X kinematic tree (smplx 0.1.28, kintree_table[0] of the official files).
SMPLX_PARENTS = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15,
    20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
    21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53,
)  # fmt: skip

# The first 55 names of smplx.joint_names.JOINT_NAMES.
SMPLX_JOINT_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "jaw", "left_eye_smplhf",
    "right_eye_smplhf",
    "left_index1", "left_index2", "left_index3", "left_middle1", "left_middle2", "left_middle3",
    "left_pinky1", "left_pinky2", "left_pinky3", "left_ring1", "left_ring2", "left_ring3",
    "left_thumb1", "left_thumb2", "left_thumb3",
    "right_index1", "right_index2", "right_index3", "right_middle1", "right_middle2", "right_middle3",
    "right_pinky1", "right_pinky2", "right_pinky3", "right_ring1", "right_ring2", "right_ring3",
    "right_thumb1", "right_thumb2", "right_thumb3",
)  # fmt: skip

# smplx.vertex_ids.vertex_ids["smplx"] in VertexJointSelector order, with the joint each one hangs from and its
# offset (m) from that joint in the rest pose.
EXTRA_VERTICES = (
    ("nose", 9120, 15, (0.0, 0.02, 0.11)),
    ("reye", 9929, 24, (0.0, 0.0, 0.012)),
    ("leye", 9448, 23, (0.0, 0.0, 0.012)),
    ("rear", 616, 15, (-0.075, 0.03, 0.0)),
    ("lear", 6, 15, (0.075, 0.03, 0.0)),
    ("LBigToe", 5770, 10, (0.02, -0.05, 0.12)),
    ("LSmallToe", 5780, 10, (0.07, -0.05, 0.10)),
    ("LHeel", 8846, 7, (0.0, -0.07, -0.06)),
    ("RBigToe", 8463, 11, (-0.02, -0.05, 0.12)),
    ("RSmallToe", 8474, 11, (-0.07, -0.05, 0.10)),
    ("RHeel", 8635, 8, (0.0, -0.07, -0.06)),
    ("lthumb", 5361, 39, (0.02, -0.005, 0.015)),
    ("lindex", 4933, 27, (0.025, 0.0, 0.0)),
    ("lmiddle", 5058, 30, (0.025, 0.0, 0.0)),
    ("lring", 5169, 36, (0.025, 0.0, 0.0)),
    ("lpinky", 5286, 33, (0.02, 0.0, 0.0)),
    ("rthumb", 8079, 54, (-0.02, -0.005, 0.015)),
    ("rindex", 7669, 42, (-0.025, 0.0, 0.0)),
    ("rmiddle", 7794, 45, (-0.025, 0.0, 0.0)),
    ("rring", 7905, 51, (-0.025, 0.0, 0.0)),
    ("rpinky", 8022, 48, (-0.02, 0.0, 0.0)),
)

# Rest-pose joint locations of the left side and the midline (m); the right side mirrors x.
_LEFT_AND_MID_JOINTS = {
    "pelvis": (0.0, -0.35, 0.01),
    "left_hip": (0.06, -0.44, -0.01),
    "spine1": (0.0, -0.24, -0.02),
    "left_knee": (0.10, -0.81, -0.02),
    "spine2": (0.0, -0.11, 0.0),
    "left_ankle": (0.07, -1.19, -0.05),
    "spine3": (0.0, -0.05, 0.02),
    "left_foot": (0.11, -1.24, 0.07),
    "neck": (0.0, 0.18, -0.03),
    "left_collar": (0.07, 0.10, -0.01),
    "head": (0.0, 0.33, 0.0),
    "left_shoulder": (0.17, 0.13, -0.02),
    "left_elbow": (0.42, 0.11, -0.04),
    "left_wrist": (0.66, 0.12, -0.04),
    "jaw": (0.0, 0.31, 0.05),
    "left_eye_smplhf": (0.03, 0.39, 0.08),
    "left_index1": (0.75, 0.11, -0.01), "left_index2": (0.785, 0.11, -0.01), "left_index3": (0.81, 0.11, -0.01),
    "left_middle1": (0.755, 0.11, -0.035), "left_middle2": (0.795, 0.11, -0.035),
    "left_middle3": (0.82, 0.11, -0.035),
    "left_pinky1": (0.73, 0.105, -0.08), "left_pinky2": (0.755, 0.105, -0.08), "left_pinky3": (0.775, 0.105, -0.08),
    "left_ring1": (0.745, 0.108, -0.058), "left_ring2": (0.78, 0.108, -0.058), "left_ring3": (0.805, 0.108, -0.058),
    "left_thumb1": (0.69, 0.10, 0.0), "left_thumb2": (0.715, 0.09, 0.025), "left_thumb3": (0.74, 0.085, 0.04),
}  # fmt: skip

# The bone each joint's vertices are scattered along: joint -> (end point, radius m).
_MAIN_CHILD = {"pelvis": "spine1", "spine3": "neck", "left_wrist": "left_middle1", "right_wrist": "right_middle1"}


def rest_skeleton() -> np.ndarray:
    """The synthetic T-pose skeleton: (55, 3) joint locations in metres."""
    joints = np.zeros((NUM_JOINTS, 3))
    for j, name in enumerate(SMPLX_JOINT_NAMES):
        if name in _LEFT_AND_MID_JOINTS:
            joints[j] = _LEFT_AND_MID_JOINTS[name]
        else:
            mirrored = "left_" + name.removeprefix("right_")
            x, y, z = _LEFT_AND_MID_JOINTS[mirrored]
            joints[j] = (-x, y, z)
    return joints


def _bone_ends_and_radii(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each joint, the end point of its bone (the main child, or a short extension for a leaf) and a radius."""
    children: dict[int, list[int]] = {j: [] for j in range(NUM_JOINTS)}
    for j, p in enumerate(SMPLX_PARENTS[1:], start=1):
        children[p].append(j)
    ends = np.zeros_like(joints)
    radii = np.zeros(NUM_JOINTS)
    for j, name in enumerate(SMPLX_JOINT_NAMES):
        main = _MAIN_CHILD.get(name)
        if main is not None:
            ends[j] = joints[SMPLX_JOINT_NAMES.index(main)]
        elif children[j]:
            ends[j] = joints[children[j][0]]
        elif name == "head":
            ends[j] = joints[j] + (0.0, 0.2, 0.0)
        else:  # leaves: extend the parent bone by 60 %
            p = SMPLX_PARENTS[j]
            ends[j] = joints[j] + 0.6 * (joints[j] - joints[p])
        if "index" in name or "middle" in name or "ring" in name or "pinky" in name or "thumb" in name:
            radii[j] = 0.009
        elif name in ("head",):
            radii[j] = 0.09
        elif name in ("jaw",):
            radii[j] = 0.05
        elif "eye" in name:
            radii[j] = 0.012
        elif name in ("pelvis", "spine1", "spine2", "spine3"):
            radii[j] = 0.13
        elif "hip" in name or "knee" in name:
            radii[j] = 0.065
        elif "ankle" in name or "foot" in name or "wrist" in name:
            radii[j] = 0.04
        else:
            radii[j] = 0.05
    return ends, radii


def _vertex_counts() -> np.ndarray:
    """How many vertices hang from each joint (sums to NUM_VERTICES); a face and hands as dense as SMPL-X's."""
    counts = np.zeros(NUM_JOINTS, dtype=np.int64)
    for j, name in enumerate(SMPLX_JOINT_NAMES):
        if j >= 25:
            counts[j] = 40  # finger segments
        elif name == "head":
            counts[j] = 2400
        elif name == "jaw":
            counts[j] = 500
        elif "eye" in name:
            counts[j] = 120
        elif "wrist" in name:
            counts[j] = 180
        else:
            counts[j] = 1  # filled below
    body = [j for j in range(NUM_JOINTS) if counts[j] == 1]
    rest = NUM_VERTICES - int(counts.sum()) + len(body)
    counts[body] = rest // len(body)
    counts[body[0]] += rest - (rest // len(body)) * len(body)
    return counts


def _round32(x: np.ndarray) -> np.ndarray:
    """Round to float32 and store as float64, so float32 and float64 readers see identical numbers."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def _dyadic_rows(x: np.ndarray) -> np.ndarray:
    """Non-negative rows (last axis) rounded to multiples of 2**-DYADIC_BITS that sum to exactly one, in float32
    and in float64 alike (the largest entry of each row takes up the rounding)."""
    scale = 2.0**DYADIC_BITS
    x = np.asarray(x, dtype=np.float64)
    ticks = np.round(x / x.sum(axis=-1, keepdims=True) * scale)
    largest = np.argmax(ticks, axis=-1)[..., None]
    short = scale - ticks.sum(axis=-1, keepdims=True)
    np.put_along_axis(ticks, largest, np.take_along_axis(ticks, largest, axis=-1) + short, axis=-1)
    return ticks / scale


def make_model_data(num_components: int = 20, seed: int = 0) -> dict[str, Any]:
    """Build the contents of a synthetic SMPL-X file, keyed as the official ``.npz``.

    Args:
        num_components: shape plus expression components in ``shapedirs``: 20 (10 + 10, older files) or 400
            (300 + 100, current files).
        seed: seed of the random generator; the same seed gives the same bytes.

    Returns:
        ``{key: value}`` with ``v_template (V,3)``, ``f (F,3) int32``, ``shapedirs (V,3,num_components)``,
        ``posedirs (V,3,486)``, ``J_regressor (55,V)`` dense, ``weights (V,55)``, ``kintree_table (2,55) int64``,
        ``hands_componentsl/r (45,45)``, ``hands_meanl/r (45,)``, ``lmk_faces_idx (51,)``, ``lmk_bary_coords (51,3)``,
        ``dynamic_lmk_faces_idx (79,17)``, ``dynamic_lmk_bary_coords (79,17,3)``, ``joint2num``, ``part2num`` (dicts).
    """
    if num_components not in (20, 400):
        raise ValueError(f"num_components must be 20 or 400 (the official layouts), got {num_components}")
    rng = np.random.default_rng(seed)
    joints = rest_skeleton()
    ends, radii = _bone_ends_and_radii(joints)
    counts = _vertex_counts()

    # Vertices: point on the bone plus a radial offset. home[v] is the joint a vertex hangs from, t[v] where along.
    home = np.repeat(np.arange(NUM_JOINTS), counts)
    home = home[rng.permutation(NUM_VERTICES)]
    t = rng.uniform(0.0, 1.0, NUM_VERTICES)
    radial = rng.normal(size=(NUM_VERTICES, 3))
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    radius = radii[home] * rng.uniform(0.6, 1.0, NUM_VERTICES)
    v_template = joints[home] + t[:, None] * (ends[home] - joints[home]) + radius[:, None] * radial
    for _, vertex, joint, offset in EXTRA_VERTICES:
        home[vertex] = joint
        t[vertex] = 0.5
        v_template[vertex] = joints[joint] + np.asarray(offset)

    # Skinning weights: mostly the home joint, blended towards the parent near the joint, a little of the child.
    parents = np.asarray(SMPLX_PARENTS)
    weights = np.zeros((NUM_VERTICES, NUM_JOINTS))
    rows = np.arange(NUM_VERTICES)
    weights[rows, home] = 0.6 + 0.4 * t
    has_parent = parents[home] >= 0
    weights[rows[has_parent], parents[home[has_parent]]] += 0.4 * (1.0 - t[has_parent])
    first_child = np.full(NUM_JOINTS, -1)
    for j in range(NUM_JOINTS - 1, 0, -1):
        first_child[parents[j]] = j
    has_child = first_child[home] >= 0
    weights[rows[has_child], first_child[home[has_child]]] += 0.1 * t[has_child] * rng.uniform(size=has_child.sum())
    weights = _dyadic_rows(weights)

    # Joint regressor: 12 nearest vertices of each joint, positive weights summing to one.
    tree = scipy.spatial.cKDTree(v_template)
    _, nearest = tree.query(joints, k=REGRESSOR_VERTICES_PER_JOINT)
    regressor = np.zeros((NUM_JOINTS, NUM_VERTICES))
    for j in range(NUM_JOINTS):
        w = rng.uniform(0.5, 1.5, REGRESSOR_VERTICES_PER_JOINT)
        regressor[j, nearest[j]] = w / w.sum()
    regressor = _dyadic_rows(regressor)

    # Faces: each vertex with two of its 8 nearest neighbours, cycled until there are NUM_FACES.
    _, neighbours = tree.query(v_template, k=9)
    face_first = np.concatenate([rng.permutation(NUM_VERTICES), rng.permutation(NUM_VERTICES)])
    face_first = np.concatenate([face_first, rng.permutation(NUM_VERTICES)])[:NUM_FACES]
    picks = np.argsort(rng.uniform(size=(NUM_FACES, 8)), axis=1)[:, :2] + 1
    faces = np.stack(
        [face_first, neighbours[face_first, picks[:, 0]], neighbours[face_first, picks[:, 1]]], axis=1
    ).astype(np.int32)

    # Blend shapes: smooth per-joint displacement fields carried by the weights, plus a little per-vertex noise.
    num_shape = 10 if num_components == 20 else 300
    head_mask = np.isin(home, [SMPLX_JOINT_NAMES.index(n) for n in ("head", "jaw")]).astype(np.float64)
    fields = rng.normal(scale=0.01, size=(NUM_JOINTS, 3 * num_components)) / np.sqrt(
        1.0 + np.repeat(np.arange(num_components), 3) / 10.0
    )
    shapedirs = (weights @ fields).reshape(NUM_VERTICES, 3, num_components)
    shapedirs += rng.normal(scale=0.001, size=shapedirs.shape)
    shapedirs[:, :, num_shape:] *= head_mask[:, None, None]  # expression moves the face only
    shapedirs = _round32(shapedirs)
    posedirs = (weights @ rng.normal(scale=0.01, size=(NUM_JOINTS, 3 * NUM_POSE_BASIS))).reshape(
        NUM_VERTICES, 3, NUM_POSE_BASIS
    )
    posedirs += rng.normal(scale=0.0005, size=posedirs.shape)
    posedirs = _round32(posedirs)

    hands = {}
    for side in "lr":
        q, r = np.linalg.qr(rng.normal(size=(45, 45)))
        hands[f"hands_components{side}"] = _round32(q * np.sign(np.diag(r)))
        hands[f"hands_mean{side}"] = _round32(rng.normal(scale=0.15, size=45))

    face_vertices = head_mask[faces].all(axis=1) & (v_template[faces[:, 0], 2] > 0.0)
    face_ids = np.flatnonzero(face_vertices)
    lmk_faces_idx = rng.choice(face_ids, NUM_LANDMARKS, replace=False).astype(np.int64)
    lmk_bary_coords = _dyadic_rows(rng.dirichlet(np.ones(3), NUM_LANDMARKS))
    dynamic_faces = rng.choice(face_ids, (NUM_DYNAMIC_ANGLES, NUM_DYNAMIC_LANDMARKS)).astype(np.int64)
    dynamic_bary = _dyadic_rows(rng.dirichlet(np.ones(3), (NUM_DYNAMIC_ANGLES, NUM_DYNAMIC_LANDMARKS)))

    kintree = np.stack([parents, np.arange(NUM_JOINTS)]).astype(np.int64)
    kintree[0, 0] = ROOT_PARENT
    return {
        "v_template": _round32(v_template),
        "f": faces,
        "shapedirs": shapedirs,
        "posedirs": posedirs,
        "J_regressor": regressor,
        "weights": weights,
        "kintree_table": kintree,
        **hands,
        "lmk_faces_idx": lmk_faces_idx,
        "lmk_bary_coords": lmk_bary_coords,
        "dynamic_lmk_faces_idx": dynamic_faces,
        "dynamic_lmk_bary_coords": dynamic_bary,
        "joint2num": {name: j for j, name in enumerate(SMPLX_JOINT_NAMES)},
        "part2num": {"global": 0, "body": 1, "head": 2, "leftHand": 3, "rightHand": 4},
    }


def write_npz(path: str | Path, data: dict[str, Any]) -> Path:
    """Write ``data`` as the official ``.npz`` does: dicts become pickled 0-d object arrays."""
    path = Path(path)
    arrays = {k: (np.array(v, dtype=object) if isinstance(v, dict) else v) for k, v in data.items()}
    with open(path, "wb") as f:  # an open file keeps numpy from appending ".npz" to odd suffixes
        np.savez(f, **arrays)
    return path


def write_pkl(path: str | Path, data: dict[str, Any]) -> Path:
    """Write ``data`` as the official ``.pkl`` does: a pickled dict (readable with ``encoding="latin1"``),
    ``J_regressor`` a ``scipy.sparse.csc_matrix``, ``f`` and ``kintree_table`` uint32, no chumpy objects."""
    path = Path(path)
    out = dict(data)
    if "J_regressor" in out:
        out["J_regressor"] = scipy.sparse.csc_matrix(out["J_regressor"])
    if "f" in out:
        out["f"] = np.asarray(out["f"]).astype(np.uint32)
    if "kintree_table" in out:
        out["kintree_table"] = np.asarray(out["kintree_table"]).astype(np.uint32)
    with open(path, "wb") as f:
        pickle.dump(out, f, protocol=2)
    return path


def write_synthetic_model(path: str | Path, *, num_components: int = 20, seed: int = 0) -> Path:
    """Write a synthetic SMPL-X model to ``path`` (``.npz`` or ``.pkl``, by suffix)."""
    path = Path(path)
    data = make_model_data(num_components, seed)
    if path.suffix == ".pkl":
        return write_pkl(path, data)
    return write_npz(path, data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", help="output file, .npz or .pkl")
    parser.add_argument("--components", type=int, default=20, choices=(20, 400), help="shape + expression comps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(write_synthetic_model(args.path, num_components=args.components, seed=args.seed))


if __name__ == "__main__":
    main()
