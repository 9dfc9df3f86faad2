"""Shared helpers of the benchmark scripts: machine description, timing, memory sampling, tables and JSON results.

Timing follows the house rules (``/work/shared/STYLE.md``, Benchmarks): the first call (trace + compile + one run) is
reported apart from the steady state, the median of repeated calls; every timed call ends in
``jax.block_until_ready`` (the fitter returns host arrays, so its calls are synchronous anyway).

Memory: :class:`MemorySampler` samples the resident set size of this process (``/proc/self/statm``) on a background
thread while a block runs and reports its peak; that is per-row, unlike ``resource.getrusage(...).ru_maxrss``, which
is the high-water mark of the whole process so far (reported as well). On an accelerator, the device's own
``peak_bytes_in_use`` is added where ``Device.memory_stats()`` provides it.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import numpy as np

import _cache

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

MEMORY_SAMPLE_INTERVAL_S = 0.01
"""Period of the resident-set-size sampler, seconds."""
PAGE_BYTES = os.sysconf("SC_PAGE_SIZE")


# --------------------------------------------------------------------------------------------------------------------
# Machine


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return None


def _package_version(name: str) -> str | None:
    try:
        from importlib.metadata import version

        return version(name)
    except Exception:  # noqa: BLE001 - not installed
        return None


def _git_revision() -> dict[str, Any]:
    """The commit the benchmark ran on and whether the library had uncommitted changes (read-only git calls)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                                timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "smplx_jax"], cwd=ROOT, capture_output=True,
                               text=True, timeout=10).stdout.strip()
        return {"commit": commit or None, "library_modified": bool(dirty)}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "library_modified": None}


def device_name() -> str:
    """'platform: device kind' of JAX's default device, e.g. 'gpu: NVIDIA H100 80GB HBM3' or 'cpu: cpu'."""
    device = jax.devices()[0]
    return f"{device.platform}: {device.device_kind}"


def load_average() -> list[float]:
    """The 1-, 5- and 15-minute load averages now (NaN where the platform has none)."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return [round(v, 2) for v in load]


def machine_info() -> dict[str, Any]:
    """Where and with what a benchmark ran: CPU, cores, memory, load at the start, JAX and its devices, the
    persistent compilation cache, package versions, git. :func:`finish` adds the load at the end."""
    return {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpu_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "memory_gib": _memory_gib(),
        "load_average_at_start": load_average(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax_version": jax.__version__,
        "jaxlib_version": _package_version("jaxlib"),
        "optimistix_version": _package_version("optimistix"),
        "scipy_version": _package_version("scipy"),
        "numpy_version": np.__version__,
        "device": device_name(),
        "devices": [str(d) for d in jax.devices()],
        "x64": bool(jax.config.jax_enable_x64),
        "compilation_cache": _cache.describe(),
        **_git_revision(),
    }


def finish(info: dict[str, Any]) -> dict[str, Any]:
    """Record the load average and the persistent compilation cache at the end of the run in ``info`` (before the
    tables are printed); returns it."""
    info["load_average_at_end"] = load_average()
    info["compilation_cache_at_end"] = _cache.describe()
    return info


def describe_machine(info: dict[str, Any]) -> str:
    """Two lines for the top of a printed table: the machine with its 1-minute load average at the start (and at the
    end, once :func:`finish` has run), then the persistent compilation cache."""
    load = f"load average (1 min) {info['load_average_at_start'][0]:.2f} at start"
    if "load_average_at_end" in info:
        load += f", {info['load_average_at_end'][0]:.2f} at end"
    cores = info.get("cpu_affinity") or info["cpu_count"]
    highest = max(info["load_average_at_start"][0], info.get("load_average_at_end", [0.0])[0])
    if cores and highest > cores:
        load += f" (above the {cores} usable cores: other work competed for the CPU, timings are inflated)"
    return (f"{info['cpu_model']}, {info['cpu_count']} cores, {info['memory_gib']} GiB; device {info['device']}; "
            f"jax {info['jax_version']}; {load}; {info['date']}\n"
            f"{_cache.summary(info['compilation_cache'], info.get('compilation_cache_at_end'))}")


# --------------------------------------------------------------------------------------------------------------------
# Timing and memory


def fill_defaults(args, quick: dict[str, Any], full: dict[str, Any]) -> None:
    """Give every option the user left unset (None) its value from ``quick`` (with ``--quick``) or ``full``."""
    for key, value in (quick if args.quick else full).items():
        if getattr(args, key) is None:
            setattr(args, key, value)


def time_call(fn: Callable[[], Any], repeats: int) -> dict[str, Any]:
    """Time ``fn``: ``first_s`` (trace + compile + one run), then ``median_s`` of ``repeats`` later calls (``times``).

    With ``repeats`` 0 the steady state is unknown (``median_s`` None). Returns also ``result``, the last output.
    """
    start = time.perf_counter()
    result = jax.block_until_ready(fn())
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return {"first_s": first, "median_s": statistics.median(times) if times else None, "times": times,
            "result": result}


def _rss_bytes() -> int:
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * PAGE_BYTES


def max_rss_mb() -> float:
    """``resource.getrusage(RUSAGE_SELF).ru_maxrss``: the process's high-water mark so far, MB (Linux gives KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _device_peak_bytes() -> int | None:
    try:
        stats = jax.devices()[0].memory_stats()
    except Exception:  # noqa: BLE001 - CPU backends have none
        return None
    return None if not stats else stats.get("peak_bytes_in_use")


