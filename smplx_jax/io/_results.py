"""Result files: `fit.npz` (per-frame parameters and joints), meshes (OBJ/PLY), AMASS-style `.npz`.

`fit.npz` keys: every `BodyParams` field with a leading F axis (`betas (B,)` shared), `joints (F, 127, 3)` world
metres, `reprojection_error_px (F, C)` (NaN where a view saw nothing), `camera_names (C,)`, `fps ()`,
`model_name ()`, `model_sha256 ()`, `gender ()` (the body model's sex: neutral, male or female; a file without it was
written before the model came in three sexes, with a neutral one), `format ()` = "smplx-jax fit 1", and any extra
arrays as `extra/<name>`.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from smplx_jax.io._atomic import atomic_write
from smplx_jax.io._npz import numeric_array, read_npz, string_array
from smplx_jax.model import GENDERS, check_gender

FIT_FORMAT = "smplx-jax fit 1"
NUM_JOINTS_OUT = 127  # 55 kinematic + 21 vertex joints + 51 face landmarks
NUM_BODY_JOINTS = 21
NUM_HAND_JOINTS = 15
PER_FRAME_SHAPES = {  # trailing shape per frame; None: one trailing axis of any size (expression, PCA hands)
    "expression": None, "global_orient": (3,), "transl": (3,), "body_pose": (NUM_BODY_JOINTS, 3),
    "jaw_pose": (3,), "leye_pose": (3,), "reye_pose": (3,), "left_hand_pose": (NUM_HAND_JOINTS, 3),
    "right_hand_pose": (NUM_HAND_JOINTS, 3),
}
PCA_ALLOWED = ("left_hand_pose", "right_hand_pose")  # these may also be (F, P) PCA coefficients
PARAM_NAMES = ("betas", *PER_FRAME_SHAPES)
EXTRA_PREFIX = "extra/"
DEFAULT_GENDER = "neutral"
"""`gender` of a fit.npz written before the key existed (the bundled model was neutral only)."""


def check_params(params: dict, source: str = "params") -> tuple[dict[str, np.ndarray], int]:
    """Validated float arrays of the BodyParams fields (leading F, `betas (B,)`) and the frame count F."""
    missing = [name for name in PARAM_NAMES if name not in params]
    unknown = sorted(set(params) - set(PARAM_NAMES))
    if missing or unknown:
        raise ValueError(f"{source}: missing fields {missing}, unknown fields {unknown}; expected exactly "
                         f"{list(PARAM_NAMES)}")
    arrays = {name: np.asarray(params[name]) for name in PARAM_NAMES}
    if arrays["betas"].ndim != 1:
        raise ValueError(f"{source}: betas: shape {arrays['betas'].shape} found, expected (B,) shared by all frames")
    num_frames = arrays["global_orient"].shape[0] if arrays["global_orient"].ndim else 0
    for name, trailing in PER_FRAME_SHAPES.items():
        shape = arrays[name].shape
        ok = len(shape) >= 1 and shape[0] == num_frames
        ok = ok and (len(shape) == 2 if trailing is None else shape[1:] == trailing
                     or (name in PCA_ALLOWED and len(shape) == 2))
        if not ok:
            expected = (f"({num_frames}, E)" if trailing is None else
                        f"({num_frames}, {', '.join(map(str, trailing))})"
                        + (f" or ({num_frames}, P) PCA" if name in PCA_ALLOWED else ""))
            raise ValueError(f"{source}: {name}: shape {shape} found, expected {expected} (F = {num_frames} "
                             f"frames from global_orient)")
    for name, array in arrays.items():
        if not np.issubdtype(array.dtype, np.floating) or not np.all(np.isfinite(array)):
            raise ValueError(f"{source}: {name}: expected finite floating-point values (dtype {array.dtype})")
    return arrays, num_frames


def save_fit(path, *, params: dict, joints, reprojection_error_px, camera_names, fps: float, model_name: str,
             model_sha256: str, gender: str = DEFAULT_GENDER, extra: dict | None = None) -> None:
    """Write a fit result `.npz` (atomically); ValueError naming the field on a shape mismatch. `gender`: the body
    model's sex (`SMPLXModel.gender`)."""
    check_gender(gender)
    arrays, num_frames = check_params(params)
    joints = np.asarray(joints)
    if joints.shape != (num_frames, NUM_JOINTS_OUT, 3):
        raise ValueError(f"joints: shape {joints.shape} found, expected ({num_frames}, {NUM_JOINTS_OUT}, 3)")
    names = [str(n) for n in camera_names]
    error = np.asarray(reprojection_error_px, dtype=np.float64)
    if error.shape != (num_frames, len(names)):
        raise ValueError(f"reprojection_error_px: shape {error.shape} found, expected ({num_frames}, {len(names)}) "
                         f"for cameras {names}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: {fps} found, expected a positive frame rate")
    extra = {f"{EXTRA_PREFIX}{key}": np.asarray(value) for key, value in (extra or {}).items()}
    with atomic_write(path) as temp:
        with open(temp, "wb") as handle:
            np.savez_compressed(handle, allow_pickle=True, **arrays, joints=joints, reprojection_error_px=error,
                                camera_names=np.array(names, dtype=str), fps=np.float64(fps),
                                model_name=np.array(str(model_name)), model_sha256=np.array(str(model_sha256)),
                                gender=np.array(gender), format=np.array(FIT_FORMAT), **extra)


