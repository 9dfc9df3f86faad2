"""The SMPL-X body model as an immutable pytree, and the loader for the official files and the bundled open model.

The model records the file it was read from (``path``); what other data belongs to that file, such as the MediaPipe
landmark map, is found by the floors that own it (``smplx_jax.landmarks.keypoint_map``)."""

from __future__ import annotations

import hashlib
import pickle
import re
from importlib import resources
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from smplx_jax.model import _tables

GENDERS = ("neutral", "male", "female")
"""The sexes of SMPL-X body models: official files come as SMPLX_NEUTRAL / SMPLX_MALE / SMPLX_FEMALE, the bundled open
model in the same three variants."""
BUNDLED_MODELS = {"neutral": "open_smplx.npz", "male": "open_smplx_male.npz", "female": "open_smplx_female.npz"}
"""File name of each variant of the open body model shipped in ``smplx_jax/data`` (built by
``tools/build_open_model.py``: one mesh, skeleton and MediaPipe map, each its own mean shape and shape space)."""
BUNDLED_MODEL = BUNDLED_MODELS["neutral"]
OFFICIAL_NAME_GENDER = re.compile(r"SMPLX_(NEUTRAL|MALE|FEMALE)", re.IGNORECASE)
"""The official file names (``SMPLX_MALE.npz``, ``SMPLX_FEMALE.pkl``...), which say the sex of a file without a
``gender`` key."""
OFFICIAL_SHAPE_SPACE_DIM = 300
OFFICIAL_OLD_SHAPE_SPACE_DIM = 10
NUM_HAND_POSE = _tables.NUM_HAND_JOINTS * 3  # 45


class SMPLXModel(eqx.Module):
    """An SMPL-X body model: template, blend shapes, joint regressor, skinning weights and kinematic tree.

    Arrays are leaves (floats in the model's dtype); the kinematic tree and options are static.
    """

    v_template: Float[Array, "V 3"]
    """Mean template mesh in the rest (T) pose, metres."""
    shapedirs: Float[Array, "V 3 B"]
    """Shape blend shapes (identity)."""
    exprdirs: Float[Array, "V 3 E"]
    """Expression blend shapes."""
    posedirs: Float[Array, "486 V*3"]
    """Pose-corrective blend shapes, driven by (R_j - I) of joints 1..54 (rows), over vertex-major xyz (columns):
    the reference package's layout, a plain matrix product at any batch size."""
    J_regressor: Float[Array, "55 V"]
    """Rest joints as linear combinations of the shaped template's vertices."""
    weights: Float[Array, "V 55"]
    """Linear blend skinning weights; each row sums to one."""
    faces: Int[Array, "Fc 3"]
    """Triangles (vertex indices)."""
    hand_components_left: Float[Array, "P 45"]
    """PCA basis of the left hand pose (rows), or the identity when PCA is off."""
    hand_components_right: Float[Array, "P 45"]
    hand_mean_left: Float[Array, "45"]
    """Mean left-hand pose added to the hand pose (zeros with ``flat_hand_mean``)."""
    hand_mean_right: Float[Array, "45"]
    lmk_bary_coords: Float[Array, "51 3"]
    """Barycentric coordinates of the 51 face landmarks in their triangles."""
    lmk_vertex_ids: tuple[tuple[int, int, int], ...] = eqx.field(static=True)
    """Vertices of the triangles carrying the 51 face landmarks (static: index tables are structure)."""
    parents: tuple[int, ...] = eqx.field(static=True)
    extra_vertex_ids: tuple[int, ...] = eqx.field(static=True)
    use_pca: bool = eqx.field(static=True)
    flat_hand_mean: bool = eqx.field(static=True)
    name: str = eqx.field(static=True)
    """File name of the model (provenance)."""
    sha256: str = eqx.field(static=True)
    """SHA-256 of the model file (provenance)."""
    path: str = eqx.field(static=True)
    """The file the model was loaded from (absolute), where files that accompany it are looked up."""
    gender: str = eqx.field(static=True, default="neutral")
    """Sex of the body model, one of ``GENDERS``: the file's ``gender`` key, else its official name
    (``SMPLX_MALE``...), else what ``load_model`` was asked for (provenance, written to fit.npz and amass.npz)."""

    @property
    def num_vertices(self) -> int:
        return self.v_template.shape[0]

    @property
    def num_betas(self) -> int:
        return self.shapedirs.shape[-1]

    @property
    def num_expression(self) -> int:
        return self.exprdirs.shape[-1]

    @property
    def num_hand_pose(self) -> int:
        """Hand pose parameters per hand: the PCA count with PCA hands, else 45 (15 joints x 3)."""
        return self.hand_components_left.shape[0] if self.use_pca else NUM_HAND_POSE

    @property
    def dtype(self):
        return self.v_template.dtype


