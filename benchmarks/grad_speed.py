"""Gradient speed: one gradient through the fit (``smplx_jax.fitting.fit_outputs``) beside one steady fit of the same
shape, same run.

For each case (synthetic sequence of the bundled model, ``smplx_jax.evaluation.synthetic_sequence`` defaults: 2.5 px
noise, 5% outliers, hands missing in a third of the frames, one swapped view), in this order:

- "fit": ``smplx_jax.fit`` with the default config (prepare, start stage, joint stage, quality gate: what a user
  runs), steady = median of ``--repeats`` calls after the first;
- "diff. forward": ``fit_outputs`` alone from the prepared problem (the joint stage to the differentiable path's
  tolerances: LM, then exact Newton steps), no derivative;
- "gradient": ``jax.grad`` of a scalar loss of the outputs (the joints' mean) with respect to every input
  (pixels, confidences, cameras, weights): the forward solve, then one adjoint solve and the mixed product;
- "adjoint only" = gradient - diff. forward: what the derivative adds to a converged solve.

Memory: the peak resident set size of the process during the steady calls of each row (sampled every 10 ms,
``/proc/self/statm``) and its increase over the resident size just before that row (the compiled programs of all
rows stay loaded, so the increase is the row's working memory).

    python benchmarks/grad_speed.py [--quick] [--cases small reference] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _cache  # noqa: E402

CACHE = _cache.configure()  # before jax is imported: the persistent cache off unless --cache

import _common  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import smplx_jax  # noqa: E402
from smplx_jax.fitting import fit_outputs, prepare, prepare_differentiable  # noqa: E402

CASES = {"small": {"views": 3, "frames": 10, "parts": "body"},
         "reference": {"views": 4, "frames": 100, "parts": "face"}}
"""The issue's shapes: a small body-only case, and the reference case (4 views x 100 frames, body + hands + face)."""
BAR = 2.0
"""The issue's bar: one gradient <= 2x a steady fit, in time and in memory."""


def _timed(call, repeats):
    before = _common._rss_bytes() / 2**20
    first_start = time.perf_counter()
    jax.block_until_ready(call())
    first = time.perf_counter() - first_start
    with _common.MemorySampler() as memory:
        timing = _common.time_call(call, repeats - 1)
    return {"first_s": first, "steady_s": timing["median_s"], "times_s": timing["times"],
            "peak_rss_mb": memory.peak_rss_mb, "rss_increase_mb": memory.peak_rss_mb - before,
            "result": timing["result"]}


def run_case(model, name, spec, repeats):
    sequence, _ = _common.synthetic_case(model, views=spec["views"], frames=spec["frames"])
    config = _common.fit_config(spec["parts"])
    rows = []
    fit = _timed(lambda: smplx_jax.fit(model, sequence.cameras, sequence.keypoints, config), repeats)
    fit.pop("result")
    rows.append({"row": "fit", **fit})
    problem = prepare(model, sequence.cameras, sequence.keypoints, config)
    prepared, inputs = prepare_differentiable(problem)
    forward = _timed(lambda: fit_outputs(inputs, prepared), repeats)
    out = forward.pop("result")
    rows.append({"row": "diff. forward", **forward})

    def loss(x):
        return jnp.mean(fit_outputs(x, prepared).joints[:, :55])

    gradient = _timed(lambda: jax.grad(loss)(inputs), repeats)
    gradient.pop("result")
    rows.append({"row": "gradient", **gradient})
    adjoint = {"row": "adjoint only", "steady_s": gradient["steady_s"] - forward["steady_s"]}
    rows.append(adjoint)
    for row in rows:
        row["case"] = name
        row["shape"] = f"{spec['views']} views x {spec['frames']} frames, {_common.PART_LABELS[spec['parts']]}"
        row["x_fit_time"] = row["steady_s"] / fit["steady_s"]
        if "rss_increase_mb" in row:
            row["x_fit_memory"] = row["rss_increase_mb"] / max(fit["rss_increase_mb"], 1e-9)
    summary = {"case": name, **spec, "converged": bool(out.converged), "lm_steps": int(out.steps),
               "decrement": float(out.decrement), "gradient_max": float(out.gradient_max),
               "gradient_over_fit_time": gradient["steady_s"] / fit["steady_s"],
               "adjoint_over_fit_time": adjoint["steady_s"] / fit["steady_s"],
               "gradient_over_fit_peak_rss": gradient["peak_rss_mb"] / fit["peak_rss_mb"],
               "gradient_over_fit_rss_increase": gradient["rss_increase_mb"] / max(fit["rss_increase_mb"], 1e-9)}
    return rows, summary


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="the small case only, 2 calls per row")
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=None)
    parser.add_argument("--repeats", type=int, default=None, help="calls per row (the first is the compile)")
    parser.add_argument("--cache", action="store_true", help="use the persistent compilation cache")
    parser.add_argument("--out", type=Path, default=_common.RESULTS / "grad_speed.json")
    args = parser.parse_args(argv)
    cases = args.cases or (["small"] if args.quick else ["small", "reference"])
    repeats = args.repeats or (2 if args.quick else 3)
    info = _common.machine_info()
    model = smplx_jax.load_model()
    rows, summaries = [], []
    for name in cases:
        case_rows, summary = run_case(model, name, CASES[name], repeats)
        rows += case_rows
        summaries.append(summary)
    _common.finish(info)
    print(_common.describe_machine(info))
    print(f"dtype {model.dtype}; bar: gradient <= {BAR}x a steady fit in time and memory")
    print(_common.format_table(rows, [
        ("case", "case", "s"), ("shape", "shape", "s"), ("row", "row", "s"), ("first s", "first_s", ".2f"),
        ("steady s", "steady_s", ".3f"), ("x fit", "x_fit_time", ".2f"), ("peak RSS MB", "peak_rss_mb", ".0f"),
        ("RSS +MB", "rss_increase_mb", ".0f"), ("x fit mem", "x_fit_memory", ".2f")]))
    for s in summaries:
        print(f"{s['case']}: converged {s['converged']} (LM steps {s['lm_steps']}, Newton decrement "
              f"{s['decrement']:.2g}, max gradient {s['gradient_max']:.2g}); gradient / fit: time "
              f"{s['gradient_over_fit_time']:.2f}, adjoint alone {s['adjoint_over_fit_time']:.2f}, peak RSS "
              f"{s['gradient_over_fit_peak_rss']:.2f}, RSS increase {s['gradient_over_fit_rss_increase']:.2f}")
    path = _common.write_json({"machine": info, "dtype": str(model.dtype), "bar": BAR, "rows": rows,
                               "summary": summaries}, args.out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
