"""Run a batch's sessions on workers: Ray (a local instance by default, or a cluster), or a local process pool.

:func:`run_batch` hands each session to a worker as one task (``_worker.run_session``: outputs in a temporary folder,
renamed when complete), records each result in the manifest as it arrives (rewritten atomically) and draws a
progress line (sessions done, rate, time left).

- **Ray** (``pip install "smplx-jax[cluster]"``): each session is a task declaring its CPU and GPU needs
  (:class:`Resources`), retried once by Ray when its worker dies (``max_retries=1``; exceptions are not retried:
  they fail the session). Without ``address`` a local instance is started with one worker per core (or
  ``workers``); ``address="auto"`` or ``"ray://host:port"`` joins a running cluster, whose nodes must have
  smplx-jax installed and see the batch root and OUT at the same paths (shared storage).
- **The local pool** (``concurrent.futures.ProcessPoolExecutor``, started by spawning), the default where Ray is
  not installed: the same manifest, with at most ``workers`` sessions in flight. When a worker dies the pool
  breaks: every session in flight then is retried once in a new pool (an innocent bystander of a crash counts an
  attempt too). Workers end with the command however it ends (``smplx_jax._children.die_with_parent``: SIGKILL from the kernel
  when the command dies, SIGKILL included); a stopped command (SIGTERM, Ctrl-C) ends them at once and removes the
  temporary folders of the sessions they were running.

The JAX compilation cache folder (``cache_dir``, or ``SMPLX_JAX_CACHE``) is passed to every task, so that workers
on shared storage compile each program shape once between them.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from smplx_jax._progress import Progress
from smplx_jax.batch._manifest import DONE, FAILED, Record, now, read_manifest, write_manifest
from smplx_jax.batch._sessions import Session
from smplx_jax._children import die_with_parent
from smplx_jax.batch._worker import Job, error_line, remove_partial, run_session

ENGINES = ("auto", "ray", "local")
"""``auto``: Ray where it is installed, else the local pool."""
MAX_RETRIES = 1
"""Retries of a session whose worker died (its first attempt plus this many)."""
STOP_GRACE_S = 2.0
"""Seconds a stopped batch gives its pool's workers to end after SIGTERM before they are killed."""
OBJECT_STORE_BYTES = 256 * 2**20
"""Object store of the local Ray instance: tasks pass only paths and small records."""


@dataclasses.dataclass(frozen=True)
class Resources:
    """What one session's task asks of a Ray node."""

    cpus: float = 1.0
    """CPU cores (Ray's ``num_cpus``): with the default one, a node runs one session per core."""
    gpus: float = 0.0
    """GPUs (``num_gpus``); Ray sets ``CUDA_VISIBLE_DEVICES`` so JAX in the task sees those."""

    def __post_init__(self) -> None:
        if not self.cpus > 0:
            raise ValueError(f"--cpus-per-session {self.cpus}: expected a number of cores > 0")
        if not self.gpus >= 0:
            raise ValueError(f"--gpus-per-session {self.gpus}: expected a number of GPUs >= 0")


