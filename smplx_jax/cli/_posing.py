"""Re-posing a fit's parameters with the body model (shared by the `render` and `eval` commands)."""

from __future__ import annotations

import functools
import sys

FORWARD_CHUNK = 32
"""Frames posed per forward call (bounds memory: the full mesh is 10475 x 3 floats per frame)."""


def load_matching_model(path, params: dict, fit: dict, *, command: str, gender: str | None = None):
    """The body model with the betas/expression/hand-pose sizes the fit's parameters have: the file ``path``, else
    the bundled one of ``gender`` (default: the gender the fit records)."""
    import smplx_jax

    if gender is None and path is None:
        gender = fit.get("gender")

    hands = params["left_hand_pose"]
    use_pca = hands.ndim == 2
    options = {"num_betas": params["betas"].shape[0], "num_expression": params["expression"].shape[1],
               "use_pca": use_pca}
    if use_pca:
        options["num_pca_comps"] = hands.shape[1]
    model = smplx_jax.load_model(path, gender=gender, **options)
    if fit["model_sha256"] and model.sha256 != fit["model_sha256"]:
        print(f"smplx-jax {command}: warning: the fit was made with model {fit['model_name']} "
              f"(sha256 {fit['model_sha256'][:12]}…), posing with {model.name} ({model.sha256[:12]}…); "
              "pass the fit's model with --model", file=sys.stderr)
    return model


@functools.cache
def _pose_frames(has_map: bool):
    """The jitted, frame-vmapped forward pass (one per has_map, so repeated calls reuse its compilations)."""
    import equinox as eqx
    import jax

    import smplx_jax
    from smplx_jax.landmarks import mediapipe_landmarks

    def pose(model, params):
        output = smplx_jax.forward(model, params)
        if has_map:
            points = mediapipe_landmarks(model, output)
        else:
            points = output.joints
        return output.vertices, points, output.joints

    # The model is an argument, not a closed-over constant (XLA would constant-fold its arrays); vmap over frames.
    return eqx.filter_jit(jax.vmap(pose, in_axes=(None, 0)))


def pose_sequence(model, params: dict):
    """Vertices (F, V, 3) and keypoints to reproject (F, K, 3) in world metres, plus joints (F, 127, 3)."""
    import jax.numpy as jnp
    import numpy as np

    import smplx_jax
    from smplx_jax.landmarks import find_keypoint_map

    num_frames = params["global_orient"].shape[0]
    has_map = find_keypoint_map(model) is not None
    pose_frames = _pose_frames(has_map)

    vertices, points, joints = [], [], []
    for start in range(0, num_frames, FORWARD_CHUNK):
        stop = min(start + FORWARD_CHUNK, num_frames)
        fields = {name: value[start:stop] for name, value in params.items() if name != "betas"}
        betas = np.broadcast_to(params["betas"], (stop - start, params["betas"].shape[0]))
        chunk = smplx_jax.BodyParams(betas=jnp.asarray(betas, model.dtype),
                                     **{k: jnp.asarray(v, model.dtype) for k, v in fields.items()})
        v, p, j = pose_frames(model, chunk)
        vertices.append(np.asarray(v))
        points.append(np.asarray(p))
        joints.append(np.asarray(j))
    return np.concatenate(vertices), np.concatenate(points), np.concatenate(joints), has_map
