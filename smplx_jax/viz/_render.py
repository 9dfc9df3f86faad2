"""A headless numpy/OpenCV mesh rasteriser for overlays: z-buffered, Gouraud-shaded, back-face culled.

No OpenGL: triangles are projected with `cv2.projectPoints` (so lens distortion is applied at the vertices), every
pixel centre inside a triangle's bounding box is tested with edge functions in one vectorised pass, and the nearest
triangle per pixel wins (a numpy z-buffer, `np.minimum.at`). Shading is Lambertian with the light at the camera
centre, interpolated from per-vertex normals with perspective-correct barycentric weights; or, given a `Light`,
from a fixed world direction with its own intensity and ambient share, over per-vertex colours if given
(`lambert_intensity`). `noise_background` draws a seeded cluttered backdrop for synthetic scenes.

Pixel convention: OpenCV's, the centre of pixel (u, v) is at integer coordinates (u, v).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

NEAR_PLANE = 1e-3
"""Metres: triangles with a vertex closer to the camera plane than this are dropped (no clipping)."""
MAX_CANDIDATES_PER_CHUNK = 2_000_000
"""Candidate pixels tested at once; bounds the rasteriser's memory (about 100 bytes per candidate)."""
STENCIL_SIZES = (2, 4, 8, 16, 32)
"""Side lengths, pixels, of the rectangular stencils: a triangle whose bounding box is at most w x h pixels, with w
and h in this list, is tested on a w x h stencil (bigger ones enumerate their box)."""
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
    corners = np.asarray(faces).reshape(-1)  # (3 Fc,) vertex of each face corner
    weights = np.repeat(face_normals, 3, axis=0)  # (3 Fc, 3) the face normal at each of its corners
    normals = np.stack([np.bincount(corners, weights=weights[:, k], minlength=len(points)) for k in range(3)], axis=1)
    length = np.linalg.norm(normals, axis=-1, keepdims=True)
    return normals / np.where(length > 0, length, 1.0)


@dataclass(frozen=True)
class MeshNormals:
    """World-space normals of one posed mesh, shared by every view that draws it (`mesh_normals`).

    Attributes:
        vertex: (V, 3) unit area-weighted vertex normals.
        face: (Fc, 3) face normals, length twice the triangle's area (counter-clockwise seen from outside).
    """

    vertex: np.ndarray
    face: np.ndarray


