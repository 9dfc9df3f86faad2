"""`load_cameras` (reader chosen by content) and `save_cameras` (writer chosen by `format` or by the path)."""

from __future__ import annotations

from pathlib import Path

from smplx_jax.cameras import Cameras
from smplx_jax.io._calib_easymocap import EXTRINSICS_NAME, INTRINSICS_NAME, read_easymocap, write_easymocap
from smplx_jax.io._calib_json import read_json_cameras, write_json_cameras
from smplx_jax.io._calib_pose2sim import read_pose2sim_toml, write_pose2sim_toml
from smplx_jax.io._calib_qualisys import read_qualisys, write_qualisys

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
    head = _without_leading_comments(text)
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


def _without_leading_comments(text: str) -> str:
    """The text from its first line that is neither blank nor a `#` comment (TOML and YAML comments; a YAML file
    keeps its `%YAML` line, and JSON and XML have no `#` comments)."""
    lines = text.splitlines(keepends=True)
    first = next((i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")), len(lines))
    return "".join(lines[first:]).lstrip()


WRITERS = {"json": write_json_cameras, "pose2sim": write_pose2sim_toml, "easymocap": write_easymocap,
           "qualisys": write_qualisys}
"""`save_cameras` formats: our JSON, Pose2Sim TOML, EasyMocap intri.yml + extri.yml, Qualisys .qca.txt."""


def calibration_format(path) -> str:
    """The `save_cameras` format that `path` names: `.json`, `.toml`, `.qca.txt`, `intri.yml` / `extri.yml` or an
    existing folder (EasyMocap); ValueError for anything else."""
    path = Path(path)
    name = path.name.lower()
    if path.is_dir() or name in (INTRINSICS_NAME, EXTRINSICS_NAME):
        return "easymocap"
    for suffix, format in ((".json", "json"), (".toml", "pose2sim"), (".qca.txt", "qualisys")):
        if name.endswith(suffix):
            return format
    raise ValueError(f"{path}: cannot tell the calibration format from the name; expected a .json, .toml, .qca.txt "
                     f"file, {INTRINSICS_NAME} / {EXTRINSICS_NAME} or a folder (EasyMocap), or pass format= one of "
                     f"{list(WRITERS)}")


def save_cameras(cameras: Cameras, path, *, format: str | None = None) -> None:
    """Write `cameras` as a calibration file (atomically: temporary file, then rename).

    Args:
        cameras: the cameras to write.
        path: the file (or, for EasyMocap, the folder that gets `intri.yml` + `extri.yml`).
        format: "json" (ours), "pose2sim" (TOML), "easymocap" (intri.yml + extri.yml) or "qualisys" (.qca.txt);
            None: chosen from `path` (`calibration_format`).

    Every format reads back with `load_cameras` to the same values (1e-9); Qualisys refuses cameras with skew.
    """
    if format is None:
        format = calibration_format(path)
    if format not in WRITERS:
        raise ValueError(f"format: {format!r} found, expected one of {list(WRITERS)}")
    WRITERS[format](cameras, path)
