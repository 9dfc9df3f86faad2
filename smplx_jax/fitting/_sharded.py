"""Windows of a long sequence solved side by side, one per local JAX device, with ``jax.shard_map``.

The windows of a stage (``_fit.windows``) have equal length and, once the shape is fixed, are independent solves from
the same stage start; :func:`solve_windows` stacks k of them on a leading window axis W, shards that axis over a
one-dimensional mesh of k devices (``WINDOW_AXIS``) and runs :func:`~smplx_jax.solvers.solve_sequence` on each
device's window. Every device runs the single-window program on its own window (no collective inside), so the result
is the single-device fit's, window by window; the shared constants (model, cameras, smoothing) are replicated.
"""

from __future__ import annotations

import functools
import logging
import os
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from jaxtyping import Array, Int

from smplx_jax.solvers import SequenceProblem, SequenceVariables, SolveSettings, SolveStats, solve_sequence

WINDOW_AXIS = "windows"
"""Name of the mesh axis the stacked windows are sharded over."""
CPU_POOL_ENV = ("PJRT_NPROC", "NPROC")
"""Environment variables that size XLA's CPU intra-op thread pool (read by its CPU client at start-up)."""

logger = logging.getLogger(__name__)


def cpu_pool_threads() -> int:
    """Threads of XLA's CPU intra-op pool in this process: ``PJRT_NPROC`` or ``NPROC`` where set (XLA's CPU client
    reads them when it starts), else the cores this process may use."""
    for name in CPU_POOL_ENV:
        value = os.environ.get(name, "").strip()
        if value.isdigit():
            return int(value)
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def window_devices(devices: Sequence[jax.Device] | None = None) -> tuple[jax.Device, ...]:
    """The devices windows are spread over: ``devices`` as given, else every local device of JAX's default backend
    (``jax.local_devices()``; one device on a plain CPU, k on a node with k GPUs, or with
    ``XLA_FLAGS=--xla_force_host_platform_device_count=k`` on the host).

    CPU devices share XLA's intra-op thread pool, and a batched LAPACK call (the solver's Cholesky) blocks a pool
    thread while its pieces wait for another: k CPU devices solving at once deadlock unless the pool has more than k
    threads. So at most ``cpu_pool_threads() - 1`` CPU devices are used (a warning is logged when that is fewer than
    asked for; ``PJRT_NPROC=k+1`` set before JAX starts lifts the limit).
    """
    chosen = tuple(jax.local_devices() if devices is None else devices)
    if not chosen:
        raise ValueError("devices: an empty list; expected at least one JAX device (or None for all local devices)")
    if chosen[0].platform == "cpu" and len(chosen) > 1:
        threads = cpu_pool_threads()
        usable = max(1, threads - 1)
        if usable < len(chosen):
            _warn_cpu_pool(len(chosen), threads, usable)
            chosen = chosen[:usable]
    return chosen


@functools.cache
def _warn_cpu_pool(asked: int, threads: int, usable: int) -> None:
    logger.warning("smplx_jax.fit: %d CPU devices, but XLA's CPU thread pool has %d threads: windows are spread over "
                   "%d device(s) only (k CPU devices need more than k pool threads; set PJRT_NPROC=%d before JAX "
                   "starts to use all %d)", asked, threads, usable, asked + 1, asked)


def window_mesh(devices: Sequence[jax.Device]) -> Mesh:
    """A one-dimensional mesh (axis ``WINDOW_AXIS``) over ``devices``."""
    return Mesh(np.asarray(devices, dtype=object), (WINDOW_AXIS,))


def stack_windows(problem: SequenceProblem, starts: Sequence[int], size: int) -> SequenceProblem:
    """The problem's per-frame data cut into windows ``[s, s + size)`` and stacked: every data leaf (F, ...) becomes
    (W, size, ...); constants and smoothing are unchanged."""
    index: Int[Array, "W size"] = jnp.asarray(np.asarray(starts)[:, None] + np.arange(size)[None, :])
    return SequenceProblem(frame=problem.frame, data=jax.tree_util.tree_map(lambda a: a[index], problem.data),
                           constants=problem.constants, smoothing=problem.smoothing)


def solve_windows(stacked: SequenceProblem, y0: SequenceVariables, settings: SolveSettings, mesh: Mesh
                  ) -> tuple[SequenceVariables, SolveStats]:
    """Solve W stacked windows (W = the mesh's size), one per device.

    Args:
        stacked: from :func:`stack_windows`: data leaves (W, size, ...), constants and smoothing shared.
        y0: starts, frames (W, size, P), shared (W, S).
        settings: as for :func:`~smplx_jax.solvers.solve_sequence`.
        mesh: from :func:`window_mesh`, W devices.
    Returns:
        (solutions, stats), each with a leading W axis: window w's equals ``solve_sequence`` on window w alone.
    """
    count = mesh.devices.size
    if y0.frames.shape[0] != count:
        raise ValueError(f"solve_windows: {y0.frames.shape[0]} windows for a mesh of {count} devices; expected one "
                         "window per device")
    windowed = NamedSharding(mesh, PartitionSpec(WINDOW_AXIS))
    replicated = NamedSharding(mesh, PartitionSpec())
    data, data_static = eqx.partition(stacked.data, eqx.is_array)
    constants, constants_static = eqx.partition(stacked.constants, eqx.is_array)
    data, y0 = jax.device_put((data, y0), windowed)
    constants, smoothing = jax.device_put((constants, stacked.smoothing), replicated)
    return _solve_sharded(data, constants, smoothing, y0, frame=stacked.frame, data_static=data_static,
                          constants_static=constants_static, settings=settings, mesh=mesh)


@eqx.filter_jit
def _solve_sharded(data, constants, smoothing, y0: SequenceVariables, *, frame, data_static, constants_static,
                   settings: SolveSettings, mesh: Mesh) -> tuple[SequenceVariables, SolveStats]:
    """The jitted shard_map of :func:`solve_windows` (one program for every group of windows of one shape)."""

    def local(data, constants, smoothing, y0):  # one device: a (1, size, ...) slice of the windows
        first = lambda tree: jax.tree_util.tree_map(lambda a: a[0], tree)  # noqa: E731
        problem = SequenceProblem(frame=frame, data=eqx.combine(first(data), data_static),
                                  constants=eqx.combine(constants, constants_static), smoothing=smoothing)
        solution, stats = solve_sequence(problem, first(y0), settings)
        return jax.tree_util.tree_map(lambda a: a[None], (solution, stats))

    windowed, replicated = PartitionSpec(WINDOW_AXIS), PartitionSpec()
    return jax.shard_map(local, mesh=mesh, in_specs=(windowed, replicated, replicated, windowed),
                         out_specs=windowed, check_vma=False)(data, constants, smoothing, y0)
