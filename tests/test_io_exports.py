"""A fit exported for other tools, each file read back independently of the writer: BVH by a small parser and its
own forward kinematics (scipy's Euler angles) against fit.npz's joints; TRC as Pose2Sim reads it (five header lines,
the fifth the column header) against the joints and landmarks; the GLB by an independent glTF evaluator (morph
targets, then skinning) against the forward pass; and the `smplx-jax export` command."""

import ast
import importlib.util
import json
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import smplx_jax
from smplx_jax.cli._main import main
from smplx_jax.io import (load_fit, save_fit, save_fit_bvh, save_fit_glb, save_fit_joints_trc,
                          save_fit_landmarks_trc, save_bvh)
from smplx_jax.io._bvh import matrix_to_euler_zxy
from smplx_jax.landmarks import mediapipe_landmarks
from smplx_jax.model import tables
from test_io_results import quaternion_matrix, read_glb

NUM_FRAMES = 4
FPS = 50.0
JOINT_TOL_M = 1e-3  # the bar for BVH joints against fit.npz
MARKER_TOL_M = 2e-6  # TRC text has 6 decimals
GLB_TOL_M = 2e-4  # float32 storage, 8 skinning influences kept
EXPRESSION_CHANGE = 0.05  # standard deviation of the expression about its mean over the frames
Z_TO_Y = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])


@pytest.fixture(scope="module")
def model():
    return smplx_jax.load_model(dtype=jnp.float64)


@pytest.fixture(scope="module")
def fitted(model, tmp_path_factory):
    """A fit.npz of random shape, expression and pose, its joints from the forward pass, and that output."""
    rng = np.random.default_rng(5)
    # expression: a face held with small changes (SMPL-X's joints move with the expression: the exported skeleton
    # takes the mean expression, and each frame is off by its distance from it, see rest_shape)
    expression = rng.normal(0, 1, 10) + rng.normal(0, EXPRESSION_CHANGE, (NUM_FRAMES, 10))
    params = {"betas": rng.normal(0, 1, 10), "expression": expression,
              "global_orient": rng.normal(0, 0.6, (NUM_FRAMES, 3)), "transl": rng.normal(0, 0.5, (NUM_FRAMES, 3)),
              "body_pose": rng.normal(0, 0.3, (NUM_FRAMES, 21, 3)), "jaw_pose": rng.normal(0, 0.2, (NUM_FRAMES, 3)),
              "leye_pose": rng.normal(0, 0.2, (NUM_FRAMES, 3)), "reye_pose": rng.normal(0, 0.2, (NUM_FRAMES, 3)),
              "left_hand_pose": rng.normal(0, 0.3, (NUM_FRAMES, 15, 3)),
              "right_hand_pose": rng.normal(0, 0.3, (NUM_FRAMES, 15, 3))}
    batch = {**params, "betas": np.broadcast_to(params["betas"], (NUM_FRAMES, 10))}
    output = smplx_jax.forward(model, smplx_jax.BodyParams(**{k: jnp.asarray(v) for k, v in batch.items()}))
    path = tmp_path_factory.mktemp("fit") / "fit.npz"
    save_fit(path, params=params, joints=np.asarray(output.joints), reprojection_error_px=np.zeros((NUM_FRAMES, 1)),
             camera_names=["cam01"], fps=FPS, model_name=model.name, model_sha256=model.sha256)
    return path, load_fit(path), output


# --- an independent BVH reader -----------------------------------------------------------------------------------

