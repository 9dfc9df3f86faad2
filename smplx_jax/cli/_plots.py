"""The fit report picture of `smplx-jax render --report` from a loaded `fit.npz` (see `smplx_jax.viz.plot_fit_report`).

Solver statistics are drawn when the fit stores them as `extra/stage_names (S,)`, `extra/stage_initial_cost (S,)`,
`extra/stage_cost (S,)` and optionally `extra/stage_steps (S,)`, `extra/stage_seconds (S,)`.
"""

from __future__ import annotations

from pathlib import Path


def stage_costs(extra: dict) -> list:
    """The `StageCost`s stored in a fit's extras (empty when it stores none)."""
    import numpy as np

    from smplx_jax.viz import StageCost

    if not all(key in extra for key in ("stage_names", "stage_initial_cost", "stage_cost")):
        return []
    names = [str(name) for name in np.asarray(extra["stage_names"]).reshape(-1)]
    count = len(names)

    def column(key, default):
        values = np.asarray(extra.get(key, np.full(count, default))).reshape(-1)
        if values.shape != (count,):
            raise ValueError(f"fit extra/{key}: shape {values.shape} found, expected ({count},) for stages {names}")
        return values

    initial, cost = column("stage_initial_cost", np.nan), column("stage_cost", np.nan)
    steps, seconds = column("stage_steps", 0), column("stage_seconds", 0.0)
    return [StageCost(names[i], float(initial[i]), float(cost[i]), int(steps[i]), float(seconds[i]))
            for i in range(count)]


def write_fit_report(path: Path, fitted: dict, fit: Path) -> Path:
    """Write the report PNG of a loaded fit (`smplx_jax.io.load_fit`) to `path` (atomically)."""
    import numpy as np

    from smplx_jax.io import atomic_write
    from smplx_jax.viz import plot_fit_report

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"--report {path}: expected a .png file name")
    extra = fitted["extra"]
    robust = "robust_error_px" in extra
    errors = np.asarray(extra["robust_error_px"] if robust else fitted["reprojection_error_px"], np.float64)
    num_frames = errors.shape[0]

    def optional(key, shape):
        value = extra.get(key)
        if value is None:
            return None
        value = np.asarray(value)
        if value.shape != shape:
            raise ValueError(f"{fit}: extra/{key}: shape {value.shape} found, expected {shape}")
        return value

    png = plot_fit_report(errors, fitted["camera_names"], frame_numbers=optional("frame_index", (num_frames,)),
                          swapped=optional("swapped", (len(fitted["camera_names"]), num_frames)),
                          disagreeing=optional("disagreeing", (len(fitted["camera_names"]), num_frames)),
                          error_kind="median" if robust else "mean",
                          interpolated=optional("interpolated", (num_frames,)), betas=fitted["params"]["betas"],
                          stages=stage_costs(extra),
                          title=f"{fit}: {num_frames} frames, {len(fitted['camera_names'])} views, "
                                f"{fitted['fps']:g} frames/s, model {fitted['model_name']}")
    with atomic_write(path) as temp:
        Path(temp).write_bytes(png)
    return path
