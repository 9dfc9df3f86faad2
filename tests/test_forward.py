"""The SMPL-X forward pass against an independent NumPy implementation, the reference ``smplx`` package (0.1.28, on
PyTorch), analytic properties, and JAX's transformations (jit, vmap, grad, jacfwd).

Compiling the forward pass for one batch shape costs seconds on a small CPU, so the tests share compiled functions
and always pass the model to jitted functions as an argument (closed over, its arrays become constants that XLA
spends long seconds folding):
``JIT_FORWARD`` on the default float64 model at the batch shapes ``()``, ``(1,)``, ``(3, 2)`` serves the reference,
analytic and keypoint tests; the reference-package tests run un-jitted at batch ``(2,)``, where JAX's per-operation
cache is shared by all model options.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import reference_numpy as ref
import smplx_jax
from fixtures_models import load, model_data, model_folder, npz_path, pkl_path, reference_model  # noqa: F401

TOL_M = {"float64": 1e-5, "float32": 1e-4}
"""Largest allowed position error (m) against an independent implementation, per dtype."""
TOL_ANALYTIC = 1e-9
"""Float64 result against a closed-form expectation, or two float64 evaluations of the same quantity (m)."""
TOL_REF_VS_PACKAGE = 1e-6
"""NumPy reference against the smplx package (float64; the package adds 1e-8 inside its Rodrigues norm) (m)."""
BATCH_SHAPES = [(), (1,), (3, 2)]
NUM_PCA = 6
JIT_FORWARD = jax.jit(smplx_jax.forward)


def to_params(params: dict[str, np.ndarray], dtype) -> smplx_jax.BodyParams:
    return smplx_jax.BodyParams(**{k: jnp.asarray(v, dtype=dtype) for k, v in params.items()})


def assert_close(actual, expected, tol: float, name: str) -> None:
    actual = np.asarray(actual, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    assert actual.shape == expected.shape, f"{name}: shape {actual.shape}, expected {expected.shape}"
    error = float(np.max(np.abs(actual - expected))) if actual.size else 0.0
    assert error <= tol, f"{name}: max |error| {error:.3g} > tolerance {tol:g}"


def hard_params(batch_shape, seed: int, hand_dim: int | None = None) -> dict[str, np.ndarray]:
    """Random parameters with large angles, plus joints turned by exactly pi and one left at exactly zero."""
    params = ref.random_params(np.random.default_rng(seed), batch_shape, hand_dim=hand_dim)
    params["body_pose"][..., 0, :] = (np.pi, 0.0, 0.0)  # left hip: exactly pi
    params["body_pose"][..., 5, :] = (0.0, 0.0, 0.0)  # spine2: exactly zero
    params["jaw_pose"][...] = (0.0, -np.pi, 0.0)
    return params


def rest_pose_params(batch_shape, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Random shape, expression and translation; every joint at exactly zero rotation on a model with the hand mean
    (the hand poses cancel the file's hand mean exactly)."""
    data = model_data()
    params = ref.zero_params(batch_shape)
    for key in ("betas", "expression", "transl"):
        params[key] = rng.normal(size=params[key].shape)
    params["left_hand_pose"][...] = -data["hands_meanl"].reshape(15, 3)
    params["right_hand_pose"][...] = -data["hands_meanr"].reshape(15, 3)
    return params


def shaped_template(params: dict[str, np.ndarray]) -> np.ndarray:
    """v_shaped[..., v, c] = T[v, c] + S[v, c, :10] β + S[v, c, 10:20] ψ (the 20-component layout), from the file."""
    data = model_data()
    return (
        data["v_template"]
        + np.einsum("vck,...k->...vc", data["shapedirs"][:, :, :10], params["betas"])
        + np.einsum("vck,...k->...vc", data["shapedirs"][:, :, 10:20], params["expression"])
    )


@pytest.mark.parametrize("batch_shape", BATCH_SHAPES, ids=str)
def test_forward_matches_numpy_reference_float64(npz_path, batch_shape):
    model = load(npz_path, "float64")
    params = hard_params(batch_shape, seed=len(batch_shape))
    expected = ref.forward(reference_model(), params, batch_shape)
    out = JIT_FORWARD(model, to_params(params, jnp.float64))
    for field in ("vertices", "joints", "rest_joints", "transforms"):
        assert getattr(out, field).dtype == jnp.float64, f"{field}: dtype {getattr(out, field).dtype}"
        assert_close(getattr(out, field), expected[field], TOL_M["float64"], field)


