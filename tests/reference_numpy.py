"""An independent NumPy float64 SMPL-X forward pass (the semantics of smplx 0.1.28), the tests' oracle.

Written from the SMPL / SMPL-X papers and the reference package's documented behaviour, sharing no code with
``smplx_jax``. Steps, with the paper's names:

1. shape blend: ``v_shaped = T + S·β + E·ψ``;
2. joint regression on the shaped template: ``J = 𝒥 v_shaped``;
3. Rodrigues: axis-angle θ_k → R_k for the 55 joints (hand PCA and hand mean applied first);
4. pose blend: ``v_posed = v_shaped + P·vec(R_k - I, k = 1..54)``;
5. rigid transforms: ``G_k = G_parent(k) · [R_k | J_k - J_parent(k)]``, ``A_k = G_k · [I | -J_k]``;
6. linear blend skinning: ``v = Σ_k w_k A_k v_posed``;
7. 21 vertex joints (smplx's ``VertexJointSelector``) and 51 barycentric face landmarks on the posed mesh;
8. translation added last, to vertices and joints.

Everything runs joint by joint in float64 on flattened batches; it is slow and plain on purpose.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

NUM_JOINTS = 55
NUM_BODY_JOINTS = 21
NUM_HAND_JOINTS = 15

# smplx.vertex_ids.vertex_ids["smplx"], in VertexJointSelector order (face, feet, left tips, right tips).
SMPLX_EXTRA_VERTEX_IDS = (
    9120, 9929, 9448, 616, 6,  # nose, reye, leye, rear, lear
    5770, 5780, 8846, 8463, 8474, 8635,  # LBigToe, LSmallToe, LHeel, RBigToe, RSmallToe, RHeel
    5361, 4933, 5058, 5169, 5286,  # lthumb, lindex, lmiddle, lring, lpinky
    8079, 7669, 7794, 7905, 8022,  # rthumb, rindex, rmiddle, rring, rpinky
)  # fmt: skip

PARAM_SHAPES = {  # per-frame shapes of the axis-angle parameters (hands without PCA)
    "global_orient": (3,),
    "transl": (3,),
    "body_pose": (NUM_BODY_JOINTS, 3),
    "jaw_pose": (3,),
    "leye_pose": (3,),
    "reye_pose": (3,),
    "left_hand_pose": (NUM_HAND_JOINTS, 3),
    "right_hand_pose": (NUM_HAND_JOINTS, 3),
}


def read_model_file(path: str | Path) -> dict[str, Any]:
    """Read an official SMPL-X ``.npz`` or ``.pkl`` into a dict of dense float64/int64 arrays (no chumpy)."""
    path = Path(path)
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=True) as f:
            raw = {k: f[k] for k in f.files}
    elif path.suffix == ".pkl":
        with open(path, "rb") as f:
            raw = pickle.load(f, encoding="latin1")
    else:
        raise ValueError(f"unknown model file extension {path.suffix!r}")
    out = {}
    for key, value in raw.items():
        if hasattr(value, "toarray"):  # scipy.sparse
            value = value.toarray()
        value = np.asarray(value)
        if value.dtype.kind == "f":
            value = value.astype(np.float64)
        elif value.dtype.kind in "iu":
            value = value.astype(np.int64)
        out[key] = value
    return out


@dataclass(frozen=True)
class ReferenceModel:
    """Model arrays in float64 for the chosen options, taken from an official-layout dict."""

    v_template: np.ndarray  # (V, 3)
    shapedirs: np.ndarray  # (V, 3, B)
    exprdirs: np.ndarray  # (V, 3, E)
    posedirs: np.ndarray  # (V, 3, 486)
    J_regressor: np.ndarray  # (55, V)
    weights: np.ndarray  # (V, 55)
    parents: tuple[int, ...]  # (55,), root -1
    faces: np.ndarray  # (F, 3)
    hand_components: tuple[np.ndarray, np.ndarray]  # (P, 45) each, or identity (45, 45) without PCA
    hand_mean: tuple[np.ndarray, np.ndarray]  # (45,) each; zeros with flat_hand_mean
    lmk_faces_idx: np.ndarray  # (51,)
    lmk_bary_coords: np.ndarray  # (51, 3)
    use_pca: bool


def make_reference_model(
    data: dict[str, Any],
    *,
    num_betas: int = 10,
    num_expression: int = 10,
    use_pca: bool = False,
    num_pca_comps: int = 12,
    flat_hand_mean: bool = False,
) -> ReferenceModel:
    """Select the components the options ask for (shape space 300 of 400 components, or 10 of 20)."""
    shapedirs = np.asarray(data["shapedirs"], dtype=np.float64)
    num_shape_space = 300 if shapedirs.shape[-1] >= 400 else 10
    if num_betas > num_shape_space or num_expression > shapedirs.shape[-1] - num_shape_space:
        raise ValueError("more components than the file has")
    parents = np.asarray(data["kintree_table"], dtype=np.int64)[0].copy()
    parents[0] = -1
    if use_pca:
        components = tuple(np.asarray(data[f"hands_components{s}"], dtype=np.float64)[:num_pca_comps] for s in "lr")
    else:
        components = (np.eye(45), np.eye(45))
    mean = tuple(
        np.zeros(45) if flat_hand_mean else np.asarray(data[f"hands_mean{s}"], dtype=np.float64) for s in "lr"
    )
    return ReferenceModel(
        v_template=np.asarray(data["v_template"], dtype=np.float64),
        shapedirs=shapedirs[:, :, :num_betas],
        exprdirs=shapedirs[:, :, num_shape_space : num_shape_space + num_expression],
        posedirs=np.asarray(data["posedirs"], dtype=np.float64),
        J_regressor=np.asarray(data["J_regressor"], dtype=np.float64),
        weights=np.asarray(data["weights"], dtype=np.float64),
        parents=tuple(int(p) for p in parents),
        faces=np.asarray(data["f"], dtype=np.int64),
        hand_components=components,
        hand_mean=mean,
        lmk_faces_idx=np.asarray(data["lmk_faces_idx"], dtype=np.int64),
        lmk_bary_coords=np.asarray(data["lmk_bary_coords"], dtype=np.float64),
        use_pca=use_pca,
    )


def rodrigues(axis_angle: np.ndarray) -> np.ndarray:
    """Axis-angle (N, 3) -> rotation matrices (N, 3, 3): R = I + sin θ K + (1 - cos θ) K², K = [axis]×."""
    axis_angle = np.asarray(axis_angle, dtype=np.float64)
    out = np.empty((axis_angle.shape[0], 3, 3))
    for n, w in enumerate(axis_angle):
        theta = np.linalg.norm(w)
        if theta == 0.0:
            out[n] = np.eye(3)
            continue
        x, y, z = w / theta
        k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        out[n] = np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)
    return out


def full_pose(model: ReferenceModel, params: dict[str, np.ndarray]) -> np.ndarray:
    """One frame's parameters -> axis-angle of all 55 joints (55, 3), hand PCA and hand mean applied."""
    hands = []
    for side, key in enumerate(("left_hand_pose", "right_hand_pose")):
        coeffs = np.asarray(params[key], dtype=np.float64).reshape(-1)
        hands.append((coeffs @ model.hand_components[side] + model.hand_mean[side]).reshape(NUM_HAND_JOINTS, 3))
    return np.concatenate(
        [
            np.asarray(params["global_orient"], dtype=np.float64).reshape(1, 3),
            np.asarray(params["body_pose"], dtype=np.float64).reshape(NUM_BODY_JOINTS, 3),
            np.asarray(params["jaw_pose"], dtype=np.float64).reshape(1, 3),
            np.asarray(params["leye_pose"], dtype=np.float64).reshape(1, 3),
            np.asarray(params["reye_pose"], dtype=np.float64).reshape(1, 3),
            *hands,
        ]
    )


