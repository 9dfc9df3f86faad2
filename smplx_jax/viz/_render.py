"""A headless numpy/OpenCV mesh rasteriser for overlays: z-buffered, Gouraud-shaded, back-face culled.

No OpenGL: triangles are projected with `cv2.projectPoints` (so lens distortion is applied at the vertices), every
pixel centre inside a triangle's bounding box is tested with edge functions in one vectorised pass, and the nearest
triangle per pixel wins (a numpy z-buffer, `np.minimum.at`). Shading is Lambertian with the light at the camera
centre, interpolated from per-vertex normals with perspective-correct barycentric weights.

Pixel convention: OpenCV's, the centre of pixel (u, v) is at integer coordinates (u, v).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

NEAR_PLANE = 1e-3
"""Metres: triangles with a vertex closer to the camera plane than this are dropped (no clipping)."""
MAX_CANDIDATES_PER_CHUNK = 4_000_000
"""Bounding-box pixels tested at once; bounds the rasteriser's memory (about 100 bytes per candidate)."""
AMBIENT = 0.25
"""Fraction of the colour shown on a surface facing away from the light."""
DEFAULT_MESH_COLOR = (200, 170, 120)  # BGR, light blue-grey
DEFAULT_KEYPOINT_COLOR = (0, 255, 0)


@dataclass(frozen=True)
class Fragments:
    """The visible surface per covered pixel: the result of `rasterize`.

    Attributes:
        pixel: (M,) flat pixel index v * W + u of each covered pixel.
        face: (M,) index of the nearest triangle at that pixel.
        bary: (M, 3) perspective-correct barycentric weights of its three vertices.
        depth: (M,) camera-space depth z of the surface, metres.
        shape: (H, W) of the image.
    """

    pixel: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    depth: np.ndarray
    shape: tuple[int, int]

    def mask(self) -> np.ndarray:
        """(H, W) bool: pixels covered by the mesh."""
        mask = np.zeros(self.shape[0] * self.shape[1], dtype=bool)
        mask[self.pixel] = True
        return mask.reshape(self.shape)

    def face_map(self) -> np.ndarray:
        """(H, W) int: the visible triangle per pixel, -1 where there is none."""
        faces = np.full(self.shape[0] * self.shape[1], -1, dtype=np.int64)
        faces[self.pixel] = self.face
        return faces.reshape(self.shape)


def camera_points(vertices: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """World (V, 3) -> camera coordinates (V, 3): x_cam = R x_world + t."""
    return vertices @ np.asarray(R, dtype=np.float64).T + np.asarray(t, dtype=np.float64).reshape(1, 3)


def project_vertices(vertices, K, dist, R, t) -> tuple[np.ndarray, np.ndarray]:
    """Project world points (V, 3) with OpenCV's camera model; returns pixels (V, 2) and depth (V,) in metres."""
    vertices = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64).reshape(-1, 3))
    depth = camera_points(vertices, R, t)[:, 2]
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    pixels, _ = cv2.projectPoints(
        vertices,
        rvec,
        np.asarray(t, dtype=np.float64).reshape(3, 1),
        np.asarray(K, dtype=np.float64),
        np.asarray(dist, dtype=np.float64).reshape(-1),
    )
    return pixels.reshape(-1, 2), depth