def _read_npz(path: Path) -> dict[str, object]:
    try:
        with np.load(path, allow_pickle=True) as archive:
            return {key: archive[key] for key in archive.files}
    except (OSError, ValueError, EOFError, pickle.UnpicklingError) as error:
        raise ValueError(f"{path}: not a readable .npz archive ({error})") from None


class _ChumpyStub:
    """Stands in for chumpy's array classes when unpickling old model files, keeping only the array data."""

    def __init__(self, *args, **kwargs):
        self.state = None

    def __setstate__(self, state):
        self.state = state

    def to_array(self) -> np.ndarray:
        state = self.state if isinstance(self.state, dict) else {}
        for key in ("x", "a", "_x"):
            if key in state:
                value = state[key]
                return value.to_array() if isinstance(value, _ChumpyStub) else np.asarray(value)
        raise ValueError("a chumpy object in the file holds no array data")


class _ModelUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module.startswith("chumpy"):
            return _ChumpyStub
        return super().find_class(module, name)


def _read_pkl(path: Path) -> dict[str, object]:
    try:
        with open(path, "rb") as handle:
            data = _ModelUnpickler(handle, encoding="latin1").load()
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError) as error:
        raise ValueError(f"{path}: not a readable SMPL-X .pkl file ({error})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a pickled dict of model arrays, found {type(data).__name__}")
    out = {}
    for key, value in data.items():
        if isinstance(value, _ChumpyStub):
            value = value.to_array()
        elif hasattr(value, "toarray") and hasattr(value, "tocsr"):  # scipy.sparse, without importing scipy
            value = value.toarray()
        out[key] = value
    return out


def _array(data: dict, key: str, path: Path, shape: tuple, kind: str = "float") -> np.ndarray:
    """Fetch ``data[key]`` as an array of ``shape`` (None = any size), or raise naming the file, key and shapes."""
    if key not in data:
        raise ValueError(f"{path}: missing key '{key}' (expected an array of shape {_shape_text(shape)})")
    value = data[key]
    if hasattr(value, "toarray") and hasattr(value, "tocsr"):
        value = value.toarray()
    try:
        value = np.asarray(value, dtype=np.float64 if kind == "float" else np.int64)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: key '{key}' is not a numeric array") from None
    if value.ndim != len(shape) or any(e is not None and e != s for s, e in zip(value.shape, shape)):
        raise ValueError(f"{path}: key '{key}' has shape {value.shape}, expected {_shape_text(shape)}")
    if kind == "float" and not np.all(np.isfinite(value)):
        raise ValueError(f"{path}: key '{key}' contains non-finite values")
    return value


def _shape_text(shape: tuple) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"


def _split_shape_space(data: dict, total: int, path: Path) -> int:
    """Number of identity components in ``shapedirs``; the rest are expression components."""
    if "shape_space_dim" in data:
        dim = int(np.asarray(data["shape_space_dim"]))
        if not 0 < dim <= total:
            raise ValueError(f"{path}: 'shape_space_dim' is {dim}, expected 1..{total} (shapedirs has {total})")
        return dim
    if total >= OFFICIAL_SHAPE_SPACE_DIM + 1:
        return OFFICIAL_SHAPE_SPACE_DIM
    if total == 2 * OFFICIAL_OLD_SHAPE_SPACE_DIM:
        return OFFICIAL_OLD_SHAPE_SPACE_DIM
    raise ValueError(
        f"{path}: key 'shapedirs' has {total} components; expected 400 (300 shape + 100 expression) or 20 "
        "(10 + 10), or a 'shape_space_dim' key saying how many are shape components"
    )


def _components_used(data: dict, key: str, columns: int, path: Path) -> int:
    """How many of a block's ``columns`` carry data: ``data[key]`` when the file has it (the rest are zero padding)."""
    if key not in data:
        return columns
    used = int(np.asarray(data[key]))
    if not 0 <= used <= columns:
        raise ValueError(f"{path}: '{key}' is {used}, expected 0..{columns} (the columns of its shapedirs block)")
    return used


def _parents_from_kintree(kintree: np.ndarray, path: Path) -> tuple[int, ...]:
    parents = kintree[0].astype(np.int64)
    parents[parents >= 2**31] = -1
    if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, len(parents))):
        raise ValueError(
            f"{path}: key 'kintree_table' row 0 is not a kinematic tree with the root first and each parent "
            f"before its child (found {parents.tolist()})"
        )
    return tuple(int(p) for p in parents)


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_gender(gender: str, source: str = "gender") -> str:
    """``gender`` if it is one of ``GENDERS``, else ValueError naming ``source``, the value and the choices."""
    if gender not in GENDERS:
        raise ValueError(f"{source}: {gender!r} found, expected one of {list(GENDERS)}")
    return gender