def parse_bvh(text: str):
    """(joints [{name, parent, offset, channels}], frame_time, motion (F, channels)) of a BVH text."""
    tokens = text.split()
    joints, stack, position = [], [], 1  # tokens[0] == "HIERARCHY"
    while tokens[position] != "MOTION":
        token = tokens[position]
        if token in ("ROOT", "JOINT"):
            joints.append({"name": tokens[position + 1], "parent": stack[-1] if stack else -1})
            position += 2
        elif token == "End":  # End Site { OFFSET x y z }
            position += 8
        elif token == "{":
            stack.append(len(joints) - 1)
            position += 1
        elif token == "}":
            stack.pop()
            position += 1
        elif token == "OFFSET":
            joints[-1]["offset"] = np.array(tokens[position + 1:position + 4], float)
            position += 4
        elif token == "CHANNELS":
            count = int(tokens[position + 1])
            joints[-1]["channels"] = tokens[position + 2:position + 2 + count]
            position += 2 + count
        else:
            raise AssertionError(f"unexpected token {token!r}")
    num_frames = int(tokens[position + 2])
    frame_time = float(tokens[position + 5])
    motion = np.array(tokens[position + 6:], float).reshape(num_frames, -1)
    return joints, frame_time, motion


def bvh_world_positions(joints, motion) -> np.ndarray:
    """Forward kinematics of a parsed BVH: `(F, J, 3)` joint positions, rotations by scipy (intrinsic order)."""
    positions = np.zeros((len(motion), len(joints), 3))
    for f, values in enumerate(motion):
        world, column = [], 0
        for j, joint in enumerate(joints):
            channels = joint["channels"]
            local = np.eye(4)
            local[:3, 3] = joint["offset"]
            moves = [c for c in channels if c.endswith("position")]
            turns = [c for c in channels if c.endswith("rotation")]
            frame = dict(zip(channels, values[column:column + len(channels)]))
            column += len(channels)
            if moves:
                local[:3, 3] = local[:3, 3] + [frame[f"{a}position"] for a in "XYZ"]
            order = "".join(c[0] for c in turns)
            local[:3, :3] = Rotation.from_euler(order, [frame[c] for c in turns], degrees=True).as_matrix()
            world.append(local if joint["parent"] < 0 else world[joint["parent"]] @ local)
            positions[f, j] = world[-1][:3, 3]
    return positions


def test_bvh_joints_match_fit(fitted, model, tmp_path):
    path, fit, _ = fitted
    save_fit_bvh(tmp_path / "fit.bvh", fit, model)
    joints, frame_time, motion = parse_bvh((tmp_path / "fit.bvh").read_text())
    assert [j["name"] for j in joints] == sorted(tables.SMPLX_JOINT_NAMES[:55],
                                                 key=[j["name"] for j in joints].index)
    assert len(joints) == 55 and {"left_index3", "right_thumb3", "jaw"} <= {j["name"] for j in joints}
    assert frame_time == pytest.approx(1 / FPS) and motion.shape == (NUM_FRAMES, 6 + 54 * 3)
    world = bvh_world_positions(joints, motion) @ Z_TO_Y  # Y-up back to the fit's Z-up: p = C^T p'
    order = [tables.SMPLX_JOINT_NAMES.index(j["name"]) for j in joints]
    error = np.linalg.norm(world - fit["joints"][:, order], axis=-1)
    assert error.max() <= JOINT_TOL_M, f"BVH joints {error.max() * 1000:.3f} mm from fit.npz"
    # cm: the same skeleton, 100 times larger
    save_fit_bvh(tmp_path / "cm.bvh", fit, model, units="cm", up_axis="y")
    joints_cm, _, motion_cm = parse_bvh((tmp_path / "cm.bvh").read_text())
    np.testing.assert_allclose(bvh_world_positions(joints_cm, motion_cm) / 100, fit["joints"][:, order],
                               atol=JOINT_TOL_M)


@pytest.mark.parametrize("angles", [(0.3, -0.4, 1.2), (2.5, 0.2, -3.0), (0.7, np.pi / 2, 0.0), (-1.0, -np.pi / 2,
                                                                                                  0.0)])
def test_euler_zxy(angles):
    R = Rotation.from_euler("ZXY", angles).as_matrix()
    back = Rotation.from_euler("ZXY", matrix_to_euler_zxy(R)).as_matrix()
    np.testing.assert_allclose(back, R, atol=1e-9)


