"""Accuracy metrics: analytic checks (known offsets, rigid copies, constant velocity) and the `eval` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from smplx_jax.evaluation import _metrics
from smplx_jax.evaluation import acceleration_error, evaluate, mpjpe, pa_mpjpe, procrustes_align, pve

EXACT = 1e-9  # float64 arithmetic on metre-scale values
NUM_JOINTS_OUT = 127


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _sequence(rng: np.random.Generator, frames: int = 6, joints: int = NUM_JOINTS_OUT) -> np.ndarray:
    return rng.normal(scale=0.3, size=(frames, joints, 3))


def test_known_offset_gives_known_mpjpe():
    rng = np.random.default_rng(0)
    gt = _sequence(rng)
    offset = np.array([0.03, -0.04, 0.0])  # |offset| = 0.05 m
    assert mpjpe(gt + offset, gt) == pytest.approx(0.05, abs=EXACT)
    assert pve(gt + offset, gt) == pytest.approx(0.05, abs=EXACT)


def test_rigid_scaled_copy_has_zero_pa_mpjpe_but_positive_mpjpe():
    rng = np.random.default_rng(1)
    gt = _sequence(rng)
    pred = np.stack([1.3 * frame @ _random_rotation(rng).T + rng.normal(size=3) for frame in gt])
    assert mpjpe(pred, gt) > 0.1
    assert pa_mpjpe(pred, gt) == pytest.approx(0.0, abs=1e-7)
    np.testing.assert_allclose(procrustes_align(pred, gt), gt, atol=1e-7)


def test_pa_mpjpe_does_not_use_reflections():
    rng = np.random.default_rng(2)
    gt = _sequence(rng, frames=2, joints=10)
    mirrored = gt * np.array([-1.0, 1.0, 1.0])
    # A mirror image cannot be rotated onto the original: the best rotation leaves a non-zero error.
    assert pa_mpjpe(mirrored, gt) > 0.01


def test_constant_velocity_has_zero_acceleration():
    rng = np.random.default_rng(3)
    start = _sequence(rng, frames=1)
    velocity = rng.normal(size=(1, NUM_JOINTS_OUT, 3))
    time = np.arange(10.0)[:, None, None]
    pred = start + velocity * time
    gt = np.zeros_like(pred) + start  # at rest: also zero acceleration
    assert acceleration_error(pred, gt) == pytest.approx(0.0, abs=EXACT)
    assert acceleration_error(pred, gt, fps=30.0) == pytest.approx(0.0, abs=1e-6)


def test_known_acceleration_in_both_units():
    time = np.arange(8.0)[:, None, None]
    acceleration = np.array([0.0, 0.0, 0.002])  # m per frame²
    pred = 0.5 * acceleration * time**2 * np.ones((1, 4, 1))
    gt = np.zeros_like(pred)
    assert acceleration_error(pred, gt) == pytest.approx(0.002, rel=1e-9)
    assert acceleration_error(pred, gt, fps=25.0) == pytest.approx(0.002 * 25.0**2, rel=1e-9)


def test_nan_points_are_ignored():
    rng = np.random.default_rng(4)
    gt = _sequence(rng)
    pred = gt + np.array([0.01, 0.0, 0.0])
    pred[0, 3] = np.nan
    gt[2, 5, 1] = np.nan
    assert mpjpe(pred, gt) == pytest.approx(0.01, abs=EXACT)
    assert pa_mpjpe(pred, gt) == pytest.approx(0.0, abs=1e-7)
    assert acceleration_error(pred, gt) == pytest.approx(0.0, abs=EXACT)


def test_all_nan_gives_nan_without_warning():
    gt = np.full((4, 5, 3), np.nan)
    assert np.isnan(mpjpe(gt, gt))
    assert np.isnan(pa_mpjpe(gt, gt))
    assert np.isnan(acceleration_error(gt, gt))
    assert np.isnan(acceleration_error(np.zeros((2, 5, 3)), np.zeros((2, 5, 3))))  # fewer than three frames


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match=r"ground truth has shape \(2, 4, 3\), prediction \(2, 5, 3\)"):
        mpjpe(np.zeros((2, 5, 3)), np.zeros((2, 4, 3)))
    with pytest.raises(ValueError, match=r"expected \(F, J, 3\)"):
        pa_mpjpe(np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="fps is -1"):
        acceleration_error(np.zeros((3, 2, 3)), np.zeros((3, 2, 3)), fps=-1)


def test_evaluate_groups_and_wrist_alignment():
    rng = np.random.default_rng(5)
    gt = _sequence(rng, frames=5)
    pred = gt.copy()
    shift = np.array([0.0, 0.02, 0.0])
    left = list(_metrics.JOINT_GROUPS["left_hand"])
    pred[:, left] += shift  # the whole left hand moved, wrist included
    face = list(_metrics.JOINT_GROUPS["face"])
    pred[:, face] += np.array([0.0, 0.0, 0.01])
    result = evaluate(pred, gt, fps=30.0)
    groups = result["groups"]
    assert set(groups) == {"body", "left_hand", "right_hand", "face"}
    assert groups["left_hand"]["joints"] == 21 and groups["face"]["joints"] == 51 and groups["body"]["joints"] == 55
    assert groups["left_hand"]["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)  # wrist alignment removes the shift
    assert groups["right_hand"]["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    assert groups["face"]["mpjpe_mm"] == pytest.approx(10.0, abs=1e-6)
    assert groups["face"]["pa_mpjpe_mm"] == pytest.approx(0.0, abs=1e-4)
    # body: 16 of the 55 joints (wrist 20, 25..39) moved by 20 mm
    assert groups["body"]["mpjpe_mm"] == pytest.approx(20.0 * 16 / 55, abs=1e-6)
    assert result["pve_mm"] is None
    assert "left_hand" in _metrics.format_table(result)


def test_evaluate_body_only_ground_truth_and_vertices():
    rng = np.random.default_rng(6)
    pred = _sequence(rng, frames=3)
    vertices = rng.normal(size=(3, 50, 3))
    result = evaluate(pred, pred[:, :55], fit_vertices=vertices + [0.0, 0.0, 0.004], gt_vertices=vertices)
    assert set(result["groups"]) == {"body"}
    assert result["pve_mm"] == pytest.approx(4.0, abs=1e-9)
    assert np.isnan(result["groups"]["body"]["accel_m_s2"])  # no fps given


def test_evaluate_errors():
    fit = np.zeros((4, NUM_JOINTS_OUT, 3))
    with pytest.raises(ValueError, match="the fit has 4 frames, the ground truth 3"):
        evaluate(fit, np.zeros((3, NUM_JOINTS_OUT, 3)))
    with pytest.raises(ValueError, match="J=17, expected 127"):
        evaluate(fit, np.zeros((4, 17, 3)))
    with pytest.raises(ValueError, match=r"fit joints have shape \(4, 55, 3\)"):
        evaluate(fit[:, :55], fit[:, :55])
    with pytest.raises(ValueError, match="vertices differ in shape"):
        evaluate(fit, fit, fit_vertices=np.zeros((4, 10, 3)), gt_vertices=np.zeros((4, 11, 3)))


# ---- the `smplx-jax eval` command --------------------------------------------------------------------------------


def _write_pair(tmp_path, frames_fit=4, frames_gt=4, gt_joints=NUM_JOINTS_OUT, vertices=False):
    rng = np.random.default_rng(7)
    joints = _sequence(rng, frames=max(frames_fit, frames_gt))
    fit_path, gt_path = tmp_path / "fit.npz", tmp_path / "gt.npz"
    fit = {"joints": joints[:frames_fit] + np.array([0.01, 0.0, 0.0]), "fps": np.array(30.0)}
    gt = {"joints": joints[:frames_gt, :gt_joints]}
    if vertices:
        verts = rng.normal(size=(max(frames_fit, frames_gt), 20, 3))
        fit["vertices"] = verts[:frames_fit] + np.array([0.0, 0.003, 0.0])
        gt["vertices"] = verts[:frames_gt]
    np.savez(fit_path, **fit)
    np.savez(gt_path, **gt)
    return fit_path, gt_path


def test_eval_command_prints_table_and_writes_json(tmp_path, capsys):
    from smplx_jax import cli

    fit_path, gt_path = _write_pair(tmp_path, vertices=True)
    out = tmp_path / "metrics.json"
    assert cli.main(["eval", "--fit", str(fit_path), "--gt", str(gt_path), "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "PA-MPJPE" in printed and "face" in printed and "PVE" in printed
    result = json.loads(out.read_text())
    assert result["groups"]["body"]["mpjpe_mm"] == pytest.approx(10.0, abs=1e-6)
    assert result["pve_mm"] == pytest.approx(3.0, abs=1e-6)
    assert result["fps"] == 30.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"frames_gt": 3}, "frame counts differ: the fit has 4 frames, the ground truth 3"),
        ({"gt_joints": 30}, "J=30, expected 127"),
    ],
)
def test_eval_command_reports_mismatches(tmp_path, capsys, kwargs, message):
    from smplx_jax import cli

    fit_path, gt_path = _write_pair(tmp_path, **kwargs)
    assert cli.main(["eval", "--fit", str(fit_path), "--gt", str(gt_path)]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1


def test_eval_command_missing_file_and_key(tmp_path, capsys):
    from smplx_jax import cli

    fit_path, _ = _write_pair(tmp_path)
    assert cli.main(["eval", "--fit", str(fit_path), "--gt", str(tmp_path / "nope.npz")]) == 2
    assert "nope.npz" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    np.savez(bad, positions=np.zeros((4, 127, 3)))
    assert cli.main(["eval", "--fit", str(fit_path), "--gt", str(bad)]) == 2
    assert "no 'joints' array" in capsys.readouterr().err


@pytest.mark.slow  # poses the model: JAX compiles the forward pass
def test_eval_command_poses_fit_parameters_for_pve(tmp_path, capsys):
    import jax
    import jax.numpy as jnp
    import synthetic_model

    import smplx_jax
    from smplx_jax import cli
    from smplx_jax.io import save_fit

    model_path = synthetic_model.write_synthetic_model(tmp_path / "SMPLX_SYNTH.npz")
    model = smplx_jax.load_model(model_path, dtype=jnp.float64)
    frames = 3
    zeros = smplx_jax.BodyParams.zeros(model, (frames,))
    params = {name: np.asarray(value) for name, value in zeros.as_dict().items()}
    params["betas"] = params["betas"][0]
    output = jax.vmap(smplx_jax.forward, in_axes=(None, 0))(model, zeros)
    save_fit(tmp_path / "fit.npz", params=params, joints=np.asarray(output.joints),
             reprojection_error_px=np.zeros((frames, 1)), camera_names=["c0"], fps=30.0,
             model_name=model.name, model_sha256=model.sha256)
    np.savez(tmp_path / "gt.npz", joints=np.asarray(output.joints),
             vertices=np.asarray(output.vertices) + np.array([0.005, 0.0, 0.0]))
    code = cli.main(["eval", "--fit", str(tmp_path / "fit.npz"), "--gt", str(tmp_path / "gt.npz"),
                     "--model", str(model_path), "--json", str(tmp_path / "m.json")])
    assert code == 0
    assert json.loads((tmp_path / "m.json").read_text())["pve_mm"] == pytest.approx(5.0, abs=1e-3)
    assert "PVE: 5.0 mm" in capsys.readouterr().out