def test_forward_matches_numpy_reference_float32(npz_path):
    model = load(npz_path, "float32")
    params = hard_params((3, 2), seed=20)
    expected = ref.forward(reference_model(), params, (3, 2))
    out = JIT_FORWARD(model, to_params(params, jnp.float32))
    for field in ("vertices", "joints", "rest_joints", "transforms"):
        assert getattr(out, field).dtype == jnp.float32, f"{field}: dtype {getattr(out, field).dtype}"
        assert_close(getattr(out, field), expected[field], TOL_M["float32"], field)


def test_reference_matches_smplx_package(npz_path):
    """The oracle itself: the NumPy reference against the reference smplx package (PCA hands with the hand mean)."""
    torch = pytest.importorskip("torch")
    smplx = pytest.importorskip("smplx")
    params = hard_params((2,), seed=3, hand_dim=NUM_PCA)
    expected = ref.forward(reference_model(use_pca=True, num_pca_comps=NUM_PCA), params, (2,))
    body = smplx.SMPLX(
        model_path=str(npz_path), num_betas=10, num_expression_coeffs=10, use_pca=True, num_pca_comps=NUM_PCA,
        flat_hand_mean=False, ext="npz", batch_size=2, dtype=torch.float64,
    )  # fmt: skip
    with torch.no_grad():
        out = body(**{k: torch.tensor(v.reshape(2, -1)) for k, v in params.items()})
    assert_close(out.vertices.numpy(), expected["vertices"], TOL_REF_VS_PACKAGE, "vertices")
    assert_close(out.joints.numpy(), expected["joints"], TOL_REF_VS_PACKAGE, "joints")


PACKAGE_CASES = [
    ("npz", False, False), ("npz", False, True), ("npz", True, False), ("npz", True, True),
    ("pkl", False, False), ("pkl", True, True),
]  # fmt: skip
"""(file, use_pca, flat_hand_mean): every option pair on the .npz, both extremes on the .pkl (whose arrays
test_model_loading shows equal to the .npz's)."""


@pytest.mark.parametrize(("ext", "use_pca", "flat_hand_mean"), PACKAGE_CASES, ids=lambda v: str(v))
def test_forward_matches_smplx_package(npz_path, pkl_path, ext, use_pca, flat_hand_mean):
    torch = pytest.importorskip("torch")
    smplx = pytest.importorskip("smplx")
    path = npz_path if ext == "npz" else pkl_path
    options = dict(use_pca=use_pca, num_pca_comps=NUM_PCA, flat_hand_mean=flat_hand_mean)
    model = load(path, "float64", **options)
    params = hard_params((2,), seed=4, hand_dim=NUM_PCA if use_pca else None)
    body = smplx.SMPLX(
        model_path=str(path), num_betas=10, num_expression_coeffs=10, ext=ext, batch_size=2, dtype=torch.float64,
        **options,
    )
    with torch.no_grad():
        expected = body(**{k: torch.tensor(v.reshape(2, -1)) for k, v in params.items()})
    out = smplx_jax.forward(model, to_params(params, jnp.float64))  # un-jitted: see the module docstring
    assert_close(out.vertices, expected.vertices.numpy(), TOL_M["float64"], "vertices")
    assert_close(out.joints, expected.joints.numpy(), TOL_M["float64"], "joints")


@pytest.mark.parametrize("batch_shape", BATCH_SHAPES, ids=str)
def test_zero_pose_is_shaped_template(npz_path, batch_shape):
    data = model_data()
    model = load(npz_path, "float64")
    params = rest_pose_params(batch_shape, np.random.default_rng(5))
    out = JIT_FORWARD(model, to_params(params, jnp.float64))
    shaped = shaped_template(params)
    transl = params["transl"][..., None, :]
    assert_close(out.vertices, shaped + transl, TOL_ANALYTIC, "vertices")
    rest = np.einsum("jv,...vc->...jc", data["J_regressor"], shaped)  # J = 𝒥 v_shaped
    assert_close(out.rest_joints, rest, TOL_ANALYTIC, "rest_joints")
    assert_close(out.joints[..., :55, :], rest + transl, TOL_ANALYTIC, "joints[:55]")
    assert_close(out.transforms, np.broadcast_to(np.eye(4), (*batch_shape, 55, 4, 4)), TOL_ANALYTIC, "transforms")


