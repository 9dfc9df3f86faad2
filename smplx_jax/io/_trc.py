"""TRC marker trajectories, as OpenSim reads them and Pose2Sim writes them (its `make_trc`).

Five tab-separated header lines: `PathFileType 4 (X/Y/Z) <file name>`; the names `DataRate CameraRate NumFrames
NumMarkers Units OrigDataRate OrigDataStartFrame OrigNumFrames`; their values (units "m" or "mm"); `Frame# Time`
and the marker names (each followed by two empty columns); the coordinate labels `X1 Y1 Z1 X2 ...` after two empty
columns. Then one line per frame, no blank line before the first (Pose2Sim reads the file with the fifth line as
its column header): the frame number (from `start_frame`, 1 by default), the time in seconds (frame index / fps), and
x, y, z per marker; a marker missing in a frame is written as NaN (OpenSim and Pose2Sim read it as missing). OpenSim
is Y-up: with `up_axis="z"` a Z-up world point (x, y, z) is written as (y, z, x), Pose2Sim's own `zup2yup`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from smplx_jax.io._atomic import atomic_write

UNITS = {"m": 1.0, "mm": 1000.0}


def trc_text(*, marker_names, positions, fps: float, file_name: str = "markers.trc", up_axis: str = "z",
             units: str = "m", start_frame: int = 1) -> str:
    """The TRC text of `positions (F, M, 3)` (metres, world axes); arguments as `save_trc`."""
    names = [str(n) for n in marker_names]
    points = np.asarray(positions, dtype=np.float64)
    if points.ndim != 3 or points.shape[1:] != (len(names), 3) or len(points) == 0:
        raise ValueError(f"save_trc: positions: shape {points.shape} found, expected (F >= 1, {len(names)}, 3) for "
                         f"{len(names)} marker names")
    if np.any(np.isinf(points)):
        raise ValueError("save_trc: positions: infinite values; expected finite numbers (NaN for a missing marker)")
    if len(set(names)) != len(names) or any(not n or "\t" in n or "\n" in n for n in names):
        raise ValueError("save_trc: marker_names: expected distinct non-empty names without tabs")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"save_trc: fps: {fps} found, expected a positive frame rate")
    if up_axis not in ("y", "z"):
        raise ValueError(f"save_trc: up_axis: {up_axis!r} found, expected 'y' or 'z'")
    if units not in UNITS:
        raise ValueError(f"save_trc: units: {units!r} found, expected one of {list(UNITS)}")
    if up_axis == "z":
        points = points[..., [1, 2, 0]]  # Pose2Sim's zup2yup: X <- y, Y <- z, Z <- x
    points = points * UNITS[units]
    num_frames, num_markers = points.shape[:2]
    rate = f"{fps:g}"
    header = [
        f"PathFileType\t4\t(X/Y/Z)\t{file_name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        "\t".join([rate, rate, str(num_frames), str(num_markers), units, rate, str(start_frame), str(num_frames)]),
        "Frame#\tTime\t" + "\t\t\t".join(names) + "\t\t",
        "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(num_markers)),
    ]
    rows = []
    for f in range(num_frames):
        values = "\t".join("NaN" if np.isnan(v) else f"{v:.6f}" for v in points[f].ravel())
        rows.append(f"{start_frame + f}\t{f / fps:.6f}\t{values}")
    return "\n".join(header + rows) + "\n"


def save_trc(path, *, marker_names, positions, fps: float, up_axis: str = "z", units: str = "m",
             start_frame: int = 1) -> None:
    """Write marker trajectories as a TRC file (atomically).

    Args:
        path: output `.trc`.
        marker_names: `M` names.
        positions: `(F, M, 3)` world positions in metres; NaN for a marker missing in a frame.
        fps: frames per second.
        up_axis: "z" when the world is Z-up (written Y-up, as OpenSim expects), "y" when it already is.
        units: "m" (Pose2Sim's) or "mm".
        start_frame: number of the first frame.
    """
    text = trc_text(marker_names=marker_names, positions=positions, fps=fps, file_name=Path(path).name,
                    up_axis=up_axis, units=units, start_frame=start_frame)
    with atomic_write(path) as temp:
        temp.write_text(text)


def load_trc(path) -> tuple[list[str], np.ndarray, float]:
    """`(marker names, positions (F, M, 3) in metres as the file's axes, frame rate)` of a TRC file (Pose2Sim's,
    OpenSim's, ours); empty cells are NaN. Pose2Sim writes Y-up: its (X, Y, Z) is a Z-up world's (y, z, x).

    Raises ValueError naming the file and the line that does not follow the layout above.
    """
    path = Path(path)
    lines = path.read_text().splitlines()
    if len(lines) < 6 or not lines[0].startswith("PathFileType"):
        raise ValueError(f"{path}: not a TRC file (line 1 {lines[0][:40] if lines else ''!r}); expected "
                         "'PathFileType 4 (X/Y/Z) ...' and four more header lines")
    keys, values = lines[1].split("\t"), lines[2].split("\t")
    header = dict(zip((k.strip() for k in keys), (v.strip() for v in values)))
    try:
        fps = float(header["DataRate"])
        scale = UNITS[header.get("Units", "m")]
    except (KeyError, ValueError):
        raise ValueError(f"{path}: line 3: DataRate {header.get('DataRate')!r} and Units {header.get('Units')!r}; "
                         f"expected a number and one of {list(UNITS)}") from None
    names = [cell.strip() for cell in lines[3].split("\t")[2:] if cell.strip()]
    rows = []
    for number, line in enumerate(lines[5:], start=6):
        cells = line.split("\t")
        if not line.strip():
            continue
        try:
            numbers = [float(cell) if cell.strip() else np.nan for cell in cells[2:2 + 3 * len(names)]]
        except ValueError:
            raise ValueError(f"{path}: line {number}: not numbers; expected x, y, z for {len(names)} markers") \
                from None
        numbers += [np.nan] * (3 * len(names) - len(numbers))
        rows.append(numbers)
    positions = np.asarray(rows, np.float64).reshape(len(rows), len(names), 3) / scale
    return names, positions, fps
