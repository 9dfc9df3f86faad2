"""One session in a worker: its outputs written into a temporary folder, renamed to OUT/<session>/ when complete.

The temporary folder sits next to the final one and is named like ``io.atomic_write``'s temporary files
(``.smplx-jax-tmp.<pid>.<hex>.<leaf>``). A worker that dies mid-session leaves it behind; the session's next attempt
(Ray's retry, or the local pool's) removes it first and counts it as an earlier attempt, and the driver removes
what a session's last attempt left (:func:`remove_partial`). So OUT/<session>/ only ever holds a finished session.
"""

from __future__ import annotations

import os
import shutil
import socket
import time
from collections.abc import Callable
from pathlib import Path

from smplx_jax.batch._manifest import DONE, FAILED, Record, digest_outputs, now
from smplx_jax.batch._sessions import Session
from smplx_jax.io import is_temporary_for, temporary_path

Job = Callable[[Session, Path], dict]
"""``job(session, folder) -> {"quality": str | None, "seconds": {...}}``: processes one session and writes its
outputs into ``folder`` (an empty temporary folder). Raising fails the session with the exception's first line."""

def partial_folders(out: Path, session: str) -> list[Path]:
    """Temporary folders of ``session`` under ``out`` left by attempts that did not finish."""
    final = Path(out) / session
    if not final.parent.is_dir():
        return []
    return sorted(p for p in final.parent.iterdir() if p.is_dir() and is_temporary_for(p, final.name))


def remove_partial(out: Path, session: str) -> int:
    """Delete the session's unfinished temporary folders; returns how many there were."""
    folders = partial_folders(out, session)
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)
    return len(folders)


def error_line(error: BaseException) -> str:
    """``Type: first line of the message`` (what the manifest records for a failed session)."""
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0]}" if text else type(error).__name__


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_session(job: Job, session: Session, out: Path, cache_dir: str | None = None) -> Record:
    """Run ``job`` on ``session`` in this process and return its manifest record (status done or failed; an
    exception of the job is caught and recorded). ``cache_dir``: the JAX compilation cache folder to use
    (``SMPLX_JAX_CACHE``), shared by the workers when it is on shared storage."""
    from smplx_jax.fitting import CACHE_ENV

    if cache_dir:
        os.environ[CACHE_ENV] = cache_dir
    started, began = now(), time.perf_counter()
    final = Path(out) / session.name
    final.parent.mkdir(parents=True, exist_ok=True)
    attempts = 1 + remove_partial(out, session.name)  # a dead attempt leaves its temporary folder
    temp = temporary_path(final.parent, final.name)
    temp.mkdir()
    try:
        info = job(session, temp)
        outputs = digest_outputs(temp)
        _replace_folder(temp, final)
    except Exception as error:  # noqa: BLE001 - a session's failure is recorded, the batch goes on
        shutil.rmtree(temp, ignore_errors=True)
        return Record(session=session.name, status=FAILED, attempts=attempts, started=started, finished=now(),
                      seconds={"total_s": time.perf_counter() - began}, error=error_line(error),
                      worker=worker_name())
    except BaseException:
        shutil.rmtree(temp, ignore_errors=True)
        raise
    seconds = dict(info.get("seconds", {}))
    seconds["total_s"] = time.perf_counter() - began
    return Record(session=session.name, status=DONE, attempts=attempts, started=started, finished=now(),
                  seconds=seconds, quality=info.get("quality"), worker=worker_name(), outputs=outputs)


def _replace_folder(temp: Path, final: Path) -> None:
    """Rename ``temp`` to ``final``; an existing ``final`` (an earlier run's) is moved aside first and deleted."""
    old = None
    if final.exists():
        old = temporary_path(final.parent, f"old.{final.name}")
        os.replace(final, old)
    os.replace(temp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