def bundled_model_path(gender: str = "neutral") -> Path:
    """Where the bundled open body model of ``gender`` lies (``smplx_jax/data/open_smplx.npz`` for neutral,
    ``open_smplx_male.npz``, ``open_smplx_female.npz``), whether or not it exists."""
    return Path(str(resources.files("smplx_jax") / "data" / BUNDLED_MODELS[check_gender(gender)]))


def _bundled_path(gender: str) -> Path:
    path = bundled_model_path(gender)
    if not path.exists():
        raise FileNotFoundError(
            f"the bundled open body model {path} is missing; rebuild it with `python tools/build_open_model.py` "
            "or pass the path of an official SMPL-X file (load_model(path=...) / --model PATH)"
        )
    return path


def _bundled_gender(path: Path) -> str | None:
    """The variant of the bundled model that ``path`` is, or None."""
    resolved = path.resolve()
    return next((gender for gender in GENDERS if bundled_model_path(gender).resolve() == resolved), None)


def _file_gender(data: dict, path: Path, asked: str | None) -> str:
    """The model's sex: the file's ``gender`` key, else its official name (or the bundled model's), else ``asked``,
    else neutral; ValueError when the file says one sex and ``asked`` another."""
    if "gender" in data:
        value = np.asarray(data["gender"])
        raw = value.item() if value.ndim == 0 else value.tolist()
        text = raw.decode() if isinstance(raw, bytes) else str(raw)
        found, how = check_gender(text.lower(), f"{path}: key 'gender'"), "its 'gender' key"
    elif (named := OFFICIAL_NAME_GENDER.fullmatch(path.stem)) is not None:
        found, how = named.group(1).lower(), "its file name"
    elif (bundled := _bundled_gender(path)) is not None:
        found, how = bundled, "the bundled model's file"
    else:
        return asked or "neutral"
    if asked is not None and asked != found:
        raise ValueError(f"{path}: is a {found} model ({how}), asked for gender {asked!r}; pass the {asked} model "
                         f"file (SMPLX_{asked.upper()}.npz), or leave the gender out to use the file's")
    return found


