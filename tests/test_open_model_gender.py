"""The bundled model's three sexes (open_smplx.npz neutral, open_smplx_male.npz, open_smplx_female.npz), how a model's
gender is chosen and read, and how it travels: fit.npz, amass.npz, the GLB, `--gender` on the command line.

Reference values are properties a reader can check without the build script: the shared arrays are equal, the mean
shapes differ as men and women differ on average (stature, shoulder to hip width), the recorded gender is the one
written.
"""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

import smplx_jax
import synthetic_model
from smplx_jax.io import load_fit, save_amass, save_fit
from smplx_jax.model import GENDERS, bundled_model_path, tables
from test_cli_fit import run_cli

SEXES = ("male", "female")
SHARED = ("f", "weights", "kintree_table", "posedirs", "hands_componentsl", "hands_componentsr", "hands_meanl",
          "hands_meanr", "lmk_faces_idx", "lmk_bary_coords", "dynamic_lmk_faces_idx", "dynamic_lmk_bary_coords",
          "extra_vertex_ids", "extra_vertex_names", "shape_space_dim", "num_shape_components",
          "num_expression_components")
"""Arrays every variant has the same: mesh, skinning, kinematic tree, hands, landmarks, the layout counts."""
MIN_TEMPLATE_DIFFERENCE_M = 0.02  # the mean shapes of the two sexes differ by more than this somewhere
MIN_STATURE_GAP_M = 0.05  # men's mean stature above women's (WHO: about 0.13 m for adults; children pull it down)
HIP_SLAB_M = 0.01  # vertices within this height of the hip joints make the hip slice
NUM_FRAMES = 2
J = tables.JOINT_INDEX


@pytest.fixture(scope="module")
def files() -> dict[str, dict]:
    out = {}
    for gender in GENDERS:
        with np.load(bundled_model_path(gender)) as f:
            out[gender] = {key: f[key] for key in f.files}
    return out


def expression_columns(model: dict) -> np.ndarray:
    start = int(model["shape_space_dim"])
    return model["shapedirs"][:, :, start:start + int(model["num_expression_components"])]


def shape_columns(model: dict) -> np.ndarray:
    return model["shapedirs"][:, :, :int(model["num_shape_components"])].astype(np.float64)


@pytest.mark.parametrize("sex", SEXES)
def test_variants_share_mesh_skeleton_and_map(files, sex):
    neutral, variant = files["neutral"], files[sex]
    assert str(variant["gender"]) == sex
    assert "gender" not in neutral, "open_smplx.npz is kept byte for byte (fits record its SHA-256)"
    for key in SHARED:
        np.testing.assert_array_equal(variant[key], neutral[key], err_msg=f"{sex}: {key} differs from neutral's")
    np.testing.assert_array_equal(expression_columns(variant), expression_columns(neutral),
                                  err_msg=f"{sex}: expression directions differ from neutral's")
    # the joint regressor: the same vertices per joint, affine rows (its weights are fitted per sex)
    np.testing.assert_array_equal(variant["J_regressor"] != 0, neutral["J_regressor"] != 0,
                                  err_msg=f"{sex}: J_regressor uses other vertices than neutral's")
    np.testing.assert_allclose(variant["J_regressor"].astype(np.float64).sum(1), 1.0, atol=1e-4)
    moved = np.linalg.norm(variant["v_template"].astype(np.float64) - neutral["v_template"], axis=1).max()
    assert moved > MIN_TEMPLATE_DIFFERENCE_M, f"{sex}: mean shape within {moved * 1000:.1f} mm of neutral's"
    assert not np.allclose(shape_columns(variant), shape_columns(neutral)), f"{sex}: the neutral shape space"


@pytest.mark.parametrize("gender", GENDERS)
def test_shape_space_is_principal(files, gender):
    """PCA directions: mutually orthogonal, by decreasing variance (unit-variance coefficients: column norm =
    the component's standard deviation)."""
    dirs = shape_columns(files[gender]).reshape(-1, int(files[gender]["num_shape_components"]))
    gram = dirs.T @ dirs
    norms = np.sqrt(np.diag(gram))
    off = np.abs(gram - np.diag(np.diag(gram))).max() / norms.max() ** 2
    assert off < 1e-4, f"{gender}: shape directions not orthogonal ({off:.1e})"
    assert np.all(np.diff(norms) <= 1e-7), f"{gender}: shape directions not by decreasing variance"


