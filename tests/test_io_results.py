"""Result writers: fit.npz, meshes, AMASS .npz, the animated GLB (checked by an independent glTF reader and LBS)."""

import json
import struct

import numpy as np
import pytest

from smplx_jax.io import (atomic_write, full_pose, load_fit, save_amass, save_animated_glb, save_fit, save_mesh)

NUM_FRAMES = 4
GLB_TOL = 1e-4  # metres; float32 storage


def make_params(num_frames=NUM_FRAMES, seed=0):
    rng = np.random.default_rng(seed)
    shapes = {"betas": (10,), "expression": (num_frames, 10), "global_orient": (num_frames, 3),
              "transl": (num_frames, 3), "body_pose": (num_frames, 21, 3), "jaw_pose": (num_frames, 3),
              "leye_pose": (num_frames, 3), "reye_pose": (num_frames, 3), "left_hand_pose": (num_frames, 15, 3),
              "right_hand_pose": (num_frames, 15, 3)}
    return {name: rng.normal(0, 0.3, shape) for name, shape in shapes.items()}


def fit_kwargs(**changes):
    kwargs = {"params": make_params(), "joints": np.zeros((NUM_FRAMES, 127, 3)),
              "reprojection_error_px": np.full((NUM_FRAMES, 2), np.nan), "camera_names": ["cam01", "cam02"],
              "fps": 60.0, "model_name": "open_model.npz", "model_sha256": "ab" * 32}
    kwargs.update(changes)
    return kwargs


def test_fit_round_trip(tmp_path):
    kwargs = fit_kwargs(extra={"loss": np.arange(3.0)})
    kwargs["reprojection_error_px"][1, 0] = 2.5
    save_fit(tmp_path / "fit.npz", **kwargs)
    loaded = load_fit(tmp_path / "fit.npz")
    for name, value in kwargs["params"].items():
        np.testing.assert_array_equal(loaded["params"][name], value, err_msg=name)
    np.testing.assert_array_equal(loaded["reprojection_error_px"], kwargs["reprojection_error_px"])
    assert loaded["camera_names"] == ("cam01", "cam02") and loaded["fps"] == 60.0
    assert loaded["model_name"] == "open_model.npz" and loaded["model_sha256"] == "ab" * 32
    np.testing.assert_array_equal(loaded["extra"]["loss"], np.arange(3.0))
    assert [p.name for p in tmp_path.iterdir()] == ["fit.npz"]


@pytest.mark.parametrize("changes, message", [
    ({"joints": np.zeros((NUM_FRAMES, 55, 3))}, r"joints: shape \(4, 55, 3\) found, expected \(4, 127, 3\)"),
    ({"reprojection_error_px": np.zeros((NUM_FRAMES, 3))},
     r"reprojection_error_px: shape \(4, 3\) found, expected \(4, 2\)"),
    ({"fps": -1.0}, r"fps: -1.0 found"),
])
def test_fit_errors(tmp_path, changes, message):
    with pytest.raises(ValueError, match=message):
        save_fit(tmp_path / "fit.npz", **fit_kwargs(**changes))
    assert not any(tmp_path.iterdir())


def test_param_errors(tmp_path):
    params = make_params()
    params["body_pose"] = params["body_pose"][:, :20]
    with pytest.raises(ValueError, match=r"body_pose: shape \(4, 20, 3\) found, expected \(4, 21, 3\)"):
        save_fit(tmp_path / "fit.npz", **fit_kwargs(params=params))
    params = make_params()
    params["pose"] = params.pop("jaw_pose")
    with pytest.raises(ValueError, match=r"missing fields \['jaw_pose'\], unknown fields \['pose'\]"):
        save_fit(tmp_path / "fit.npz", **fit_kwargs(params=params))
    params = make_params()
    params["transl"][0, 0] = np.inf
    with pytest.raises(ValueError, match=r"transl: expected finite floating-point values"):
        save_fit(tmp_path / "fit.npz", **fit_kwargs(params=params))
    params = make_params()
    params["expression"] = params["expression"][:, :, None]
    with pytest.raises(ValueError, match=r"expression: shape \(4, 10, 1\) found, expected \(4, E\)"):
        save_fit(tmp_path / "fit.npz", **fit_kwargs(params=params))
    params = make_params()
    params["left_hand_pose"] = params["right_hand_pose"] = np.zeros((NUM_FRAMES, 12))  # PCA coefficients
    save_fit(tmp_path / "pca.npz", **fit_kwargs(params=params))
    assert load_fit(tmp_path / "pca.npz")["params"]["left_hand_pose"].shape == (NUM_FRAMES, 12)
    np.savez(tmp_path / "other.npz", joints=np.zeros(3))
    with pytest.raises(ValueError, match=r"other.npz: missing keys \['betas', .*expected a smplx-jax fit file"):
        load_fit(tmp_path / "other.npz")
    with pytest.raises(FileNotFoundError, match=r"absent.npz: file not found"):
        load_fit(tmp_path / "absent.npz")