def load_model(
    path: str | Path | None = None,
    *,
    gender: str | None = None,
    num_betas: int = 10,
    num_expression: int = 10,
    use_pca: bool = False,
    num_pca_comps: int = 12,
    flat_hand_mean: bool = False,
    dtype=jnp.float32,
) -> SMPLXModel:
    """Load an SMPL-X model file (.npz or .pkl in the official layout), or the bundled open model when ``path`` is None.

    Args:
        path: an official ``SMPLX_*.npz`` / ``.pkl`` file, or None for the bundled open body model.
        gender: "neutral", "male" or "female". Without ``path``, which variant of the bundled model (None: neutral);
            with ``path``, the sex of a file that does not say it (a file's ``gender`` key or its official name
            ``SMPLX_MALE``... wins, and a different ``gender`` is an error).
        num_betas: identity components to use (at most what the file has).
        num_expression: expression components to use (at most what the file has).
        use_pca: hand poses as ``num_pca_comps`` PCA coefficients instead of 15 x 3 axis-angles.
        num_pca_comps: PCA components per hand (1..45) when ``use_pca``.
        flat_hand_mean: if False, the file's mean hand pose is added to the hand pose (as in the reference package).
        dtype: floating dtype of the arrays.
    Returns:
        An immutable :class:`SMPLXModel`.
    """
    if gender is not None:
        check_gender(gender)
    path = _bundled_path(gender or "neutral") if path is None else Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: model file not found")
    if path.is_dir():
        raise ValueError(f"{path}: is a folder; expected an SMPL-X model file such as SMPLX_NEUTRAL.npz")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        data = _read_npz(path)
    elif suffix == ".pkl":
        data = _read_pkl(path)
    else:
        raise ValueError(f"{path}: unknown model file extension '{path.suffix}', expected .npz or .pkl")

    model_gender = _file_gender(data, path, gender)
    v_template = _array(data, "v_template", path, (None, 3))
    num_vertices = v_template.shape[0]
    nj = _tables.NUM_JOINTS
    faces = _array(data, "f", path, (None, 3), kind="int")
    if faces.min() < 0 or faces.max() >= num_vertices:
        raise ValueError(f"{path}: key 'f' indexes vertices outside 0..{num_vertices - 1}")
    shapedirs_all = _array(data, "shapedirs", path, (num_vertices, 3, None))
    posedirs = _array(data, "posedirs", path, (num_vertices, 3, _tables.NUM_POSE_BASIS))
    j_regressor = _array(data, "J_regressor", path, (nj, num_vertices))
    weights = _array(data, "weights", path, (num_vertices, nj))
    kintree = _array(data, "kintree_table", path, (2, nj), kind="int")
    parents = _parents_from_kintree(kintree, path)
    hands = {}
    for key in ("hands_componentsl", "hands_componentsr"):
        hands[key] = _array(data, key, path, (NUM_HAND_POSE, NUM_HAND_POSE))
    for key in ("hands_meanl", "hands_meanr"):
        hands[key] = _array(data, key, path, (NUM_HAND_POSE,))
    lmk_faces_idx = _array(data, "lmk_faces_idx", path, (_tables.NUM_FACE_LANDMARKS,), kind="int")
    lmk_bary = _array(data, "lmk_bary_coords", path, (_tables.NUM_FACE_LANDMARKS, 3))
    if lmk_faces_idx.min() < 0 or lmk_faces_idx.max() >= len(faces):
        raise ValueError(f"{path}: key 'lmk_faces_idx' indexes faces outside 0..{len(faces) - 1}")

    shape_dim = _split_shape_space(data, shapedirs_all.shape[-1], path)
    expression_dim = shapedirs_all.shape[-1] - shape_dim
    # a file padded with zero columns to the smplx package's 300 + 100 layout says how many carry data
    shape_used = _components_used(data, "num_shape_components", shape_dim, path)
    expression_used = _components_used(data, "num_expression_components", expression_dim, path)
    if not 0 <= num_betas <= shape_used:
        raise ValueError(f"{path}: asked for num_betas={num_betas}, but the file has {shape_used} shape components")
    if not 0 <= num_expression <= expression_used:
        raise ValueError(
            f"{path}: asked for num_expression={num_expression}, but the file has {expression_used} expression components"
        )
    if use_pca and not 1 <= num_pca_comps <= NUM_HAND_POSE:
        raise ValueError(f"num_pca_comps={num_pca_comps}: expected 1..{NUM_HAND_POSE} PCA components per hand")

    if "extra_vertex_ids" in data:
        extra = _array(data, "extra_vertex_ids", path, (_tables.NUM_EXTRA_JOINTS,), kind="int")
    elif num_vertices == _tables.SMPLX_NUM_VERTICES:
        extra = np.asarray(_tables.SMPLX_EXTRA_VERTEX_IDS)
    else:
        raise ValueError(
            f"{path}: has {num_vertices} vertices (not SMPL-X's {_tables.SMPLX_NUM_VERTICES}) and no "
            "'extra_vertex_ids' key (21 vertex ids of the nose, eyes, ears, toes, heels and fingertips)"
        )
    if extra.min() < 0 or extra.max() >= num_vertices:
        raise ValueError(f"{path}: key 'extra_vertex_ids' indexes vertices outside 0..{num_vertices - 1}")

    if use_pca:
        comps_l = hands["hands_componentsl"][:num_pca_comps]
        comps_r = hands["hands_componentsr"][:num_pca_comps]
    else:
        comps_l = comps_r = np.eye(NUM_HAND_POSE)
    mean_l, mean_r = hands["hands_meanl"], hands["hands_meanr"]
    if flat_hand_mean:
        mean_l, mean_r = np.zeros_like(mean_l), np.zeros_like(mean_r)

    def as_float(x):
        return jnp.asarray(x, dtype=dtype)

    return SMPLXModel(
        v_template=as_float(v_template),
        shapedirs=as_float(shapedirs_all[:, :, :num_betas]),
        exprdirs=as_float(shapedirs_all[:, :, shape_dim : shape_dim + num_expression]),
        posedirs=as_float(posedirs.reshape(num_vertices * 3, _tables.NUM_POSE_BASIS).T),
        J_regressor=as_float(j_regressor),
        weights=as_float(weights),
        faces=jnp.asarray(faces, dtype=jnp.int32),
        hand_components_left=as_float(comps_l),
        hand_components_right=as_float(comps_r),
        hand_mean_left=as_float(mean_l),
        hand_mean_right=as_float(mean_r),
        lmk_bary_coords=as_float(lmk_bary),
        lmk_vertex_ids=tuple((int(a), int(b), int(c)) for a, b, c in faces[lmk_faces_idx]),
        parents=parents,
        extra_vertex_ids=tuple(int(i) for i in extra),
        use_pca=bool(use_pca),
        flat_hand_mean=bool(flat_hand_mean),
        name=path.name,
        sha256=file_sha256(path),
        path=str(path.resolve()),
        gender=model_gender,
    )
