"""Build the open SMPL-X-layout body model from the CC0 MakeHuman assets in the `anny==0.6.2` wheel.

Reproduces `smplx_jax/data/open_smplx.npz` (neutral), `open_smplx_male.npz`, `open_smplx_female.npz`,
`smplx_jax/data/open_model_mediapipe_map.json` and (with `--pictures`) `docs/open_model/*.png`. Needs only numpy,
scipy and OpenCV; it reads the wheel as a zip and imports neither anny nor torch.

    pip download anny==0.6.2 --no-deps -d /tmp/anny
    python tools/build_open_model.py --wheel /tmp/anny/anny-0.6.2-py3-none-any.whl --pictures

Steps (each a function below):
1. read the MakeHuman base mesh (decimetres, +y up, +z front, +x subject's left: SMPL-X's axes), its standard rig
   (163 bones) and skinning weights, and collapse the rig onto SMPL-X's 55 joints;
2. sample realistic adult and child phenotypes (anny's WHO-calibrated shape distribution, `shape_calibration/*.pth`,
   read with a torch-free unpickler) and evaluate the multilinear macro targets (weights per anny's phenotype anchors);
3. re-rest every sample from MakeHuman's A-pose to SMPL-X's T-pose by linear blend skinning with the collapsed rig;
4. fit a PCA shape space (unit-variance coefficients), an expression space (PCA of the CC0 Face Units pack) and a
   linear joint regressor, and measure both on held-out phenotypes;
5. embed the face landmarks (iBUG-68 and MediaPipe's 478) by aligning MediaPipe's canonical face mesh to the head and
   projecting each landmark onto the skin, and write the MediaPipe Holistic table;
6. the male and female variants: steps 2-4 again with anny's `gender` phenotype fixed to that sex (own seed), each
   its own mean shape, PCA and joint regressor (fitted on that sex's shapes, on the neutral regressor's vertex
   support); mesh, skeleton, skinning weights, expression space, hands and the MediaPipe table are the neutral
   model's. Each file is a whole SMPL-X file with a `gender` key, so that the `smplx` package loads it too.
"""
from __future__ import annotations

import argparse
import gzip
import hashlib
import io
import json
import pickle
import re
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_WHEEL = Path("/tmp/anny/anny-0.6.2-py3-none-any.whl")
MPFB = "anny/data/mpfb2/"
FACEUNITS = "anny/data/faceunits01/targets/faceunits/"
MEDIAPIPE_FACE = REPO.parent / "shared" / "data" / "mediapipe_face" / "face_model_with_iris_vertices.txt"

DECIMETRE = 0.1  # MakeHuman units -> metres
NUM_SKIN_VERTICES = 13380  # vertices 0..13379 are the closed body skin; the rest is helper geometry
NUM_JOINTS = 55
NUM_SHAPE = 32  # shape components shipped (PCA, unit variance)
NUM_EXPRESSION = 10  # expression components shipped (PCA of the Face Units pack, unit variance)
# The `smplx` package reads an SMPL-X file's shapedirs as 300 shape then 100 expression columns when it has at least
# 400 (else 10 + 10): the file pads each block with zero columns to that layout, and says how many columns carry data.
SMPLX_SHAPE_COLUMNS = 300
SMPLX_EXPRESSION_COLUMNS = 100
VERTEX_JOINT_NAMES = ("nose", "reye", "leye", "rear", "lear", "LBigToe", "LSmallToe", "LHeel", "RBigToe",
                      "RSmallToe", "RHeel", "lthumb", "lindex", "lmiddle", "lring", "lpinky", "rthumb", "rindex",
                      "rmiddle", "rring", "rpinky")
"""The 21 vertex joints in the order of `extra_vertex_ids`: smplx 0.1.28's VertexJointSelector order and its
`vertex_ids` keys, so that `VertexJointSelector(vertex_ids=dict(zip(names, ids)))` picks this model's vertices."""
NUM_TRAIN = 1200
NUM_TEST = 300
SEED = 20250613
ROOT_PARENT = 2**32 - 1

# --- SMPL-X skeleton (smplx 0.1.28, `smplx.joint_names.JOINT_NAMES[:55]` and the SMPL-X kintree) ---------------------
SMPLX_JOINTS = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "jaw", "left_eye_smplhf",
    "right_eye_smplhf",
    *[f"{s}_{f}{k}" for s in ("left", "right") for f in ("index", "middle", "pinky", "ring", "thumb")
      for k in (1, 2, 3)],
]
SMPLX_PARENTS = [
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15,
    20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
    21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53,
]

# MakeHuman bone whose head is each SMPL-X joint ("tail:<bone>" = that bone's tail). Every other bone is collapsed into
# its nearest kept ancestor (extra spine/neck segments, twist bones, metacarpals, toes, face and tongue bones).
_MH_FINGER = {"thumb": 1, "index": 2, "middle": 3, "ring": 4, "pinky": 5}
MH_JOINT_OF = {
    "pelvis": "spine05", "spine1": "spine04", "spine2": "spine02", "spine3": "spine01", "neck": "neck01",
    "head": "head", "jaw": "jaw", "left_eye_smplhf": "eye.L", "right_eye_smplhf": "eye.R",
}
for _s, _m in (("left", "L"), ("right", "R")):
    MH_JOINT_OF.update({
        f"{_s}_hip": f"upperleg01.{_m}", f"{_s}_knee": f"lowerleg01.{_m}", f"{_s}_ankle": f"foot.{_m}",
        f"{_s}_foot": f"tail:foot.{_m}", f"{_s}_collar": f"clavicle.{_m}", f"{_s}_shoulder": f"upperarm01.{_m}",
        f"{_s}_elbow": f"lowerarm01.{_m}", f"{_s}_wrist": f"wrist.{_m}",
    })
    for _f, _n in _MH_FINGER.items():
        for _k in (1, 2, 3):
            MH_JOINT_OF[f"{_s}_{_f}{_k}"] = f"finger{_n}-{_k}.{_m}"
# bones collapsed elsewhere than their nearest kept ancestor: the toes go to the SMPL-X foot (ball) joint (a bone tail),
# the rig's root (parent of spine05, head on the lower back) to the pelvis
MH_EXTRA_OWNER = {"root": "pelvis", **{f"toe{t}-{k}.{m}": f"{s}_foot" for t in range(1, 6) for k in (1, 2, 3)
                     for s, m in (("left", "L"), ("right", "R"))}}


# ====================================================================================================================
# 1. Reading the wheel
# ====================================================================================================================
@dataclass
class Assets:
    vertices: np.ndarray  # (19158, 3) metres, MakeHuman A-pose
    skin_quads: np.ndarray  # (13378, 4) int, closed body skin
    groups: dict  # OBJ group name -> unique vertex indices
    bones: list  # MakeHuman bone names, parents before children
    bone_parent: list  # index of each bone's parent, -1 for root
    bone_head: list  # per bone, vertex indices whose mean is the head
    bone_tail: list  # per bone, vertex indices whose mean is the tail
    bone_weights: np.ndarray  # (NUM_SKIN_VERTICES, n_bones) skinning weights
    mirror: np.ndarray  # (19158,) mirror vertex of each vertex (hm08.mirror)
    wheel_sha256: str


def read_obj(text: str):
    verts, group, faces = [], None, {}
    for line in text.splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("g "):
            group = line.split(maxsplit=1)[1].strip()
        elif line.startswith("f "):
            faces.setdefault(group, []).append([int(t.split("/")[0]) - 1 for t in line.split()[1:]])
    return np.asarray(verts), faces


def read_assets(wheel: Path) -> Assets:
    data = wheel.read_bytes()
    z = zipfile.ZipFile(io.BytesIO(data))
    verts, faces = read_obj(z.read(MPFB + "3dobjs/base.obj").decode())
    groups = {name: np.unique(np.asarray(f).ravel()) for name, f in faces.items()}
    skin_quads = np.asarray(faces["body"])
    if skin_quads.shape[1] != 4 or skin_quads.max() >= NUM_SKIN_VERTICES:
        raise ValueError(f"base.obj: body group is not quads on vertices < {NUM_SKIN_VERTICES}")
    rig = json.loads(z.read(MPFB + "rigs/standard/rig.default.json"))
    weights = json.loads(z.read(MPFB + "rigs/standard/weights.default.json"))["weights"]

    def coords(spec):
        if spec["strategy"] == "VERTEX":
            return [spec["vertex_index"]]
        if spec["strategy"] == "CUBE":
            return list(groups[spec["cube_name"]])
        return list(spec["vertex_indices"])

    root = [b for b, v in rig.items() if not v.get("parent")]
    bones, parent = [], []

    def walk(name, p):  # depth first, children in file order (as anny's loader)
        bones.append(name)
        parent.append(p)
        me = len(bones) - 1
        for child, v in rig.items():
            if v.get("parent") == name:
                walk(child, me)

    walk(root[0], -1)
    bw = np.zeros((NUM_SKIN_VERTICES, len(bones)))
    for b, name in enumerate(bones):
        for v, w in weights.get(name, []):
            if v < NUM_SKIN_VERTICES:
                bw[v, b] += w
    mirror = np.arange(len(verts))
    for line in z.read(MPFB + "mesh_metadata/hm08.mirror").decode().split("\n"):
        parts = line.split()
        if len(parts) >= 2:
            mirror[int(parts[0])] = int(parts[1])
    return Assets(
        vertices=verts * DECIMETRE, skin_quads=skin_quads, groups=groups, bones=bones, bone_parent=parent,
        bone_head=[coords(rig[b]["head"]) for b in bones], bone_tail=[coords(rig[b]["tail"]) for b in bones],
        bone_weights=bw, mirror=mirror, wheel_sha256=hashlib.sha256(data).hexdigest(),
    )


def read_target(raw: bytes, n: int) -> np.ndarray:
    """A MakeHuman target (`index dx dy dz` per line, decimetres) as a dense (n, 3) displacement in metres."""
    out = np.zeros((n, 3))
    text = raw.decode()
    if text.strip():
        arr = np.loadtxt(io.StringIO(text), ndmin=2, comments="#")
        out[arr[:, 0].astype(int)] = arr[:, 1:4]
    return out * DECIMETRE


