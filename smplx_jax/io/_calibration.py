"""`load_cameras` (reader chosen by content) and `save_cameras` (our JSON)."""

from __future__ import annotations

from pathlib import Path

from smplx_jax.cameras import Cameras
from smplx_jax.io._calib_easymocap import EXTRINSICS_NAME, INTRINSICS_NAME, read_easymocap
from smplx_jax.io._calib_json import read_json_cameras, write_json_cameras
from smplx_jax.io._calib_pose2sim import read_pose2sim_toml
from smplx_jax.io._calib_qualisys import read_qualisys

FORMATS = ("our JSON ({\"cameras\": [...]})", "Pose2Sim TOML", "EasyMocap intri.yml + extri.yml",
           "Qualisys .qca.txt XML")


def load_cameras(path) -> Cameras:
    """Read a calibration, choosing the reader by content.

    Accepts our JSON, a Pose2Sim TOML, EasyMocap's `intri.yml` + `extri.yml` (`path` is their folder or either
    file) and a Qualisys `.qca.txt`. Values are validated (shapes, finite, rotations, unique names) and returned
    as float64 `Cameras` (float32 when JAX's x64 is off), world→camera, metres.

    Raises:
        FileNotFoundError: `path` does not exist (or an EasyMocap file is missing).
        ValueError: unrecognised content or a bad value; the message names the file, camera and field.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: calibration file not found")
    if path.is_dir():
        if (path / INTRINSICS_NAME).exists() or (path / EXTRINSICS_NAME).exists():
            return read_easymocap(path)
        found = sorted(p.name for p in path.iterdir())[:10]
        raise ValueError(f"{path}: is a folder without {INTRINSICS_NAME}/{EXTRINSICS_NAME}; found {found}; "
                         f"pass a calibration file ({', '.join(FORMATS)})")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file; expected one of {', '.join(FORMATS)}") from None
    head = text.lstrip()
    if path.name in (INTRINSICS_NAME, EXTRINSICS_NAME) or head.startswith("%YAML"):
        return read_easymocap(path)
    if head.startswith("{"):
        return read_json_cameras(path, text)
    if head.startswith("<"):
        return read_qualisys(path, text)
    if head.startswith("["):
        return read_pose2sim_toml(path, text)
    raise ValueError(f"{path}: calibration format not recognised (starts with {head[:30]!r}); expected one of "
                     f"{', '.join(FORMATS)}")


def save_cameras(cameras: Cameras, path) -> None:
    """Write `cameras` as our JSON calibration (atomically: temporary file, then rename)."""
    write_json_cameras(cameras, path)