def vertex_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit per-vertex normals (V, 3): area-weighted sums of the incident face normals (zero for lone vertices)."""
    tri = points[faces]  # (Fc, 3, 3)
    face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
    normals = np.zeros_like(points)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], face_normals)
    length = np.linalg.norm(normals, axis=-1, keepdims=True)
    return normals / np.where(length > 0, length, 1.0)


def rasterize(
    pixels: np.ndarray,
    depth: np.ndarray,
    faces: np.ndarray,
    shape: tuple[int, int],
    *,
    front: np.ndarray | None = None,
) -> Fragments:
    """Z-buffer the triangles: for each pixel centre, the nearest triangle containing it.

    Args:
        pixels: (V, 2) projected vertices, pixels.
        depth: (V,) camera-space depth of each vertex, metres (positive in front of the camera).
        faces: (Fc, 3) vertex indices.
        shape: (H, W) of the image.
        front: optional (Fc,) bool, triangles to draw (e.g. the front-facing ones); default all.

    Returns:
        The visible `Fragments`.
    """
    height, width = shape
    faces = np.asarray(faces, dtype=np.int64)
    tri = pixels[faces]  # (Fc, 3, 2)
    tri_z = depth[faces]  # (Fc, 3)
    x0 = np.ceil(tri[..., 0].min(axis=1))
    x1 = np.floor(tri[..., 0].max(axis=1))
    y0 = np.ceil(tri[..., 1].min(axis=1))
    y1 = np.floor(tri[..., 1].max(axis=1))
    # Edge functions: e_i(p) = (b - a) x (p - a) over the edge opposite vertex i, normalised by the signed area,
    # so that the three are the screen-space barycentric coordinates of p.
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    keep = (
        np.isfinite(tri).all(axis=(1, 2))
        & (tri_z > NEAR_PLANE).all(axis=1)
        & (np.abs(area) > 1e-12)
        & (x1 >= np.maximum(x0, 0))
        & (y1 >= np.maximum(y0, 0))
        & (x0 <= width - 1)
        & (y0 <= height - 1)
    )
    if front is not None:
        keep &= np.asarray(front, dtype=bool)
    ids = np.flatnonzero(keep)
    x0 = np.clip(x0[ids], 0, width - 1).astype(np.int64)
    x1 = np.clip(x1[ids], 0, width - 1).astype(np.int64)
    y0 = np.clip(y0[ids], 0, height - 1).astype(np.int64)
    y1 = np.clip(y1[ids], 0, height - 1).astype(np.int64)
    box_w = x1 - x0 + 1
    counts = box_w * (y1 - y0 + 1)
    inv_area = 1.0 / area[ids]
    # Barycentric coordinate of vertex i at pixel (x0 + du, y0 + dv): l_i = A_i du + B_i dv + C_i, with C_i its
    # value at the box corner. Box-relative offsets keep float32 exact enough (|du|, |dv| < box size).
    coeff = np.empty((ids.size, 3, 3))
    for i, (p, q) in enumerate(((b, c), (c, a), (a, b))):
        p, q = p[ids], q[ids]
        coeff[:, i, 0] = (p[:, 1] - q[:, 1]) * inv_area
        coeff[:, i, 1] = (q[:, 0] - p[:, 0]) * inv_area
        coeff[:, i, 2] = ((q[:, 0] - p[:, 0]) * (y0 - p[:, 1]) - (q[:, 1] - p[:, 1]) * (x0 - p[:, 0])) * inv_area
    # Structure of arrays in float32 for the per-candidate pass: planes[k][i] is coefficient k of vertex i.
    planes = [[np.ascontiguousarray(coeff[:, i, k], dtype=np.float32) for i in range(3)] for k in range(3)]
    inv_z = [np.ascontiguousarray(1.0 / tri_z[ids, i], dtype=np.float32) for i in range(3)]  # 1/z: affine on screen

    # Buffers over the window that the triangles' boxes span, not the whole image.
    win_x0 = int(x0.min()) if ids.size else 0
    win_y0 = int(y0.min()) if ids.size else 0
    win_w = int(x1.max()) - win_x0 + 1 if ids.size else 1
    win_h = int(y1.max()) - win_y0 + 1 if ids.size else 1
    zbuffer = np.full(win_h * win_w, np.inf, dtype=np.float32)
    winner = np.full(win_h * win_w, -1, dtype=np.int64)  # position in ids of the nearest triangle
    # Chunks of triangles whose bounding boxes hold at most MAX_CANDIDATES_PER_CHUNK pixels (one big triangle alone
    # may exceed it).
    ends = np.cumsum(counts)
    start = 0
    while start < ids.size:
        base = ends[start - 1] if start > 0 else 0
        stop = max(int(np.searchsorted(ends, base + MAX_CANDIDATES_PER_CHUNK, side="right")), start + 1)
        chunk_counts = counts[start:stop]

        def per_candidate(values: np.ndarray) -> np.ndarray:
            """The value of each candidate's triangle (np.repeat: much faster than a gather)."""
            return np.repeat(values[start:stop], chunk_counts)

        local = np.arange(int(chunk_counts.sum()), dtype=np.float64) - per_candidate(ends - counts - base)
        width_of = per_candidate(box_w)
        dv = np.floor((local + 0.5) / width_of)  # exact: local and width are small integers in float64
        du = local - dv * width_of
        duf, dvf = du.astype(np.float32), dv.astype(np.float32)
        # l_i = A_i du + B_i dv + C_i for the three vertices i
        lam = [per_candidate(planes[0][i]) * duf + per_candidate(planes[1][i]) * dvf + per_candidate(planes[2][i])
               for i in range(3)]
        inside = (lam[0] >= -1e-5) & (lam[1] >= -1e-5) & (lam[2] >= -1e-5)
        inv_depth = sum(lam[i] * per_candidate(inv_z[i]) for i in range(3))
        z = 1.0 / inv_depth[inside]
        owner = per_candidate(np.arange(ids.size))[inside]
        flat = (per_candidate(y0 - win_y0)[inside] + dv[inside].astype(np.int64)) * win_w + (
            per_candidate(x0 - win_x0)[inside] + du[inside].astype(np.int64)
        )
        np.minimum.at(zbuffer, flat, z)
        win = z <= zbuffer[flat]
        winner[flat[win]] = owner[win]
        start = stop
    covered_window = np.flatnonzero(winner >= 0)
    # Barycentric weights of the visible triangle at each covered pixel, in float64, perspective-correct:
    # w_i = (l_i / z_i) / sum_k (l_k / z_k).
    owner = winner[covered_window]
    v, u = np.divmod(covered_window, win_w)
    v, u = v + win_y0, u + win_x0
    covered = v * width + u
    co = coeff[owner]
    lam = co[:, :, 0] * (u - x0[owner])[:, None] + co[:, :, 1] * (v - y0[owner])[:, None] + co[:, :, 2]
    weighted = lam / tri_z[ids[owner]]
    inv_depth = weighted.sum(axis=1)
    bary = weighted / inv_depth[:, None]
    return Fragments(covered, ids[owner], bary, 1.0 / inv_depth, (height, width))