def ray_available() -> bool:
    """Whether Ray can be imported here."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


def choose_engine(engine: str, address: str | None) -> str:
    """``"ray"`` or ``"local"`` for the requested engine; ValueError when it cannot run here."""
    if engine not in ENGINES:
        raise ValueError(f"--engine {engine!r}: expected one of {list(ENGINES)}")
    if engine == "local" and address is not None:
        raise ValueError(f"--address {address}: a cluster needs the Ray engine; drop --engine local")
    if engine == "auto":
        engine = "ray" if ray_available() or address is not None else "local"
    if engine == "ray" and not ray_available():
        raise ValueError("--engine ray / --address: Ray is not installed; pip install 'smplx-jax[cluster]' (or run "
                         "without them: the local process pool)")
    return engine


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_batch(sessions: Sequence[Session], job: Job, out: Path, *, engine: str = "auto", address: str | None = None,
              workers: int | None = None, resources: Resources = Resources(), cache_dir: str | None = None,
              quiet: bool = False, on_record: Callable[[Record], None] | None = None) -> dict[str, Record]:
    """Run ``job`` on every session (each into OUT/<session>/) and keep OUT/manifest.jsonl up to date.

    Args:
        sessions: the sessions to run (see ``plan_batch`` for which are due).
        job: ``job(session, folder) -> info`` (``_worker.Job``); must be picklable (a module-level function, or a
            ``functools.partial`` of one).
        out: the batch's output folder (exists).
        engine: ``"auto"``, ``"ray"`` or ``"local"`` (:func:`choose_engine`).
        address: a Ray cluster (``"auto"``, ``"ray://host:port"``); None starts a local instance (or uses the one
            this process already started).
        workers: concurrent sessions on this machine (default one per core); not used on a cluster.
        resources: CPU and GPU needs of one session (Ray).
        cache_dir: JAX compilation cache folder for the workers (default ``SMPLX_JAX_CACHE`` where set).
        quiet: no progress line.
        on_record: called with each record as it arrives (after the manifest is written).
    Returns:
        The manifest's records after the run, by session name.
    """
    from smplx_jax.fitting import CACHE_ENV

    engine = choose_engine(engine, address)
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ValueError(f"--workers {workers}: expected at least 1")
    cache_dir = cache_dir or os.environ.get(CACHE_ENV) or None
    records = read_manifest(out)
    progress = Progress(len(sessions), "batch", unit="sessions", quiet=quiet, ticker=True)
    counts = {DONE: 0, FAILED: 0}

    def record(result: Record) -> None:
        records[result.session] = result
        write_manifest(out, records)
        counts[result.status] += 1
        progress.update(status=f"{counts[DONE]} done, {counts[FAILED]} failed; last {result.session} "
                               f"{result.status}")
        if on_record is not None:
            on_record(result)

    try:
        if sessions:
            runner = _run_on_ray if engine == "ray" else _run_on_pool
            runner(list(sessions), job, Path(out), record, address=address, workers=workers, resources=resources,
                   cache_dir=cache_dir)
    except BaseException:
        progress.close(status="stopped")
        raise
    progress.close(status=f"{counts[DONE]} done, {counts[FAILED]} failed")
    return records


def _died(session: Session, out: Path, attempts: int, detail: str) -> Record:
    """The record of a session whose worker died on every attempt; its partial outputs are removed."""
    remove_partial(out, session.name)
    return Record(session=session.name, status=FAILED, attempts=attempts, finished=now(),
                  error=f"worker died ({detail}) on {attempts} attempts; nothing written")


# ---------------------------------------------------------------------------------------------------------------------
# Ray


def _run_on_ray(sessions: list[Session], job: Job, out: Path, record: Callable[[Record], None], *,
                address: str | None, workers: int, resources: Resources, cache_dir: str | None) -> None:
    import ray
    from ray.exceptions import RayError

    started = False
    if not ray.is_initialized():
        if address is None:  # a local instance: one worker per core (or --workers), no dashboard
            ray.init(num_cpus=workers, object_store_memory=OBJECT_STORE_BYTES, include_dashboard=False,
                     log_to_driver=False)
        else:  # join a cluster ("auto", "host:port") or connect a Ray client ("ray://host:port")
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        task = ray.remote(run_session).options(num_cpus=resources.cpus, num_gpus=resources.gpus,
                                               max_retries=MAX_RETRIES, retry_exceptions=False)
        pending = {task.remote(job, session, out, cache_dir): session for session in sessions}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                session = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except RayError as error:  # the worker died on every attempt (or the cluster lost the task)
                    result = _died(session, out, 1 + MAX_RETRIES, error_line(error))
                record(result)
    finally:
        if started:
            ray.shutdown()


# ---------------------------------------------------------------------------------------------------------------------
# The local process pool


def _run_on_pool(sessions: list[Session], job: Job, out: Path, record: Callable[[Record], None], *,
                 address: str | None, workers: int, resources: Resources, cache_dir: str | None) -> None:
    del address, resources  # one machine, one session per worker
    context = multiprocessing.get_context("spawn")  # JAX does not survive a fork of a process that started it
    queue = list(reversed(sessions))  # popped from the end: in order
    attempts = {session.name: 0 for session in sessions}
    while queue:
        crashed: list[Session] = []
        pool = concurrent.futures.ProcessPoolExecutor(max_workers=min(workers, len(queue)), mp_context=context,
                                                      initializer=die_with_parent, initargs=(os.getpid(),))
        running: dict[concurrent.futures.Future, Session] = {}
        try:
            def submit() -> None:
                while queue and len(running) < workers:
                    session = queue.pop()
                    attempts[session.name] += 1
                    running[pool.submit(run_session, job, session, out, cache_dir)] = session

            submit()
            while running:
                finished, _ = concurrent.futures.wait(running, return_when=concurrent.futures.FIRST_COMPLETED)
                for future in finished:
                    session = running.pop(future)
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        crashed.append(session)
                        continue
                    record(dataclasses.replace(result, attempts=attempts[session.name]))
                if crashed:  # the pool is broken: every other session in flight ends with it (or just finished)
                    concurrent.futures.wait(running)
                    for future, session in running.items():
                        if future.exception() is None:
                            record(dataclasses.replace(future.result(), attempts=attempts[session.name]))
                        else:
                            crashed.append(session)
                    running.clear()
                    break
                submit()
        except BaseException:  # stopped (SIGTERM, Ctrl-C) or the driver failed: no worker outlives the command
            _stop_pool(pool)
            for session in running.values():
                remove_partial(out, session.name)
            raise
        pool.shutdown(wait=True)
        for session in crashed:
            if attempts[session.name] > MAX_RETRIES:
                record(_died(session, out, attempts[session.name], "its process ended abruptly"))
            else:
                queue.append(session)


def _stop_pool(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """End the pool's worker processes now (SIGTERM, then SIGKILL after `STOP_GRACE_S`) and let the pool go."""
    processes = list(getattr(pool, "_processes", {}).values())  # the executor has no public way to stop them
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(STOP_GRACE_S)
        if process.is_alive():
            process.kill()
            process.join()
    pool.shutdown(wait=False, cancel_futures=True)
