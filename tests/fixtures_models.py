"""Session-wide synthetic SMPL-X files and loaded models for the forward-pass tests.

Import the fixtures into a test module (``from fixtures_models import npz_path  # noqa: F401``). Files are written
once per session into one temporary folder; the module-level caches keep two test modules that import the same
fixture from writing or loading twice.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import pytest

import reference_numpy
import synthetic_model

SEED = 0
_FILES: dict[tuple[str, int], Path] = {}


@functools.cache
def model_data(num_components: int = 20) -> dict[str, Any]:
    """The synthetic model's contents (official keys), generated once per component count."""
    return synthetic_model.make_model_data(num_components, seed=SEED)


def model_file(folder: Path, suffix: str, num_components: int = 20) -> Path:
    """The synthetic model written as ``suffix`` (".npz" or ".pkl") into ``folder``, once per session."""
    key = (suffix, num_components)
    if key not in _FILES:
        path = folder / f"SMPLX_SYNTH{num_components}{suffix}"
        writer = synthetic_model.write_pkl if suffix == ".pkl" else synthetic_model.write_npz
        _FILES[key] = writer(path, model_data(num_components))
    return _FILES[key]


@functools.cache
def load(path: Path, dtype_name: str = "float64", **options: Any):
    """``smplx_jax.load_model(path, dtype=..., **options)``, cached per (file, dtype, options)."""
    import jax.numpy as jnp

    import smplx_jax

    return smplx_jax.load_model(path, dtype=getattr(jnp, dtype_name), **options)


@functools.cache
def reference_model(num_components: int = 20, **options: Any) -> reference_numpy.ReferenceModel:
    """The NumPy reference model for these options (same contents as every synthetic file)."""
    return reference_numpy.make_reference_model(model_data(num_components), **options)


@pytest.fixture(scope="session")
def model_folder(tmp_path_factory) -> Path:
    if _FILES:
        return next(iter(_FILES.values())).parent
    return tmp_path_factory.mktemp("smplx_models")


@pytest.fixture(scope="session")
def npz_path(model_folder) -> Path:
    """Synthetic SMPL-X ``.npz``: 10 + 10 shape/expression components."""
    return model_file(model_folder, ".npz")


@pytest.fixture(scope="session")
def pkl_path(model_folder) -> Path:
    """The same model as ``npz_path`` in the ``.pkl`` layout (sparse J_regressor, uint32 faces)."""
    return model_file(model_folder, ".pkl")


@pytest.fixture(scope="session")
def npz400_path(model_folder) -> Path:
    """Synthetic SMPL-X ``.npz`` with the current 400 components (300 shape + 100 expression)."""
    return model_file(model_folder, ".npz", 400)