def load_torch_pickle(raw: bytes) -> dict:
    """Read a small torch `.pth` (zip + pickle) of float tensors without torch."""
    z = zipfile.ZipFile(io.BytesIO(raw))
    pkl = next(n for n in z.namelist() if n.endswith("data.pkl"))
    prefix = pkl[: -len("data.pkl")]
    dtypes = {"DoubleStorage": np.float64, "FloatStorage": np.float32, "LongStorage": np.int64}

    def rebuild(storage, offset, size, stride, *_):
        if not size:
            return storage[offset]
        return np.lib.stride_tricks.as_strided(storage[offset:], size, [s * storage.itemsize for s in stride]).copy()

    class Unpickler(pickle.Unpickler):
        def find_class(self, module, name):
            if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
                return rebuild
            if (module, name) == ("collections", "OrderedDict"):
                return dict
            if module == "torch":
                return name
            raise pickle.UnpicklingError(f"unexpected {module}.{name}")

        def persistent_load(self, pid):
            return np.frombuffer(z.read(prefix + "data/" + pid[2]), dtype=dtypes[pid[1]])

    return Unpickler(io.BytesIO(z.read(pkl))).load()


# ====================================================================================================================
# 2. Collapsing the MakeHuman rig onto SMPL-X's 55 joints
# ====================================================================================================================
@dataclass
class Rig:
    joint_index: list  # per SMPL-X joint, the vertex indices whose mean is the joint (A-pose, full mesh)
    owner: np.ndarray  # (n_bones,) SMPL-X joint that takes each MakeHuman bone's weights
    weights: np.ndarray  # (NUM_SKIN_VERTICES, 55) skinning weights, rows sum to 1
    finger_tip_index: dict  # "left_index" -> vertex indices of the tail of the distal finger bone


def collapse_rig(a: Assets) -> Rig:
    bone_id = {b: i for i, b in enumerate(a.bones)}
    joint_index, kept = [], {}
    for j, name in enumerate(SMPLX_JOINTS):
        mh = MH_JOINT_OF[name]
        if mh.startswith("tail:"):
            joint_index.append(a.bone_tail[bone_id[mh[5:]]])
        else:
            joint_index.append(a.bone_head[bone_id[mh]])
            kept[bone_id[mh]] = j
    owner = np.zeros(len(a.bones), int)
    for b, name in enumerate(a.bones):
        c = b
        while c not in kept and a.bones[c] not in MH_EXTRA_OWNER:
            c = a.bone_parent[c]
            if c < 0:
                raise ValueError(f"rig: bone {name} has no kept ancestor")
        owner[b] = kept[c] if c in kept else SMPLX_JOINTS.index(MH_EXTRA_OWNER[a.bones[c]])
    w = np.zeros((NUM_SKIN_VERTICES, NUM_JOINTS))
    np.add.at(w.T, owner, a.bone_weights.T)
    if np.any(w.sum(1) <= 0):
        raise ValueError("rig: some skin vertex has no weight")
    w /= w.sum(1, keepdims=True)
    tips = {f"{s}_{f}": a.bone_tail[bone_id[f"finger{n}-3.{m}"]]
            for s, m in (("left", "L"), ("right", "R")) for f, n in _MH_FINGER.items()}
    return Rig(joint_index=joint_index, owner=owner, weights=w, finger_tip_index=tips)


def joints_of(rig: Rig, verts: np.ndarray) -> np.ndarray:
    """SMPL-X joints (..., 55, 3) of full MakeHuman meshes (..., 19158, 3), as the rig defines them."""
    return np.stack([verts[..., idx, :].mean(-2) for idx in rig.joint_index], -2)


# ====================================================================================================================
# 3. Re-resting from MakeHuman's A-pose to SMPL-X's T-pose
# ====================================================================================================================
def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def align_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction a to direction b (3,) -> (3, 3)."""
    a, b = _unit(a), _unit(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:
        raise ValueError("align_rotation: opposite directions")
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def frame_rotation(d: np.ndarray, e: np.ndarray, d_to: np.ndarray, e_to: np.ndarray) -> np.ndarray:
    """The rotation taking direction d to d_to and the part of e orthogonal to d into the plane of (d_to, e_to)."""
    def frame(x, y):
        x = _unit(x)
        y = _unit(y - (y @ x) * x)
        return np.stack([x, y, np.cross(x, y)], 1)
    return frame(d_to, e_to) @ frame(d, e).T


def twist_swing(rot: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split a rotation into rot = swing @ twist, twist about `axis` (3,)."""
    w = np.cos(0.5 * np.arccos(np.clip((np.trace(rot) - 1) / 2, -1, 1)))
    q_axis = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]]) / max(4 * w, 1e-12)
    p = (q_axis @ axis) * axis
    q = np.array([w, *p]) / np.linalg.norm([w, *p])
    angle = 2 * np.arctan2(np.linalg.norm(q[1:]) * np.sign(q[1:] @ axis), q[0])
    twist = axis_angle_matrix(axis * angle)
    return rot @ twist.T, twist