def load_fit(path) -> dict:
    """Read a `fit.npz`: `{"params": {...}, "joints", "reprojection_error_px", "camera_names" (tuple), "fps",
    "model_name", "model_sha256", "gender", "extra": {...}}` (`gender` DEFAULT_GENDER when the file has none)."""
    data = read_npz(path)
    required = (*PARAM_NAMES, "joints", "reprojection_error_px", "camera_names", "fps", "model_name", "model_sha256")
    missing = [key for key in required if key not in data]
    if missing:
        raise ValueError(f"{path}: missing keys {missing}; expected a smplx-jax fit file with {list(required)}")
    params, num_frames = check_params({name: data[name] for name in PARAM_NAMES}, source=str(path))
    _check_fit_arrays(path, data, num_frames)
    gender = DEFAULT_GENDER
    if "gender" in data:
        gender = check_gender(str(string_array(path, "gender", data["gender"], ndim=0)), f"{path}: gender")
    return {"params": params, "joints": data["joints"], "reprojection_error_px": data["reprojection_error_px"],
            "camera_names": tuple(str(n) for n in data["camera_names"]), "fps": float(data["fps"]),
            "model_name": str(data["model_name"]), "model_sha256": str(data["model_sha256"]), "gender": gender,
            "extra": {key[len(EXTRA_PREFIX):]: value for key, value in data.items() if key.startswith(EXTRA_PREFIX)}}


def _check_fit_arrays(path, data: dict, num_frames: int) -> None:
    """ValueError naming the file and key unless joints, errors, names, fps and provenance have their documented
    types and shapes (F from the parameters)."""
    names = string_array(path, "camera_names", data["camera_names"], ndim=1)
    for key in ("model_name", "model_sha256"):
        string_array(path, key, data[key], ndim=0)
    fps = float(numeric_array(path, "fps", data["fps"], ndim=0))
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"{path}: fps: {fps} found, expected a positive frame rate")
    expected = {"joints": (num_frames, NUM_JOINTS_OUT, 3), "reprojection_error_px": (num_frames, names.size)}
    for key, shape in expected.items():
        array = numeric_array(path, key, data[key])
        if array.shape != shape:
            raise ValueError(f"{path}: {key}: shape {array.shape} found, expected {shape} (F = {num_frames} frames, "
                             f"C = {names.size} cameras)")
    if not np.all(np.isfinite(data["joints"])):
        raise ValueError(f"{path}: joints: {int(np.sum(~np.isfinite(data['joints'])))} non-finite values; expected "
                         f"finite positions (metres)")


def full_pose(params: dict, *, hand_mean_left=None, hand_mean_right=None) -> np.ndarray:
    """`(F, 55, 3)` axis-angle per kinematic joint: global_orient, body 21, jaw, leye, reye, left hand 15, right 15.

    Hand poses must be full axis-angle `(F, 15, 3)` (not PCA). When the model was loaded with
    `flat_hand_mean=False` the pose parameters are offsets from the mean hand: pass the model's
    `hand_mean_left/right (45,)` to get absolute rotations (what AMASS, Blender and glTF expect).
    """
    arrays, num_frames = check_params(params)
    hands = []
    for side, mean in (("left", hand_mean_left), ("right", hand_mean_right)):
        hand = arrays[f"{side}_hand_pose"]
        if hand.shape[1:] != (NUM_HAND_JOINTS, 3):
            raise ValueError(f"params: {side}_hand_pose: shape {hand.shape} found, expected ({num_frames}, "
                             f"{NUM_HAND_JOINTS}, 3) axis-angle; convert PCA hand poses to axis-angle first")
        if mean is not None:
            hand = hand + np.asarray(mean, dtype=hand.dtype).reshape(1, NUM_HAND_JOINTS, 3)
        hands.append(hand)
    single = [arrays[name][:, None] for name in ("jaw_pose", "leye_pose", "reye_pose")]
    return np.concatenate([arrays["global_orient"][:, None], arrays["body_pose"], *single, *hands], axis=1)