class MemorySampler:
    """Context manager: peak resident set size (MB) of this process while the block runs, sampled every 10 ms.

    ``peak_rss_mb`` after the block; ``device_peak_mb`` where the device reports ``peak_bytes_in_use`` (a
    high-water mark since the process started: XLA does not reset it).
    """

    def __init__(self, interval_s: float = MEMORY_SAMPLE_INTERVAL_S):
        self.interval_s = interval_s
        self.peak_rss_mb = float("nan")
        self.device_peak_mb = None
        self._stop = threading.Event()
        self._peak = 0

    def _run(self):
        while not self._stop.is_set():
            self._peak = max(self._peak, _rss_bytes())
            self._stop.wait(self.interval_s)

    def __enter__(self):
        self._peak = _rss_bytes()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self._peak = max(self._peak, _rss_bytes())
        self.peak_rss_mb = self._peak / 2**20
        device = _device_peak_bytes()
        self.device_peak_mb = None if device is None else device / 2**20
        return False


class Budget:
    """A wall-clock budget: rows that would start after it is spent are skipped (and listed as skipped)."""

    def __init__(self, seconds: float | None):
        self.seconds = seconds
        self.start = time.perf_counter()

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self.start

    def exhausted(self) -> bool:
        return self.seconds is not None and self.elapsed_s > self.seconds


# --------------------------------------------------------------------------------------------------------------------
# Output


def format_table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str, str]]) -> str:
    """A plain-text table: ``columns`` are (header, key, format spec); a missing or None value prints as '-'."""
    cells = [[header for header, _, _ in columns]]
    for row in rows:
        line = []
        for _, key, spec in columns:
            value = row.get(key)
            if value is None or (isinstance(value, float) and not np.isfinite(value)):
                line.append("-")
            else:
                line.append(format(value, spec))
        cells.append(line)
    widths = [max(len(r[i]) for r in cells) for i in range(len(columns))]
    left = [i == 0 or spec == "s" for i, (_, _, spec) in enumerate(columns)]
    out = []
    for n, line in enumerate(cells):
        out.append("  ".join(c.ljust(w) if left[i] else c.rjust(w) for i, (c, w) in enumerate(zip(line, widths))))
        if n == 0:
            out.append("-" * len(out[0]))
    return "\n".join(out)


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not np.isfinite(value) else float(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    return value


def write_json(result: dict[str, Any], path: Path) -> Path:
    """Write ``result`` as indented JSON (NaN becomes null, numpy scalars plain numbers); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(path.suffix + ".tmp")
    temporary.write_text(json.dumps(_jsonable(result), indent=2) + "\n")
    temporary.replace(path)
    return path


# --------------------------------------------------------------------------------------------------------------------
# Data


PARTS = {"body": (False, False), "hands": (True, False), "face": (True, True)}
"""Parts setting -> (FitConfig.fit_hands, FitConfig.fit_face): 'body' alone, 'hands' = body + hands, 'face' = body +
hands + face (the full fit)."""
SYNTHETIC_DATA = "synthetic_sequence defaults: 2.5 px noise, 5% outliers, 1/3 hand dropout, one swapped view"
PART_LABELS = {"body": "body", "hands": "+hands", "face": "+face"}


def fit_config(parts: str = "face", **overrides):
    """The default :class:`smplx_jax.FitConfig` with the parts chosen (see ``PARTS``) and any field overridden."""
    import smplx_jax

    fit_hands, fit_face = PARTS[parts]
    return smplx_jax.FitConfig(fit_hands=fit_hands, fit_face=fit_face, **overrides)


def synthetic_case(model, *, views: int, frames: int, seed: int = 0, **options):
    """A synthetic sequence of the bundled model (quality-bar corruptions unless ``options`` say otherwise) and the
    seconds it took to generate."""
    from smplx_jax.evaluation import synthetic_sequence

    start = time.perf_counter()
    sequence = synthetic_sequence(model, num_cameras=views, num_frames=frames, seed=seed, **options)
    return sequence, time.perf_counter() - start


def real_sequence(folder: Path, cache: Path, dtype):
    """The shared real sequence (``calibration/`` and ``videos/`` in ``folder``) as ``(keypoints, cameras)``: the
    MediaPipe detections, made once with ``smplx_jax.detect.detect_videos`` and cached as ``cache/keypoints.npz``
    (``benchmarks/heldout.py``'s cache), and the calibration paired with the videos by name and rescaled to the
    keypoints' image sizes as ``smplx-jax fit`` does, with float arrays of ``dtype`` (the model's)."""
    import contextlib
    import io

    from smplx_jax.cli._demo import find_real_inputs, pair_cameras_by_stem
    from smplx_jax.cli._pipeline import as_dtype, fit_cameras
    from smplx_jax.detect import detect_videos
    from smplx_jax.io import load_cameras, load_keypoints

    calibration, videos = find_real_inputs(folder)
    cache.mkdir(parents=True, exist_ok=True)
    cached = cache / "keypoints.npz"
    keypoints = load_keypoints(cached) if cached.is_file() else detect_videos(videos, cached).keypoints
    cameras, _ = pair_cameras_by_stem(load_cameras(calibration), list(keypoints.camera_names))
    with contextlib.redirect_stderr(io.StringIO()):  # the letterbox rescale warning
        cameras = fit_cameras(cameras, keypoints, by_order=False, command="benchmark")
    return keypoints, as_dtype(cameras, dtype)
