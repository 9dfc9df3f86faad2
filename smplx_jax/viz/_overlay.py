"""One overlay picture per frame: the fitted mesh over every view's video frame, detections and reprojected
keypoints, a label per view, the views tiled; and the threads that draw frames in parallel.

Pure drawing: callers read the videos and pass the images (`OverlayFrame`); nothing here reads a file.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Iterable, Iterator

import numpy as np

from smplx_jax.landmarks import PART_OFFSETS
from smplx_jax.viz._render import (draw_keypoints, mesh_normals, project_vertices, put_label, render_mesh, resize_image,
                                   tile_views)

DETECTION_COLOR = (0, 220, 0)  # BGR green: the detections
REPROJECTION_COLOR = (0, 0, 255)  # BGR red: the fitted model's keypoints projected into the view
DETECTION_THRESHOLD = 0.3
"""Detections with a lower confidence are not drawn."""
FACE_START = PART_OFFSETS["face"]
"""Index of the first face landmark in the stacked body, left hand, right hand, face keypoints."""
TARGET_ASPECT = 16 / 9
"""`grid_columns` picks the grid whose width / height is nearest this (a screen, a browser's video player)."""
IN_FLIGHT_PER_WORKER = 2
"""Frames queued per drawing thread: enough to keep it busy, few enough to bound memory."""


def grid_columns(num_views: int, cell_aspect: float, *, target: float = TARGET_ASPECT) -> int:
    """Columns of the grid of `num_views` cells of width / height `cell_aspect` whose aspect is nearest `target`
    (by ratio): four portrait 9:16 views go in one row (36:16), four landscape 16:9 views in two rows."""
    if num_views < 1:
        raise ValueError(f"num_views is {num_views}, expected at least 1")
    best, best_cost = 1, math.inf
    for columns in range(1, num_views + 1):
        rows = math.ceil(num_views / columns)
        cost = abs(math.log(columns * cell_aspect / rows / target))
        if cost < best_cost - 1e-12:
            best, best_cost = columns, cost
    return best


def scaled_intrinsics(K: np.ndarray, scale: float) -> np.ndarray:
    """(3, 3) intrinsics of an image resized by `scale`, pixel centres kept aligned: u' = (u + 0.5) s - 0.5."""
    K = np.array(K, dtype=np.float64)
    K[:2, :] *= scale
    K[0, 2] += 0.5 * scale - 0.5
    K[1, 2] += 0.5 * scale - 0.5
    return K


@dataclasses.dataclass(frozen=True)
class OverlayStyle:
    """What every frame of an overlay shares: the cameras (in view order), the mesh faces and the layout.

    Attributes:
        names: (C,) view names, in the order of the images.
        K, dist, R, t: (C, 3, 3), (C, 5), (C, 3, 3), (C, 3) the cameras at the videos' full resolution.
        faces: (Fc, 3) mesh triangles.
        cell_width: width in pixels of each view in the picture (each video frame is resized to it).
        columns: views per row.
        alpha: mesh opacity in [0, 1].
        wireframe: draw mesh edges instead of a shaded surface.
        max_width: the tiled picture is scaled down to at most this width.
        last_frame: the last video frame number, for the labels.
    """

    names: tuple[str, ...]
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    faces: np.ndarray
    cell_width: int
    columns: int
    alpha: float = 0.6
    wireframe: bool = False
    max_width: int = 1920
    last_frame: int = 0


@dataclasses.dataclass(frozen=True)
class OverlayFrame:
    """What one frame's picture is drawn from.

    Attributes:
        number: the video frame number (for the labels).
        images: (C,) BGR video frames, any size (resized to the style's cell width).
        vertices: (V, 3) world metres, the posed mesh.
        points: (K, 3) world metres, the fitted keypoints to reproject (NaN rows are skipped).
        errors: (C,) the fit's reprojection error per view, px (NaN: not seen).
        detections: optional (C, N, 3) pixels + confidence at full resolution, stacked body, hands, face.
    """

    number: int
    images: tuple[np.ndarray, ...]
    vertices: np.ndarray
    points: np.ndarray
    errors: np.ndarray
    detections: np.ndarray | None = None


def draw_overlay(style: OverlayStyle, frame: OverlayFrame) -> np.ndarray:
    """The tiled picture of one frame: (rows * h, columns * cell_width, 3) uint8 BGR (before `max_width`)."""
    if len(frame.images) != len(style.names):
        raise ValueError(f"{len(frame.images)} images for {len(style.names)} views {list(style.names)}")
    views = []
    normals = mesh_normals(frame.vertices, style.faces)  # once for all views
    finite = np.isfinite(frame.points).all(axis=-1)
    points = np.where(finite[:, None], frame.points, 0.0)
    for c, (name, image) in enumerate(zip(style.names, frame.images)):
        scale = style.cell_width / image.shape[1]
        if scale != 1.0:
            image = resize_image(image, (style.cell_width, int(round(image.shape[0] * scale))))
        K = scaled_intrinsics(style.K[c], scale)
        view = render_mesh(image, frame.vertices, style.faces, K, style.dist[c], style.R[c], style.t[c],
                           alpha=style.alpha, mode="wireframe" if style.wireframe else "shaded", normals=normals)
        radius = max(1, int(round(style.cell_width / 320)))
        if frame.detections is not None:
            xy, conf = frame.detections[c, :, :2], frame.detections[c, :, 2]
            for part in (slice(0, FACE_START), slice(FACE_START, None)):  # face points drawn smaller
                view = draw_keypoints(view, (xy[part] + 0.5) * scale - 0.5, conf[part], DETECTION_COLOR,
                                      threshold=DETECTION_THRESHOLD, radius=radius + 1 if part.start == 0 else radius)
        pixels, _ = project_vertices(points, K, style.dist[c], style.R[c], style.t[c])
        pixels = np.where(finite[:, None], pixels, np.nan)
        for part in (slice(0, FACE_START), slice(FACE_START, None)):
            view = draw_keypoints(view, pixels[part], None, REPROJECTION_COLOR,
                                  radius=radius + 1 if part.start == 0 else radius, marker="cross")
        error = float(frame.errors[c])
        error_text = f"{error:.1f} px" if np.isfinite(error) else "n/a"
        views.append(put_label(view, f"{name}  frame {frame.number}  reproj {error_text}"))
    seen = np.isfinite(frame.errors)
    mean_error = f"{np.mean(frame.errors[seen]):.1f} px" if seen.any() else "n/a"
    grid = tile_views(views, columns=style.columns, max_width=style.max_width)
    rows = -(-len(style.names) // style.columns)
    return put_label(grid, f"frame {frame.number}/{style.last_frame}   mean reprojection error {mean_error}",
                     corner="bottom-left", scale=max(0.4, grid.shape[0] / rows / 900.0))


# ---------------------------------------------------------------------------------------------------------------------
# Frames in parallel


def draw_overlays(style: OverlayStyle, frames: Iterable[OverlayFrame], *, workers: int = 1) -> Iterator[np.ndarray]:
    """`draw_overlay` of every frame, in order; with `workers` > 1 that many threads draw frames at once (NumPy's
    array loops and OpenCV release the GIL, so they run on separate cores) while the caller reads the next frames
    and writes the finished ones. At most `IN_FLIGHT_PER_WORKER` frames per thread are queued."""
    if workers <= 1:
        for frame in frames:
            yield draw_overlay(style, frame)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="overlay") as pool:
        pending: deque = deque()
        try:
            for frame in frames:
                pending.append(pool.submit(draw_overlay, style, frame))
                while len(pending) >= workers * IN_FLIGHT_PER_WORKER:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for future in pending:
                future.cancel()