@pytest.mark.parametrize("batch_shape", BATCH_SHAPES, ids=str)
def test_global_rotation_rotates_about_pelvis(npz_path, batch_shape):
    """Only global_orient set (angles up to exactly pi): every vertex is rotated about the pelvis, then translated."""
    data = model_data()
    model = load(npz_path, "float64")
    rng = np.random.default_rng(6)
    params = rest_pose_params(batch_shape, rng)
    axis = rng.normal(size=(*batch_shape, 3))
    angle = np.linspace(0.3, np.pi, max(1, int(np.prod(batch_shape, dtype=np.int64)))).reshape(batch_shape)
    params["global_orient"] = angle[..., None] * axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    out = JIT_FORWARD(model, to_params(params, jnp.float64))
    shaped = shaped_template(params)
    pelvis = np.einsum("v,...vc->...c", data["J_regressor"][0], shaped)[..., None, :]
    rotation = Rotation.from_rotvec(params["global_orient"].reshape(-1, 3)).as_matrix().reshape(*batch_shape, 3, 3)
    expected = np.einsum("...ab,...vb->...va", rotation, shaped - pelvis) + pelvis + params["transl"][..., None, :]
    assert_close(out.vertices, expected, TOL_ANALYTIC, "vertices")


@pytest.mark.parametrize("ext", ["npz", "pkl"])
def test_skinning_weights_sum_to_one(npz_path, pkl_path, ext):
    """The loaded weights are non-negative and sum to one per vertex (the forward-pass consequence, a pure pelvis
    rotation moving the mesh rigidly, is test_global_rotation_rotates_about_pelvis)."""
    model = load(npz_path if ext == "npz" else pkl_path, "float64")
    weights = np.asarray(model.weights)
    assert weights.shape == (10475, 55)
    assert weights.min() >= 0.0, "weights: negative entries"
    assert_close(weights.sum(axis=-1), np.ones(10475), 1e-12, "weights.sum(-1)")


def test_vmap_and_jit_match_batched_call(npz_path):
    model = load(npz_path, "float64")
    params = to_params(hard_params((3, 2), seed=0), jnp.float64)  # the same parameters as the reference test
    batched = JIT_FORWARD(model, params)
    mapped = jax.jit(jax.vmap(smplx_jax.forward, in_axes=(None, 0)))(model, params)
    assert_close(mapped.vertices, batched.vertices, TOL_ANALYTIC, "vertices")
    assert_close(mapped.joints, batched.joints, TOL_ANALYTIC, "joints")


def everything_at_pi(batch_shape=()) -> dict[str, np.ndarray]:
    """Every rotation parameter at exactly pi, about x, y, z in turn."""
    params = ref.zero_params(batch_shape)
    axes = np.eye(3)
    for key in ref.PARAM_SHAPES:
        if key != "transl":
            count = int(np.prod(params[key].shape[:-1], dtype=np.int64))
            params[key] = (np.pi * axes[np.arange(count) % 3]).reshape(params[key].shape)
    return params


def test_gradients_finite_at_zero_and_pi(npz_path):
    """float32 (the default dtype): frame 0 has every rotation at exactly zero, frame 1 every rotation at pi."""
    model = load(npz_path, "float32", flat_hand_mean=True)
    frames = [ref.zero_params(()), everything_at_pi()]
    params = to_params({k: np.stack([f[k] for f in frames]) for k in frames[0]}, jnp.float32)

    def loss(p, model):  # frames are independent, so each frame's gradient is that of its own term
        out = smplx_jax.forward(model, p)
        return jnp.sum(out.vertices**2) + jnp.sum(out.joints**2)

    grads = jax.jit(jax.grad(loss))(params, model)  # the model as an argument: closed over, XLA constant-folds it
    for name, value in grads.as_dict().items():
        for frame, kind in enumerate(("zero", "pi")):
            assert np.all(np.isfinite(np.asarray(value)[frame])), f"d loss / d {name} is not finite at the {kind} pose"
    for frame, kind in enumerate(("zero", "pi")):
        assert np.any(np.asarray(grads.global_orient)[frame] != 0.0), f"d loss / d global_orient is 0 ({kind})"