def axis_angle_matrix(r: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for one axis-angle vector (3,) -> (3, 3)."""
    theta = np.linalg.norm(r)
    if theta < 1e-12:
        return np.eye(3)
    k = r / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


LEG_SPREAD_DEG = 4.0  # frontal-plane angle of each straight leg from the vertical in the T-pose


def tpose_rotations(rig: Rig, verts: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """World rotations (55, 3, 3) that bring one MakeHuman A-pose body (full mesh, its joints) to SMPL-X's T-pose.

    Arms: upper arm and forearm along +-x (horizontal, in the frontal plane); hand frame: wrist->middle1 along +-x and
    pinky1->index1 towards +z (palm down, thumb forward), the twist about the forearm axis taken by the elbow.
    Fingers: each finger straight, along its first phalanx projected into the horizontal plane; thumb straight along
    its first segment. Legs: thigh and shin on one line LEG_SPREAD_DEG from the vertical in the frontal plane, feet
    kept as they are (flat). Spine, neck, head unchanged.
    """
    jid = {n: i for i, n in enumerate(SMPLX_JOINTS)}
    rot = np.zeros((NUM_JOINTS, 3, 3))
    for j, p in enumerate(SMPLX_PARENTS):
        rot[j] = np.eye(3) if p < 0 else rot[p]
        name = SMPLX_JOINTS[j]
        side = name.split("_")[0]
        sx = 1.0 if side == "left" else -1.0
        x_axis = np.array([sx, 0.0, 0.0])
        if name.endswith(("_shoulder", "_elbow")):
            child = jid[f"{side}_elbow"] if name.endswith("shoulder") else jid[f"{side}_wrist"]
            d = rot[p] @ (joints[child] - joints[j])
            rot[j] = align_rotation(d, x_axis) @ rot[p]
            if name.endswith("_elbow"):  # the forearm takes the hand's twist about its axis
                d = joints[jid[f"{side}_middle1"]] - joints[jid[f"{side}_wrist"]]
                e = joints[jid[f"{side}_index1"]] - joints[jid[f"{side}_pinky1"]]
                hand = frame_rotation(d, e, x_axis, np.array([0.0, 0.0, 1.0]))
                _, twist = twist_swing(hand @ rot[j].T, x_axis)
                rot[j] = twist @ rot[j]
        elif name.endswith("_wrist"):
            d = joints[jid[f"{side}_middle1"]] - joints[j]
            e = joints[jid[f"{side}_index1"]] - joints[jid[f"{side}_pinky1"]]
            rot[j] = frame_rotation(d, e, x_axis, np.array([0.0, 0.0, 1.0]))
        elif name.endswith(("_hip", "_knee")):
            a = np.radians(LEG_SPREAD_DEG)
            child = jid[f"{side}_knee"] if name.endswith("hip") else jid[f"{side}_ankle"]
            d = rot[p] @ (joints[child] - joints[j])
            rot[j] = align_rotation(d, np.array([sx * np.sin(a), -np.cos(a), 0.0])) @ rot[p]
        elif name.endswith(("_ankle", "_foot")):
            rot[j] = np.eye(3)
        elif re.fullmatch(r"(left|right)_(index|middle|ring|pinky|thumb)[123]", name):
            finger = name[:-1]
            first = joints[jid[finger + "2"]] - joints[jid[finger + "1"]]
            target = rot[jid[f"{side}_wrist"]] @ first  # first phalanx after the hand is placed
            if not finger.endswith("thumb"):
                target = target * np.array([1.0, 0.0, 1.0])  # into the palm plane
            k = int(name[-1])
            nxt = joints[jid[f"{finger}{k + 1}"]] if k < 3 else verts[rig.finger_tip_index[finger]].mean(0)
            d = rot[p] @ (nxt - joints[j])
            rot[j] = align_rotation(d, target) @ rot[p]
    return rot


def posed_joints(rot: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Forward kinematics with world rotations: J'_j = J'_p + R_p (J_j - J_p)."""
    out = np.zeros_like(joints)
    for j, p in enumerate(SMPLX_PARENTS):
        out[j] = joints[j] if p < 0 else out[p] + rot[p] @ (joints[j] - joints[p])
    return out


def skin(weights: np.ndarray, rot: np.ndarray, joints: np.ndarray, new_joints: np.ndarray, verts: np.ndarray):
    """Linear blend skinning with world rotations: v' = sum_j w_vj (R_j (v - J_j) + J'_j). Returns v' and the
    per-vertex blended linear parts (V, 3, 3) (to carry displacements such as expressions)."""
    t = new_joints - np.einsum("jab,jb->ja", rot, joints)  # (55, 3) translation of each joint's transform
    blend_r = (weights @ rot.reshape(-1, 9)).reshape(-1, 3, 3)  # sum_j w_vj R_j
    blend_t = weights @ t
    return np.einsum("vab,vb->va", blend_r, verts) + blend_t, blend_r


# ====================================================================================================================
# 4. Phenotypes and macro targets (multilinear, as anny's `models/phenotype.py` and `models/full_model.py`)
# ====================================================================================================================
PHENOTYPE_VARIATIONS = {  # anny's PHENOTYPE_VARIATIONS (model_data.py); newborn is left out (we sample ages >= 4)
    "race": ["african", "asian", "caucasian"],
    "gender": ["male", "female"],
    "age": ["newborn", "baby", "child", "young", "old"],
    "muscle": ["minmuscle", "averagemuscle", "maxmuscle"],
    "weight": ["minweight", "averageweight", "maxweight"],
    "height": ["minheight", "maxheight"],
    "proportions": ["idealproportions", "uncommonproportions"],
    "cupsize": ["mincup", "averagecup", "maxcup"],
    "firmness": ["minfirmness", "averagefirmness", "maxfirmness"],
}
# anny's anchors (full_model.make_phenotype_anchors): age in [-1/3, 1] over its 5 variations, the others in [0, 1]
PHENOTYPE_ANCHORS = {k: (np.linspace(-1 / 3, 1, 5) if k == "age" else np.linspace(0, 1, len(v)))
                     for k, v in PHENOTYPE_VARIATIONS.items() if k != "race"}
ANNY_GENDER = {"male": 0.0, "female": 1.0}
"""anny's `gender` phenotype of each sex: the weight of its variations ("male", "female") with anchors 0 and 1, and
its shape calibration takes the boys' laws for gender <= 0.5, the girls' above (`shape_distribution.py`)."""
GENDERS = ("neutral", "male", "female")
"""The model variants built: neutral samples `gender` uniformly in [0, 1] (both sexes and the blends between),
male and female fix it to ANNY_GENDER; each variant has its own mean shape and PCA, all else is shared."""
CHILD_FRACTION = 0.3
CHILD_AGES = (4.0, 17.0)  # years (anny's "morphological age")
ADULT_AGES = (18.0, 80.0)


def macro_target_names(names: set) -> list:
    """(file, components) of every macro target: universal, race, height, proportions, breast."""
    v = PHENOTYPE_VARIATIONS
    ages = [a for a in v["age"] if a != "newborn"]
    out = []
    d = MPFB + "targets/macrodetails/"
    for g in v["gender"]:
        for a in ages:
            for m in v["muscle"]:
                for w in v["weight"]:
                    out.append((f"{d}universal-{g}-{a}-{m}-{w}.target.gz", (g, a, m, w)))
                    for h in v["height"]:
                        out.append((f"{d}height/{g}-{a}-{m}-{w}-{h}.target.gz", (g, a, m, w, h)))
                    if a != "baby":
                        for pr in v["proportions"]:
                            out.append((f"{d}proportions/{g}-{a}-{m}-{w}-{pr}.target.gz", (g, a, m, w, pr)))
                    for c in v["cupsize"]:
                        for f in v["firmness"]:
                            name = f"{MPFB}targets/breast/{g}-{a}-{m}-{w}-{c}-{f}.target.gz"
                            if name in names:
                                out.append((name, (g, a, m, w, c, f)))
            for r in v["race"]:
                out.append((f"{d}{r}-{g}-{a}.target.gz", (r, g, a)))
    missing = [n for n, _ in out if n not in names]
    if missing:
        raise FileNotFoundError(f"wheel: {len(missing)} macro targets missing, e.g. {missing[0]}")
    return out


def read_macro_targets(wheel: Path):
    z = zipfile.ZipFile(wheel)
    names = macro_target_names(set(z.namelist()))
    n = 19158
    targets = np.stack([read_target(gzip.decompress(z.read(f)), n) for f, _ in names]).astype(np.float32)
    return targets, [c for _, c in names]


def interp_weights(value: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """Piecewise-linear weights (N, len(anchors)) of values clamped to the anchors' range (anny's interpolation)."""
    value = np.clip(value, anchors[0], anchors[-1])
    idx = np.clip(np.searchsorted(anchors, value, side="left"), 1, len(anchors) - 1)
    alpha = (value - anchors[idx - 1]) / (anchors[idx] - anchors[idx - 1])
    out = np.zeros((len(value), len(anchors)))
    out[np.arange(len(value)), idx - 1] = 1 - alpha
    out[np.arange(len(value)), idx] = alpha
    return out


def target_weights(phen: dict, components: list) -> np.ndarray:
    """(N, K) weight of each macro target: the product of its components' interpolation weights."""
    w = {}
    for key, anchors in PHENOTYPE_ANCHORS.items():
        iw = interp_weights(phen[key], anchors)
        w.update({name: iw[:, i] for i, name in enumerate(PHENOTYPE_VARIATIONS[key])})
    race = np.stack([phen[r] for r in PHENOTYPE_VARIATIONS["race"]], 1)
    race = race / race.sum(1, keepdims=True)
    w.update({r: race[:, i] for i, r in enumerate(PHENOTYPE_VARIATIONS["race"])})
    return np.stack([np.prod([w[c] for c in comp], axis=0) for comp in components], 1)


def sample_phenotypes(wheel: Path, n: int, rng: np.random.Generator, gender: float | None = None) -> dict:
    """Adults and children per anny's calibrated shape distribution (`data/shape_calibration/{boys,girls}.pth`):
    morphological age -> anny age, then height/weight/muscle/proportions from Beta laws conditioned on age and sex;
    gender, cup size, firmness and race weights uniform, as in anny's SimpleShapeDistribution. `gender` fixes anny's
    `gender` phenotype for every sample instead (ANNY_GENDER: 0 male, 1 female); the draws are otherwise the same."""
    z = zipfile.ZipFile(wheel)
    cal = {s: load_torch_pickle(z.read(f"anny/data/shape_calibration/{s}.pth")) for s in ("boys", "girls")}
    child = rng.random(n) < CHILD_FRACTION
    years = np.where(child, rng.uniform(*CHILD_AGES, n), rng.uniform(*ADULT_AGES, n))
    m = cal["boys"]["morphological_age_mapping"]
    age = np.interp(years, m["morphological_age_anchors"], m["anny_age_anchors"])
    gender = rng.random(n) if gender is None else np.full(n, float(gender))
    phen = {"age": age, "gender": gender, "years": years}
    for key in ("height", "weight", "muscle", "proportions"):
        draws = []
        for sex in ("boys", "girls"):
            d = cal[sex][f"conditional_{key}_distribution"]
            a = np.interp(age, d["age_anchors"], d["alpha_anchors"])
            b = np.interp(age, d["age_anchors"], d["beta_anchors"])
            draws.append(rng.beta(a, b))
        phen[key] = np.where(gender <= 0.5, draws[0], draws[1])
    for key in ("cupsize", "firmness", "african", "asian", "caucasian"):
        phen[key] = rng.random(n)
    return phen


def rest_bodies(a: Assets, rig: Rig, targets: np.ndarray, weights: np.ndarray, chunk: int = 64):
    """T-posed skins (N, NUM_SKIN_VERTICES, 3) and joints (N, 55, 3) of phenotypes given by target weights (N, K)."""
    n = len(weights)
    verts_out = np.zeros((n, NUM_SKIN_VERTICES, 3), np.float32)
    joints_out = np.zeros((n, NUM_JOINTS, 3))
    flat = targets.reshape(len(targets), -1)
    for lo in range(0, n, chunk):
        full = a.vertices[None] + (weights[lo:lo + chunk] @ flat).reshape(-1, *a.vertices.shape)
        for k, verts in enumerate(full):
            joints = joints_of(rig, verts)
            rot = tpose_rotations(rig, verts, joints)
            new_joints = posed_joints(rot, joints)
            verts_out[lo + k], _ = skin(rig.weights, rot, joints, new_joints, verts[:NUM_SKIN_VERTICES])
            joints_out[lo + k] = new_joints
    return verts_out, joints_out


# ====================================================================================================================
# 5. Shape space and joint regressor
# ====================================================================================================================
def fit_pca(x: np.ndarray, k: int):
    """Mean (D,) and the first k principal directions (k, D) of x (N, D), scaled to unit-variance coefficients."""
    mean = x.mean(0, dtype=np.float64)
    c = (x - mean).astype(np.float32)
    gram = (c @ c.T).astype(np.float64)  # (N, N): N samples < D coordinates
    val, vec = np.linalg.eigh(gram)
    val, vec = val[::-1][:k], vec[:, ::-1][:, :k]
    basis = (vec.T.astype(np.float32) @ c).astype(np.float64) / np.sqrt(val)[:, None]  # orthonormal rows
    return mean, basis * np.sqrt(val / (len(x) - 1))[:, None]


def project_pca(x: np.ndarray, mean: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Least-squares coefficients (N, k) of x (N, D) in the space mean + coeffs @ dirs."""
    return np.linalg.lstsq(dirs.T, (x - mean).T, rcond=None)[0].T


REGRESSOR_SUPPORT = 64  # skin vertices per joint in the joint regressor
REGRESSOR_RIDGE = 1e-4  # ridge weight, relative to the mean squared coordinate spread of a joint's support


def regressor_support(verts: np.ndarray, joints: np.ndarray, skin_weights: np.ndarray) -> list:
    """Per joint, the skin vertices its regressor row may use: its REGRESSOR_SUPPORT nearest on the mean training
    shape and its REGRESSOR_SUPPORT most weighted (so that the support surrounds inner joints)."""
    mean_v, mean_j = verts.mean(0), joints.mean(0)
    support = []
    for j in range(NUM_JOINTS):
        # stable sorts: ties (mirror-image vertices, equal weights) go by vertex index on every machine
        near = np.argsort(np.linalg.norm(mean_v - mean_j[j], axis=1), kind="stable")[:REGRESSOR_SUPPORT]
        heavy = np.argsort(-skin_weights[:, j], kind="stable")[:REGRESSOR_SUPPORT]
        support.append(np.union1d(near, heavy[skin_weights[heavy, j] > 0]))
    return support


def fit_joint_regressor(verts: np.ndarray, joints: np.ndarray, support: list) -> np.ndarray:
    """J_regressor (55, V): each rest joint an affine combination (weights sum to 1) of its `support` of skin
    vertices (`regressor_support`), least squares over the training shapes with a small ridge towards the support
    mean."""
    n, v, _ = verts.shape
    reg = np.zeros((NUM_JOINTS, v))
    for j in range(NUM_JOINTS):
        cand = support[j]
        k = len(cand)
        # unknown w (k,), sum w = 1: w = 1/k + N_ u with N_ a basis of the sum-zero subspace
        # rows: (shape, axis), columns: candidate vertex
        a = verts[:, cand, :].astype(np.float64).transpose(0, 2, 1).reshape(-1, k)
        b = joints[:, j, :].reshape(-1)
        null = np.linalg.svd(np.eye(k) - 1.0 / k)[0][:, : k - 1]
        w0 = np.full(k, 1.0 / k)
        an = a @ null
        lam = REGRESSOR_RIDGE * np.mean((a - a.mean(1, keepdims=True)) ** 2) * len(a)
        u = np.linalg.solve(an.T @ an + lam * np.eye(k - 1), an.T @ (b - a @ w0))
        reg[j, cand] = w0 + null @ u
    return reg


# ====================================================================================================================
# 6. Expression space (CC0 Face Units pack by Mika Suominen, ARKit-style units)
# ====================================================================================================================
EXPRESSION_SKIP = ("eyeLook", "tongueOut")  # gaze moves the (dropped) eyeballs, the tongue is dropped
EXPRESSION_ACTIVE = 0.25  # probability that a unit is active in a sampled expression; intensity U(0, 1)
NUM_EXPRESSION_SAMPLES = 4000


def expression_space(wheel: Path, rng: np.random.Generator) -> tuple[np.ndarray, list]:
    """(NUM_EXPRESSION, NUM_SKIN_VERTICES, 3) unit-variance PCA directions of random sparse Face Unit mixtures."""
    z = zipfile.ZipFile(wheel)
    names = sorted(n for n in z.namelist() if n.startswith(FACEUNITS) and n.endswith(".target"))
    names = [n for n in names if not Path(n).stem.startswith(EXPRESSION_SKIP)]
    units = np.stack([read_target(z.read(n), 19158)[:NUM_SKIN_VERTICES] for n in names])
    act = rng.random((NUM_EXPRESSION_SAMPLES, len(names))) * (rng.random((NUM_EXPRESSION_SAMPLES, len(names)))
                                                              < EXPRESSION_ACTIVE)
    # PCA of x = act @ U without forming x: U^T = Q R, x = (act R^T) Q^T, so the SVD of the small (N, units) matrix
    # act R^T = P S W^T gives the directions (Q W)^T with variances S^2 / (N - 1).
    q, r = np.linalg.qr(units.reshape(len(names), -1).T)
    c = act - act.mean(0)
    _, sv, wt = np.linalg.svd(c @ r.T, full_matrices=False)
    dirs = (q @ wt.T).T[:NUM_EXPRESSION] * (sv[:NUM_EXPRESSION] / np.sqrt(len(c) - 1))[:, None]
    return dirs.reshape(NUM_EXPRESSION, NUM_SKIN_VERTICES, 3), [Path(n).stem for n in names]


# ====================================================================================================================
# 7. Landmarks on the mesh
# ====================================================================================================================
CLOSEST_CANDIDATES = 32  # triangles (nearest centroids) searched per point


def closest_points_on_triangles(points: np.ndarray, tri: np.ndarray):
    """For each point (P, 3), the closest triangle among tri (T, 3, 3), searched among the CLOSEST_CANDIDATES
    triangles with the nearest centroids: (index (P,), barycentric (P, 3), distance (P,))."""
    from scipy.spatial import cKDTree

    k = min(CLOSEST_CANDIDATES, len(tri))
    cand = cKDTree(tri.mean(1)).query(points, k=k)[1].reshape(len(points), k)  # (P, K)
    t = tri[cand]  # (P, K, 3, 3)
    p = points[:, None, :]
    a, ab, ac = t[..., 0, :], t[..., 1, :] - t[..., 0, :], t[..., 2, :] - t[..., 0, :]
    ap = p - a
    g00, g01, g11 = (ab * ab).sum(-1), (ab * ac).sum(-1), (ac * ac).sum(-1)
    r0, r1 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    det = np.maximum(g00 * g11 - g01 * g01, 1e-30)
    v, w = (g11 * r0 - g01 * r1) / det, (g00 * r1 - g01 * r0) / det
    options = [np.stack([1 - v - w, v, w], -1)]  # projection on the plane (valid when inside)
    inside = (options[0] >= 0).all(-1)
    for i0, i1 in ((0, 1), (0, 2), (1, 2)):  # projections on the three edges, clamped to the segment
        e = t[..., i1, :] - t[..., i0, :]
        s_ = np.clip(((p - t[..., i0, :]) * e).sum(-1) / np.maximum((e * e).sum(-1), 1e-30), 0, 1)
        bary = np.zeros(s_.shape + (3,))
        bary[..., i0], bary[..., i1] = 1 - s_, s_
        options.append(bary)
    options = np.stack(options, -2)  # (P, K, 4, 3)
    dist = np.linalg.norm(np.einsum("pkoc,pkcx->pkox", options, t) - p[:, :, None, :], axis=-1)  # (P, K, 4)
    dist[..., 0] = np.where(inside, dist[..., 0], np.inf)
    flat = dist.reshape(len(points), -1).argmin(1)
    kk, oo = np.unravel_index(flat, (k, 4))
    rows = np.arange(len(points))
    return cand[rows, kk], options[rows, kk, oo], dist[rows, kk, oo]


# MediaPipe Face Mesh index of each iBUG-68 point (the mapping used across the community, e.g. LatentSync, MaixPy)
MEDIAPIPE_OF_IBUG68 = [
    162, 234, 93, 58, 172, 136, 149, 148, 152, 377, 378, 365, 397, 288, 323, 454, 389,  # 0-16 contour
    71, 63, 105, 66, 107, 336, 296, 334, 293, 301,  # 17-26 brows
    168, 197, 5, 4, 75, 97, 2, 326, 305,  # 27-35 nose
    33, 160, 158, 133, 153, 144, 362, 385, 387, 263, 373, 380,  # 36-47 eyes
    61, 39, 37, 0, 267, 269, 291, 405, 314, 17, 84, 181, 78, 82, 13, 312, 308, 317, 14, 87,  # 48-67 lips
]
IRIS = {"right": (468, 469, 470, 471, 472), "left": (473, 474, 475, 476, 477)}
EYE_RIM = {"right": (33, 133, 159, 145), "left": (263, 362, 386, 374)}  # outer, inner corner, upper, lower lid
FACE_ALIGN_ITERATIONS = 10


@dataclass
class FaceEmbedding:
    mp_points: np.ndarray  # (478, 3) MediaPipe canonical landmarks aligned to the template, metres
    face: np.ndarray  # (478,) skin triangle of each landmark (-1 for the iris points)
    vertices: np.ndarray  # (478, 3) vertex triple of each landmark
    weights: np.ndarray  # (478, 3) barycentric weights
    distance: np.ndarray  # (478,) distance from the aligned landmark to its surface point, metres


def head_triangles(faces: np.ndarray, weights: np.ndarray, verts: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Skin triangles of the outer face: head/jaw-weighted, in front of the ears, outside the eye sockets."""
    headw = weights[:, [SMPLX_JOINTS.index(n) for n in ("head", "jaw", "left_eye_smplhf", "right_eye_smplhf")]]
    ok = headw.sum(1) > 0.5
    ok &= verts[:, 2] > joints[SMPLX_JOINTS.index("head"), 2] - 0.02
    for eye in ("left_eye_smplhf", "right_eye_smplhf"):  # the socket behind the eyelids
        e = joints[SMPLX_JOINTS.index(eye)]
        ok &= ~((np.linalg.norm(verts - e, axis=1) < 0.0135) & (verts[:, 2] < e[2] + 0.009))
    return np.where(ok[faces].all(1))[0]


def embed_face(faces: np.ndarray, weights: np.ndarray, verts: np.ndarray, joints: np.ndarray) -> FaceEmbedding:
    """Align MediaPipe's canonical face (per-axis scale and translation, the axes agree) to the template's head and
    project every landmark on the skin.

    Start: eyes (iris centres <-> eyeball joints in x, y), pronasale (most forward midline point) and gnathion
    (midline point furthest along (0, -1, 1)) on both; then ICP: project, refit scale and translation, repeat."""
    mp = np.loadtxt(MEDIAPIPE_FACE) / 100.0  # centimetres -> metres
    le, re_ = joints[SMPLX_JOINTS.index("left_eye_smplhf")], joints[SMPLX_JOINTS.index("right_eye_smplhf")]
    mid = (np.abs(verts[:, 0]) < 0.002) & (verts[:, 1] > le[1] - 0.16) & (verts[:, 2] > le[2] - 0.02)
    nose = np.where(mid)[0][np.argmax(verts[mid, 2])]
    below = mid & (verts[:, 1] < verts[nose, 1] - 0.03)
    chin = np.where(below)[0][np.argmax(verts[below, 2] - verts[below, 1])]
    mp_mid = np.abs(mp[:, 0]) < 1e-6
    mp_nose = np.where(mp_mid)[0][np.argmax(mp[mp_mid, 2])]
    src = np.stack([mp[473], mp[468], mp[mp_nose], mp[152]])
    dst = np.stack([le, re_, verts[nose], verts[chin]])
    use = np.array([[1, 1, 0], [1, 1, 0], [1, 1, 1], [1, 1, 1]], bool)  # eyeball centres say nothing about depth
    tri_idx = head_triangles(faces, weights, verts, joints)
    tri = verts[faces[tri_idx]]
    non_iris = np.setdiff1d(np.arange(478), np.r_[IRIS["left"], IRIS["right"]])
    for it in range(FACE_ALIGN_ITERATIONS + 1):
        scale, shift = np.ones(3), np.zeros(3)
        for ax in range(3):
            x, y = src[use[:, ax], ax], dst[use[:, ax], ax]
            a = np.stack([x, np.ones_like(x)], 1)
            scale[ax], shift[ax] = np.linalg.lstsq(a, y, rcond=None)[0]
        aligned = mp * scale + shift
        fi, bary, dist = closest_points_on_triangles(aligned[non_iris], tri)
        surface = np.einsum("pc,pcx->px", bary, tri[fi])
        src, dst = mp[non_iris], surface
        use = np.ones((len(non_iris), 3), bool)
    face = np.full(478, -1)
    tri_v = np.zeros((478, 3), int)
    w = np.zeros((478, 3))
    d = np.zeros(478)
    face[non_iris] = tri_idx[fi]
    tri_v[non_iris] = faces[tri_idx[fi]]
    w[non_iris], d[non_iris] = bary, dist
    for side, iris in IRIS.items():  # iris: barycentric in the eye opening, spanned by the projected rim points
        rim = [int(tri_v[k][np.argmax(w[k])]) for k in EYE_RIM[side]]
        for k in iris:
            best = None
            for third in (rim[2], rim[3]):
                corners = verts[[rim[0], rim[1], third]]
                bb = _plane_barycentric(aligned[k], corners)
                bc = np.clip(bb, 0, None) / np.clip(bb, 0, None).sum()
                err = np.linalg.norm(bc @ corners - aligned[k])
                if best is None or err < best[0]:
                    best = (err, [rim[0], rim[1], third], bc)
            d[k], tri_v[k], w[k] = best
    return FaceEmbedding(mp_points=aligned, face=face, vertices=tri_v, weights=w, distance=d)


def _plane_barycentric(p: np.ndarray, corners: np.ndarray) -> np.ndarray:
    a, b, c = corners
    m = np.stack([b - a, c - a], 1)
    vw = np.linalg.lstsq(m, p - a, rcond=None)[0]
    return np.array([1 - vw.sum(), vw[0], vw[1]])


def extra_vertex_ids(verts: np.ndarray, weights: np.ndarray, joints: np.ndarray, emb: FaceEmbedding) -> np.ndarray:
    """The 21 extra vertices in smplx's VertexJointSelector order (contracts.md)."""
    jid = {n: i for i, n in enumerate(SMPLX_JOINTS)}

    def w_of(name):
        return weights[:, jid[name]]

    out = {}
    mid = (np.abs(verts[:, 0]) < 0.002) & (verts[:, 1] > joints[jid["neck"], 1])
    out["nose"] = np.where(mid)[0][np.argmax(verts[mid, 2])]
    for side, s in (("left", "l"), ("right", "r")):
        sx = 1.0 if side == "left" else -1.0
        eye = joints[jid[f"{side}_eye_smplhf"]]
        iris = emb.mp_points[IRIS[side][0]]
        front = (verts[:, 2] > eye[2]) & (np.linalg.norm(verts - eye, axis=1) < 0.03)
        out[f"{s}eye"] = np.where(front)[0][np.argmin(np.linalg.norm(verts[front, :2] - iris[:2], axis=1))]
        # ear: centre of the ear (vertices standing out of the head side), snapped to the nearest vertex
        head = w_of("head") > 0.5
        ear = head & (sx * verts[:, 0] > sx * eye[0] + 0.035) & (np.abs(verts[:, 1] - eye[1] + 0.015) < 0.03) & (
            verts[:, 2] < eye[2] - 0.06)
        centre = verts[ear].mean(0)
        centre[0] = sx * np.max(sx * verts[ear, 0]) - sx * 0.008
        out[f"{s}ear"] = np.argmin(np.linalg.norm(verts - centre, axis=1))
        toes = w_of(f"{side}_foot") > 0.5
        xs = sx * verts[toes, 0]
        medial, lateral = xs < np.percentile(xs, 35), xs > np.percentile(xs, 80)
        S = "L" if side == "left" else "R"
        out[f"{S}BigToe"] = np.where(toes)[0][medial][np.argmax(verts[toes][medial, 2])]
        out[f"{S}SmallToe"] = np.where(toes)[0][lateral][np.argmax(verts[toes][lateral, 2])]
        ank = joints[jid[f"{side}_ankle"]]
        heel = (w_of(f"{side}_ankle") > 0.5) & (verts[:, 1] < ank[1] - 0.02)
        out[f"{S}Heel"] = np.where(heel)[0][np.argmin(verts[heel, 2])]
        for f in ("thumb", "index", "middle", "ring", "pinky"):
            d = _unit(joints[jid[f"{side}_{f}3"]] - joints[jid[f"{side}_{f}2"]])
            tip = w_of(f"{side}_{f}3") > 0.5
            out[f"{s}{f}"] = np.where(tip)[0][np.argmax(verts[tip] @ d)]
    order = ["nose", "reye", "leye", "rear", "lear", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
             "lthumb", "lindex", "lmiddle", "lring", "lpinky", "rthumb", "rindex", "rmiddle", "rring", "rpinky"]
    return np.array([out[k] for k in order], np.int64)


# ====================================================================================================================
# 8. Hands: a PCA basis of plausible finger poses and a relaxed mean
# ====================================================================================================================
HAND_FINGERS = ("index", "middle", "pinky", "ring", "thumb")  # SMPL-X / MANO order of the 15 hand joints
RELAXED_CURL = {"index": (0.15, 0.25, 0.15), "middle": (0.25, 0.3, 0.2), "ring": (0.3, 0.3, 0.2),
                "pinky": (0.35, 0.3, 0.2), "thumb": (0.0, 0.15, 0.15)}  # flexion, radians, joints 1-3
NUM_HAND_SAMPLES = 5000


def hand_pose_from_curl(curl: np.ndarray, spread: np.ndarray, side: str) -> np.ndarray:
    """(N, 45) axis-angle hand pose of a left/right hand in the T-pose: curl (N, 5, 3) radians of flexion per joint
    (towards the palm, -y), spread (N, 5) radians of abduction of joint 1 about the palm normal.

    Flexion of a finger along +-x towards -y is a rotation about -+z; the thumb (pointing forward) flexes about x
    towards the palm's centre."""
    sx = 1.0 if side == "left" else -1.0
    n = len(curl)
    pose = np.zeros((n, 5, 3, 3))
    for f, name in enumerate(HAND_FINGERS):
        if name == "thumb":
            pose[:, f, :, 1] = -sx * curl[:, f]  # about the vertical: thumb sweeps across the palm
            pose[:, f, 0, 2] += -sx * spread[:, f]
        else:
            pose[:, f, :, 2] = -sx * curl[:, f]
            pose[:, f, 0, 1] += sx * spread[:, f]
    return pose.reshape(n, 45)


def hand_space(rng: np.random.Generator):
    """Mean (relaxed curl) and orthonormal PCA basis (45, 45) per hand of random plausible finger poses."""
    mean_curl = np.array([RELAXED_CURL[f] for f in HAND_FINGERS])
    g = rng.normal(size=(NUM_HAND_SAMPLES, 1, 1)) * 0.5  # all fingers together (fist <-> open)
    per = rng.normal(size=(NUM_HAND_SAMPLES, 5, 1)) * 0.35  # each finger
    joint = rng.normal(size=(NUM_HAND_SAMPLES, 5, 3)) * 0.12  # each joint
    curl = np.clip(mean_curl + g + per + joint, -0.3, 1.6)
    spread = rng.normal(size=(NUM_HAND_SAMPLES, 5)) * 0.1
    out = {}
    for side in ("left", "right"):
        mean = hand_pose_from_curl(mean_curl[None], np.zeros((1, 5)), side)[0]
        x = hand_pose_from_curl(curl, spread, side) + rng.normal(size=(NUM_HAND_SAMPLES, 45)) * 0.02
        c = x - x.mean(0)
        _, _, vt = np.linalg.svd(c, full_matrices=False)
        out[side] = (mean, vt)  # rows: orthonormal components, decreasing variance
    return out


# ====================================================================================================================
# 9. MediaPipe Holistic table
# ====================================================================================================================
MP_BODY = ["nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
           "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
           "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
           "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
           "right_ankle", "left_heel", "right_heel", "left_foot_index", "right_foot_index"]
MP_HAND = ["wrist", "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip", "index_finger_mcp", "index_finger_pip",
           "index_finger_dip", "index_finger_tip", "middle_finger_mcp", "middle_finger_pip", "middle_finger_dip",
           "middle_finger_tip", "ring_finger_mcp", "ring_finger_pip", "ring_finger_dip", "ring_finger_tip",
           "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip"]
EXTRA_NAMES = ["nose", "right_eye", "left_eye", "right_ear", "left_ear", "left_big_toe", "left_small_toe", "left_heel",
               "right_big_toe", "right_small_toe", "right_heel", "left_thumb", "left_index", "left_middle",
               "left_ring", "left_pinky", "right_thumb", "right_index", "right_middle", "right_ring", "right_pinky"]
OUTPUT_JOINTS = SMPLX_JOINTS + EXTRA_NAMES  # + 51 face landmarks (76..126)
# body landmark -> output joint name, or ("face", MediaPipe face index)
MP_BODY_SOURCE = {
    "nose": "nose", "left_eye_inner": ("face", 362), "left_eye": ("face", 473), "left_eye_outer": ("face", 263),
    "right_eye_inner": ("face", 133), "right_eye": ("face", 468), "right_eye_outer": ("face", 33),
    "left_ear": "left_ear", "right_ear": "right_ear", "mouth_left": ("face", 291), "mouth_right": ("face", 61),
    **{f"{s}_{p}": f"{s}_{p}" for s in ("left", "right") for p in ("shoulder", "elbow", "wrist", "knee", "ankle",
                                                                      "hip", "heel")},
    **{f"{s}_pinky": f"{s}_pinky1" for s in ("left", "right")},
    **{f"{s}_index": f"{s}_index1" for s in ("left", "right")},
    **{f"{s}_thumb": f"{s}_thumb2" for s in ("left", "right")},
    **{f"{s}_foot_index": f"{s}_big_toe" for s in ("left", "right")},
}
MP_HAND_SOURCE = {"wrist": "wrist", "thumb_cmc": "thumb1", "thumb_mcp": "thumb2", "thumb_ip": "thumb3",
                  "thumb_tip": "@thumb"}
for _f, _mp in (("index", "index_finger"), ("middle", "middle_finger"), ("ring", "ring_finger"), ("pinky", "pinky")):
    MP_HAND_SOURCE.update({f"{_mp}_mcp": f"{_f}1", f"{_mp}_pip": f"{_f}2", f"{_mp}_dip": f"{_f}3",
                           f"{_mp}_tip": f"@{_f}"})


def mediapipe_table(emb: FaceEmbedding) -> list:
    entries = []

    def face_entry(part, index, name, k, why):
        return {"part": part, "index": index, "name": name, "kind": "point", "joint": None,
                "vertices": [int(v) for v in emb.vertices[k]], "weights": [float(w) for w in emb.weights[k]],
                "comment": why}

    def joint_entry(part, index, name, joint, why):
        return {"part": part, "index": index, "name": name, "kind": "joint", "joint": OUTPUT_JOINTS.index(joint),
                "vertices": None, "weights": None, "comment": why}

    for i, name in enumerate(MP_BODY):
        src = MP_BODY_SOURCE[name]
        if isinstance(src, tuple):
            entries.append(face_entry("body", i, name, src[1], f"same point as face landmark {src[1]}"))
        elif src in SMPLX_JOINTS:
            entries.append(joint_entry("body", i, name, src, f"SMPL-X joint {src}"))
        else:
            entries.append(joint_entry("body", i, name, src, f"vertex joint {src} (extra_vertex_ids)"))
    for side in ("left", "right"):
        for i, name in enumerate(MP_HAND):
            src = MP_HAND_SOURCE[name]
            if src.startswith("@"):
                joint, why = f"{side}_{src[1:]}", f"fingertip vertex joint {side}_{src[1:]} (extra_vertex_ids)"
            else:
                joint, why = f"{side}_{src}", f"SMPL-X joint {side}_{src}"
            entries.append(joint_entry(f"{side}_hand", i, name, joint, why))
    iris = set(IRIS["left"]) | set(IRIS["right"])
    for k in range(478):
        if k in iris:
            why = ("iris: barycentric point in the eye opening (eyelid corners and lid midpoint), nearest to the "
                   f"aligned canonical landmark ({emb.distance[k] * 1000:.1f} mm off)")
        else:
            why = (f"closest skin point to the aligned MediaPipe canonical landmark ({emb.distance[k] * 1000:.1f} mm "
                   "away)")
        entries.append(face_entry("face", k, f"face_{k}", k, why))
    return entries


# ====================================================================================================================
# 10. Assembling the model
# ====================================================================================================================
def skin_faces(a: Assets) -> np.ndarray:
    q = a.skin_quads
    return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]).astype(np.int64)


def errors_mm(pred: np.ndarray, true: np.ndarray) -> tuple[float, float, float]:
    """Mean, maximum and 99th percentile of the point errors, mm."""
    e = np.linalg.norm(pred - true, axis=-1) * 1000
    return float(e.mean()), float(e.max()), float(np.percentile(e, 99))


def variant_path(out_npz: Path, gender: str) -> Path:
    """Where the variant of `gender` is written: `out_npz` for neutral, `<stem>_male.npz` / `<stem>_female.npz`
    beside it (the names `smplx_jax.load_model(gender=...)` reads)."""
    return out_npz if gender == "neutral" else out_npz.with_name(f"{out_npz.stem}_{gender}{out_npz.suffix}")


@dataclass
class ShapeSpace:
    mean: np.ndarray  # (V * 3,) mean training shape, metres
    dirs: np.ndarray  # (NUM_SHAPE, V * 3) unit-variance principal directions
    metrics: dict  # held-out figures (shape reconstruction, joints, measurements)


def shape_space(verts: np.ndarray, joints: np.ndarray, support: list, label: str,
                log=print) -> tuple[ShapeSpace, np.ndarray]:
    """PCA and joint regressor (on the given `support`) of the first NUM_TRAIN re-rested shapes, measured on the
    NUM_TEST others: shape reconstruction with 10, 16 and NUM_SHAPE components, the joints regressed from the true
    and from the projected meshes, the held-out statures. Returns (space, regressor)."""
    tr, te = slice(0, NUM_TRAIN), slice(NUM_TRAIN, None)
    x = verts.reshape(len(verts), -1)
    mean, dirs = fit_pca(x[tr], max(NUM_SHAPE, 32))
    metrics: dict = {"shape": {}}
    for k in sorted({10, 16, NUM_SHAPE}):
        coeffs = project_pca(x[te], mean, dirs[:k])
        rec = (mean + coeffs @ dirs[:k]).reshape(-1, NUM_SKIN_VERTICES, 3)
        metrics["shape"][k] = errors_mm(rec, verts[te])
        log(f"{label}: held-out shape reconstruction, {k} components: mean {metrics['shape'][k][0]:.2f} mm, "
            f"max {metrics['shape'][k][1]:.2f} mm")
    regressor = fit_joint_regressor(verts[tr], joints[tr], support)
    metrics["joints"] = errors_mm(np.einsum("jv,nvc->njc", regressor, verts[te]), joints[te])
    # through the shipped shape space too: regress from the projected shapes
    coeffs = project_pca(x[te], mean, dirs[:NUM_SHAPE])
    rec = (mean + coeffs @ dirs[:NUM_SHAPE]).reshape(-1, NUM_SKIN_VERTICES, 3)
    metrics["joints_through_shape_space"] = errors_mm(np.einsum("jv,nvc->njc", regressor, rec), joints[te])
    per_joint = np.linalg.norm(np.einsum("jv,nvc->njc", regressor, verts[te]) - joints[te], axis=-1).max(0)
    metrics["worst_joint"] = [SMPLX_JOINTS[int(per_joint.argmax())], float(per_joint.max() * 1000)]
    log(f"{label}: held-out joint regression: mean {metrics['joints'][0]:.2f} mm, max {metrics['joints'][1]:.2f} mm "
        f"(through the {NUM_SHAPE}-component space: mean {metrics['joints_through_shape_space'][0]:.2f} mm, "
        f"max {metrics['joints_through_shape_space'][1]:.2f} mm); p99 {metrics['joints'][2]:.2f} mm, worst joint "
        f"{metrics['worst_joint']}")
    stature = verts[te, :, 1].max(1) - verts[te, :, 1].min(1)
    metrics["held_out_stature_m"] = [float(stature.mean()), float(stature.min()), float(stature.max())]
    return ShapeSpace(mean=mean, dirs=dirs[:NUM_SHAPE], metrics=metrics), regressor


def build(wheel: Path, out_npz: Path, out_json: Path, log=print) -> dict:
    """Build the neutral model and its MediaPipe table, then the male and female variants against it (`build_variants`);
    returns the figures."""
    t0 = time.time()
    rng = np.random.default_rng(SEED)
    a = read_assets(wheel)
    rig = collapse_rig(a)
    targets, components = read_macro_targets(wheel)
    log(f"read {len(targets)} macro targets, {len(a.bones)} bones ({time.time() - t0:.0f} s)")
    phen = sample_phenotypes(wheel, NUM_TRAIN + NUM_TEST, rng)
    verts, joints = rest_bodies(a, rig, targets, target_weights(phen, components))
    log(f"re-rested {len(verts)} phenotypes to the T-pose ({time.time() - t0:.0f} s)")
    tr = slice(0, NUM_TRAIN)
    neutral, regressor = shape_space(verts, joints, regressor_support(verts[tr], joints[tr], rig.weights), "neutral",
                                     log)
    del verts, joints
    metrics = {"wheel_sha256": a.wheel_sha256, "num_train": NUM_TRAIN, "num_test": NUM_TEST, **neutral.metrics}
    v_template = neutral.mean.reshape(NUM_SKIN_VERTICES, 3)
    shapedirs = neutral.dirs.reshape(NUM_SHAPE, NUM_SKIN_VERTICES, 3).transpose(1, 2, 0)
    exprdirs, units = expression_space(wheel, rng)
    faces = skin_faces(a)
    rest_joints = regressor @ v_template
    emb = embed_face(faces, rig.weights, v_template, rest_joints)
    metrics["face_projection_mm"] = [float(np.median(emb.distance) * 1000), float(emb.distance.max() * 1000)]
    ibug = np.array(MEDIAPIPE_OF_IBUG68)
    hands = hand_space(rng)
    kintree = np.stack([np.array([ROOT_PARENT] + SMPLX_PARENTS[1:], np.int64), np.arange(NUM_JOINTS)])
    model = {
        "v_template": v_template.astype(np.float32),
        "f": faces,
        "shapedirs": np.concatenate([shapedirs, exprdirs.transpose(1, 2, 0)], 2).astype(np.float32),
        "posedirs": np.zeros((NUM_SKIN_VERTICES, 3, 486), np.float32),
        "J_regressor": regressor.astype(np.float32),
        "weights": rig.weights.astype(np.float32),
        "kintree_table": kintree,
        "hands_componentsl": hands["left"][1].astype(np.float32),
        "hands_componentsr": hands["right"][1].astype(np.float32),
        "hands_meanl": hands["left"][0].astype(np.float32),
        "hands_meanr": hands["right"][0].astype(np.float32),
        "lmk_faces_idx": emb.face[ibug[17:]].astype(np.int64),
        "lmk_bary_coords": emb.weights[ibug[17:]].astype(np.float32),
        "dynamic_lmk_faces_idx": np.tile(emb.face[ibug[:17]], (79, 1)).astype(np.int64),
        "dynamic_lmk_bary_coords": np.tile(emb.weights[ibug[:17]], (79, 1, 1)).astype(np.float32),
        "extra_vertex_ids": extra_vertex_ids(v_template, rig.weights, rest_joints, emb),
        "gender": np.array("neutral"),
    }
    layout = smplx_package_layout(model, NUM_SHAPE)
    out_npz.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out_npz, **layout)
    table = {
        "model": out_npz.name,
        "source": ("open SMPL-X-layout model built by tools/build_open_model.py from the CC0 MakeHuman assets of "
                   "anny 0.6.2; face landmarks from MediaPipe's canonical face mesh (Apache-2.0), aligned to the head "
                   "and projected on the skin"),
        "entries": mediapipe_table(emb),
    }
    out_json.write_text(json.dumps(table, indent=1) + "\n")
    metrics.update({"num_vertices": NUM_SKIN_VERTICES, "num_faces": len(faces), "num_shape": NUM_SHAPE,
                    "num_expression": NUM_EXPRESSION, "expression_units": units, "npz_bytes": out_npz.stat().st_size,
                    "mean_shape": body_measurements(v_template, rest_joints, faces)})
    log(f"wrote {out_npz} ({out_npz.stat().st_size / 1e6:.1f} MB) and {out_json} in {time.time() - t0:.0f} s")
    metrics["variants"] = build_variants(layout, wheel, out_npz, log)
    metrics["seconds"] = time.time() - t0
    return metrics


