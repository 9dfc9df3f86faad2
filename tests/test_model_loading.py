"""Loading official-layout SMPL-X files (.npz and .pkl): the arrays the model holds, its options, and the errors
for bad files and bad requests."""

from __future__ import annotations

import hashlib
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference_numpy as ref
import smplx_jax
import synthetic_model
from fixtures_models import load, model_data, model_folder, npz400_path, npz_path, pkl_path  # noqa: F401


def _posedirs_as_file(posedirs: np.ndarray) -> np.ndarray:
    """The model's pose blend shapes in the file's (V, 3, 486) layout, whether it keeps that or smplx's (486, 3 V)."""
    posedirs = np.asarray(posedirs)
    if posedirs.shape == (486, 10475 * 3):
        return posedirs.T.reshape(10475, 3, 486)
    return posedirs


def _all_of(*parts: str) -> str:
    """A regex matching a message that contains every one of ``parts`` (literally, in any order)."""
    return "(?s)" + "".join(f"(?=.*{re.escape(p)})" for p in parts)


@pytest.mark.parametrize("ext", ["npz", "pkl"])
def test_loads_official_arrays(npz_path, pkl_path, ext):
    path = npz_path if ext == "npz" else pkl_path
    data = model_data()
    model = load(path, "float64")
    expected = {
        "v_template": data["v_template"],
        "shapedirs": data["shapedirs"][:, :, :10],
        "exprdirs": data["shapedirs"][:, :, 10:20],
        "J_regressor": data["J_regressor"],
        "weights": data["weights"],
        "hand_mean_left": data["hands_meanl"],
        "hand_mean_right": data["hands_meanr"],
        "lmk_bary_coords": data["lmk_bary_coords"],
    }
    for name, value in expected.items():
        np.testing.assert_array_equal(np.asarray(getattr(model, name)), value, err_msg=name)
    np.testing.assert_array_equal(_posedirs_as_file(model.posedirs), data["posedirs"], err_msg="posedirs")
    np.testing.assert_array_equal(np.asarray(model.faces), data["f"], err_msg="faces")
    if hasattr(model, "lmk_faces_idx"):
        np.testing.assert_array_equal(np.asarray(model.lmk_faces_idx), data["lmk_faces_idx"])
    else:  # the landmark triangles' vertices
        np.testing.assert_array_equal(np.asarray(model.lmk_vertex_ids), data["f"][data["lmk_faces_idx"]])
    assert model.parents == synthetic_model.SMPLX_PARENTS
    assert model.extra_vertex_ids == ref.SMPLX_EXTRA_VERTEX_IDS
    assert model.name == path.name
    assert model.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert (model.num_vertices, model.num_betas, model.num_expression) == (10475, 10, 10)


def test_npz_and_pkl_give_the_same_model(npz_path, pkl_path):
    from_npz = jax.tree_util.tree_leaves(load(npz_path, "float64"))
    from_pkl = jax.tree_util.tree_leaves(load(pkl_path, "float64"))
    assert len(from_npz) == len(from_pkl)
    for a, b in zip(from_npz, from_pkl):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_default_dtype_is_float32(npz_path):
    model = load(npz_path, "float32")
    floats = [leaf for leaf in jax.tree_util.tree_leaves(model) if jnp.issubdtype(leaf.dtype, jnp.floating)]
    assert floats and all(leaf.dtype == jnp.float32 for leaf in floats)
    assert smplx_jax.load_model(npz_path).v_template.dtype == jnp.float32


@pytest.mark.parametrize("use_pca", [False, True], ids=["axis_angle_hands", "pca_hands"])
@pytest.mark.parametrize("flat_hand_mean", [False, True], ids=["hand_mean", "flat_hand_mean"])
def test_hand_options(npz_path, use_pca, flat_hand_mean):
    data = model_data()
    model = load(npz_path, "float64", use_pca=use_pca, num_pca_comps=7, flat_hand_mean=flat_hand_mean)
    for side, suffix in (("left", "l"), ("right", "r")):
        components = np.asarray(getattr(model, f"hand_components_{side}"))
        expected = data[f"hands_components{suffix}"][:7] if use_pca else np.eye(45)
        np.testing.assert_array_equal(components, expected, err_msg=f"hand_components_{side}")
        mean = np.zeros(45) if flat_hand_mean else data[f"hands_mean{suffix}"]
        np.testing.assert_array_equal(np.asarray(getattr(model, f"hand_mean_{side}")), mean, err_msg=side)
    assert (model.use_pca, model.flat_hand_mean) == (use_pca, flat_hand_mean)


