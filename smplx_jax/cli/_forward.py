"""`smplx-jax forward`: pose the body model once and write the mesh (a quick check that the model works)."""

from __future__ import annotations

import argparse

HELP = "Run one forward pass of a body model (default: the bundled open model) and write the mesh as OBJ/PLY."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from smplx_jax.cli._gender import add_gender_option

    parser.add_argument("--model", default=None, help="SMPL-X .npz/.pkl file (default: the bundled open model)")
    add_gender_option(parser)
    parser.add_argument("--out", default="smplx-jax-forward.obj", help="output mesh, .obj or .ply")
    parser.add_argument("--seed", type=int, default=0, help="random shape and a mild random pose from this seed")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from smplx_jax.cli._gender import gender_option
    from smplx_jax.cli._pipeline import check_out_file, check_spares_inputs

    out = Path(args.out)
    if out.suffix.lower() not in (".obj", ".ply"):
        raise ValueError(f"--out {out}: expected a .obj or .ply file name")
    check_out_file(out, "--out")
    check_spares_inputs([("--out", out)], [("--model", None if args.model is None else Path(args.model))])
    gender = gender_option(args)

    import jax
    import numpy as np
    import trimesh

    import smplx_jax
    from smplx_jax.io import atomic_write

    model = smplx_jax.load_model(args.model, gender=gender)
    rng = np.random.default_rng(args.seed)
    zeros = smplx_jax.BodyParams.zeros(model)
    params = zeros.__class__(
        **{
            **zeros.as_dict(),
            "betas": jax.numpy.asarray(rng.normal(size=zeros.betas.shape), model.dtype),
            "body_pose": jax.numpy.asarray(rng.normal(scale=0.15, size=zeros.body_pose.shape), model.dtype),
        }
    )
    output = jax.jit(smplx_jax.forward)(model, params)
    mesh = trimesh.Trimesh(np.asarray(output.vertices), np.asarray(model.faces), process=False)
    with atomic_write(out) as tmp:
        mesh.export(tmp, file_type=out.suffix[1:].lower())
    print(f"{model.name} ({model.gender}): {model.num_vertices} vertices, {len(model.faces)} faces -> {out}")
    return 0