def body_figures(model: dict) -> dict[str, float]:
    """Stature (vertical extent), shoulder width (between the shoulder joints), hip width (x extent of the skin at
    the hip joints' height) of a file's mean shape, metres."""
    v = model["v_template"].astype(np.float64)
    joints = model["J_regressor"].astype(np.float64) @ v
    hip_y = joints[J["left_hip"], 1]
    slab = v[np.abs(v[:, 1] - hip_y) < HIP_SLAB_M]
    return {"stature": float(np.ptp(v[:, 1])),
            "shoulders": float(np.linalg.norm(joints[J["left_shoulder"]] - joints[J["right_shoulder"]])),
            "hips": float(np.ptp(slab[:, 0]))}


def test_male_mean_shape_is_taller_and_broader_shouldered(files):
    male, female, neutral = (body_figures(files[g]) for g in ("male", "female", "neutral"))
    assert male["stature"] > female["stature"] + MIN_STATURE_GAP_M, (male, female)
    assert female["stature"] < neutral["stature"] < male["stature"], (male, neutral, female)
    assert male["shoulders"] > female["shoulders"], (male, female)
    assert male["shoulders"] / male["hips"] > female["shoulders"] / female["hips"], (male, female)


@pytest.mark.parametrize("gender", GENDERS)
def test_load_model_picks_the_variant(files, gender):
    model = smplx_jax.load_model(gender=gender)
    assert model.gender == gender and model.name == bundled_model_path(gender).name
    np.testing.assert_allclose(np.asarray(model.v_template), files[gender]["v_template"])
    assert smplx_jax.load_model(bundled_model_path(gender)).gender == gender, "by its path, too"
    if gender != "neutral":
        with pytest.raises(ValueError, match=rf"is a {gender} model \(its 'gender' key\), asked for gender 'neutral'"):
            smplx_jax.load_model(bundled_model_path(gender), gender="neutral")
    with pytest.raises(ValueError, match=r"open_smplx.npz: is a neutral model \(the bundled model's file\)"):
        smplx_jax.load_model(bundled_model_path(), gender="male")


def test_load_model_default_and_bad_gender():
    assert smplx_jax.load_model().gender == "neutral"
    with pytest.raises(ValueError, match=r"gender: 'man' found, expected one of \['neutral', 'male', 'female'\]"):
        smplx_jax.load_model(gender="man")


def test_gender_of_a_model_file(tmp_path):
    """A file's `gender` key wins, then its official name, then what was asked, then neutral; a conflict or a bad
    key is an error naming the file."""
    data = synthetic_model.make_model_data(20, seed=0)
    named = synthetic_model.write_npz(tmp_path / "SMPLX_MALE.npz", data)
    assert smplx_jax.load_model(named).gender == "male"
    assert smplx_jax.load_model(named, gender="male").gender == "male"
    with pytest.raises(ValueError, match=r"SMPLX_MALE.npz: is a male model \(its file name\), asked for gender "
                                         r"'female'"):
        smplx_jax.load_model(named, gender="female")
    plain = synthetic_model.write_npz(tmp_path / "body.npz", data)
    assert smplx_jax.load_model(plain).gender == "neutral"
    assert smplx_jax.load_model(plain, gender="female").gender == "female"
    keyed = synthetic_model.write_pkl(tmp_path / "SMPLX_NEUTRAL.pkl", {**data, "gender": "female"})
    assert smplx_jax.load_model(keyed).gender == "female", "the key wins over the name"
    with pytest.raises(ValueError, match=r"is a female model \(its 'gender' key\), asked for gender 'neutral'"):
        smplx_jax.load_model(keyed, gender="neutral")
    bad = synthetic_model.write_npz(tmp_path / "odd.npz", {**data, "gender": np.array("robot")})
    with pytest.raises(ValueError, match=r"odd.npz: key 'gender': 'robot' found, expected one of"):
        smplx_jax.load_model(bad)


def fit_params(num_betas: int = 10, num_expression: int = 10) -> dict:
    zeros = {name: np.zeros((NUM_FRAMES, *shape)) for name, shape in
             {"global_orient": (3,), "transl": (3,), "body_pose": (21, 3), "jaw_pose": (3,), "leye_pose": (3,),
              "reye_pose": (3,), "left_hand_pose": (15, 3), "right_hand_pose": (15, 3),
              "expression": (num_expression,)}.items()}
    return {"betas": np.linspace(-1, 1, num_betas), **zeros}


