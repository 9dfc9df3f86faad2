"""EasyMocap / OpenCV FileStorage calibration: `intri.yml` + `extri.yml`, reader and writer.

`intri.yml`: `names` (list), `K_<cam>` (3×3), `dist_<cam>` (1×5 or 1×4: k1 k2 p1 p2 [k3]), optional `H_<cam>`,
`W_<cam>` (image height and width). Without them the image size is estimated as twice the principal point,
rounded (as Pose2Sim does): check it against the videos with `check_image_sizes`.
`extri.yml`: `names`, `Rot_<cam>` (3×3) and/or `R_<cam>` (Rodrigues 3×1), `T_<cam>` (3×1, metres), world→camera.
When both rotations are present they must agree.
The writer writes what EasyMocap's `write_camera` (easymocap/mytools/camera_utils.py) writes and its `read_camera`
reads, through OpenCV's FileStorage: `names`, `K_`, `dist_` (1×5), `H_`, `W_` in `intri.yml`; `names`, `R_`
(Rodrigues 3×1), `Rot_` (3×3), `T_` (3×1) in `extri.yml`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from smplx_jax.cameras import Cameras
from smplx_jax.io._atomic import atomic_write
from smplx_jax.io._camera_checks import LOG, as_array, build_cameras, check_rotation, rodrigues_to_matrix

INTRINSICS_NAME = "intri.yml"
EXTRINSICS_NAME = "extri.yml"
ROTATION_AGREEMENT_TOL = 1e-4  # max |Rot - Rodrigues(R)| between the two rotations of one camera


def easymocap_pair(path: Path) -> tuple[Path, Path]:
    """The (intri.yml, extri.yml) pair for a folder holding them or for either file."""
    folder = path if path.is_dir() else path.parent
    intri, extri = folder / INTRINSICS_NAME, folder / EXTRINSICS_NAME
    missing = [p.name for p in (intri, extri) if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"{path}: EasyMocap calibration needs {INTRINSICS_NAME} and {EXTRINSICS_NAME} in "
                                f"{folder}; missing {missing}")
    return intri, extri


def _open(path: Path):
    import cv2

    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as error:  # OpenCV's parser may raise cv2.error wrapped in a SystemError
        cause = error.__cause__ or error.__context__ or error
        reason = (str(cause).strip().splitlines() or [type(cause).__name__])[-1]
        raise ValueError(f"{path}: not an OpenCV FileStorage YAML file ({reason})") from None
    if not storage.isOpened():
        raise ValueError(f"{path}: OpenCV could not open it as a FileStorage YAML file")
    return storage


def _names(path: Path, storage) -> list[str]:
    node = storage.getNode("names")
    if node.empty() or not node.isSeq():
        raise ValueError(f"{path}: missing key 'names' (a list of camera names); expected EasyMocap's format")
    names = []
    for i in range(node.size()):
        item = node.at(i)
        names.append(item.string() if item.isString() else str(int(item.real())))
    return names


def _matrix(path: Path, storage, key: str, camera: str, required: bool = True):
    node = storage.getNode(key)
    if node.empty():
        if required:
            raise ValueError(f"{path}: camera {camera!r}: missing key {key!r}")
        return None
    import cv2

    try:
        value = node.mat() if node.isMap() else node.real()
    except (cv2.error, SystemError):  # e.g. a matrix cut off by a truncated file
        value = None
    if value is None:
        raise ValueError(f"{path}: camera {camera!r}: key {key!r} is not a matrix or number")
    return value


def shared_names(source: str, intri_names: list[str], extri_names: list[str]) -> list[str]:
    """The cameras both files name, in `intri.yml`'s order; a warning names those only one file has (EasyMocap
    keeps the intrinsics of every camera it ever calibrated, the extrinsics of one session's)."""
    names = [name for name in intri_names if name in extri_names]
    if not intri_names and not extri_names:
        raise ValueError(f"{source}: no cameras found: 'names' is empty in {INTRINSICS_NAME} and {EXTRINSICS_NAME}; "
                         "expected at least one camera")
    if not names:
        raise ValueError(f"{source}: no camera is in both files: {INTRINSICS_NAME} names {intri_names}, "
                         f"{EXTRINSICS_NAME} {extri_names}; expected the same cameras in both")
    only_intri = [name for name in intri_names if name not in names]
    only_extri = [name for name in extri_names if name not in names]
    if only_intri or only_extri:
        left_out = "; ".join(f"{len(only)} only in {file}: {only}" for file, only in
                             ((INTRINSICS_NAME, only_intri), (EXTRINSICS_NAME, only_extri)) if only)
        LOG.warning(f"{source}: using the {len(names)} cameras both files name; left out {left_out}")
    return names