def test_400_component_file(npz400_path):
    """The current layout: 300 shape then 100 expression components; all of them may be asked for, no more."""
    data = model_data(400)
    model = smplx_jax.load_model(npz400_path, num_betas=300, num_expression=100, dtype=jnp.float64)
    np.testing.assert_array_equal(np.asarray(model.shapedirs), data["shapedirs"][:, :, :300])
    np.testing.assert_array_equal(np.asarray(model.exprdirs), data["shapedirs"][:, :, 300:])
    small = smplx_jax.load_model(npz400_path, num_betas=16, num_expression=12, dtype=jnp.float64)
    np.testing.assert_array_equal(np.asarray(small.shapedirs), data["shapedirs"][:, :, :16])
    np.testing.assert_array_equal(np.asarray(small.exprdirs), data["shapedirs"][:, :, 300:312])
    with pytest.raises(ValueError, match=_all_of(npz400_path.name, "num_betas", "301", "300")):
        smplx_jax.load_model(npz400_path, num_betas=301)
    with pytest.raises(ValueError, match=_all_of(npz400_path.name, "num_expression", "101", "100")):
        smplx_jax.load_model(npz400_path, num_expression=101)


@pytest.mark.parametrize(("option", "value"), [("num_betas", 11), ("num_expression", 11)])
def test_more_components_than_the_file_has(npz_path, option, value):
    with pytest.raises(ValueError, match=_all_of(npz_path.name, option, str(value), "10")):
        smplx_jax.load_model(npz_path, **{option: value})


@pytest.fixture(scope="module")
def broken_folder(tmp_path_factory):
    return tmp_path_factory.mktemp("broken_models")


@pytest.mark.parametrize("ext", ["npz", "pkl"])
@pytest.mark.parametrize("key", ["v_template", "J_regressor", "lmk_bary_coords"])
def test_missing_key(broken_folder, ext, key):
    data = {k: v for k, v in model_data().items() if k != key}
    writer = synthetic_model.write_npz if ext == "npz" else synthetic_model.write_pkl
    path = writer(broken_folder / f"no_{key}.{ext}", data)
    with pytest.raises(ValueError, match=_all_of(path.name, key, "missing")):
        smplx_jax.load_model(path)


@pytest.mark.parametrize(
    ("key", "shape", "expected"),
    [
        ("weights", (10475, 54), "(10475, 55)"),
        ("posedirs", (10475, 3, 485), "486"),
        ("hands_componentsl", (45, 44), "(45, 45)"),
        ("lmk_bary_coords", (50, 3), "(51, 3)"),
    ],
)
def test_wrong_shape(broken_folder, key, shape, expected):
    data = dict(model_data())
    data[key] = np.zeros(shape)
    path = synthetic_model.write_npz(broken_folder / f"bad_{key}.npz", data)
    with pytest.raises(ValueError, match=_all_of(path.name, key, str(shape), expected)):
        smplx_jax.load_model(path)


def test_shapedirs_of_unknown_layout(broken_folder):
    data = dict(model_data())
    data["shapedirs"] = data["shapedirs"][:, :, :7]
    path = synthetic_model.write_npz(broken_folder / "shapedirs7.npz", data)
    with pytest.raises(ValueError, match=_all_of(path.name, "shapedirs", "7")):
        smplx_jax.load_model(path)


def test_unknown_extension(broken_folder):
    path = broken_folder / "SMPLX_NEUTRAL.obj"
    path.write_bytes(b"v 0 0 0\n")
    with pytest.raises(ValueError, match=_all_of(path.name, ".obj")):
        smplx_jax.load_model(path)


def test_not_a_model_file(broken_folder):
    path = broken_folder / "garbage.npz"
    path.write_bytes(b"this is not a zip archive")
    with pytest.raises(ValueError, match=_all_of(path.name)):
        smplx_jax.load_model(path)


def test_nonexistent_file(tmp_path):
    path = tmp_path / "nowhere" / "SMPLX_NEUTRAL.npz"
    with pytest.raises(FileNotFoundError, match=_all_of(str(path))):
        smplx_jax.load_model(path)
