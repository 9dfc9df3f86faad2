"""A small fitted rig for the tests of the commands that draw a fit (`render`, `view`), with nothing fitted: the
bundled model moving for a few frames (synthetic motion), portrait cameras in a ring, exact detections (the model's
landmarks projected, no noise), and a `fit.npz` holding the true parameters, with `calibration.json` and
`keypoints.npz` beside it (as `smplx-jax run` writes them)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

IMAGE_SIZE = (270, 480)  # portrait, a quarter of 1080 x 1920
FIT_ERROR_PX = 1.0
"""The reprojection error the rig's fit file records for every view and frame."""


def make_rig(folder: Path, *, num_frames: int, num_cameras: int = 3, fps: float = 30.0, seed: int = 3) -> dict:
    """Write the rig into `folder`; returns its paths ("fit", "calib", "keypoints"), the cameras and the sequence."""
    import smplx_jax
    from smplx_jax.evaluation import ring_cameras, synthetic_sequence
    from smplx_jax.io import save_cameras, save_fit, save_keypoints

    model = smplx_jax.load_model()
    cameras = ring_cameras(num_cameras, image_size=IMAGE_SIZE, focal_range=(350.0, 420.0), distortion=False,
                           seed=seed, dtype=model.dtype)
    sequence = synthetic_sequence(model, cameras=cameras, num_frames=num_frames, fps=fps, noise_px=0.0,
                                  outlier_rate=0.0, hand_dropout=0.0, swap_view=None, seed=seed)
    params = {name: np.asarray(value, np.float32) for name, value in sequence.params.as_dict().items()}
    params["betas"] = params["betas"][0]
    save_cameras(cameras, folder / "calibration.json")
    save_keypoints(sequence.keypoints, folder / "keypoints.npz")
    save_fit(folder / "fit.npz", params=params, joints=sequence.joints,
             reprojection_error_px=np.full((num_frames, num_cameras), FIT_ERROR_PX), camera_names=cameras.names,
             fps=fps, model_name=model.name, model_sha256=model.sha256,
             extra={"frame_index": np.arange(num_frames), "swapped": np.zeros((num_cameras, num_frames), bool),
                    "interpolated": np.zeros(num_frames, bool)})
    return {"folder": folder, "cameras": cameras, "sequence": sequence, "model": model, "fit": folder / "fit.npz",
            "calib": folder / "calibration.json", "keypoints": folder / "keypoints.npz"}
