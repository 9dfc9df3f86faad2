"""File formats: calibrations, keypoints and results (readers validate and name the file, camera and field).

Imports the model, cameras and landmarks floors only. ``Keypoints`` is the landmarks floor's type, re-exported here
because ``load_keypoints`` returns it.
"""

from smplx_jax.io._animated_glb import save_animated_glb
from smplx_jax.io._association import Association, associate, associate_people
from smplx_jax.io._atomic import (TEMP_PREFIX, atomic_write, is_temporary_for, remove_own_temporaries, temporary_path,
                                  temporary_target)
from smplx_jax.io._bvh import save_bvh
from smplx_jax.io._calibration import load_cameras, save_cameras
from smplx_jax.io._fit_exports import (load_fit_model, save_fit_bvh, save_fit_glb, save_fit_joints_trc,
                                       save_fit_landmarks_trc)
from smplx_jax.io._keypoints import load_keypoints, save_keypoints
from smplx_jax.io._matching import (camera_key, check_image_sizes, match_cameras, pair_cameras, pair_names,
                                    rescale_cameras)
from smplx_jax.io._openpose import OpenPoseRead, load_openpose, read_openpose
from smplx_jax.io._results import full_pose, load_fit, save_amass, save_fit, save_mesh
from smplx_jax.io._trc import save_trc
from smplx_jax.landmarks import Keypoints

__all__ = [
    "Association",
    "Keypoints",
    "OpenPoseRead",
    "TEMP_PREFIX",
    "associate",
    "associate_people",
    "atomic_write",
    "is_temporary_for",
    "remove_own_temporaries",
    "temporary_path",
    "temporary_target",
    "camera_key",
    "check_image_sizes",
    "full_pose",
    "load_cameras",
    "load_fit",
    "load_fit_model",
    "load_keypoints",
    "load_openpose",
    "match_cameras",
    "pair_cameras",
    "pair_names",
    "read_openpose",
    "rescale_cameras",
    "save_amass",
    "save_animated_glb",
    "save_bvh",
    "save_cameras",
    "save_fit",
    "save_fit_bvh",
    "save_fit_glb",
    "save_fit_joints_trc",
    "save_fit_landmarks_trc",
    "save_keypoints",
    "save_mesh",
    "save_trc",
]