def test_amass_layout(tmp_path):
    params = make_params()
    mean = np.linspace(-0.1, 0.1, 45)
    save_amass(tmp_path / "amass.npz", params=params, gender="neutral", fps=60.0, hand_mean_left=mean,
               hand_mean_right=-mean)
    with np.load(tmp_path / "amass.npz") as data:
        poses = data["poses"]
        assert poses.shape == (NUM_FRAMES, 165)
        np.testing.assert_array_equal(poses[:, :3], params["global_orient"])
        np.testing.assert_array_equal(poses[:, 3:66], params["body_pose"].reshape(NUM_FRAMES, 63))
        np.testing.assert_array_equal(poses[:, 66:69], params["jaw_pose"])
        np.testing.assert_array_equal(poses[:, 69:72], params["leye_pose"])
        np.testing.assert_array_equal(poses[:, 72:75], params["reye_pose"])
        np.testing.assert_allclose(poses[:, 75:120], params["left_hand_pose"].reshape(NUM_FRAMES, 45) + mean)
        np.testing.assert_allclose(poses[:, 120:], params["right_hand_pose"].reshape(NUM_FRAMES, 45) - mean)
        np.testing.assert_array_equal(data["trans"], params["transl"])
        np.testing.assert_array_equal(data["betas"], params["betas"])
        assert str(data["gender"]) == "neutral" and float(data["mocap_framerate"]) == 60.0
    with pytest.raises(ValueError, match=r"gender: 'other' found, expected one of \['neutral', 'male', 'female'\]"):
        save_amass(tmp_path / "a.npz", params=params, gender="other", fps=60.0)
    params["left_hand_pose"] = np.zeros((NUM_FRAMES, 12))
    with pytest.raises(ValueError, match=r"left_hand_pose: shape \(4, 12\) found, expected \(4, 15, 3\) axis-angle"):
        save_amass(tmp_path / "a.npz", params=params, gender="male", fps=60.0)


@pytest.mark.parametrize("suffix", [".obj", ".ply"])
def test_mesh_round_trip(tmp_path, suffix):
    import trimesh

    rng = np.random.default_rng(1)
    vertices, faces = rng.normal(size=(30, 3)), rng.integers(0, 30, (40, 3))
    save_mesh(tmp_path / f"frame{suffix}", vertices, faces)
    mesh = trimesh.load(tmp_path / f"frame{suffix}", process=False, force="mesh")
    np.testing.assert_allclose(mesh.vertices, vertices, atol=1e-6)
    np.testing.assert_array_equal(mesh.faces, faces)
    with pytest.raises(ValueError, match=r"frame.stl: suffix '.stl' found, expected .obj or .ply"):
        save_mesh(tmp_path / "frame.stl", vertices, faces)
    with pytest.raises(ValueError, match=r"faces: shape \(40, 3\) found, expected \(Fc, 3\) indices below 30"):
        save_mesh(tmp_path / f"bad{suffix}", vertices, faces + 5)


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    target = tmp_path / "result.npz"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="interrupted"):
        with atomic_write(target) as temp:
            temp.write_bytes(b"half")
            raise RuntimeError("interrupted")
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["result.npz"]
    with pytest.raises(FileNotFoundError, match=r"folder .*missing does not exist"):
        save_fit(tmp_path / "missing" / "fit.npz", **fit_kwargs())


# --- animated GLB ---