def test_bvh_errors(tmp_path):
    good = {"rest_joints": np.zeros((2, 3)) + [[0, 0, 0], [0, 0, 1]], "parents": [-1, 0],
            "poses": np.zeros((3, 2, 3)), "transl": np.zeros((3, 3)), "fps": 30.0}
    with pytest.raises(ValueError, match=r"save_bvh: parents: \[0, 0\] found, expected 2 entries, -1 for joint 0"):
        save_bvh(tmp_path / "a.bvh", **{**good, "parents": [0, 0]})
    with pytest.raises(ValueError, match=r"save_bvh: poses: shape \(3, 3, 3\) found, expected \(\*, 2, 3\)"):
        save_bvh(tmp_path / "a.bvh", **{**good, "poses": np.zeros((3, 3, 3))})
    with pytest.raises(ValueError, match=r"save_bvh: transl: non-finite values"):
        save_bvh(tmp_path / "a.bvh", **{**good, "transl": np.full((3, 3), np.nan)})
    with pytest.raises(ValueError, match=r"save_bvh: units: 'ft' found, expected one of \['m', 'cm', 'mm'\]"):
        save_bvh(tmp_path / "a.bvh", **good, units="ft")
    with pytest.raises(ValueError, match=r"joint_names: expected 2 distinct names without spaces"):
        save_bvh(tmp_path / "a.bvh", **good, joint_names=["a b", "c"])
    assert not (tmp_path / "a.bvh").exists()


# --- TRC, read as Pose2Sim reads it ------------------------------------------------------------------------------

def read_trc(path):
    """(header lines, marker names, frame numbers, times, (F, M, 3)): five header lines, then the data."""
    lines = path.read_text().splitlines()
    header, columns = lines[:5], lines[3].split("\t")
    names = [c for c in columns[2:] if c]
    data = np.array([[float(v) for v in line.split("\t")] for line in lines[5:]])
    return header, names, data[:, 0], data[:, 1], data[:, 2:].reshape(len(data), -1, 3)


def test_joints_trc(fitted, tmp_path):
    _, fit, _ = fitted
    save_fit_joints_trc(tmp_path / "joints.trc", fit)
    header, names, frames, times, points = read_trc(tmp_path / "joints.trc")
    assert header[0].split("\t") == ["PathFileType", "4", "(X/Y/Z)", "joints.trc"]
    keys = header[1].split("\t")
    values = dict(zip(keys, header[2].split("\t")))
    assert keys == ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                    "OrigDataStartFrame", "OrigNumFrames"]
    assert (float(values["DataRate"]), int(values["NumFrames"]), int(values["NumMarkers"]), values["Units"]) == \
        (FPS, NUM_FRAMES, 55, "m")
    assert header[4].split("\t")[2:5] == ["X1", "Y1", "Z1"] and len(header[4].split("\t")) == 2 + 3 * 55
    assert names == list(tables.SMPLX_JOINT_NAMES[:55])
    np.testing.assert_array_equal(frames, np.arange(1, NUM_FRAMES + 1))
    np.testing.assert_allclose(times, np.arange(NUM_FRAMES) / FPS, atol=1e-6)
    joints = fit["joints"][:, :55]
    np.testing.assert_allclose(points, joints[..., [1, 2, 0]], atol=MARKER_TOL_M)  # Pose2Sim's zup2yup
    save_fit_joints_trc(tmp_path / "mm.trc", fit, units="mm", up_axis="y")
    _, _, _, _, points_mm = read_trc(tmp_path / "mm.trc")
    np.testing.assert_allclose(points_mm / 1000, joints, atol=MARKER_TOL_M)


def test_landmarks_trc(fitted, model, tmp_path, monkeypatch):
    import smplx_jax.io._fit_exports as exports

    _, fit, output = fitted
    monkeypatch.setattr(exports, "FRAME_CHUNK", 3)  # two chunks for four frames
    save_fit_landmarks_trc(tmp_path / "landmarks.trc", fit, model, up_axis="y")
    _, names, _, _, points = read_trc(tmp_path / "landmarks.trc")
    assert len(names) == 553 and names[11] == "left_shoulder" and names[33] == "left_hand_wrist"
    expected = np.asarray(mediapipe_landmarks(model, output))
    assert np.isfinite(expected).all()  # the bundled model places every Holistic landmark
    np.testing.assert_allclose(points, expected, atol=MARKER_TOL_M)


