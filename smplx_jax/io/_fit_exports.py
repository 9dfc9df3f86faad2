"""A fit (`load_fit`'s dict) and its body model, written for other tools: BVH, TRC (joints or Holistic landmarks),
animated GLB with expression morph targets.

The model must be the fit's own (`check_fit_model` compares the SHA-256 that `fit.npz` records), loaded with as many
betas and expression components as the fit has (`load_fit_model`). Hand poses are offsets from the model's mean hand
unless it was loaded with `flat_hand_mean=True` (the fit command's default model is not): the exports write absolute
rotations, as `full_pose` explains.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from smplx_jax.io._animated_glb import save_animated_glb
from smplx_jax.io._bvh import save_bvh
from smplx_jax.io._results import NUM_JOINTS_OUT, full_pose
from smplx_jax.io._trc import save_trc
from smplx_jax.landmarks import BODY_LANDMARK_NAMES, HAND_LANDMARK_NAMES, NUM_FACE_LANDMARKS, mediapipe_landmarks
from smplx_jax.model import BodyParams, SMPLXModel, forward, load_model, tables

NUM_KINEMATIC_JOINTS = tables.NUM_JOINTS  # 55
HOLISTIC_MARKER_NAMES = (*BODY_LANDMARK_NAMES, *(f"left_hand_{n}" for n in HAND_LANDMARK_NAMES),
                         *(f"right_hand_{n}" for n in HAND_LANDMARK_NAMES),
                         *(f"face_{i}" for i in range(NUM_FACE_LANDMARKS)))
"""TRC marker names of the 553 stacked Holistic landmarks (body, left hand, right hand, face mesh)."""
FRAME_CHUNK = 64  # frames per forward pass when posing the mesh for the Holistic landmarks


def load_fit_model(fit: dict, path=None, *, gender: str | None = None, dtype=np.float32) -> SMPLXModel:
    """The body model of `fit` (`path`, else the bundled one of `gender`, by default the fit's recorded gender) with
    the fit's numbers of betas and expression components; ValueError when its SHA-256 is not the one the fit
    records."""
    params = fit["params"]
    if gender is None and path is None:
        gender = fit.get("gender", "neutral")
    model = load_model(path, gender=gender, num_betas=int(params["betas"].shape[0]),
                       num_expression=int(params["expression"].shape[1]), dtype=dtype)
    check_fit_model(fit, model)
    return model


def check_fit_model(fit: dict, model: SMPLXModel) -> None:
    """ValueError unless `model` is the file the fit was made with (same SHA-256)."""
    if model.sha256 != fit["model_sha256"]:
        raise ValueError(f"model {model.name} (sha256 {model.sha256[:12]}...) is not the fit's model "
                         f"{fit['model_name']} (sha256 {fit['model_sha256'][:12]}...); pass the model file the fit "
                         f"was made with (--model PATH)")


def _hand_means(model: SMPLXModel) -> dict:
    if model.flat_hand_mean:
        return {}
    return {"hand_mean_left": np.asarray(model.hand_mean_left), "hand_mean_right": np.asarray(model.hand_mean_right)}


def rest_shape(model: SMPLXModel, betas, expression=None) -> tuple[np.ndarray, np.ndarray]:
    """`(rest vertices (V, 3), rest joints (55, 3))`, metres: the vertices of the shape `betas (B,)` with expression
    zero, the joints regressed from them with `expression (E,)` added (None: zero).

    SMPL-X regresses the joints from the rest mesh with its expression, so they move a little with it (the bundled
    model's jaw joint 4.7 mm per unit of its largest expression component, the neck 0.75 mm, head and eyes under
    0.3 mm). A fixed skeleton (BVH, glTF) takes the sequence's mean expression: its joints then differ from
    `fit.npz`'s by that much times each frame's distance from the mean expression.
    """
    betas = np.asarray(betas, dtype=np.float64)
    # vck,k->vc: shape blend offsets of the betas
    vertices = np.asarray(model.v_template, np.float64) + np.einsum("vck,k->vc", np.asarray(model.shapedirs,
                                                                                           np.float64), betas)
    shaped = vertices
    if expression is not None:
        # vce,e->vc: expression blend offsets
        shaped = vertices + np.einsum("vce,e->vc", np.asarray(model.exprdirs, np.float64),
                                      np.asarray(expression, np.float64))
    return vertices, np.asarray(model.J_regressor, np.float64) @ shaped


def _mean_expression(params: dict) -> np.ndarray:
    return np.mean(np.asarray(params["expression"], np.float64), axis=0)


def save_fit_bvh(path, fit: dict, model: SMPLXModel, *, up_axis: str = "z", units: str = "m") -> None:
    """The fit as BVH: the 55-joint skeleton (fingers, jaw and eyes included) with the rest offsets of the fitted
    shape at the sequence's mean expression (see `rest_shape`), the fit's rotations per frame at its frame rate (see
    `save_bvh`)."""
    check_fit_model(fit, model)
    params = fit["params"]
    _, joints = rest_shape(model, params["betas"], _mean_expression(params))
    save_bvh(path, rest_joints=joints, parents=model.parents, poses=full_pose(params, **_hand_means(model)),
             transl=params["transl"], fps=fit["fps"], joint_names=tables.SMPLX_JOINT_NAMES[:NUM_KINEMATIC_JOINTS],
             up_axis=up_axis, units=units)


def save_fit_joints_trc(path, fit: dict, *, up_axis: str = "z", units: str = "m", start_frame: int = 1) -> None:
    """The fit's 55 kinematic joints (`fit.npz` `joints[:, :55]`) as TRC markers named after SMPL-X's joints."""
    joints = np.asarray(fit["joints"], np.float64)
    if joints.ndim != 3 or joints.shape[1] != NUM_JOINTS_OUT:
        raise ValueError(f"fit joints: shape {joints.shape} found, expected (F, {NUM_JOINTS_OUT}, 3)")
    save_trc(path, marker_names=tables.SMPLX_JOINT_NAMES[:NUM_KINEMATIC_JOINTS],
             positions=joints[:, :NUM_KINEMATIC_JOINTS], fps=fit["fps"], up_axis=up_axis, units=units,
             start_frame=start_frame)


def fit_landmarks(fit: dict, model: SMPLXModel) -> np.ndarray:
    """`(F, 553, 3)` the fitted body's MediaPipe Holistic landmarks in world metres (NaN where the model has none)."""
    check_fit_model(fit, model)
    params = fit["params"]
    num_frames = params["global_orient"].shape[0]
    chunks = []
    for start in range(0, num_frames, FRAME_CHUNK):
        window = slice(start, start + FRAME_CHUNK)
        count = len(range(num_frames)[window])
        fields = {name: np.asarray(value[window]) for name, value in params.items() if name != "betas"}
        fields["betas"] = np.broadcast_to(params["betas"], (count, len(params["betas"])))
        output = forward(model, BodyParams(**{k: jnp.asarray(v, model.dtype) for k, v in fields.items()}))
        chunks.append(np.asarray(mediapipe_landmarks(model, output), np.float64))
    return np.concatenate(chunks)


def save_fit_landmarks_trc(path, fit: dict, model: SMPLXModel, *, up_axis: str = "z", units: str = "m",
                           start_frame: int = 1) -> None:
    """The fitted body's 553 Holistic landmarks as TRC markers (`HOLISTIC_MARKER_NAMES`; NaN where the model has no
    counterpart, e.g. the face mesh of an official SMPL-X file)."""
    save_trc(path, marker_names=HOLISTIC_MARKER_NAMES, positions=fit_landmarks(fit, model), fps=fit["fps"],
             up_axis=up_axis, units=units, start_frame=start_frame)


def save_fit_glb(path, fit: dict, model: SMPLXModel, *, up_axis: str = "z") -> None:
    """The fit as an animated, skinned GLB: the rest mesh of the fitted shape, the 55-joint skeleton, the fit's
    rotations per frame, and the model's expression directions as morph targets weighted by the fit's expression
    (the skeleton at the sequence's mean expression, see `rest_shape`); the model's name, SHA-256 and gender in
    `asset.extras`."""
    check_fit_model(fit, model)
    params = fit["params"]
    vertices, joints = rest_shape(model, params["betas"], _mean_expression(params))
    targets = np.transpose(np.asarray(model.exprdirs, np.float64), (2, 0, 1))  # (E, V, 3)
    save_animated_glb(path, rest_vertices=vertices, faces=np.asarray(model.faces), rest_joints=joints,
                      parents=np.asarray(model.parents), weights=np.asarray(model.weights),
                      poses=full_pose(params, **_hand_means(model)), transl=params["transl"], fps=fit["fps"],
                      joint_names=tables.SMPLX_JOINT_NAMES[:NUM_KINEMATIC_JOINTS], up_axis=up_axis,
                      morph_targets=targets, morph_weights=params["expression"],
                      morph_names=[f"expression_{e}" for e in range(len(targets))],
                      metadata={"model_name": model.name, "model_sha256": model.sha256, "gender": model.gender})