def rodrigues(axis_angle):
    """Reference rotation matrices (Rodrigues' formula) for (..., 3) axis-angle."""
    angle = np.linalg.norm(axis_angle, axis=-1, keepdims=True)[..., None]
    axis = axis_angle / np.maximum(np.linalg.norm(axis_angle, axis=-1, keepdims=True), 1e-12)
    cross = np.zeros(axis.shape[:-1] + (3, 3))
    cross[..., 0, 1], cross[..., 0, 2], cross[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    cross = cross - np.swapaxes(cross, -1, -2)
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


def reference_lbs(vertices, joints, parents, weights, pose, transl):
    """SMPL's linear blend skinning (no pose correctives) for one frame."""
    rotations = rodrigues(pose)
    world = np.zeros((len(joints), 4, 4))
    for j, parent in enumerate(parents):
        local = np.eye(4)
        local[:3, :3] = rotations[j]
        local[:3, 3] = joints[j] - (joints[parent] if parent >= 0 else 0)
        world[j] = local if parent < 0 else world[parent] @ local
    skinning = world.copy()
    skinning[:, :3, 3] -= np.einsum("jab,jb->ja", world[:, :3, :3], joints)  # remove the rest joint
    blended = np.einsum("vj,jab->vab", weights, skinning)
    return np.einsum("vab,vb->va", blended[:, :3, :3], vertices) + blended[:, :3, 3] + transl


def read_glb(path):
    """Independent GLB reader: the JSON document and a function decoding accessors to numpy."""
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    json_length, json_type = struct.unpack_from("<II", data, 12)
    assert json_type == 0x4E4F534A
    document = json.loads(data[20:20 + json_length])
    bin_length, bin_type = struct.unpack_from("<II", data, 20 + json_length)
    assert bin_type == 0x004E4942
    binary = data[28 + json_length:28 + json_length + bin_length]
    dtypes = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
    widths = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}

    def accessor(index):
        acc = document["accessors"][index]
        view = document["bufferViews"][acc["bufferView"]]
        assert view["byteOffset"] % 4 == 0
        count, width = acc["count"], widths[acc["type"]]
        array = np.frombuffer(binary, dtypes[acc["componentType"]], count * width, view["byteOffset"])
        return array.reshape(count, width) if width > 1 else array

    return document, accessor


def quaternion_matrix(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def skin_from_glb(document, accessor, frame):
    """Vertices of the skinned mesh at `frame`, computed from the glTF data only (spec semantics)."""
    nodes = document["nodes"]
    local = []
    for node in nodes:
        matrix = np.eye(4)
        matrix[:3, :3] = quaternion_matrix(np.array(node.get("rotation", [0, 0, 0, 1]), float))
        matrix[:3, 3] = node.get("translation", [0, 0, 0])
        local.append(matrix)
    animation = document["animations"][0]
    for channel in animation["channels"]:
        sampler = animation["samplers"][channel["sampler"]]
        value = accessor(sampler["output"])[frame].astype(float)
        node = channel["target"]["node"]
        if channel["target"]["path"] == "rotation":
            local[node][:3, :3] = quaternion_matrix(value)
        else:
            local[node][:3, 3] = value
    world = [None] * len(nodes)

    def visit(index, parent):
        world[index] = parent @ local[index]
        for child in nodes[index].get("children", []):
            visit(child, world[index])

    for root in document["scenes"][0]["nodes"]:
        visit(root, np.eye(4))
    skin = document["skins"][0]
    inverse_bind = accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    joint_matrices = np.stack([world[n] for n in skin["joints"]]) @ inverse_bind
    primitive = document["meshes"][0]["primitives"][0]
    positions = accessor(primitive["attributes"]["POSITION"]).astype(float)
    blended = np.zeros((len(positions), 4, 4))
    for i in range(2):
        if f"JOINTS_{i}" in primitive["attributes"]:
            joints = accessor(primitive["attributes"][f"JOINTS_{i}"]).astype(int)
            weights = accessor(primitive["attributes"][f"WEIGHTS_{i}"]).astype(float)
            blended += np.einsum("vk,vkab->vab", weights, joint_matrices[joints])
    homogeneous = np.c_[positions, np.ones(len(positions))]
    return np.einsum("vab,vb->va", blended, homogeneous)[:, :3]


def make_rig(seed=0, num_joints=55, num_vertices=120, influences=6):
    rng = np.random.default_rng(seed)
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, num_joints)]
    joints = rng.normal(0, 0.4, (num_joints, 3))
    vertices = joints[rng.integers(0, num_joints, num_vertices)] + rng.normal(0, 0.05, (num_vertices, 3))
    weights = np.zeros((num_vertices, num_joints))
    for v in range(num_vertices):
        chosen = rng.choice(num_joints, influences, replace=False)
        weights[v, chosen] = rng.uniform(0.1, 1, influences)
    weights /= weights.sum(axis=1, keepdims=True)
    faces = rng.integers(0, num_vertices, (200, 3))
    return vertices, faces, joints, parents, weights


