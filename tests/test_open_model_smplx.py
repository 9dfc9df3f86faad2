"""The bundled open model (each of its three sexes) in the reference `smplx` package (0.1.28, torch CPU), with the
recipe of docs/open_model.md: its 32 shape and 10 expression columns where smplx reads them (shape 0..299, expression
300..399), and smplx's vertex-joint selector given the file's own `extra_vertex_ids`. Vertices and all 127 joints must match our forward
pass for random shape, expression and pose (smplx is the independent implementation)."""

import jax.numpy as jnp
import numpy as np
import pytest

import smplx_jax
from smplx_jax.model import bundled_model_path

torch = pytest.importorskip("torch")
smplx = pytest.importorskip("smplx")

TOL_M = 1e-6  # float64 on both sides
NUM_BETAS = 32
NUM_EXPRESSION = 10
BATCH = 3


def smplx_body(gender: str = "neutral", **options):
    """The recipe: smplx.SMPLX on the bundled file, then its vertex joints picked by the file's own vertex ids."""
    from smplx.vertex_joint_selector import VertexJointSelector

    path = bundled_model_path(gender)
    body = smplx.SMPLX(str(path), num_betas=NUM_BETAS, num_expression_coeffs=NUM_EXPRESSION, use_pca=False,
                       flat_hand_mean=False, batch_size=BATCH, dtype=torch.float64, gender=gender, **options)
    with np.load(path) as f:
        vertex_ids = dict(zip(f["extra_vertex_names"].tolist(), f["extra_vertex_ids"].tolist()))
    body.vertex_joint_selector = VertexJointSelector(vertex_ids=vertex_ids)
    return body


def random_params(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    shapes = {"betas": (BATCH, NUM_BETAS), "expression": (BATCH, NUM_EXPRESSION), "global_orient": (BATCH, 3),
              "transl": (BATCH, 3), "body_pose": (BATCH, 21, 3), "jaw_pose": (BATCH, 3), "leye_pose": (BATCH, 3),
              "reye_pose": (BATCH, 3), "left_hand_pose": (BATCH, 15, 3), "right_hand_pose": (BATCH, 15, 3)}
    params = {name: rng.normal(0, 0.4, shape) for name, shape in shapes.items()}
    params["betas"] *= 4  # +-2 standard deviations and more
    params["expression"] *= 4
    return params


def load_ours(gender: str = "neutral"):
    return smplx_jax.load_model(gender=gender, num_betas=NUM_BETAS, num_expression=NUM_EXPRESSION, dtype=jnp.float64)


@pytest.fixture(scope="module")
def ours():
    return load_ours()


@pytest.mark.parametrize("gender", ["neutral", "male", "female"])
def test_bundled_model_matches_smplx_package(gender):
    ours = load_ours(gender)
    body = smplx_body(gender)
    assert body.num_betas == NUM_BETAS and body.num_expression_coeffs == NUM_EXPRESSION
    params = random_params(7)
    with torch.no_grad():
        expected = body(**{name: torch.tensor(value.reshape(BATCH, -1)) for name, value in params.items()})
    out = smplx_jax.forward(ours, smplx_jax.BodyParams(**{k: jnp.asarray(v) for k, v in params.items()}))
    assert expected.joints.shape == (BATCH, 127, 3)
    for name, actual, reference in (("vertices", out.vertices, expected.vertices), ("joints", out.joints,
                                                                                      expected.joints)):
        error = float(np.max(np.abs(np.asarray(actual) - reference.numpy())))
        assert error <= TOL_M, f"{name}: max |error| {error:.3g} m > {TOL_M} m"


def test_expression_is_read_from_the_expression_columns(ours):
    """expression[0] = 1 moves smplx's vertices exactly as ours (the issue: 13.5 mm off when read from column 10)."""
    body = smplx_body()
    expression = np.zeros((BATCH, NUM_EXPRESSION))
    expression[:, 0] = 1.0
    with torch.no_grad():
        moved = body(expression=torch.tensor(expression)).vertices.numpy() - body().vertices.numpy()
    expected = np.asarray(ours.exprdirs[:, :, 0])
    assert np.abs(expected).max() > 1e-3  # the first expression component does move the face
    np.testing.assert_allclose(moved, np.broadcast_to(expected, moved.shape), atol=TOL_M)


def test_without_the_vertex_ids_smplx_picks_smplx_vertices():
    """The limitation the recipe removes: smplx.SMPLX hard-codes SMPL-X's vertex ids for the 21 vertex joints (and
    refuses a `vertex_ids` argument), so on this mesh they land elsewhere."""
    path = bundled_model_path()
    with pytest.raises(TypeError, match="vertex_ids"):
        smplx.SMPLX(str(path), vertex_ids={}, num_betas=NUM_BETAS)
    plain = smplx.SMPLX(str(path), num_betas=NUM_BETAS, num_expression_coeffs=NUM_EXPRESSION, use_pca=False,
                        batch_size=BATCH, dtype=torch.float64)
    with torch.no_grad():
        wrong = plain().joints.numpy()[:, 55:76]
        right = smplx_body()().joints.numpy()[:, 55:76]
    assert np.linalg.norm(wrong - right, axis=-1).max() > 0.1
