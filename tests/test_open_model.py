"""The bundled open model (smplx_jax/data/open_smplx.npz, and its male and female variants) and its MediaPipe table:
layout, rest pose, symmetry; the model tests run for each of the three files.

Reference values are analytic properties (rows summing to one, orthonormal bases, SMPL-X's kinematic tree as listed
by the smplx reference package, mirror symmetry of the MakeHuman mesh), never numbers from the build script.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / "smplx_jax" / "data"
NPZ = DATA / "open_smplx.npz"
VARIANTS = {"neutral": NPZ, "male": DATA / "open_smplx_male.npz", "female": DATA / "open_smplx_female.npz"}
MAP = DATA / "open_model_mediapipe_map.json"

NUM_VERTICES = 13380
NUM_JOINTS = 55
NUM_OUTPUT_JOINTS = 127  # 55 kinematic + 21 vertex joints + 51 face landmarks
MIN_SHAPE = 16
ARM_TOLERANCE_DEG = 5.0  # T-pose: shoulder->elbow->wrist horizontal
MIRROR_TOLERANCE_M = 0.003  # mirrored left joints vs right joints
WEIGHT_SUM_TOLERANCE = 1e-5
NOSE_TIP_TOLERANCE_M = 0.001  # the nose vertex (picked on the neutral template, shared by the sexes) vs the tip
MP_PARTS = {"body": 33, "left_hand": 21, "right_hand": 21, "face": 478}

# SMPL-X parents (smplx 0.1.28 kintree_table of SMPLX_NEUTRAL), root first
SMPLX_PARENTS = [
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15,
    20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
    21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53,
]


@pytest.fixture(scope="module", params=list(VARIANTS))
def model(request) -> dict:
    with np.load(VARIANTS[request.param]) as f:
        return {k: f[k] for k in f.files}


@pytest.fixture(scope="module")
def table() -> dict:
    return json.loads(MAP.read_text())


def joint_names() -> list[str]:
    smplx_joint_names = pytest.importorskip("smplx.joint_names")
    return list(smplx_joint_names.JOINT_NAMES[:NUM_JOINTS])


def rest_joints(model: dict, betas: np.ndarray | None = None) -> np.ndarray:
    v = model["v_template"].astype(np.float64)
    if betas is not None:
        v = v + model["shapedirs"][:, :, : len(betas)].astype(np.float64) @ betas
    return model["J_regressor"].astype(np.float64) @ v


def test_keys_and_shapes(model):
    s = int(model["shape_space_dim"])
    assert s >= MIN_SHAPE, f"shape_space_dim {s} < {MIN_SHAPE}"
    n_dirs = model["shapedirs"].shape[2]
    assert n_dirs - s >= 10, f"shapedirs has {n_dirs} components, {s} of shape: expected >= 10 of expression"
    expected = {
        "v_template": (NUM_VERTICES, 3),
        "shapedirs": (NUM_VERTICES, 3, n_dirs),
        "posedirs": (NUM_VERTICES, 3, 486),
        "J_regressor": (NUM_JOINTS, NUM_VERTICES),
        "weights": (NUM_VERTICES, NUM_JOINTS),
        "kintree_table": (2, NUM_JOINTS),
        "hands_componentsl": (45, 45),
        "hands_componentsr": (45, 45),
        "hands_meanl": (45,),
        "hands_meanr": (45,),
        "lmk_faces_idx": (51,),
        "lmk_bary_coords": (51, 3),
        "dynamic_lmk_faces_idx": (79, 17),
        "dynamic_lmk_bary_coords": (79, 17, 3),
        "extra_vertex_ids": (21,),
        "shape_space_dim": (),
    }
    for key, shape in expected.items():
        assert key in model, f"missing key {key}"
        assert model[key].shape == shape, f"{key}: shape {model[key].shape}, expected {shape}"
    f = model["f"]
    assert f.ndim == 2 and f.shape[1] == 3, f"f: shape {f.shape}, expected (F, 3)"
    assert f.min() >= 0 and f.max() < NUM_VERTICES, "f: vertex index out of range"
    assert len(np.unique(f)) == NUM_VERTICES, "f: some vertex is in no triangle"
    for key in ("v_template", "shapedirs", "J_regressor", "weights"):
        assert np.all(np.isfinite(model[key])), f"{key}: non-finite values"


def test_closed_skin(model):
    """Every edge of the closed body skin is shared by exactly two triangles, with opposite orientations."""
    f = model["f"]
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    directed = {tuple(e) for e in edges.tolist()}
    assert len(directed) == len(edges), "f: a directed edge appears twice (inconsistent orientation)"
    assert all((b, a) in directed for a, b in directed), "f: an edge has no twin (the skin is not closed)"


@pytest.mark.parametrize("path", list(VARIANTS.values()), ids=list(VARIANTS))
def test_size_on_disk(path):
    assert path.stat().st_size < 15e6, f"{path}: {path.stat().st_size / 1e6:.1f} MB, expected < 15 MB"


def test_weights_rows_sum_to_one(model):
    w = model["weights"].astype(np.float64)
    assert w.min() >= 0, "weights: negative entries"
    err = np.abs(w.sum(1) - 1).max()
    assert err < WEIGHT_SUM_TOLERANCE, f"weights: rows sum to 1 within {err:.2e}, expected {WEIGHT_SUM_TOLERANCE}"


def test_regressor_is_affine(model):
    """Rows of J_regressor sum to one, so the rest joints move with a translated body."""
    err = np.abs(model["J_regressor"].astype(np.float64).sum(1) - 1).max()
    assert err < 1e-4, f"J_regressor: rows sum to 1 within {err:.2e}"


def test_kintree_is_smplx(model):
    kt = model["kintree_table"]
    assert int(kt[0, 0]) == 2**32 - 1, f"kintree_table[0, 0] = {kt[0, 0]}, expected 2**32-1"
    assert kt[0, 1:].tolist() == SMPLX_PARENTS[1:], "kintree_table: parents differ from SMPL-X's"
    assert kt[1].tolist() == list(range(NUM_JOINTS)), "kintree_table[1]: expected 0..54"


def test_parents_match_reference_names(model):
    """Joint names from the smplx reference package agree with the parent table (left/right, fingers)."""
    names = joint_names()
    parents = model["kintree_table"][0, 1:].astype(int)
    for j, p in enumerate(parents, start=1):
        child, parent = names[j], names[p]
        for side in ("left", "right"):
            if child.startswith(side) and parent.split("_")[0] in ("left", "right"):
                assert parent.startswith(side), f"{child} has parent {parent}"


@pytest.mark.parametrize("betas_index", [None, 0, 1, 2, 3])
@pytest.mark.parametrize("sign", [-2.0, 2.0])
def test_tpose_arms_horizontal(model, betas_index, sign):
    names = joint_names()
    betas = None
    if betas_index is not None:
        betas = np.zeros(int(model["shape_space_dim"]))
        betas[betas_index] = sign
    j = rest_joints(model, betas)
    for side in ("left", "right"):
        sh, el, wr = (j[names.index(f"{side}_{n}")] for n in ("shoulder", "elbow", "wrist"))
        for a, b, seg in ((sh, el, "upper arm"), (el, wr, "forearm"), (sh, wr, "arm")):
            d = b - a
            elevation = np.degrees(np.arcsin(abs(d[1]) / np.linalg.norm(d)))
            forward = np.degrees(np.arcsin(abs(d[2]) / np.linalg.norm(d)))
            assert elevation < ARM_TOLERANCE_DEG, f"{side} {seg}: {elevation:.1f} deg from horizontal (betas {betas})"
            assert forward < ARM_TOLERANCE_DEG, f"{side} {seg}: {forward:.1f} deg out of the frontal plane"
        sign_x = 1 if side == "left" else -1
        assert sign_x * (wr[0] - sh[0]) > 0.3, f"{side} arm does not point to the subject's {side} (+x is left)"


def test_mirror_symmetry(model):
    names = joint_names()
    mirror = np.array([-1.0, 1.0, 1.0])
    for betas in (None, np.eye(int(model["shape_space_dim"]))[0] * 2.0, np.eye(int(model["shape_space_dim"]))[1]):
        j = rest_joints(model, betas)
        for i, n in enumerate(names):
            if n.startswith("left_"):
                r = names.index("right_" + n[5:])
                err = np.linalg.norm(j[i] * mirror - j[r])
                assert err < MIRROR_TOLERANCE_M, f"{n} mirrored is {err * 1000:.1f} mm from right_{n[5:]}"
            elif not n.startswith("right_"):
                assert abs(j[i, 0]) < MIRROR_TOLERANCE_M, f"{n}: x = {j[i, 0]:.4f}, expected on the midline"


def test_extra_vertices_mirror(model):
    """extra_vertex_ids pairs (eyes, ears, toes, heels, fingertips) are mirror images of each other."""
    v = model["v_template"].astype(np.float64)
    ids = model["extra_vertex_ids"]
    assert ids.min() >= 0 and ids.max() < NUM_VERTICES
    pairs = [(2, 1), (4, 3), (5, 8), (6, 9), (7, 10)] + [(11 + k, 16 + k) for k in range(5)]
    for left, right in pairs:
        err = np.linalg.norm(v[ids[left]] * [-1, 1, 1] - v[ids[right]])
        assert err < MIRROR_TOLERANCE_M, f"extra vertices {left}/{right}: {err * 1000:.1f} mm from mirror images"
    tip = v[:, 2][v[:, 1] > v[:, 1].max() - 0.3].max()
    assert tip - v[ids[0], 2] < NOSE_TIP_TOLERANCE_M, f"nose: {(tip - v[ids[0], 2]) * 1000:.2f} mm behind the tip"


def test_hand_spaces(model):
    for s in "lr":
        c = model[f"hands_components{s}"].astype(np.float64)
        err = np.abs(c @ c.T - np.eye(45)).max()
        assert err < 1e-5, f"hands_components{s}: not orthonormal ({err:.1e})"
        assert np.all(np.abs(model[f"hands_mean{s}"]) < 1.0), f"hands_mean{s}: not a relaxed pose"
    ml, mr = model["hands_meanl"].reshape(15, 3), model["hands_meanr"].reshape(15, 3)
    np.testing.assert_allclose(ml * [1, -1, -1], mr, atol=1e-6, err_msg="hand means are not mirror images")


def test_landmark_embedding(model):
    nf = len(model["f"])
    for key in ("lmk_faces_idx", "dynamic_lmk_faces_idx"):
        assert model[key].min() >= 0 and model[key].max() < nf, f"{key}: face index out of range"
    for key in ("lmk_bary_coords", "dynamic_lmk_bary_coords"):
        b = model[key].astype(np.float64)
        assert b.min() >= -1e-6, f"{key}: negative barycentric weights"
        np.testing.assert_allclose(b.sum(-1), 1.0, atol=1e-5, err_msg=f"{key}: rows do not sum to 1")
    # iBUG 36 / 45 (points 19 / 28 of the 51): right / left outer eye corners, mirror images
    f, b, v = model["f"], model["lmk_bary_coords"], model["v_template"].astype(np.float64)
    pts = np.einsum("lc,lcx->lx", b, v[f[model["lmk_faces_idx"]]])
    assert pts[19, 0] < 0 < pts[28, 0], "eye corners on the wrong sides"
    assert np.linalg.norm(pts[19] * [-1, 1, 1] - pts[28]) < MIRROR_TOLERANCE_M


def test_mediapipe_table_covers_every_landmark(table):
    entries = table["entries"]
    assert len(entries) == sum(MP_PARTS.values()), f"{len(entries)} entries, expected 553"
    for part, n in MP_PARTS.items():
        idx = sorted(e["index"] for e in entries if e["part"] == part)
        assert idx == list(range(n)), f"part {part}: indices {idx[:3]}..., expected 0..{n - 1}"
    for e in entries:
        where = f"{e['part']}[{e['index']}] {e['name']}"
        assert e["kind"] in ("joint", "point", "none"), f"{where}: kind {e['kind']}"
        assert e["comment"], f"{where}: no comment"
        if e["kind"] == "joint":
            assert 0 <= e["joint"] < NUM_OUTPUT_JOINTS, f"{where}: joint {e['joint']}"
        elif e["kind"] == "point":
            assert len(e["vertices"]) == 3 and all(0 <= v < NUM_VERTICES for v in e["vertices"]), where
            assert abs(sum(e["weights"]) - 1) < 1e-6 and min(e["weights"]) >= 0, f"{where}: weights {e['weights']}"


def test_mediapipe_face_is_mirror_consistent(model, table):
    """MediaPipe's right outer eye corner (33) and left one (263) land on mirror-image points on the x<0 / x>0 side."""
    v = model["v_template"].astype(np.float64)
    face = {e["index"]: e for e in table["entries"] if e["part"] == "face"}

    def point(k):
        return np.asarray(face[k]["weights"]) @ v[face[k]["vertices"]]

    for r, l in ((33, 263), (61, 291), (468, 473), (234, 454)):
        pr, pl = point(r), point(l)
        assert pr[0] < 0 < pl[0], f"face {r}/{l}: sides swapped"
        assert np.linalg.norm(pr * [-1, 1, 1] - pl) < MIRROR_TOLERANCE_M, f"face {r}/{l}: not mirror images"


@pytest.mark.parametrize("gender", list(VARIANTS))
def test_loads_through_load_model(gender):
    import smplx_jax

    m = smplx_jax.load_model(gender=gender)
    assert m.num_vertices == NUM_VERTICES
    assert m.name == VARIANTS[gender].name and m.gender == gender
    assert len(m.parents) == NUM_JOINTS and m.parents[0] == -1
    assert tuple(m.parents[1:]) == tuple(SMPLX_PARENTS[1:])
    assert len(m.extra_vertex_ids) == 21
    assert m.num_betas == 10 and m.num_expression == 10