@pytest.mark.parametrize("up_axis", ["z", "y"])
def test_animated_glb_reproduces_linear_blend_skinning(tmp_path, up_axis):
    vertices, faces, joints, parents, weights = make_rig()
    rng = np.random.default_rng(1)
    poses = rng.normal(0, 0.5, (NUM_FRAMES, 55, 3))
    poses[0] = 0  # rest pose, zero angles
    poses[1, 3] = [np.pi, 0, 0]  # a half turn
    transl = rng.normal(0, 1, (NUM_FRAMES, 3))
    path = tmp_path / "fit.glb"
    save_animated_glb(path, rest_vertices=vertices, faces=faces, rest_joints=joints, parents=parents,
                      weights=weights, poses=poses, transl=transl, fps=30.0, up_axis=up_axis)
    document, accessor = read_glb(path)
    assert document["asset"]["version"] == "2.0" and len(document["skins"][0]["joints"]) == 55
    times = accessor(document["animations"][0]["samplers"][0]["input"])
    np.testing.assert_allclose(times, np.arange(NUM_FRAMES) / 30.0, atol=1e-6)
    to_y_up = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]) if up_axis == "z" else np.eye(3)
    for frame in range(NUM_FRAMES):
        expected = reference_lbs(vertices, joints, parents, weights, poses[frame], transl[frame]) @ to_y_up.T
        np.testing.assert_allclose(skin_from_glb(document, accessor, frame), expected, atol=GLB_TOL,
                                   err_msg=f"frame {frame}")
    attributes = document["meshes"][0]["primitives"][0]["attributes"]
    sums = accessor(attributes["WEIGHTS_0"]).sum(axis=1) + accessor(attributes["WEIGHTS_1"]).sum(axis=1)
    np.testing.assert_allclose(sums, 1.0, atol=1e-6)  # 6 influences per vertex: two sets, normalised together


def test_animated_glb_loads_in_trimesh(tmp_path):
    import trimesh

    vertices, faces, joints, parents, weights = make_rig(influences=3)
    save_animated_glb(tmp_path / "fit.glb", rest_vertices=vertices, faces=faces, rest_joints=joints,
                      parents=parents, weights=weights, poses=np.zeros((2, 55, 3)), transl=np.zeros((2, 3)),
                      fps=60.0)
    scene = trimesh.load(tmp_path / "fit.glb")
    geometry = list(scene.geometry.values())
    assert len(geometry) == 1 and len(geometry[0].vertices) == len(vertices)
    document, _ = read_glb(tmp_path / "fit.glb")
    assert "JOINTS_1" not in document["meshes"][0]["primitives"][0]["attributes"]  # 3 influences: one set


def test_animated_glb_errors(tmp_path):
    vertices, faces, joints, parents, weights = make_rig()
    kwargs = dict(rest_vertices=vertices, faces=faces, rest_joints=joints, parents=parents, weights=weights,
                  poses=np.zeros((2, 55, 3)), transl=np.zeros((2, 3)), fps=60.0)
    with pytest.raises(ValueError, match=r"poses: shape \(2, 54, 3\) found, expected \(\*, 55, 3\)"):
        save_animated_glb(tmp_path / "a.glb", **{**kwargs, "poses": np.zeros((2, 54, 3))})
    with pytest.raises(ValueError, match=r"transl: shape \(3, 3\) found, expected \(2, 3\)"):
        save_animated_glb(tmp_path / "a.glb", **{**kwargs, "transl": np.zeros((3, 3))})
    with pytest.raises(ValueError, match=r"parents: .* expected -1 for joint 0"):
        save_animated_glb(tmp_path / "a.glb", **{**kwargs, "parents": [0] + parents[1:]})
    with pytest.raises(ValueError, match=r"up_axis: 'x' found"):
        save_animated_glb(tmp_path / "a.glb", **kwargs, up_axis="x")
    assert not any(tmp_path.iterdir())


def test_full_pose_order():
    params = make_params()
    pose = full_pose(params)
    assert pose.shape == (NUM_FRAMES, 55, 3)
    np.testing.assert_array_equal(pose[:, 0], params["global_orient"])
    np.testing.assert_array_equal(pose[:, 1:22], params["body_pose"])
    np.testing.assert_array_equal(pose[:, 22], params["jaw_pose"])
    np.testing.assert_array_equal(pose[:, 25:40], params["left_hand_pose"])
    np.testing.assert_array_equal(pose[:, 40:], params["right_hand_pose"])