# --- GLB: an independent evaluator with morph targets ------------------------------------------------------------

def evaluate_glb(document, accessor, frame: int) -> np.ndarray:
    """World positions of the skinned mesh at `frame`: morph targets by the animated weights, then skinning."""
    nodes = document["nodes"]
    local = []
    for node in nodes:
        matrix = np.eye(4)
        matrix[:3, :3] = quaternion_matrix(np.array(node.get("rotation", [0, 0, 0, 1]), float))
        matrix[:3, 3] = node.get("translation", [0, 0, 0])
        local.append(matrix)
    mesh_node = next(i for i, node in enumerate(nodes) if "mesh" in node)
    mesh = document["meshes"][nodes[mesh_node]["mesh"]]
    primitive = mesh["primitives"][0]
    weights = np.array(mesh.get("weights", []), float)
    animation = document["animations"][0]
    for channel in animation["channels"]:
        output = accessor(animation["samplers"][channel["sampler"]]["output"]).astype(float)
        node, path = channel["target"]["node"], channel["target"]["path"]
        if path == "weights":
            weights = output.reshape(-1, len(weights))[frame]
        elif path == "rotation":
            local[node][:3, :3] = quaternion_matrix(output[frame])
        else:
            local[node][:3, 3] = output[frame]
    world = [np.eye(4)] * len(nodes)

    def visit(index, parent):
        world[index] = parent @ local[index]
        for child in nodes[index].get("children", []):
            visit(child, world[index])

    for root in document["scenes"][0]["nodes"]:
        visit(root, np.eye(4))
    positions = accessor(primitive["attributes"]["POSITION"]).astype(float)
    for weight, target in zip(weights, primitive.get("targets", [])):
        positions = positions + weight * accessor(target["POSITION"]).astype(float)
    skin = document["skins"][nodes[mesh_node]["skin"]]
    inverse_bind = accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    joint_matrices = np.stack([world[n] for n in skin["joints"]]) @ inverse_bind
    blended = np.zeros((len(positions), 4, 4))
    for i in range(2):
        if f"JOINTS_{i}" in primitive["attributes"]:
            joints = accessor(primitive["attributes"][f"JOINTS_{i}"]).astype(int)
            influence = accessor(primitive["attributes"][f"WEIGHTS_{i}"]).astype(float)
            blended += np.einsum("vk,vkab->vab", influence, joint_matrices[joints])
    return np.einsum("vab,vb->va", blended, np.c_[positions, np.ones(len(positions))])[:, :3]


def test_glb_morph_targets_root_mesh_and_frame_rate(fitted, model, tmp_path):
    _, fit, output = fitted
    save_fit_glb(tmp_path / "fit.glb", fit, model)
    document, accessor = read_glb(tmp_path / "fit.glb")
    nodes, roots = document["nodes"], document["scenes"][0]["nodes"]
    skinned = [i for i, node in enumerate(nodes) if "skin" in node]
    assert skinned and all(i in roots for i in skinned)  # no NODE_SKINNED_MESH_NON_ROOT
    children = {c for node in nodes for c in node.get("children", [])}
    assert not set(roots) & children and len(children) == len(nodes) - len(roots)  # a forest, each node once
    assert document["asset"]["extras"]["fps"] == FPS and document["animations"][0]["extras"]["fps"] == FPS
    assert document["scenes"][0]["extras"] == {"fps": FPS, "num_frames": NUM_FRAMES}  # Blender: scene properties
    assert document["animations"][0]["extras"]["num_frames"] == NUM_FRAMES
    mesh = document["meshes"][0]
    assert len(mesh["primitives"][0]["targets"]) == 10 and mesh["extras"]["targetNames"][0] == "expression_0"
    for target in mesh["primitives"][0]["targets"]:
        assert "min" in document["accessors"][target["POSITION"]] and "max" in document["accessors"][target["POSITION"]]
    times = accessor(document["animations"][0]["samplers"][0]["input"])
    np.testing.assert_allclose(times, np.arange(NUM_FRAMES) / FPS, atol=1e-6)
    for frame in range(NUM_FRAMES):
        vertices = evaluate_glb(document, accessor, frame) @ Z_TO_Y  # glTF Y-up back to Z-up
        error = np.abs(vertices - np.asarray(output.vertices[frame])).max()
        assert error <= GLB_TOL_M, f"frame {frame}: GLB vertices {error * 1000:.3f} mm from the forward pass"