AMASS_POSE_SLICES = {"root_orient": slice(0, 3), "pose_body": slice(3, 66), "pose_jaw": slice(66, 69),
                     "pose_eye": slice(69, 75), "pose_hand": slice(75, 165)}
"""AMASS's SMPL-X per-part keys as column ranges of `poses (F, 165)` (the AMASS / human_body_prior layout)."""
OPEN_MODEL_FAMILY = "smplx-jax open model"
"""`model_family` of a fit made with the bundled open body model (SMPL-X's joints and pose parameters, its own mesh
of 13,380 vertices and shape space: betas and expression mean nothing to an official SMPL-X file)."""
SMPLX_FAMILY = "smplx"


def _bundled_model_sha256s() -> set[str]:
    """SHA-256 of each bundled open model file (its three sexes) that exists."""
    import hashlib

    from smplx_jax.model import bundled_model_path

    paths = [bundled_model_path(gender) for gender in GENDERS]
    return {hashlib.sha256(path.read_bytes()).hexdigest() for path in paths if path.is_file()}


def save_amass(path, *, params: dict, gender: str, fps: float, hand_mean_left=None, hand_mean_right=None,
               model_name=None, model_sha256=None) -> None:
    """Write an AMASS-style SMPL-X `.npz` (atomically) for the SMPL-X Blender add-on and AMASS tools.

    Keys: `poses (F, 165)` = global_orient, body 21×3, jaw, leye, reye, left hand 15×3, right hand 15×3 (absolute
    rotations, see `full_pose`), the same columns per part as AMASS splits them (`root_orient (F, 3)`,
    `pose_body (F, 63)`, `pose_jaw (F, 3)`, `pose_eye (F, 6)`, `pose_hand (F, 90)`), `trans (F, 3)`, `betas (B,)`,
    `num_betas ()`, `expression (F, E)`, `gender`, `mocap_framerate` and `mocap_frame_rate` (both spellings are in
    use), `mocap_time_length ()` = F / fps seconds, `surface_model_type` = "smplx", and, when `model_name` /
    `model_sha256` (str, the fit's `FitResult.model_name` / `model_sha256`) are given, `model_name`, `model_sha256` and `model_family`: "smplx" for an SMPL-X
    file, "smplx-jax open model" when the hash is the bundled open model's (same joints and pose parameters, another
    mesh and shape space).
    """
    check_gender(gender)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: {fps} found, expected a positive frame rate")
    if model_sha256 is not None and not (isinstance(model_sha256, str)
                                         and re.fullmatch(r"[0-9a-f]{64}", model_sha256)):
        raise ValueError(f"model_sha256: {model_sha256!r} found, expected 64 lowercase hexadecimal digits")
    poses = full_pose(params, hand_mean_left=hand_mean_left, hand_mean_right=hand_mean_right)
    arrays, num_frames = check_params(params)
    poses = poses.reshape(num_frames, -1)
    keys: dict[str, Any] = {"poses": poses}
    keys.update({key: poses[:, columns] for key, columns in AMASS_POSE_SLICES.items()})
    keys.update(trans=arrays["transl"], betas=arrays["betas"], num_betas=np.int64(arrays["betas"].shape[0]),
                expression=arrays["expression"], gender=np.array(gender), mocap_framerate=np.float64(fps),
                mocap_frame_rate=np.float64(fps), mocap_time_length=np.float64(num_frames / fps),
                surface_model_type=np.array("smplx"))
    if model_name is not None:
        keys["model_name"] = np.array(str(model_name))
    if model_sha256 is not None:
        keys["model_sha256"] = np.array(model_sha256)
        keys["model_family"] = np.array(OPEN_MODEL_FAMILY if model_sha256 in _bundled_model_sha256s()
                                        else SMPLX_FAMILY)
    with atomic_write(path) as temp:
        with open(temp, "wb") as handle:
            np.savez(handle, **keys)


def save_mesh(path, vertices, faces) -> None:
    """Write one mesh as `.obj` or `.ply` (by suffix, via trimesh, atomically). `vertices (V, 3)`, `faces (Fc, 3)`."""
    import trimesh

    path = Path(path)
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in ("obj", "ply"):
        raise ValueError(f"{path}: suffix {path.suffix!r} found, expected .obj or .ply")
    vertices, faces = np.asarray(vertices, dtype=np.float64), np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.all(np.isfinite(vertices)):
        raise ValueError(f"{path}: vertices: shape {vertices.shape} found, expected finite (V, 3)")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.min(initial=0) < 0 or faces.max(initial=0) >= len(vertices):
        raise ValueError(f"{path}: faces: shape {faces.shape} found, expected (Fc, 3) indices below {len(vertices)}")
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    with atomic_write(path) as temp:
        mesh.export(temp, file_type=suffix)
