"""Child process of ``fit_speed.py --compare``: times ``smplx_jax.fit`` on one synthetic case, on command.

Imports ``smplx_jax`` from ``--tree`` only (this checkout or a worktree of another commit; the parent puts it on
``PYTHONPATH``): it first drops setuptools' editable-install finders, which would otherwise serve any module missing
from that tree (``smplx_jax.evaluation`` in an old commit, say) out of the installed checkout, and it reports any
``smplx_jax`` module loaded from elsewhere. It imports nothing of the benchmarks and only what old and new versions
of the library both have: ``load_model``, ``FitConfig(fit_hands, fit_face)``, ``fit`` and ``synthetic_sequence``
(``smplx_jax.evaluation`` now, ``smplx_jax._synthetic`` before the floors). It builds the case as
``_common.synthetic_case`` does (same arguments, same seed), prints a ready line, then reads commands on stdin, one
a line: ``first`` (the first call: trace + compile + one run), ``steady`` (one more call), ``quit``. Each answer is
one line ``@@ {json}`` on stdout; anything else the library prints is left to pass. The parent alternates its
commands between two such children (``_compare.py``).

    PYTHONPATH=<tree> python benchmarks/_time_fit.py --tree <tree> --views 4 --frames 100 --fit-hands 1 --fit-face 1
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
import time
from pathlib import Path

MARK = "@@ "
"""Prefix of the protocol's lines on stdout."""
NUM_BODY_JOINTS_EVALUATED = 55


def _say(**fields) -> None:
    print(MARK + json.dumps(fields), flush=True)


def _isolate() -> None:
    """Drop the finders of editable installs (module docstring), so that ``smplx_jax`` resolves on sys.path alone."""
    def editable(obj) -> bool:
        return str(getattr(obj, "__module__", "")).startswith("__editable__")

    sys.meta_path[:] = [finder for finder in sys.meta_path if not editable(finder)]
    sys.path_hooks[:] = [hook for hook in sys.path_hooks if not editable(hook)]
    sys.path_importer_cache.clear()


def _foreign_modules(tree: Path) -> list[str]:
    """``smplx_jax`` modules loaded from outside ``tree`` (should be none)."""
    out = []
    for name, module in list(sys.modules.items()):
        file = getattr(module, "__file__", None)
        if (name == "smplx_jax" or name.startswith("smplx_jax.")) and file and tree not in Path(file).resolve().parents:
            out.append(f"{name} ({file})")
    return out


def _synthetic_sequence():
    try:
        from smplx_jax.evaluation import synthetic_sequence
    except ImportError:  # before the floors (ef032f6)
        from smplx_jax._synthetic import synthetic_sequence
    return synthetic_sequence


def _case_digest(sequence) -> str:
    """sha256 of the case's detections and ground-truth joints: equal digests mean both versions fit the same data."""
    import numpy as np

    digest = hashlib.sha256()
    for name, array in sorted(sequence.keypoints.parts().items()):
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(np.asarray(array, np.float32)).tobytes())
    digest.update(np.ascontiguousarray(np.asarray(sequence.joints, np.float32)).tobytes())
    return digest.hexdigest()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", type=Path, required=True, help="the checkout whose smplx_jax is timed")
    parser.add_argument("--views", type=int, required=True)
    parser.add_argument("--frames", type=int, required=True)
    parser.add_argument("--fit-hands", type=int, choices=[0, 1], required=True)
    parser.add_argument("--fit-face", type=int, choices=[0, 1], required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache-dir", help="turn JAX's persistent compilation cache on in this folder")
    parser.add_argument("--no-landmark-offsets", action="store_true",
                        help="FitConfig(landmark_offsets=False), where the tree's FitConfig has that field")
    args = parser.parse_args(argv)

    _isolate()
    import jax
    import numpy as np

    if args.cache_dir:
        jax.config.update("jax_compilation_cache_dir", args.cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    import smplx_jax

    model = smplx_jax.load_model()
    start = time.perf_counter()
    sequence = _synthetic_sequence()(model, num_cameras=args.views, num_frames=args.frames, seed=args.seed)
    generate_s = time.perf_counter() - start
    config = smplx_jax.FitConfig(fit_hands=bool(args.fit_hands), fit_face=bool(args.fit_face))
    if args.no_landmark_offsets and hasattr(config, "landmark_offsets"):
        config = dataclasses.replace(config, landmark_offsets=False)
    cache_dir = jax.config.jax_compilation_cache_dir
    _say(event="ready", smplx_jax_file=smplx_jax.__file__, foreign_modules=_foreign_modules(args.tree.resolve()),
         jax_version=jax.__version__,
         device=f"{jax.devices()[0].platform}: {jax.devices()[0].device_kind}",
         persistent_cache=bool(jax.config.jax_enable_compilation_cache and cache_dir), cache_dir=cache_dir,
         generate_s=generate_s, case_sha256=_case_digest(sequence))

    n = NUM_BODY_JOINTS_EVALUATED
    for line in sys.stdin:
        command = line.strip()
        if command == "quit":
            break
        if command not in ("first", "steady"):
            _say(event="error", message=f"unknown command {command!r}; expected first, steady or quit")
            return 2
        start = time.perf_counter()
        result = smplx_jax.fit(model, sequence.cameras, sequence.keypoints, config)
        jax.block_until_ready(result.joints)
        seconds = time.perf_counter() - start
        error = np.linalg.norm(np.asarray(result.joints)[:, :n] - np.asarray(sequence.joints)[:, :n], axis=-1)
        cache_dir = jax.config.jax_compilation_cache_dir
        _say(event=command, seconds=seconds, mpjpe_mm=1000.0 * float(np.mean(error)),
             persistent_cache=bool(jax.config.jax_enable_compilation_cache and cache_dir))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