FIELD_ORDER = ("betas", "expression", "global_orient", "transl", "body_pose", "jaw_pose", "leye_pose", "reye_pose",
               "left_hand_pose", "right_hand_pose")  # fmt: skip
FD_COORDINATES = {
    "betas": [0, 9], "expression": [3], "global_orient": [0, 1, 2], "transl": [2],
    "body_pose": [0, 1, 2, 10, 20, 47], "jaw_pose": [1], "left_hand_pose": [0, 44], "right_hand_pose": [20],
}  # fmt: skip
"""Parameters differentiated (flat index within each field): body_pose 0..2 is the left hip, at exactly pi in the
random pose; 47 a wrist; the hands' first and last finger joints."""
FD_VERTICES = np.array([0, 1234, 5361, 9120, 10474])
"""Vertices (besides the 127 joints) whose Jacobian is checked."""
FD_STEP = 1e-6
FD_TOL = 1e-6
"""Central differences with step 1e-6 in float64: truncation ~1e-12, rounding ~1e-10 (m per unit)."""


def test_jacfwd_matches_finite_differences(npz_path):
    """d(joints, 5 vertices) / d(19 parameters) at the zero pose and at a random pose with joints at exactly pi."""
    model = load(npz_path, "float64")
    shapes = {k: v.shape for k, v in ref.zero_params(()).items()}
    offsets = np.cumsum([0] + [int(np.prod(shapes[k], dtype=np.int64)) for k in FIELD_ORDER])
    chosen = np.concatenate([offsets[FIELD_ORDER.index(k)] + np.asarray(i) for k, i in FD_COORDINATES.items()])

    def flatten(params):
        return np.concatenate([params[k].reshape(-1) for k in FIELD_ORDER])

    def positions(sub, full, model):
        x = full.at[..., chosen].set(sub)
        parts = jnp.split(x, offsets[1:-1], axis=-1)
        batch = x.shape[:-1]
        out = smplx_jax.forward(
            model, smplx_jax.BodyParams(**{k: p.reshape(*batch, *shapes[k]) for k, p in zip(FIELD_ORDER, parts)})
        )
        return jnp.concatenate([out.joints, out.vertices[..., FD_VERTICES, :]], axis=-2)

    jacobian = jax.jit(jax.jacfwd(positions))
    evaluate = jax.jit(positions)
    for kind, params in (("zero", ref.zero_params(())), ("random_with_pi", hard_params((), seed=9))):
        x0 = flatten(params)
        jac = np.asarray(jacobian(jnp.asarray(x0[chosen]), jnp.asarray(x0), model))  # (K, 3, D)
        # Central differences, all chosen coordinates at once as one batch of 2 D perturbed parameter vectors.
        steps = FD_STEP * np.eye(chosen.size)
        subs = np.concatenate([x0[chosen] + steps, x0[chosen] - steps])
        fulls = np.broadcast_to(x0, (subs.shape[0], x0.size))
        evaluated = np.asarray(evaluate(jnp.asarray(subs), jnp.asarray(fulls), model))
        numeric = np.moveaxis((evaluated[: chosen.size] - evaluated[chosen.size :]) / (2 * FD_STEP), 0, -1)
        assert_close(jac, numeric, FD_TOL, f"jacfwd at the {kind} pose")