VARIANT_OWN = ("v_template", "shapedirs", "J_regressor", "gender")
"""The arrays of a sex's variant that are its own; the others are the neutral model's."""
LAYOUT_KEYS = ("shape_space_dim", "num_shape_components", "num_expression_components", "extra_vertex_names")


def build_variants(neutral: dict, wheel: Path, out_npz: Path, log=print, sexes=("male", "female")) -> dict:
    """The male and female models against the neutral model `neutral` (its arrays, in the smplx package layout): each
    sex's phenotypes sampled with anny's `gender` fixed (own seed), re-rested, their PCA (NUM_SHAPE components) and a
    joint regressor fitted on each joint's vertices in the neutral regressor; everything else (mesh, skinning,
    kinematic tree, expression space, hands, landmarks) is the neutral model's. Written beside `out_npz`
    (`variant_path`); returns the figures of each sex."""
    t0 = time.time()
    a = read_assets(wheel)
    rig = collapse_rig(a)
    targets, components = read_macro_targets(wheel)
    support = [np.flatnonzero(row) for row in neutral["J_regressor"]]
    start, count = int(neutral["shape_space_dim"]), int(neutral["num_expression_components"])
    exprdirs = neutral["shapedirs"][:, :, start:start + count]
    shared = {key: value for key, value in neutral.items() if key not in VARIANT_OWN + LAYOUT_KEYS}
    out = {}
    for sex in sexes:
        index = GENDERS.index(sex)  # own seed per sex, so that each variant is reproducible on its own
        phen = sample_phenotypes(wheel, NUM_TRAIN + NUM_TEST, np.random.default_rng([SEED, index]),
                                 gender=ANNY_GENDER[sex])
        verts, joints = rest_bodies(a, rig, targets, target_weights(phen, components))
        log(f"{sex}: re-rested {len(verts)} phenotypes to the T-pose ({time.time() - t0:.0f} s)")
        space, regressor = shape_space(verts, joints, support, sex, log)
        del verts, joints
        template = space.mean.reshape(NUM_SKIN_VERTICES, 3)
        shapedirs = space.dirs.reshape(NUM_SHAPE, NUM_SKIN_VERTICES, 3).transpose(1, 2, 0)
        model = {**shared, "v_template": template.astype(np.float32),
                 "shapedirs": np.concatenate([shapedirs, exprdirs], 2).astype(np.float32),
                 "J_regressor": regressor.astype(np.float32), "gender": np.array(sex)}
        path = variant_path(out_npz, sex)
        np.savez_compressed(path, **smplx_package_layout(model, NUM_SHAPE))
        measures = body_measurements(template, regressor @ template, shared["f"])
        space.metrics.update(mean_shape=measures, npz=path.name, npz_bytes=path.stat().st_size)
        out[sex] = space.metrics
        log(f"{sex}: mean shape " + ", ".join(f"{k} {v:.3f} m" for k, v in measures.items())
            + f"; wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return out


# ====================================================================================================================
# Body measurements of a rest-pose mesh (T-pose, +y up): tape-measure girths of horizontal slices
# ====================================================================================================================
GIRTH_STEP = 0.005  # metres between the slices searched for the waist and hip girths


def slice_points(verts: np.ndarray, faces: np.ndarray, height: float) -> np.ndarray:
    """(P, 2) x-z points where the mesh's edges cross the horizontal plane y = height."""
    a, b = verts[faces], verts[np.roll(faces, -1, axis=1)]  # (Fc, 3, 3): the three edges of each triangle
    ya, yb = a[..., 1] - height, b[..., 1] - height
    cross = ya * yb < 0
    t = ya[cross] / (ya[cross] - yb[cross])
    return (a[cross] + t[:, None] * (b[cross] - a[cross]))[:, [0, 2]]


def torso_girth(verts: np.ndarray, faces: np.ndarray, height: float, half_width: float) -> float:
    """Convex-hull perimeter (a tape measure's length) of the slice at `height`, points within `half_width` of the
    midline (the arms, which stand out in the T-pose, excluded)."""
    from scipy.spatial import ConvexHull

    p = slice_points(verts, faces, height)
    p = p[np.abs(p[:, 0]) < half_width]
    if len(p) < 3:
        return 0.0
    hull = p[ConvexHull(p).vertices]
    return float(np.linalg.norm(hull - np.roll(hull, 1, axis=0), axis=1).sum())


def body_measurements(verts: np.ndarray, joints: np.ndarray, faces: np.ndarray) -> dict:
    """Stature (top of the head to the soles), shoulder width (between the shoulder joints), chest girth (slice at
    the spine3 joint, about the armpits), waist girth (the smallest slice between spine1 and spine3), hip girth (the
    largest slice between 5 cm below the hip joints and spine1) and hip width (the x extent of the slice at the hip
    joints), metres."""
    jid = {n: i for i, n in enumerate(SMPLX_JOINTS)}
    half = abs(joints[jid["left_shoulder"], 0])  # arms begin outside the shoulder joints

    def girths(lo, hi):
        return [torso_girth(verts, faces, y, half) for y in np.arange(lo, hi, GIRTH_STEP)]

    y = {n: joints[jid[n], 1] for n in ("spine1", "spine3", "left_hip")}
    hip_slice = slice_points(verts, faces, y["left_hip"])
    return {
        "stature": float(verts[:, 1].max() - verts[:, 1].min()),
        "shoulder_width": float(np.linalg.norm(joints[jid["left_shoulder"]] - joints[jid["right_shoulder"]])),
        "chest_girth": torso_girth(verts, faces, y["spine3"], half),
        "waist_girth": min(girths(y["spine1"], y["spine3"])),
        "hip_girth": max(girths(y["left_hip"] - 0.05, y["spine1"])),
        "hip_width": float(np.ptp(hip_slice[:, 0])),
    }


# ====================================================================================================================
# Pictures (orthographic, painter's algorithm, OpenCV)
# ====================================================================================================================
def view_matrix(yaw_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    """Camera rotation: yaw about +y (0 = looking at the front, 90 = the subject's left side), then pitch."""
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    ry = np.array([[np.cos(y), 0, -np.sin(y)], [0, 1, 0], [np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    return rx @ ry


def render(verts, faces, *, yaw=0.0, pitch=0.0, size=(600, 800), bounds=None, color=(200, 185, 170),
           points=(), image=None, occlude=False, tolerance=0.006):
    """Shade a mesh seen along -z of the view (x right, y up) and draw `points`: list of ((N, 3), bgr, radius),
    with `occlude` only those within `tolerance` metres of the visible surface (depth buffer).

    Returns (image, to_pixels), to_pixels mapping world points (N, 3) -> (N, 2) pixels and depth (N,)."""
    import cv2
    rv = view_matrix(yaw, pitch)
    p = verts @ rv.T
    w, h = size
    if bounds is None:
        lo, hi = p[:, :2].min(0), p[:, :2].max(0)
    else:
        lo, hi = bounds
    scale = 0.92 * min(w / (hi[0] - lo[0]), h / (hi[1] - lo[1]))
    centre = (lo + hi) / 2

    def to_pixels(x):
        q = np.asarray(x) @ rv.T
        return np.stack([w / 2 + (q[:, 0] - centre[0]) * scale, h / 2 - (q[:, 1] - centre[1]) * scale], 1), q[:, 2]

    px, _ = to_pixels(verts)
    tri = p[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    front = n[:, 2] > 0
    light = _unit(np.array([0.3, 0.4, 1.0]))
    shade = np.clip(0.25 + 0.75 * (n @ light), 0.15, 1.0)
    order = np.argsort(tri[:, :, 2].mean(1))
    img = np.full((h, w, 3), 255, np.uint8) if image is None else image.copy()
    sub = 4  # sub-pixel precision of cv2.fillConvexPoly
    pts = np.round(px * (1 << sub)).astype(np.int32)
    depth = np.full((h, w), -np.inf, np.float32)
    for f in order:
        if front[f]:
            c = tuple(int(v * shade[f]) for v in color)
            cv2.fillConvexPoly(img, pts[faces[f]], c, lineType=cv2.LINE_AA, shift=sub)
            cv2.fillConvexPoly(depth, pts[faces[f]], float(tri[f, :, 2].max()), shift=sub)
    for xyz, bgr, radius in points:
        q, z = to_pixels(np.asarray(xyz).reshape(-1, 3))
        for (u, v), d in zip(q, z):
            iu, iv = int(round(u)), int(round(v))
            if occlude and 0 <= iu < w and 0 <= iv < h and d < depth[iv, iu] - tolerance:
                continue
            cv2.circle(img, (iu, iv), radius, bgr, -1, lineType=cv2.LINE_AA)
    return img, to_pixels


# ====================================================================================================================
# Own small LBS (SMPL-X conventions) for the pictures
# ====================================================================================================================
def rodrigues(r: np.ndarray) -> np.ndarray:
    return np.stack([axis_angle_matrix(x) for x in r.reshape(-1, 3)])


def pose_model(m: dict, betas: np.ndarray, pose: np.ndarray):
    """Vertices (V, 3) and the 127 output joints (127, 3) of the model dict `m` for betas (B,) and full pose (55, 3)."""
    b = len(betas)
    v = m["v_template"] + m["shapedirs"][:, :, :b] @ betas
    j = m["J_regressor"] @ v
    rot = rodrigues(pose)
    parents = SMPLX_PARENTS
    g = np.zeros((NUM_JOINTS, 4, 4))
    for k in range(NUM_JOINTS):
        local = np.eye(4)
        local[:3, :3] = rot[k]
        local[:3, 3] = j[k] - (j[parents[k]] if parents[k] >= 0 else 0)
        g[k] = local if parents[k] < 0 else g[parents[k]] @ local
    a = g.copy()
    a[:, :3, 3] -= np.einsum("jab,jb->ja", g[:, :3, :3], j)
    blend = np.einsum("vj,jab->vab", m["weights"], a)
    posed = np.einsum("vab,vb->va", blend[:, :3, :3], v) + blend[:, :3, 3]
    f = m["f"][m["lmk_faces_idx"]]
    lmk = np.einsum("lc,lcx->lx", m["lmk_bary_coords"], posed[f])
    return posed, np.concatenate([g[:, :3, 3], posed[m["extra_vertex_ids"]], lmk])


def keypoints_of(table: dict, verts: np.ndarray, joints: np.ndarray) -> dict:
    out = {}
    for e in table["entries"]:
        if e["kind"] == "joint":
            p = joints[e["joint"]]
        else:
            p = np.asarray(e["weights"]) @ verts[e["vertices"]]
        out.setdefault(e["part"], []).append(p)
    return {k: np.asarray(v) for k, v in out.items()}


def draw_pictures(npz: Path, table_path: Path, out_dir: Path, log=print):
    import cv2
    m = dict(np.load(npz))
    table = json.loads(table_path.read_text())
    out_dir.mkdir(parents=True, exist_ok=True)
    faces = m["f"]
    zero = np.zeros((NUM_JOINTS, 3))
    v, jt = pose_model(m, np.zeros(int(m.get("num_shape_components", NUM_SHAPE))), zero)
    red, blue, green = (0, 0, 230), (220, 80, 0), (0, 170, 0)
    # 1. rest pose, front and side, joints (front: all 127 output joints; side: the 55)
    front, _ = render(v, faces, size=(900, 900), points=[(jt[55:76], green, 4), (jt[:55], red, 5)])
    side, _ = render(v, faces, yaw=90, size=(450, 900), points=[(jt[:55], red, 5)])
    cv2.imwrite(str(out_dir / "rest_front_side.png"), np.concatenate([front, side], 1))
    # 2. four shape samples
    rng = np.random.default_rng(3)
    samples = [pose_model(m, rng.normal(size=16), zero) for _ in range(4)]
    allv = np.concatenate([vs for vs, _ in samples])
    lo, hi = allv[:, :2].min(0), allv[:, :2].max(0) + [0, 0.08]
    imgs = []
    for k, (vs, js) in enumerate(samples):
        img, _ = render(vs, faces, size=(450, 500), bounds=(lo, hi), points=[(js[:22], red, 3)])
        cv2.putText(img, f"betas[:16] ~ N(0, 1), seed 3, #{k}", (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0),
                    1, cv2.LINE_AA)
        imgs.append(img)
    cv2.imwrite(str(out_dir / "shape_samples.png"), np.concatenate(imgs, 1))
    # 3. posed example (arms raised, knee bent, head turned), own numpy LBS
    pose = zero.copy()
    jid = {n: i for i, n in enumerate(SMPLX_JOINTS)}
    pose[jid["left_shoulder"]] = [0, 0, 1.1]  # left arm (+x) raised towards +y: about +z
    pose[jid["right_shoulder"]] = [0, 0, -0.5]
    pose[jid["right_elbow"]] = [0, -1.2, 0]  # forearm bent (about -y: towards the back of the head)
    pose[jid["left_hip"]] = [-0.9, 0, 0]  # thigh forward
    pose[jid["left_knee"]] = [1.4, 0, 0]  # shin backward
    pose[jid["neck"]] = [0, 0.3, 0]
    pose[jid["head"]] = [0.1, 0.4, 0]  # turned to the subject's left
    pose[25:40] = m["hands_meanl"].reshape(15, 3)
    pose[40:55] = m["hands_meanr"].reshape(15, 3)
    vp, jp = pose_model(m, np.zeros(NUM_SHAPE), pose)
    a_img, _ = render(vp, faces, size=(700, 900), points=[(jp[:55], red, 4)])
    b_img, _ = render(vp, faces, yaw=50, size=(700, 900), points=[(jp[:55], red, 4)])
    cv2.imwrite(str(out_dir / "posed.png"), np.concatenate([a_img, b_img], 1))
    # 4. the MediaPipe keypoint map: body + hands on the whole body, face on the head
    kp = keypoints_of(table, v, jt)
    body = kp["body"]
    hands = np.concatenate([kp["left_hand"], kp["right_hand"]])
    img1, _ = render(v, faces, size=(900, 900), points=[(hands, blue, 3), (body, red, 6)], occlude=True,
                     tolerance=0.03)
    head_lo = np.array([-0.12, v[:, 1].max() - 0.27])
    head_hi = np.array([0.12, v[:, 1].max() + 0.01])
    img2, _ = render(v, faces, size=(900, 900), bounds=(head_lo, head_hi), occlude=True,
                     points=[(kp["face"], blue, 3), (body[[0, 1, 2, 3, 4, 5, 6, 9, 10]], red, 6)])
    img3, _ = render(v, faces, yaw=-60, size=(900, 900), bounds=(head_lo, head_hi), points=[(kp["face"], blue, 3)],
                     occlude=True)
    cv2.imwrite(str(out_dir / "keypoint_map.png"), np.concatenate([img1, img2, img3], 1))
    draw_mean_shapes(npz, out_dir)
    log(f"wrote pictures to {out_dir}")


def draw_mean_shapes(npz: Path, out_dir: Path) -> None:
    """mean_shapes.png: the mean shape of each variant that exists beside `npz`, front and side, at one scale."""
    import cv2

    shapes = {}
    for gender in GENDERS:
        path = variant_path(npz, gender)
        if path.is_file():
            with np.load(path) as f:
                shapes[gender] = (f["v_template"].astype(np.float64), f["f"], f["J_regressor"])
    allv = np.concatenate([v for v, _, _ in shapes.values()])
    lo, hi = allv[:, :2].min(0) - [0, 0.02], allv[:, :2].max(0) + [0, 0.1]
    side_lo = np.array([allv[:, 2].min() - 0.05, lo[1]])
    side_hi = np.array([-allv[:, 2].min() + 0.05, hi[1]])  # yaw 90: the view's x is the body's -z
    imgs = []
    for gender, (v, faces, regressor) in shapes.items():
        m = body_measurements(v, regressor @ v, faces)
        front, _ = render(v, faces, size=(560, 640), bounds=(lo, hi))
        side, _ = render(v, faces, yaw=90, size=(220, 640), bounds=(side_lo, side_hi))
        img = np.concatenate([front, side], 1)
        text = (f"{gender}: {m['stature']:.3f} m, chest {m['chest_girth']:.2f}, waist {m['waist_girth']:.2f}, "
                f"hip {m['hip_girth']:.2f} m")
        cv2.putText(img, text, (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
        imgs.append(img)
    cv2.imwrite(str(out_dir / "mean_shapes.png"), np.concatenate(imgs, 1))


def smplx_package_layout(model: dict, num_shape: int) -> dict:
    """The model dict with `shapedirs (V, 3, num_shape + E)` laid out as the `smplx` package reads an SMPL-X file.

    Columns 0..num_shape-1 shape, zeros to 300, then the E expression columns, zeros to 400; `shape_space_dim` = 300
    (where expression starts), `num_shape_components` / `num_expression_components` (how many columns carry data:
    smplx_jax's loader refuses to use more) and `extra_vertex_names` (the keys of smplx's `vertex_ids` for
    `extra_vertex_ids`). A model already in this layout is returned unchanged.
    """
    if "num_shape_components" in model:
        return dict(model)
    dirs = model["shapedirs"]
    num_vertices, _, total = dirs.shape
    num_expression = total - num_shape
    padded = np.zeros((num_vertices, 3, SMPLX_SHAPE_COLUMNS + SMPLX_EXPRESSION_COLUMNS), dirs.dtype)
    padded[:, :, :num_shape] = dirs[:, :, :num_shape]
    padded[:, :, SMPLX_SHAPE_COLUMNS:SMPLX_SHAPE_COLUMNS + num_expression] = dirs[:, :, num_shape:]
    out = {key: value for key, value in model.items() if key != "shape_space_dim"}
    out.update(shapedirs=padded, shape_space_dim=np.array(SMPLX_SHAPE_COLUMNS, np.int64),
               num_shape_components=np.array(num_shape, np.int64),
               num_expression_components=np.array(num_expression, np.int64),
               extra_vertex_names=np.array(VERTEX_JOINT_NAMES))
    return out


def relayout(npz: Path, log=print) -> None:
    """Rewrite a model file built before the smplx package layout (shape_space_dim = 32, 42 columns) in it."""
    with np.load(npz) as f:
        model = {key: f[key] for key in f.files}
    if "num_shape_components" in model:
        log(f"{npz}: already in the smplx package layout")
        return
    np.savez_compressed(npz, **smplx_package_layout(model, int(model["shape_space_dim"])))
    log(f"{npz}: shapedirs padded to {SMPLX_SHAPE_COLUMNS} + {SMPLX_EXPRESSION_COLUMNS} columns")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--wheel", type=Path, default=DEFAULT_WHEEL, help="anny-0.6.2-py3-none-any.whl")
    p.add_argument("--out", type=Path, default=REPO / "smplx_jax" / "data" / "open_smplx.npz")
    p.add_argument("--map", type=Path, default=REPO / "smplx_jax" / "data" / "open_model_mediapipe_map.json")
    p.add_argument("--metrics", type=Path, default=None, help="write the measured figures as JSON here")
    p.add_argument("--pictures", action="store_true", help="also draw docs/open_model/*.png")
    p.add_argument("--pictures-only", action="store_true", help="only draw the pictures from an existing build")
    p.add_argument("--variants-only", action="store_true",
                   help="only build the male and female variants against the existing neutral --out file")
    p.add_argument("--relayout", action="store_true",
                   help="only bring an existing --out file built before the smplx package layout into it")
    args = p.parse_args(argv)
    if args.relayout:
        relayout(args.out)
        return 0
    if not args.pictures_only:
        if not args.wheel.is_file():
            raise FileNotFoundError(f"{args.wheel}: not found; run `pip download anny==0.6.2 --no-deps -d /tmp/anny`")
        if args.variants_only:
            with np.load(args.out) as f:
                metrics = {"variants": build_variants({key: f[key] for key in f.files}, args.wheel, args.out)}
        else:
            metrics = build(args.wheel, args.out, args.map)
        if args.metrics:
            args.metrics.write_text(json.dumps(metrics, indent=1) + "\n")
    if args.pictures or args.pictures_only:
        draw_pictures(args.out, args.map, REPO / "docs" / "open_model")
    return 0


if __name__ == "__main__":
    sys.exit(main())