def read_easymocap(path: Path) -> Cameras:
    intri_path, extri_path = easymocap_pair(path)
    intri, extri = _open(intri_path), _open(extri_path)
    intri_names = _names(intri_path, intri)
    extri_names = _names(extri_path, extri)
    source = f"{intri_path.parent}/{{{INTRINSICS_NAME},{EXTRINSICS_NAME}}}"
    names = shared_names(source, intri_names, extri_names)
    entries = []
    for name in names:
        K = as_array(str(intri_path), name, f"K_{name}", _matrix(intri_path, intri, f"K_{name}", name), (3, 3))
        width = _matrix(intri_path, intri, f"W_{name}", name, required=False)
        height = _matrix(intri_path, intri, f"H_{name}", name, required=False)
        if width is not None and height is not None:
            size = [float(np.ravel(width)[0]), float(np.ravel(height)[0])]
        else:
            size = [round(2 * K[0, 2]), round(2 * K[1, 2])]  # estimate: principal point at the centre
        rot = _matrix(extri_path, extri, f"Rot_{name}", name, required=False)
        rvec = _matrix(extri_path, extri, f"R_{name}", name, required=False)
        if rot is None and rvec is None:
            raise ValueError(f"{extri_path}: camera {name!r}: missing key 'Rot_{name}' (3×3) or 'R_{name}' "
                             f"(Rodrigues 3×1)")
        if rot is not None:
            R = check_rotation(str(extri_path), name, f"Rot_{name}",
                               as_array(str(extri_path), name, f"Rot_{name}", rot, (3, 3)))
            if rvec is not None:
                R_from_rvec = rodrigues_to_matrix(str(extri_path), name, f"R_{name}", rvec)
                gap = float(np.max(np.abs(R - R_from_rvec)))
                if gap > ROTATION_AGREEMENT_TOL:
                    raise ValueError(f"{extri_path}: camera {name!r}: Rot_{name} and Rodrigues(R_{name}) differ by "
                                     f"{gap:.3g}; expected the same rotation (tolerance {ROTATION_AGREEMENT_TOL})")
        else:
            R = rodrigues_to_matrix(str(extri_path), name, f"R_{name}", rvec)
        entries.append({"name": name, "image_size": size, "K": K,
                        "dist": _matrix(intri_path, intri, f"dist_{name}", name),
                        "R": R, "t": _matrix(extri_path, extri, f"T_{name}", name)})
    return build_cameras(source, entries)


def easymocap_folder(path) -> Path:
    """The folder that `write_easymocap` writes into for `path`: the folder itself or that of intri.yml / extri.yml."""
    path = Path(path)
    return path.parent if path.name in (INTRINSICS_NAME, EXTRINSICS_NAME) else path


def write_easymocap(cameras: Cameras, path) -> None:
    """Write `cameras` as EasyMocap's `intri.yml` + `extri.yml` in the folder `path` (or beside `path` when it names
    either file); each file is written atomically. The folder is created when its parent exists (and removed again
    if the writing fails); FileNotFoundError if the parent does not exist either."""
    folder = easymocap_folder(path)
    if folder.is_dir():
        _write_easymocap_files(cameras, folder)
        return
    if folder.exists():
        raise NotADirectoryError(f"{path}: {folder} is a file; expected a folder for {INTRINSICS_NAME} and "
                                 f"{EXTRINSICS_NAME}")
    if not folder.parent.is_dir():
        raise FileNotFoundError(f"{path}: folder {folder.parent} does not exist; create it first (EasyMocap's "
                                f"calibration is two files, {INTRINSICS_NAME} and {EXTRINSICS_NAME}, in one folder, "
                                f"which is created in an existing folder)")
    folder.mkdir()
    try:
        _write_easymocap_files(cameras, folder)
    except BaseException:
        if not any(folder.iterdir()):
            folder.rmdir()
        raise


def _write_easymocap_files(cameras: Cameras, folder: Path) -> None:
    import cv2

    with atomic_write(folder / INTRINSICS_NAME) as intri_temp, atomic_write(folder / EXTRINSICS_NAME) as extri_temp:
        intri = cv2.FileStorage(str(intri_temp), cv2.FILE_STORAGE_WRITE)
        extri = cv2.FileStorage(str(extri_temp), cv2.FILE_STORAGE_WRITE)
        intri.write("names", list(cameras.names))
        extri.write("names", list(cameras.names))
        for c, name in enumerate(cameras.names):
            R = np.asarray(cameras.R[c], dtype=np.float64)
            intri.write(f"K_{name}", np.asarray(cameras.K[c], dtype=np.float64))
            intri.write(f"dist_{name}", np.asarray(cameras.dist[c], dtype=np.float64).reshape(1, -1))
            intri.write(f"H_{name}", int(cameras.image_size[c, 1]))
            intri.write(f"W_{name}", int(cameras.image_size[c, 0]))
            extri.write(f"R_{name}", cv2.Rodrigues(R)[0])
            extri.write(f"Rot_{name}", R)
            extri.write(f"T_{name}", np.asarray(cameras.t[c], dtype=np.float64).reshape(3, 1))
        intri.release()
        extri.release()