def mesh_normals(vertices: np.ndarray, faces: np.ndarray) -> MeshNormals:
    """The `MeshNormals` of a mesh (V, 3) world metres, (Fc, 3) triangles: compute once per frame, draw in every view
    (a rotation turns normals like points, so each camera only rotates them)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    tri = vertices[faces]
    return MeshNormals(vertex_normals(vertices, faces), np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))


@dataclass(frozen=True)
class Light:
    """A directional light for `render_mesh` (the default, without one, is a light at the camera centre).

    Attributes:
        direction: (3,) world direction the light travels in (from the light towards the scene); need not be unit.
        intensity: factor on the diffuse term, >= 0 (1 is the default light's; above 1 saturates sooner).
        ambient: fraction of the colour shown on a surface facing away from the light, in [0, 1].
    """

    direction: tuple[float, float, float]
    intensity: float = 1.0
    ambient: float = AMBIENT


def lambert_intensity(normals: np.ndarray, to_light: np.ndarray, *, intensity: float = 1.0,
                      ambient: float = AMBIENT) -> np.ndarray:
    """Lambertian brightness per point (N,): ambient + (1 - ambient) * intensity * max(0, n . l).

    Args:
        normals: (N, 3) unit normals.
        to_light: (3,) or (N, 3) unit directions from each point towards the light (the same frame as normals).
        intensity: factor on the diffuse term, >= 0.
        ambient: share of the colour seen with no direct light, in [0, 1].

    Returns:
        (N,) brightness factors, >= ambient (above 1 where intensity > 1 lights a surface squarely).
    """
    if not intensity >= 0:
        raise ValueError(f"intensity is {intensity}, expected a value >= 0")
    if not 0.0 <= ambient <= 1.0:
        raise ValueError(f"ambient is {ambient}, expected a value in [0, 1]")
    normals = np.asarray(normals, dtype=np.float64)
    to_light = np.broadcast_to(np.asarray(to_light, dtype=np.float64), normals.shape)
    diffuse = np.clip(np.einsum("ni,ni->n", normals, to_light), 0.0, None)
    return ambient + (1.0 - ambient) * intensity * diffuse


NOISE_OCTAVES = (8, 32, 128)
"""Cell sizes, pixels, of the value-noise layers of `noise_background` (coarse blobs to fine grain)."""


def noise_background(shape: tuple[int, int], *, seed: int = 0, base: tuple[int, int, int] = (110, 110, 110),
                     contrast: float = 60.0, saturation: float = 0.3) -> np.ndarray:
    """A seeded cluttered backdrop (H, W, 3) uint8 BGR: value noise at several scales around `base`.

    Each layer of ``NOISE_OCTAVES`` is a grid of random values, one per cell of that many pixels, upsampled
    bilinearly; the layers add with equal weight, so the image holds blobs, edges and grain like a room behind a
    person. ``contrast`` is the standard deviation, in grey levels, of the whole (all layers) before clipping;
    a share ``saturation`` of it varies each colour channel apart (0: grey clutter, 1: independent channels).
    """
    height, width = (int(v) for v in shape)
    if height <= 0 or width <= 0:
        raise ValueError(f"shape is {tuple(shape)}, expected positive (height, width) pixels")
    if not contrast >= 0:
        raise ValueError(f"contrast is {contrast}, expected a value >= 0 grey levels")
    if not 0.0 <= saturation <= 1.0:
        raise ValueError(f"saturation is {saturation}, expected a value in [0, 1]")
    rng = np.random.default_rng(seed)
    image = np.broadcast_to(np.asarray(base, dtype=np.float32), (height, width, 3)).copy()
    for cell in NOISE_OCTAVES:
        cells = (height // cell + 2, width // cell + 2)
        grey = rng.normal(0.0, 1.0, cells + (1,))
        tint = rng.normal(0.0, 1.0, cells + (3,))
        # Unit variance per channel: sqrt(1 - s^2) of a shared grey value plus s of a channel's own.
        unit = np.sqrt(1.0 - saturation**2) * grey + saturation * tint
        grid = (contrast / np.sqrt(len(NOISE_OCTAVES)) * unit).astype(np.float32)
        layer = cv2.resize(grid, ((width // cell + 2) * cell, (height // cell + 2) * cell),
                           interpolation=cv2.INTER_LINEAR)
        image += layer[:height, :width]
    return np.clip(image, 0, 255).astype(np.uint8)


def _box_candidates(start: int, stop: int, box_w, counts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(owner, du, dv) of every pixel in the bounding boxes of triangles start..stop-1 (the general path, for big
    triangles): owner indexes the kept triangles, (du, dv) is the offset from the box corner."""
    chunk_counts = counts[start:stop]
    owner = np.repeat(np.arange(start, stop), chunk_counts)
    first = np.cumsum(chunk_counts) - chunk_counts  # offset of each triangle's first candidate in the chunk
    local = np.arange(int(chunk_counts.sum()), dtype=np.int64) - np.repeat(first, chunk_counts)
    dv, du = np.divmod(local, box_w[owner])
    return owner, du, dv


def rasterize(
    pixels: np.ndarray,
    depth: np.ndarray,
    faces: np.ndarray,
    shape: tuple[int, int],
    *,
    front: np.ndarray | None = None,
) -> Fragments:
    """Z-buffer the triangles: for each pixel centre, the nearest triangle containing it.

    Triangles are grouped by the size of their bounding box: those that fit in a w x h stencil (w, h in
    ``STENCIL_SIZES``) are tested on the whole stencil at once by broadcasting, (T, h, w), with no per-pixel gather;
    the few bigger ones enumerate their box pixels in chunks of at most ``MAX_CANDIDATES_PER_CHUNK``.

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
    drawn = np.arange(len(faces)) if front is None else np.flatnonzero(np.asarray(front, dtype=bool))
    corners = faces[drawn].T  # (3, T') vertex indices, one row per corner
    px, py, pz = (np.ascontiguousarray(pixels[:, 0]), np.ascontiguousarray(pixels[:, 1]),
                  np.ascontiguousarray(depth))
    xs, ys, zs = px[corners], py[corners], pz[corners]  # (3, T') per corner
    x0 = np.ceil(np.minimum(np.minimum(xs[0], xs[1]), xs[2]))
    x1 = np.floor(np.maximum(np.maximum(xs[0], xs[1]), xs[2]))
    y0 = np.ceil(np.minimum(np.minimum(ys[0], ys[1]), ys[2]))
    y1 = np.floor(np.maximum(np.maximum(ys[0], ys[1]), ys[2]))
    # Edge functions: e_i(p) = (b - a) x (p - a) over the edge opposite vertex i, normalised by the signed area,
    # so that the three are the screen-space barycentric coordinates of p.
    area = (xs[1] - xs[0]) * (ys[2] - ys[0]) - (ys[1] - ys[0]) * (xs[2] - xs[0])
    with np.errstate(invalid="ignore"):
        keep = (
            np.isfinite(area) & np.isfinite(x0) & np.isfinite(x1) & np.isfinite(y0) & np.isfinite(y1)
            & (np.minimum(np.minimum(zs[0], zs[1]), zs[2]) > NEAR_PLANE)
            & (np.abs(area) > 1e-12)
            & (x1 >= np.maximum(x0, 0))
            & (y1 >= np.maximum(y0, 0))
            & (x0 <= width - 1)
            & (y0 <= height - 1)
        )
    kept = np.flatnonzero(keep)
    ids = drawn[kept]  # face index of each kept triangle
    xs, ys, zs, area = xs[:, kept], ys[:, kept], zs[:, kept], area[kept]
    x0 = np.clip(x0[kept], 0, width - 1).astype(np.int64)
    x1 = np.clip(x1[kept], 0, width - 1).astype(np.int64)
    y0 = np.clip(y0[kept], 0, height - 1).astype(np.int64)
    y1 = np.clip(y1[kept], 0, height - 1).astype(np.int64)
    box_w = x1 - x0 + 1
    box_h = y1 - y0 + 1
    inv_area = 1.0 / area
    # Barycentric coordinate of vertex i at pixel (x0 + du, y0 + dv): l_i = A_i du + B_i dv + C_i, with C_i its
    # value at the box corner. Box-relative offsets keep float32 exact enough (|du|, |dv| < box size).
    # planes[k][i] is coefficient k (A, B, C) of vertex i, in float64 (the final weights) and float32 (the tests).
    planes64 = []
    for p, q in ((1, 2), (2, 0), (0, 1)):  # the edge opposite vertex i runs from corner p to corner q
        planes64.append(((ys[p] - ys[q]) * inv_area, (xs[q] - xs[p]) * inv_area,
                         ((xs[q] - xs[p]) * (y0 - ys[p]) - (ys[q] - ys[p]) * (x0 - xs[p])) * inv_area))
    # 1/z is affine on screen too: 1/z = sum_i l_i / z_i, so its plane is sum_i plane_i / z_i.
    depth_plane = tuple(sum(planes64[i][k] / zs[i] for i in range(3)) for k in range(3))
    planes = [tuple(plane[k].astype(np.float32) for k in range(3)) for plane in (*planes64, depth_plane)]
    corner = y0 * width + x0  # flat index of each box corner
    flats, depths, owners = [], [], []

    def test(owner: np.ndarray, du: np.ndarray, dv: np.ndarray, valid: np.ndarray | None) -> None:
        """Keep the candidates (owner, du, dv) inside their triangle, with their flat pixel index and depth.

        owner, du, dv broadcast together: (T, 1, 1), (1, 1, Sw), (1, Sh, 1) for a stencil, where each plane is
        evaluated as a row (T, 1, Sw) plus a column (T, Sh, 1); or (M,) each for the enumerated boxes."""
        duf, dvf = du.astype(np.float32), dv.astype(np.float32)
        a, b, c = planes[0]
        inside = (a[owner] * duf + c[owner]) + b[owner] * dvf >= -1e-5
        for a, b, c in planes[1:3]:
            inside &= (a[owner] * duf + c[owner]) + b[owner] * dvf >= -1e-5
        if valid is not None:
            inside &= valid
        a, b, c = planes[3]
        inv_depth = ((a[owner] * duf + c[owner]) + b[owner] * dvf)[inside]
        flats.append(((corner[owner] + du) + dv * width)[inside])
        depths.append(1.0 / inv_depth)
        owners.append(np.broadcast_to(owner, inside.shape)[inside])

    # Stencil class of each box side: the smallest STENCIL_SIZES entry that holds it (len(STENCIL_SIZES): too big).
    sizes = np.asarray(STENCIL_SIZES)
    side_w, side_h = np.searchsorted(sizes, box_w), np.searchsorted(sizes, box_h)
    fits = (side_w < len(sizes)) & (side_h < len(sizes))
    classes = np.where(fits, side_w * len(sizes) + side_h, -1)
    order = np.argsort(classes, kind="stable")
    bounds = np.searchsorted(classes[order], np.arange(len(sizes) ** 2 + 1))
    for cls in range(len(sizes) ** 2):
        members = order[bounds[cls]:bounds[cls + 1]]
        if members.size == 0:
            continue
        stencil_w, stencil_h = int(sizes[cls // len(sizes)]), int(sizes[cls % len(sizes)])
        du = np.arange(stencil_w, dtype=np.int64)[None, None, :]  # (1, 1, Sw)
        dv = np.arange(stencil_h, dtype=np.int64)[None, :, None]  # (1, Sh, 1)
        chunks = max(1, members.size * stencil_w * stencil_h // MAX_CANDIDATES_PER_CHUNK)
        for part in np.array_split(members, chunks):
            owner = part[:, None, None]  # (T, 1, 1)
            test(owner, du, dv, (du < box_w[owner]) & (dv < box_h[owner]))  # valid: inside the box
    big = np.flatnonzero(~fits)
    counts = box_w[big] * box_h[big]
    ends = np.cumsum(counts)
    start = 0
    while start < big.size:
        base = ends[start - 1] if start > 0 else 0
        stop = max(int(np.searchsorted(ends, base + MAX_CANDIDATES_PER_CHUNK, side="right")), start + 1)
        owner, du, dv = _box_candidates(start, stop, box_w[big], counts)
        test(big[owner], du, dv, None)
        start = stop

    flat = np.concatenate(flats) if flats else np.zeros(0, np.int64)
    z = np.concatenate(depths) if depths else np.zeros(0, np.float32)
    owner = np.concatenate(owners) if owners else np.zeros(0, np.int64)
    # Nearest candidate per pixel: a z-buffer (minimum per pixel) over the window the boxes span, then a candidate
    # at that depth owns the pixel.
    low, high = (int(flat.min()), int(flat.max()) + 1) if flat.size else (0, 0)
    zbuffer = np.full(high - low, np.inf, dtype=np.float32)
    np.minimum.at(zbuffer, flat - low, z)
    winner = np.full(high - low, -1, dtype=np.int64)
    nearest = z <= zbuffer[flat - low]
    winner[flat[nearest] - low] = owner[nearest]
    covered = np.flatnonzero(winner >= 0)
    owner = winner[covered]
    covered += low
    # Barycentric weights of the visible triangle at each covered pixel, in float64, perspective-correct:
    # w_i = (l_i / z_i) / sum_k (l_k / z_k).
    v, u = np.divmod(covered, width)
    du, dv = u - x0[owner], v - y0[owner]
    weighted = np.stack([(planes64[i][0][owner] * du + planes64[i][1][owner] * dv + planes64[i][2][owner])
                         / zs[i][owner] for i in range(3)], axis=1)  # (M, 3)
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
    normals: MeshNormals | None = None,
    light: Light | None = None,
    vertex_colors: np.ndarray | None = None,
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
        normals: the mesh's `mesh_normals`, when several views draw the same mesh (default: computed here).
        light: a directional `Light` for "shaded" (default: a light at the camera centre, ambient ``AMBIENT``).
        vertex_colors: (V, 3) BGR colour per vertex, interpolated over each triangle ("shaded"; default ``color``).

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
    if vertex_colors is not None:
        vertex_colors = np.asarray(vertex_colors, dtype=np.float64)
        if vertex_colors.shape != vertices.shape:
            raise ValueError(f"vertex_colors have shape {vertex_colors.shape}, expected ({len(vertices)}, 3) BGR")

    points = camera_points(vertices, R, t)  # (V, 3) camera frame
    pixels, depth = project_vertices(vertices, K, dist, R, t)
    R = np.asarray(R, dtype=np.float64)
    if normals is None:
        normals = mesh_normals(vertices, faces)
    # A face is seen from the front when its normal points back towards the camera centre: n . (x0 - C) < 0 in
    # world coordinates, with C = -R^T t (the same sign as n_cam . x0_cam, R being a rotation).
    centre = -R.T @ np.asarray(t, dtype=np.float64).reshape(3)
    front = np.einsum("fi,fi->f", normals.face, vertices[faces[:, 0]] - centre) < 0
    fragments = rasterize(pixels, depth, faces, image.shape[:2], front=front)
    out = image.copy()
    if mode == "shaded":
        vertex = normals.vertex @ R.T  # camera frame
        if light is None:  # at the camera centre: towards the light is towards the camera, per vertex
            to_light = -points / np.maximum(np.linalg.norm(points, axis=-1, keepdims=True), 1e-12)
            brightness = lambert_intensity(vertex, to_light)
        else:
            direction = R @ np.asarray(light.direction, dtype=np.float64).reshape(3)  # camera frame
            length = np.linalg.norm(direction)
            if not length > 0:
                raise ValueError(f"light direction is {light.direction}, expected a non-zero vector")
            brightness = lambert_intensity(vertex, -direction / length, intensity=light.intensity,
                                           ambient=light.ambient)
        corners = faces[fragments.face]  # (M, 3) vertices of the visible triangle at each pixel
        intensity = np.einsum("mi,mi->m", fragments.bary, brightness[corners])
        if vertex_colors is None:
            albedo = np.asarray(color, dtype=np.float64)[None, :]
        else:  # m k c: pixel m, corner k, channel c
            albedo = np.einsum("mk,mkc->mc", fragments.bary, vertex_colors[corners])
        shade = intensity[:, None] * albedo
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
    if marker == "circle" and radius <= 1:  # a 3 x 3 plus per point, set by indexing (many points, e.g. a face)
        x, y = np.round(points[keep]).astype(np.int64).T
        for dx, dy in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)):
            u, v = x + dx, y + dy
            inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
            out[v[inside], u[inside]] = bgr
        return out
    for x, y in np.round(points[keep]).astype(np.int64):
        if marker == "circle":
            cv2.circle(out, (int(x), int(y)), radius, bgr, -1, cv2.LINE_AA)
        else:
            cv2.drawMarker(out, (int(x), int(y)), bgr, cv2.MARKER_CROSS, 2 * radius + 1, 1, cv2.LINE_AA)
    return out


def resize_image(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an image to `size` (w, h): halved by OpenCV's area average (exact, fast) while both sides stay at least
    twice the target, then bilinear (OpenCV's area average at a non-integer factor is about 8x slower)."""
    width, height = int(size[0]), int(size[1])
    while image.shape[1] >= 2 * width and image.shape[0] >= 2 * height:
        image = cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2), interpolation=cv2.INTER_AREA)
    if image.shape[:2] != (height, width):
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_LINEAR)
    return image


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
            view = resize_image(view, (width, height))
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