def write_fit(path: Path, model, gender: str | None) -> Path:
    options = {} if gender is None else {"gender": gender}
    save_fit(path, params=fit_params(), joints=np.zeros((NUM_FRAMES, 127, 3)),
             reprojection_error_px=np.zeros((NUM_FRAMES, 1)), camera_names=["cam0"], fps=30.0,
             model_name=model.name, model_sha256=model.sha256, **options)
    return path


def test_gender_round_trips_through_fit_and_amass(tmp_path):
    male = smplx_jax.load_model(gender="male")
    assert load_fit(write_fit(tmp_path / "male.npz", male, "male"))["gender"] == "male"
    assert load_fit(write_fit(tmp_path / "old.npz", male, None))["gender"] == "neutral", "default of old files"
    with pytest.raises(ValueError, match=r"gender: 'm' found, expected one of"):
        write_fit(tmp_path / "bad.npz", male, "m")
    with np.load(tmp_path / "male.npz") as f:
        arrays = {key: f[key] for key in f.files}
    np.savez(tmp_path / "edited.npz", **{**arrays, "gender": np.array("robot")})
    with pytest.raises(ValueError, match=r"edited.npz: gender: 'robot' found"):
        load_fit(tmp_path / "edited.npz")
    save_amass(tmp_path / "amass.npz", params=fit_params(), gender="female", fps=30.0, model_name=male.name,
               model_sha256=male.sha256)
    with np.load(tmp_path / "amass.npz") as f:
        assert str(f["gender"]) == "female"
        assert str(f["model_family"]) == "smplx-jax open model", "every sex of the bundled model is the open family"


def glb_json(path: Path) -> dict:
    data = path.read_bytes()
    length, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    return json.loads(data[20:20 + length])


def test_export_poses_a_fit_with_its_recorded_gender(tmp_path):
    """`export` without --model loads the bundled variant the fit records (the neutral one has another SHA-256 and
    would be refused), and the GLB says which."""
    female = smplx_jax.load_model(gender="female")
    fit = write_fit(tmp_path / "fit.npz", female, "female")
    code, _, err = run_cli(["export", str(fit), "--glb", str(tmp_path / "fit.glb")])
    assert code == 0, err
    extras = glb_json(tmp_path / "fit.glb")["asset"]["extras"]
    assert extras["gender"] == "female" and extras["model_sha256"] == female.sha256
    code, _, err = run_cli(["export", str(fit), "--glb", str(tmp_path / "n.glb"), "--gender", "neutral"])
    assert code == 2 and "is not the fit's model" in err, err


def test_forward_gender_option(tmp_path):
    meshes = {}
    for gender in SEXES:
        code, out, err = run_cli(["forward", "--gender", gender, "--out", str(tmp_path / f"{gender}.obj")])
        assert code == 0 and f"({gender})" in out, err
        meshes[gender] = [line for line in (tmp_path / f"{gender}.obj").read_text().splitlines()
                          if line.startswith("v ")]
    assert meshes["male"] != meshes["female"], "the two sexes gave the same mesh"


@pytest.mark.parametrize("command", [
    ["forward", "--out", "x.obj"],
    ["fit", "--calib", "missing.json", "--keypoints", "missing.npz", "--out", "out"],
    ["export", "missing_fit.npz", "--glb", "x.glb"],
    ["render", "--fit", "missing_fit.npz", "--calib", "c.json", "--videos", "v.mp4", "--png", "x.png"],
])
def test_bad_gender_is_one_line(command, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli([*command, "--gender", "man"])
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0] == (f"smplx-jax {command[0]}: error: --gender: 'man' found, expected one of "
                        "['neutral', 'male', 'female']")


@pytest.mark.slow  # fits the shared demo's sequence (compiles the fit unless test_cli_fit compiled it first)
def test_fit_records_the_gender_it_used(tmp_path_factory):
    """`smplx-jax fit --gender female` fits with the female file and says so in fit.npz and amass.npz."""
    from test_cli_fit import demo_run

    demo = demo_run(tmp_path_factory)
    assert demo["code"] == 0, demo["err"]
    out = tmp_path_factory.mktemp("female_fit")
    code, _, err = run_cli(["fit", "--calib", str(demo["folder"] / "calibration.json"), "--keypoints",
                            str(demo["folder"] / "keypoints.npz"), "--out", str(out), "--gender", "female",
                            "--quiet", "--accept-poor"])  # the default iterations: the CLI tests' compiled fit serves
    assert code == 0, err
    fit = load_fit(out / "fit.npz")
    assert fit["gender"] == "female" and fit["model_sha256"] == smplx_jax.load_model(gender="female").sha256
    with np.load(out / "amass.npz") as f:
        assert str(f["gender"]) == "female"
