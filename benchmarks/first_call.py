"""First call of ``smplx_jax.fit`` in a new process, with the persistent compilation cache cold and then warm.

Runs ``--processes`` child processes one after another, all with ``SMPLX_JAX_CACHE`` set to one new, empty folder:
the first compiles (and writes the cache), the later ones load the compiled stages from it. Each child fits the
reference case (``--views`` views, ``--frames`` frames, body + hands + face, the fit-speed benchmark's synthetic
sequence) twice and prints the first and second call. The CPU model and the load average are printed beside them.

    python benchmarks/first_call.py [--views 4] [--frames 100] [--processes 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

CHILD = """
import json, sys, time
sys.path.insert(0, {here!r})
import _common, smplx_jax
model = smplx_jax.load_model()
sequence, _ = _common.synthetic_case(model, views={views}, frames={frames}, seed=0)
config = _common.fit_config("face")
times = []
for _ in range(2):
    start = time.perf_counter()
    smplx_jax.fit(model, sequence.cameras, sequence.keypoints, config)
    times.append(time.perf_counter() - start)
print(json.dumps(times))
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=4)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--processes", type=int, default=3)
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE))
    import _common

    print(f"first call of smplx_jax.fit, {args.views} views x {args.frames} frames, body + hands + face; "
          f"{_common._cpu_model()}; load average (1 min) {os.getloadavg()[0]:.2f} at start", flush=True)
    with tempfile.TemporaryDirectory(prefix="smplx_jax_cache_") as cache:
        env = {**os.environ, "SMPLX_JAX_CACHE": cache}
        for index in range(args.processes):
            code = CHILD.format(here=str(HERE), views=args.views, frames=args.frames)
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            first, second = json.loads(out.stdout.strip().splitlines()[-1])
            state = "cold cache (compiles, writes it)" if index == 0 else "warm cache"
            print(f"  process {index + 1}, {state}: first call {first:.1f} s, second call {second:.2f} s, "
                  f"load average {os.getloadavg()[0]:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
