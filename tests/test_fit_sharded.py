"""Windows spread over devices (``fitting/_sharded.py``): on two forced host CPU devices the fit solves its windows
two at a time with ``jax.shard_map`` and gives the single-device fit's result.

The forced devices need their own process (``XLA_FLAGS`` is read when JAX starts), so the fits run in one subprocess
that prints a JSON report; both fits there share the compiled shapes of one small problem (2 views, body only,
3 windows of 8 frames, so the second group of windows is padded).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

from smplx_jax.fitting._sharded import cpu_pool_threads, solve_windows, window_devices, window_mesh

ROOT = Path(__file__).resolve().parents[1]
JOINTS_TOLERANCE_M = 1e-5
"""The issue's bar: the sharded fit's joints equal the single-device fit's to this (world metres)."""
NUM_DEVICES = 2
FRAMES, WINDOW, OVERLAP = 20, 8, 2
"""Windows [0, 8), [6, 14), [12, 20): two groups on two devices, the second padded."""

SCRIPT = textwrap.dedent(f"""
    import json, logging, os
    import jax
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_numpy_rank_promotion", "raise")
    import jax.numpy as jnp
    import numpy as np
    import smplx_jax
    from smplx_jax.evaluation import synthetic_sequence
    from smplx_jax.fitting import _fit, _sharded

    calls = []
    solve = _fit.solve_windows
    def counted(stacked, y0, settings, mesh):
        calls.append(int(mesh.devices.size))
        return solve(stacked, y0, settings, mesh)
    _fit.solve_windows = counted

    model = smplx_jax.load_model(dtype=jnp.float64)
    sequence = synthetic_sequence(model, num_cameras=2, num_frames={FRAMES}, swap_view=None, seed=5)
    config = smplx_jax.FitConfig(fit_hands=False, fit_face=False, window={WINDOW}, window_overlap={OVERLAP})
    one = smplx_jax.fit(model, sequence.cameras, sequence.keypoints, config, devices=jax.devices()[:1])
    single_calls = len(calls)
    spread = smplx_jax.fit(model, sequence.cameras, sequence.keypoints, config)

    warnings = []
    class Collect(logging.Handler):
        def emit(self, record):
            warnings.append(record.getMessage())
    logging.getLogger("smplx_jax.fitting._sharded").addHandler(Collect())
    os.environ["PJRT_NPROC"] = "2"
    limited = len(_sharded.window_devices())
    print(json.dumps({{
        "devices": len(jax.devices()), "single_calls": single_calls, "calls": calls,
        "windows": [s.windows for s in spread.stats.stages],
        "joints_diff_m": float(np.abs(one.joints - spread.joints).max()),
        "betas_diff": float(np.abs(one.betas - spread.betas).max()),
        "steps_equal": [s.steps for s in one.stats.stages] == [s.steps for s in spread.stats.stages],
        "finite": bool(np.isfinite(spread.joints).all()), "limited": limited, "warnings": warnings}}))
""")


@pytest.fixture(scope="module")
def report() -> dict:
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={NUM_DEVICES}",
               PJRT_NPROC=str(NUM_DEVICES + 1), SMPLX_JAX_CACHE="off")
    result = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
                            timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_windows_are_solved_on_both_devices(report):
    assert report["devices"] == NUM_DEVICES
    assert report["single_calls"] == 0, "devices=[one device] must take the one-window-at-a-time loop"
    assert report["windows"] == [3, 3], "the problem was meant to have three windows per stage"
    # two stages x two groups of windows (3 windows on 2 devices: the second group padded), each on both devices
    assert report["calls"] == [NUM_DEVICES] * 4


def test_sharded_fit_equals_the_single_device_fit(report):
    assert report["finite"]
    assert report["joints_diff_m"] <= JOINTS_TOLERANCE_M, report
    assert report["betas_diff"] <= JOINTS_TOLERANCE_M, report
    assert report["steps_equal"], "each window took the same optimistix steps on its own device"


def test_cpu_devices_are_limited_by_the_thread_pool(report):
    """Two CPU devices with a 2-thread pool would deadlock in the batched Cholesky: one device, and a warning."""
    assert report["limited"] == 1
    assert any("PJRT_NPROC=3" in message for message in report["warnings"]), report["warnings"]


def test_cpu_pool_threads_reads_the_environment(monkeypatch):
    monkeypatch.setenv("PJRT_NPROC", "7")
    assert cpu_pool_threads() == 7
    monkeypatch.delenv("PJRT_NPROC")
    monkeypatch.setenv("NPROC", "5")
    assert cpu_pool_threads() == 5
    monkeypatch.delenv("NPROC")
    assert cpu_pool_threads() == len(os.sched_getaffinity(0))


def test_no_devices_is_an_error():
    with pytest.raises(ValueError, match="devices: an empty list"):
        window_devices([])


def test_one_window_per_device_is_required():
    mesh = window_mesh(jax.devices()[:1])
    y0 = type("Start", (), {"frames": np.zeros((2, 8, 3))})()
    with pytest.raises(ValueError, match="2 windows for a mesh of 1 devices"):
        solve_windows(None, y0, None, mesh)  # type: ignore[arg-type]