AMASS_SMPLX_TOL_M = 1e-5  # float64 on both sides; the fit's joints are float64 forward-pass joints


def _smplx_joints_of_amass(amass: dict, model_path, *, flat_hand_mean: bool) -> np.ndarray:
    """The 127 joints that the reference `smplx` package gives for an amass.npz, with docs/open_model.md's recipe."""
    torch = pytest.importorskip("torch")
    smplx = pytest.importorskip("smplx")
    from smplx.vertex_joint_selector import VertexJointSelector

    frames, num_betas = len(amass["trans"]), int(amass["num_betas"])
    body = smplx.SMPLX(str(model_path), num_betas=num_betas, num_expression_coeffs=amass["expression"].shape[1],
                       use_pca=False, flat_hand_mean=flat_hand_mean, batch_size=frames, dtype=torch.float64)
    with np.load(model_path) as f:
        body.vertex_joint_selector = VertexJointSelector(
            vertex_ids=dict(zip(f["extra_vertex_names"].tolist(), f["extra_vertex_ids"].tolist())))
    inputs = {"betas": np.broadcast_to(amass["betas"], (frames, num_betas)), "expression": amass["expression"],
              "transl": amass["trans"], "global_orient": amass["root_orient"], "body_pose": amass["pose_body"],
              "jaw_pose": amass["pose_jaw"], "leye_pose": amass["pose_eye"][:, :3],
              "reye_pose": amass["pose_eye"][:, 3:], "left_hand_pose": amass["pose_hand"][:, :45],
              "right_hand_pose": amass["pose_hand"][:, 45:]}
    with torch.no_grad():
        return body(**{k: torch.tensor(np.ascontiguousarray(v)) for k, v in inputs.items()}).joints.numpy()


def test_amass_npz_in_smplx_needs_flat_hand_mean(fitted, model, tmp_path):
    """amass.npz (written as `fit` writes it) holds absolute hand rotations: in `smplx` with flat_hand_mean=True, as
    docs/open_model.md says, every joint lands on the fit's; with flat_hand_mean=False the fingers are centimetres
    off (the hand mean added twice)."""
    from smplx_jax.io import save_amass
    from smplx_jax.model import bundled_model_path

    _, fit, _ = fitted
    assert not model.flat_hand_mean and np.abs(np.asarray(model.hand_mean_left)).max() > 0.1
    save_amass(tmp_path / "amass.npz", params=fit["params"], gender=model.gender, fps=FPS,
               hand_mean_left=np.asarray(model.hand_mean_left), hand_mean_right=np.asarray(model.hand_mean_right))
    with np.load(tmp_path / "amass.npz") as f:
        amass = {key: f[key] for key in f.files}
    expected = np.asarray(fit["joints"])
    right = _smplx_joints_of_amass(amass, bundled_model_path(), flat_hand_mean=True)
    error = np.abs(right - expected).max()
    assert error <= AMASS_SMPLX_TOL_M, f"flat_hand_mean=True: joints {error:.3g} m from the fit's"
    wrong = _smplx_joints_of_amass(amass, bundled_model_path(), flat_hand_mean=False)
    fingers = np.linalg.norm(wrong - expected, axis=-1)[:, 25:55]  # the 30 finger joints
    assert fingers.max() > 0.01, f"flat_hand_mean=False: fingers only {fingers.max():.3g} m off"
    assert np.abs(wrong[:, :22] - expected[:, :22]).max() <= AMASS_SMPLX_TOL_M  # body joints: the hands do not move them


