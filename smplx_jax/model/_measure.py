"""Body measurements of a shape, as a tape measure takes them: stature and chest, waist and hip girths.

Everything is measured on the zero-pose mesh (the shaped template, +y up), in NumPy float64, so that any model in
SMPL-X's layout (the bundled open model, the official files) is measured the same way and nothing compiles. A girth
is the perimeter of the convex hull of a horizontal cross-section of the torso, which is what a tape laid around the
body measures; ISO 8559-1 places them:

- **chest**: the largest torso girth between the spine's middle joint (``spine2``) and 60 % of the way from there to
  the shoulder joints (below the armpits, where a tape passes under the arms of a T-posed body);
- **waist**: the smallest torso girth between the pelvis-to-``spine1`` midpoint and ``spine3``;
- **hip**: the largest girth around the buttocks, between the hip joints and the pelvis joint (the legs' sections
  joined, as the tape joins them).

``girth_sensitivity`` linearises the measurements in the betas, so that a fitted shape can be held against the
model's population (unit-variance betas: each measurement's population standard deviation is the norm of its row).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float, Int

from smplx_jax.model import _tables as tables
from smplx_jax.model._model import SMPLXModel

MEASUREMENTS = ("stature_m", "chest_m", "waist_m", "hip_m")
"""The measurements of :class:`BodyMeasurements`, in order."""
SLICES_PER_BAND = 12
"""Horizontal sections tried in each band (the largest or smallest girth among them is taken)."""
_J = tables.JOINT_INDEX


@dataclasses.dataclass(frozen=True)
class BodyMeasurements:
    """Tape-measure figures of one zero-pose body, metres."""

    stature_m: float
    """Top of the head to the soles (the mesh's vertical extent)."""
    chest_m: float
    """Chest girth (module docstring)."""
    waist_m: float
    """Waist girth."""
    hip_m: float
    """Hip girth."""

    def as_array(self) -> np.ndarray:
        return np.array([getattr(self, name) for name in MEASUREMENTS])

    def __str__(self) -> str:
        return (f"stature {self.stature_m:.3f} m, chest {self.chest_m:.3f} m, waist {self.waist_m:.3f} m, "
                f"hip {self.hip_m:.3f} m")


def shaped_rest(model: SMPLXModel, betas: Float[np.ndarray, "B"]) -> tuple[np.ndarray, np.ndarray]:
    """Zero-pose vertices (V, 3) and joints (55, 3) of a shape, float64 (template + shape blend, joint regressor)."""
    betas = np.asarray(betas, np.float64).reshape(-1)
    dirs = np.asarray(model.shapedirs, np.float64)
    count = min(len(betas), dirs.shape[-1])
    vertices = np.asarray(model.v_template, np.float64) + dirs[..., :count] @ betas[:count]
    joints = np.asarray(model.J_regressor, np.float64) @ vertices
    return vertices, joints


def _edges(faces: Int[np.ndarray, "T 3"]) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (E, 2) of a triangle mesh and, per face, the ids of its three edges (T, 3)."""
    corner_pairs = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1)  # (T, 3, 2)
    ordered = np.sort(corner_pairs.reshape(-1, 2), axis=1)
    edges, inverse = np.unique(ordered, axis=0, return_inverse=True)
    return edges, inverse.reshape(-1, 3)


def _hull_perimeter(points: Float[np.ndarray, "N 2"]) -> float:
    """Perimeter of the convex hull of planar points (OpenCV)."""
    import cv2

    if len(points) < 3:
        return 0.0
    hull = cv2.convexHull(np.ascontiguousarray(points, np.float32))[:, 0].astype(np.float64)
    return float(np.linalg.norm(hull - np.roll(hull, -1, axis=0), axis=1).sum())


def section_loops(vertices: np.ndarray, faces: np.ndarray, height: float,
                  edge_table: tuple[np.ndarray, np.ndarray] | None = None) -> list[np.ndarray]:
    """The closed curves where the plane y = ``height`` cuts the mesh: a list of (N, 2) point sets in (x, z)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    edges, face_edges = _edges(faces) if edge_table is None else edge_table
    side = vertices[:, 1] - height
    a, b = side[edges[:, 0]], side[edges[:, 1]]
    crossing = (a < 0) != (b < 0)
    if not crossing.any():
        return []
    t = a / np.where(crossing, a - b, 1.0)
    points = vertices[edges[:, 0]] + t[:, None] * (vertices[edges[:, 1]] - vertices[edges[:, 0]])
    # a face that the plane crosses has exactly two crossing edges: they join
    cut = crossing[face_edges]  # (T, 3)
    faces_cut = np.flatnonzero(cut.sum(1) == 2)
    pairs = np.sort(np.where(cut[faces_cut], face_edges[faces_cut], -1), axis=1)[:, 1:]  # (T', 2)
    ids = np.flatnonzero(crossing)
    lookup = np.full(len(edges), -1)
    lookup[ids] = np.arange(len(ids))
    u, v = lookup[pairs[:, 0]], lookup[pairs[:, 1]]
    graph = coo_matrix((np.ones(len(u)), (u, v)), shape=(len(ids), len(ids)))
    count, label = connected_components(graph, directed=False)
    planar = points[ids][:, [0, 2]]
    return [planar[label == k] for k in range(count) if (label == k).sum() >= 3]


def _torso_girth(loops: list[np.ndarray], axis: np.ndarray) -> float:
    """Girth of the loop that encloses the body's axis point (x, z); else of the loop nearest to it."""
    if not loops:
        return float("nan")
    distance = [np.linalg.norm(loop.mean(0) - axis) for loop in loops]
    return _hull_perimeter(loops[int(np.argmin(distance))])


def _hip_girth(loops: list[np.ndarray], axis: np.ndarray, reach: float) -> float:
    """Girth around every loop whose centre lies within ``reach`` of the axis (torso and both thighs together)."""
    near = [loop for loop in loops if np.linalg.norm(loop.mean(0) - axis) < reach]
    return _hull_perimeter(np.concatenate(near)) if near else float("nan")


def measure_rest(vertices: Float[np.ndarray, "V 3"], joints: Float[np.ndarray, "55 3"],
                 faces: Int[np.ndarray, "T 3"], at: np.ndarray | None = None) -> BodyMeasurements:
    """Stature and girths of a zero-pose mesh (module docstring).

    ``at``: (3,) where in its band (0 bottom .. 1 top) to take the chest, waist and hip girths, instead of the
    largest or smallest of ``SLICES_PER_BAND`` sections (:func:`girth_heights` finds them for one shape)."""
    girths, _ = _girths(vertices, joints, faces, at)
    return BodyMeasurements(float(vertices[:, 1].max() - vertices[:, 1].min()), *girths.tolist())


def girth_heights(vertices: np.ndarray, joints: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(3,) where in their bands (0..1) this shape's chest, waist and hip girths lie (see ``measure_rest``)."""
    return _girths(vertices, joints, faces, None)[1]


def _girths(vertices: np.ndarray, joints: np.ndarray, faces: np.ndarray, at: np.ndarray | None,
            table: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(chest, waist, hip) girths and where in their bands they were taken."""
    pelvis, spine1, spine2, spine3 = (joints[_J[n]] for n in ("pelvis", "spine1", "spine2", "spine3"))
    shoulders = 0.5 * (joints[_J["left_shoulder"]] + joints[_J["right_shoulder"]])
    hips = 0.5 * (joints[_J["left_hip"]] + joints[_J["right_hip"]])
    bands = ((spine2[1], spine2[1] + 0.6 * (shoulders[1] - spine2[1])), (0.5 * (pelvis[1] + spine1[1]), spine3[1]),
             (hips[1], pelvis[1]))
    low, high = min(b[0] for b in bands), max(b[1] for b in bands)
    if table is None:  # only the faces that reach the torso's bands are cut
        corner_y = vertices[faces, 1]
        faces = faces[(corner_y.max(1) >= low) & (corner_y.min(1) <= high)]
        table = _edges(faces)
    hip_width = abs(joints[_J["left_hip"]][0] - joints[_J["right_hip"]][0])

    def torso(loops, h):
        axis = [np.interp(h, [pelvis[1], spine3[1]], [pelvis[k], spine3[k]]) for k in (0, 2)]
        return _torso_girth(loops, np.array(axis))

    def hip(loops, h):
        return _hip_girth(loops, pelvis[[0, 2]], 1.5 * hip_width)

    values, where = [], []
    for which, ((bottom, top), girth, pick) in enumerate(zip(bands, (torso, torso, hip),
                                                             (np.nanargmax, np.nanargmin, np.nanargmax))):
        steps = np.linspace(0.0, 1.0, SLICES_PER_BAND) if at is None else np.asarray(at)[which:which + 1]
        found = np.array([girth(section_loops(vertices, faces, h, table), h) for h in bottom + steps * (top - bottom)])
        best = int(pick(found)) if np.isfinite(found).any() else 0
        values.append(found[best])
        where.append(steps[best])
    return np.array(values), np.array(where)


def body_measurements(model: SMPLXModel, betas: Float[np.ndarray, "B"]) -> BodyMeasurements:
    """Stature and chest, waist and hip girths of the model's zero-pose body with these betas (metres)."""
    vertices, joints = shaped_rest(model, betas)
    return measure_rest(vertices, joints, np.asarray(model.faces))


def girth_sensitivity(model: SMPLXModel, betas: Float[np.ndarray, "B"] | None = None, step: float = 0.5
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The measurements (M,) at ``betas`` (zeros: the model's mean) and their derivative (M, B) by central
    differences of ``step`` units: with unit-variance betas, row m's norm is measurement m's population spread."""
    num_betas = model.num_betas
    betas = np.zeros(num_betas) if betas is None else np.asarray(betas, np.float64)
    faces = np.asarray(model.faces)
    vertices, joints = shaped_rest(model, betas)
    center = measure_rest(vertices, joints, faces).as_array()
    at = girth_heights(vertices, joints, faces)  # the neighbours are measured where this shape's girths are
    table = _edges(faces)

    def measure(b):
        vertices, joints = shaped_rest(model, b)
        girths, _ = _girths(vertices, joints, faces, at, table)
        return np.concatenate([[vertices[:, 1].max() - vertices[:, 1].min()], girths])

    rows = []
    for k in range(num_betas):
        delta = np.zeros(num_betas)
        delta[k] = step
        rows.append((measure(betas + delta) - measure(betas - delta)) / (2 * step))
    return center, np.stack(rows, axis=1) if rows else np.zeros((len(MEASUREMENTS), 0))


@dataclasses.dataclass(frozen=True)
class ShapeAssessment:
    """A shape's measurements held against the model's population (unit-variance betas)."""

    measured: BodyMeasurements
    """The shape's measurements."""
    mean: BodyMeasurements
    """The population mean shape's (betas 0)."""
    spread: np.ndarray
    """(M,) each measurement's population standard deviation (metres), in ``MEASUREMENTS`` order."""

    @property
    def z_scores(self) -> dict[str, float]:
        """Per measurement, (measured - mean) / spread."""
        diff = self.measured.as_array() - self.mean.as_array()
        return {name: float(d / s) if s > 0 else 0.0 for name, d, s in zip(MEASUREMENTS, diff, self.spread)}


_POPULATION: dict[str, tuple[np.ndarray, np.ndarray]] = {}
"""Per model (its SHA-256 and betas count), the mean measurements and their derivative in the betas."""


def assess_shape(model: SMPLXModel, betas: Float[np.ndarray, "B"]) -> ShapeAssessment:
    """The shape's measurements against the model's population: the mean's, and each measurement's spread as the
    norm of its gradient in the (unit-variance) betas at the mean (computed once per model and process)."""
    key = f"{model.sha256}:{model.num_betas}"
    if key not in _POPULATION:
        _POPULATION[key] = girth_sensitivity(model)
    center, jacobian = _POPULATION[key]
    return ShapeAssessment(measured=body_measurements(model, betas), mean=BodyMeasurements(*center.tolist()),
                           spread=np.linalg.norm(jacobian, axis=1))