@pytest.mark.parametrize("use_pca", [False, True], ids=["axis_angle_hands", "pca_hands"])
@pytest.mark.parametrize("batch_shape", BATCH_SHAPES, ids=str)
def test_body_params_zeros_shapes(npz_path, batch_shape, use_pca):
    model = load(npz_path, "float32", use_pca=use_pca, num_pca_comps=NUM_PCA)
    params = smplx_jax.BodyParams.zeros(model, batch_shape)
    hand = (NUM_PCA,) if use_pca else (15, 3)
    expected = {
        "betas": (10,), "expression": (10,), "global_orient": (3,), "transl": (3,), "body_pose": (21, 3),
        "jaw_pose": (3,), "leye_pose": (3,), "reye_pose": (3,), "left_hand_pose": hand, "right_hand_pose": hand,
    }  # fmt: skip
    for name, tail in expected.items():
        value = getattr(params, name)
        assert value.shape == (*batch_shape, *tail), f"{name}: shape {value.shape}, expected {(*batch_shape, *tail)}"
        assert value.dtype == jnp.float32, f"{name}: dtype {value.dtype}"
        assert not np.any(np.asarray(value)), f"{name}: not all zero"


KEYPOINT_VERTICES = (0, 17, 5361, 9120, 10474, 17)
"""Vertices asked of the keypoints-only pass: both ends, an extra-joint vertex, and a repeat."""


@pytest.mark.parametrize("batch_shape", BATCH_SHAPES, ids=str)
def test_keypoints_only_matches_full_forward(npz_path, batch_shape):
    """The solver form of the keypoints-only pass: select_points once, then pose_points under jit."""
    model = load(npz_path, "float64")
    params = to_params(hard_params(batch_shape, seed=len(batch_shape)), jnp.float64)
    full = JIT_FORWARD(model, params)
    posed = jax.jit(smplx_jax.pose_points)(smplx_jax.select_points(model, KEYPOINT_VERTICES), params)
    assert posed.points.shape == (*batch_shape, len(KEYPOINT_VERTICES), 3)
    assert_close(posed.joints, full.joints, TOL_ANALYTIC, "joints")
    assert_close(posed.points, full.vertices[..., np.array(KEYPOINT_VERTICES), :], TOL_ANALYTIC, "points")


def test_forward_keypoints_matches_full_forward(npz_path):
    """forward_keypoints itself (un-jitted, batch (2,) as the reference-package tests), and with no vertices."""
    model = load(npz_path, "float64")
    params = to_params(hard_params((2,), seed=4), jnp.float64)
    full = smplx_jax.forward(model, params)
    keypoints = smplx_jax.forward_keypoints(model, params, KEYPOINT_VERTICES)
    assert_close(keypoints.joints, full.joints, TOL_ANALYTIC, "joints")
    assert_close(keypoints.points, full.vertices[..., np.array(KEYPOINT_VERTICES), :], TOL_ANALYTIC, "points")
    empty = smplx_jax.forward_keypoints(model, params, ())
    assert empty.points.shape == (2, 0, 3)
    assert_close(empty.joints, full.joints, TOL_ANALYTIC, "joints without vertices")


def test_forward_keypoints_under_jit_with_model_argument(npz_path):
    """The model is a pytree: jit(forward_keypoints)(model, params, ids) must trace with the model's arrays abstract."""
    model = load(npz_path, "float64")
    params = to_params(hard_params((), seed=0), jnp.float64)
    keypoints = jax.jit(smplx_jax.forward_keypoints, static_argnums=2)(model, params, KEYPOINT_VERTICES)
    full = JIT_FORWARD(model, params)
    assert_close(keypoints.joints, full.joints, TOL_ANALYTIC, "joints")
    assert_close(keypoints.points, full.vertices[np.array(KEYPOINT_VERTICES)], TOL_ANALYTIC, "points")


def test_keypoints_only_float32(npz_path):
    model = load(npz_path, "float32")
    raw = hard_params((3, 2), seed=20)  # the float32 reference test's parameters
    expected = ref.forward(reference_model(), raw, (3, 2))
    points_model = smplx_jax.select_points(model, KEYPOINT_VERTICES)
    keypoints = jax.jit(smplx_jax.pose_points)(points_model, to_params(raw, jnp.float32))
    assert_close(keypoints.joints, expected["joints"], TOL_M["float32"], "joints")
    chosen = expected["vertices"][..., np.array(KEYPOINT_VERTICES), :]
    assert_close(keypoints.points, chosen, TOL_M["float32"], "points")