BLENDER_IMPORT = """
import sys, bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
if sys.argv[2] != "default":
    bpy.context.scene.render.fps = int(sys.argv[2])
bpy.ops.import_scene.gltf(filepath=sys.argv[1])
print("RESULT", repr(([list(action.frame_range) for action in bpy.data.actions], bpy.context.scene.get("fps"))))
"""
"""Blender's glTF import of argv[1] at the factory frame rate (24) or at argv[2]: each action's frame range and the
scene's `fps` custom property (from the glTF scene's extras)."""


def _blender_import(glb, fps: str) -> tuple[list[list[float]], float]:
    done = subprocess.run([sys.executable, "-c", BLENDER_IMPORT, str(glb), fps], capture_output=True, text=True,
                          timeout=120)
    line = next((line for line in done.stdout.splitlines() if line.startswith("RESULT ")), None)
    assert done.returncode == 0 and line, done.stdout[-2000:] + done.stderr[-2000:]
    ranges, scene_fps = ast.literal_eval(line[len("RESULT "):])
    return ranges, scene_fps


@pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="bpy (Blender as a module, 370 MB) not installed")
def test_blender_imports_the_glb_on_the_fit_s_frames_at_the_fit_s_frame_rate(fitted, model, tmp_path):
    """Blender reads no frame rate from a glTF (keys at time x scene fps): at its default 24 fps the fit's frames
    land on frame x 24 / FPS; with the scene's Frame Rate set to the fit's, as docs/formats.md says, on 0 .. F-1."""
    _, fit, _ = fitted
    save_fit_glb(tmp_path / "fit.glb", fit, model)
    ranges, scene_fps = _blender_import(tmp_path / "fit.glb", "default")
    assert scene_fps == FPS and ranges, ranges
    np.testing.assert_allclose(ranges, [[0, (NUM_FRAMES - 1) * 24 / FPS]] * len(ranges), atol=1e-4)
    ranges, _ = _blender_import(tmp_path / "fit.glb", str(int(FPS)))
    np.testing.assert_allclose(ranges, [[0, NUM_FRAMES - 1]] * len(ranges), atol=1e-4)


# --- the command ---------------------------------------------------------------------------------------------------

def test_export_command(fitted, tmp_path, capsys):
    path, fit, _ = fitted
    out = {name: tmp_path / name for name in ("a.bvh", "a.trc", "l.trc", "a.glb")}
    assert main(["export", str(path), "--bvh", str(out["a.bvh"]), "--trc", str(out["a.trc"]), "--trc-landmarks",
                 str(out["l.trc"]), "--glb", str(out["a.glb"])]) == 0
    assert f"exported {NUM_FRAMES} frames at 50 fps" in capsys.readouterr().out
    assert all(p.is_file() for p in out.values())
    _, _, motion = parse_bvh(out["a.bvh"].read_text())
    assert motion.shape[0] == NUM_FRAMES
    assert main(["export", str(path)]) == 2
    assert "nothing to export: give at least one of --bvh, --trc" in capsys.readouterr().err
    other = tmp_path / "other.npz"
    with np.load(smplx_jax.model.bundled_model_path()) as f:
        np.savez(other, **{k: f[k] for k in f.files})
    assert main(["export", str(path), "--model", str(other), "--bvh", str(tmp_path / "x.bvh")]) == 2
    assert "is not the fit's model open_smplx.npz" in capsys.readouterr().err
    assert main(["export", str(path), "--trc", str(tmp_path / "x.trc"), "--units", "cm"]) == 2
    assert "--units cm: TRC files are in m or mm" in capsys.readouterr().err
    assert json.loads(json.dumps(fit["fps"])) == FPS