def render_mesh(
    image: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    *,
    mode: str = "shaded",
    color: tuple[int, int, int] = DEFAULT_MESH_COLOR,
    alpha: float = 0.7,
    line_thickness: int = 1,
) -> np.ndarray:
    """Draw a mesh over an image as seen by one OpenCV camera.

    Args:
        image: (H, W, 3) uint8 BGR background; not modified.
        vertices: (V, 3) world points, metres.
        faces: (Fc, 3) vertex indices, counter-clockwise seen from outside (as SMPL-X).
        K: (3, 3) intrinsics, pixels. dist: (5,) OpenCV k1 k2 p1 p2 k3. R: (3, 3), t: (3,) world -> camera.
        mode: "shaded" (Lambert shading, light at the camera) or "wireframe" (edges of the visible triangles).
        color: BGR colour of the mesh.
        alpha: opacity of the mesh over the image, in [0, 1].
        line_thickness: wireframe line width, pixels.

    Returns:
        (H, W, 3) uint8, a new image.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image has shape {image.shape} and dtype {image.dtype}, expected (H, W, 3) uint8")
    if mode not in ("shaded", "wireframe"):
        raise ValueError(f"mode is {mode!r}, expected 'shaded' or 'wireframe'")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha is {alpha}, expected a value in [0, 1]")
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices have shape {vertices.shape}, expected (V, 3)")
    if faces.ndim != 2 or faces.shape[1] != 3 or (faces.size and (faces.min() < 0 or faces.max() >= len(vertices))):
        raise ValueError(f"faces have shape {faces.shape}, expected (Fc, 3) indices into {len(vertices)} vertices")

    points = camera_points(vertices, R, t)  # (V, 3) camera frame
    pixels, depth = project_vertices(vertices, K, dist, R, t)
    tri = points[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    front = np.einsum("fi,fi->f", normal, tri[:, 0]) < 0  # normal points back towards the camera centre
    fragments = rasterize(pixels, depth, faces, image.shape[:2], front=front)
    out = image.copy()
    if mode == "shaded":
        normals = vertex_normals(points, faces)
        view = -points / np.maximum(np.linalg.norm(points, axis=-1, keepdims=True), 1e-12)
        lambert = np.clip(np.einsum("vi,vi->v", normals, view), 0.0, 1.0)  # (V,)
        intensity = np.einsum("mi,mi->m", fragments.bary, lambert[faces[fragments.face]])
        shade = (AMBIENT + (1.0 - AMBIENT) * intensity)[:, None] * np.asarray(color, dtype=np.float64)
        flat = out.reshape(-1, 3)
        flat[fragments.pixel] = np.clip(
            alpha * shade + (1.0 - alpha) * flat[fragments.pixel], 0, 255
        ).astype(np.uint8)
        return out
    visible = np.unique(fragments.face)
    polygons = np.round(pixels[faces[visible]]).astype(np.int32)  # (n, 3, 2)
    layer = image.copy()
    cv2.polylines(layer, list(polygons), True, tuple(int(c) for c in color), line_thickness, cv2.LINE_AA)
    return cv2.addWeighted(layer, alpha, image, 1.0 - alpha, 0.0)


def render_overlay(image: np.ndarray, vertices: np.ndarray, faces: np.ndarray, camera, index: int = 0, **kwargs):
    """`render_mesh` with the camera taken from a `smplx_jax.Cameras` (camera `index`, default the first)."""
    return render_mesh(
        image,
        vertices,
        faces,
        np.asarray(camera.K)[index],
        np.asarray(camera.dist)[index],
        np.asarray(camera.R)[index],
        np.asarray(camera.t)[index],
        **kwargs,
    )


def draw_keypoints(
    image: np.ndarray,
    points: np.ndarray,
    conf: np.ndarray | None = None,
    color: tuple[int, int, int] = DEFAULT_KEYPOINT_COLOR,
    *,
    threshold: float = 0.0,
    radius: int = 3,
    marker: str = "circle",
) -> np.ndarray:
    """Draw 2-D points (N, 2) pixels on a copy of image; points with conf <= threshold or non-finite are skipped.

    marker: "circle" (filled) or "cross".
    """
    if marker not in ("circle", "cross"):
        raise ValueError(f"marker is {marker!r}, expected 'circle' or 'cross'")
    out = np.array(image, copy=True)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    keep = np.isfinite(points).all(axis=1)
    if conf is not None:
        conf = np.asarray(conf, dtype=np.float64).reshape(-1)
        if conf.shape[0] != points.shape[0]:
            raise ValueError(f"conf has {conf.shape[0]} values for {points.shape[0]} points")
        keep &= conf > threshold
    height, width = out.shape[:2]
    keep &= (np.abs(points) < 4 * max(height, width)).all(axis=1)  # cv2 needs int coordinates in range
    bgr = tuple(int(c) for c in color)
    for x, y in np.round(points[keep]).astype(np.int64):
        if marker == "circle":
            cv2.circle(out, (int(x), int(y)), radius, bgr, -1, cv2.LINE_AA)
        else:
            cv2.drawMarker(out, (int(x), int(y)), bgr, cv2.MARKER_CROSS, 2 * radius + 1, 1, cv2.LINE_AA)
    return out


def tile_views(images: list[np.ndarray], *, columns: int | None = None, max_width: int | None = None) -> np.ndarray:
    """Tile images in a grid (row-major), each resized to the first image's size; empty cells are black.

    Args:
        images: non-empty list of (H, W, 3) uint8.
        columns: grid columns; default ceil(sqrt(n)).
        max_width: if given and the grid is wider, it is scaled down to this width (aspect kept; sides even so
            video encoders accept it).

    Returns:
        (rows * H, columns * W, 3) uint8 (before any max_width scaling).
    """
    if len(images) == 0:
        raise ValueError("tile_views needs at least one image, got none")
    count = len(images)
    columns = int(np.ceil(np.sqrt(count))) if columns is None else int(columns)
    if columns < 1:
        raise ValueError(f"columns is {columns}, expected at least 1")
    rows = int(np.ceil(count / columns))
    height, width = images[0].shape[:2]
    grid = np.zeros((rows * height, columns * width, 3), dtype=np.uint8)
    for i, view in enumerate(images):
        if view.shape[:2] != (height, width):
            view = cv2.resize(view, (width, height), interpolation=cv2.INTER_AREA)
        r, c = divmod(i, columns)
        grid[r * height : (r + 1) * height, c * width : (c + 1) * width] = view
    if max_width is not None and grid.shape[1] > max_width:
        scale = max_width / grid.shape[1]
        size = (int(max_width) // 2 * 2, max(2, int(round(grid.shape[0] * scale)) // 2 * 2))
        grid = cv2.resize(grid, size, interpolation=cv2.INTER_AREA)
    return grid


def put_label(
    image: np.ndarray,
    text: str,
    *,
    corner: str = "top-left",
    scale: float | None = None,
    color: tuple[int, int, int] = (255, 255, 255),
) -> np.ndarray:
    """Write text (lines split on newlines) on a dark box in a corner ("top-left" or "bottom-left") of a copy."""
    if corner not in ("top-left", "bottom-left"):
        raise ValueError(f"corner is {corner!r}, expected 'top-left' or 'bottom-left'")
    out = np.array(image, copy=True)
    height = out.shape[0]
    scale = max(0.4, height / 900.0) if scale is None else scale
    thickness = max(1, int(round(scale * 1.5)))
    font = cv2.FONT_HERSHEY_SIMPLEX
    lines = text.split("\n")
    sizes = [cv2.getTextSize(line, font, scale, thickness) for line in lines]
    line_h = max(size[0][1] + size[1] for size in sizes) + int(6 * scale)
    box_w = max(size[0][0] for size in sizes) + int(16 * scale)
    box_h = line_h * len(lines) + int(8 * scale)
    top = 0 if corner == "top-left" else height - box_h
    region = out[max(top, 0) : top + box_h, :box_w]
    region[:] = (region.astype(np.float32) * 0.35).astype(np.uint8)
    for i, line in enumerate(lines):
        baseline_y = top + int(4 * scale) + line_h * (i + 1) - int(6 * scale)
        cv2.putText(out, line, (int(8 * scale), baseline_y), font, scale, color, thickness, cv2.LINE_AA)
    return out