def forward_frame(model: ReferenceModel, params: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """SMPL-X forward pass of one frame.

    Returns ``vertices (V,3)``, ``joints (127,3)`` (55 kinematic, 21 vertex joints, 51 landmarks),
    ``rest_joints (55,3)``, ``transforms (55,4,4)`` (smplx's ``A``, without transl), ``v_shaped (V,3)``; metres.
    """
    betas = np.asarray(params["betas"], dtype=np.float64)
    expression = np.asarray(params["expression"], dtype=np.float64)
    # 1. v_shaped[v, i] = T[v, i] + Σ_b S[v, i, b] β[b] + Σ_e E[v, i, e] ψ[e]
    v_shaped = model.v_template + model.shapedirs @ betas + model.exprdirs @ expression
    # 2. J[j, i] = Σ_v 𝒥[j, v] v_shaped[v, i]
    rest_joints = model.J_regressor @ v_shaped
    # 3.
    rot = rodrigues(full_pose(model, params))
    # 4. v_posed[v, i] = v_shaped[v, i] + Σ_p P[v, i, p] f[p], f = vec(R_k - I) for k = 1..54, row-major
    pose_feature = (rot[1:] - np.eye(3)).reshape(-1)
    v_posed = v_shaped + model.posedirs @ pose_feature
    # 5. world transforms of the joints, walked parent before child
    world = np.zeros((NUM_JOINTS, 4, 4))
    for k in range(NUM_JOINTS):
        local = np.eye(4)
        local[:3, :3] = rot[k]
        p = model.parents[k]
        local[:3, 3] = rest_joints[k] - (rest_joints[p] if p >= 0 else 0.0)
        world[k] = local if p < 0 else world[p] @ local
    posed_joints = world[:, :3, 3].copy()
    transforms = world.copy()
    transforms[:, :3, 3] -= np.einsum("kij,kj->ki", world[:, :3, :3], rest_joints)
    # 6. v[v] = (Σ_k w[v, k] A_k) [v_posed[v]; 1]
    blended = np.einsum("vk,kij->vij", model.weights, transforms)
    vertices = np.einsum("vij,vj->vi", blended[:, :3, :3], v_posed) + blended[:, :3, 3]
    # 7. vertex joints and landmarks (barycentric over the posed face corners)
    extra = vertices[list(SMPLX_EXTRA_VERTEX_IDS)]
    corners = vertices[model.faces[model.lmk_faces_idx]]  # (51, 3 corners, 3)
    landmarks = np.einsum("lc,lci->li", model.lmk_bary_coords, corners)
    joints = np.concatenate([posed_joints, extra, landmarks])
    # 8. translation last
    transl = np.asarray(params["transl"], dtype=np.float64).reshape(1, 3)
    return {
        "vertices": vertices + transl,
        "joints": joints + transl,
        "rest_joints": rest_joints,
        "transforms": transforms,
        "v_shaped": v_shaped,
    }


def forward(model: ReferenceModel, params: dict[str, np.ndarray], batch_shape: tuple[int, ...]) -> dict[str, Any]:
    """Batched SMPL-X forward: ``params`` fields carry leading ``batch_shape`` axes; outputs do too."""
    count = int(np.prod(batch_shape, dtype=np.int64))
    flat = {k: np.asarray(v).reshape((count, *np.asarray(v).shape[len(batch_shape) :])) for k, v in params.items()}
    frames = [forward_frame(model, {k: v[n] for k, v in flat.items()}) for n in range(count)]
    return {k: np.stack([f[k] for f in frames]).reshape((*batch_shape, *frames[0][k].shape)) for k in frames[0]}


def random_params(
    rng: np.random.Generator,
    batch_shape: tuple[int, ...],
    *,
    num_betas: int = 10,
    num_expression: int = 10,
    hand_dim: int | None = None,
    pose_scale: float = 1.0,
) -> dict[str, np.ndarray]:
    """Random parameters in float64: poses N(0, pose_scale²) rad per component (so many joints turn by more than
    90 degrees), betas and expression N(0, 1), transl N(0, 1) m. ``hand_dim`` set: PCA hands of that many
    coefficients."""
    params = {
        "betas": rng.normal(size=(*batch_shape, num_betas)),
        "expression": rng.normal(size=(*batch_shape, num_expression)),
    }
    for key, shape in PARAM_SHAPES.items():
        scale = 1.0 if key == "transl" else pose_scale
        if hand_dim is not None and key in ("left_hand_pose", "right_hand_pose"):
            shape = (hand_dim,)
        params[key] = rng.normal(scale=scale, size=(*batch_shape, *shape))
    return params


def zero_params(
    batch_shape: tuple[int, ...], *, num_betas: int = 10, num_expression: int = 10, hand_dim: int | None = None
) -> dict[str, np.ndarray]:
    """All-zero parameters (float64)."""
    params = {"betas": np.zeros((*batch_shape, num_betas)), "expression": np.zeros((*batch_shape, num_expression))}
    for key, shape in PARAM_SHAPES.items():
        if hand_dim is not None and key in ("left_hand_pose", "right_hand_pose"):
            shape = (hand_dim,)
        params[key] = np.zeros((*batch_shape, *shape))
    return params
