"""Atomic file writing: write a temporary file in the destination folder, then rename it over the final name.

Temporary files are named `TEMP_PREFIX<pid>.<random>.<final name>` (hidden, ending in the final name, so its
suffix is kept for writers that choose the format by it). A process killed while writing (SIGKILL, power loss) leaves
its temporary file behind; the next `atomic_write` into the same folder removes every such file whose process is no
longer running (`remove_stale_temporaries`). A path that is itself one of these temporary names is written in
place: the outer `atomic_write` that made it renames it, so there are never temporaries of temporaries.

A final name too long for the temporary layout (within the folder's name limit, but not with the prefix) gets
`TEMP_PREFIX<pid>.<random>~<end of the final name>` instead: the suffix is kept and the name still fits. The temporary
files that this process has open are recorded, so a caught signal (the CLI turns SIGTERM into an exception) removes
them (`remove_own_temporaries`); errors of the file system name the final path, not the temporary one.
"""

from __future__ import annotations

import contextlib
import os
import threading
import re
import secrets
import time
from pathlib import Path

TEMP_PREFIX = ".smplx-jax-tmp."
"""Every temporary file that `atomic_write` makes starts with this (then the writer's process id)."""
STALE_AFTER_S = 24 * 3600.0
"""A temporary file older than this (seconds since its last change) is stale even if a process with its writer's id
runs (process ids are reused)."""
_TEMP_NAME = re.compile(re.escape(TEMP_PREFIX) + r"(\d+)\.[0-9a-f]+([.~])")
SHORTENED = "~"
"""Separator after the random part when the final name was cut to its end so that the temporary name fits."""
DEFAULT_NAME_MAX = 255
"""Longest file name in bytes where the file system does not say (``os.pathconf(..., "PC_NAME_MAX")``)."""
_OWN: set[Path] = set()
"""Temporary files of `atomic_write` in this process not yet renamed or removed."""
_OWN_LOCK = threading.Lock()


def is_temporary(path) -> bool:
    """Whether `path` is a temporary file name made by `atomic_write`."""
    return _TEMP_NAME.match(Path(path).name) is not None


def name_max(folder) -> int:
    """The longest file name (bytes) that the file system of `folder` (or of the nearest folder above that exists)
    takes."""
    folder = Path(folder)
    for above in (folder, *folder.parents):
        try:
            return int(os.pathconf(above, "PC_NAME_MAX"))
        except (OSError, ValueError, AttributeError):
            continue
    return DEFAULT_NAME_MAX


def temporary_path(folder, name: str) -> Path:
    """A new temporary name in `folder` for the final name `name` (the layout of the module docstring: shortened to
    the end of `name` when the whole would not fit the file system's name limit); the file or folder is not
    created."""
    head = f"{TEMP_PREFIX}{os.getpid()}.{secrets.token_hex(4)}"
    limit = name_max(folder)
    if len(os.fsencode(f"{head}.{name}")) <= limit:
        return Path(folder) / f"{head}.{name}"
    room = limit - len(os.fsencode(head + SHORTENED))
    tail = name
    while tail and len(os.fsencode(tail)) > room:
        tail = tail[1:]
    return Path(folder) / f"{head}{SHORTENED}{tail}"


def temporary_target(path) -> str | None:
    """The final name that the temporary name `path` stands for, or its end when it was shortened (None when it is
    not a temporary name)."""
    match = _TEMP_NAME.match(Path(path).name)
    return None if match is None else Path(path).name[match.end():]


def is_temporary_for(path, name: str) -> bool:
    """Whether `path` is a temporary name that `temporary_path` makes for the final name `name`."""
    match = _TEMP_NAME.match(Path(path).name)
    if match is None:
        return False
    target = Path(path).name[match.end():]
    return target == name if match.group(2) == "." else bool(target) and name.endswith(target) and target != name


def remove_own_temporaries() -> list[Path]:
    """Delete the temporary files that `atomic_write` made in this process and has not renamed yet (what a caught
    signal leaves when it ends the process); returns what was deleted."""
    with _OWN_LOCK:
        own = sorted(_OWN)
        _OWN.clear()
    removed = []
    for path in own:
        with contextlib.suppress(FileNotFoundError, NotADirectoryError):
            path.unlink()
            removed.append(path)
    return removed


def _naming(error: OSError, temp: Path, path: Path) -> OSError:
    """`error` with the final `path` in place of the temporary name (the same OSError subclass)."""
    if error.errno is None or error.filename not in (str(temp), temp, os.fsencode(temp)):
        return error
    return OSError(error.errno, error.strerror, str(path))


def _process_runs(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def remove_stale_temporaries(folder) -> list[Path]:
    """Delete the temporary files of `atomic_write` in `folder` whose writer is gone; returns what was deleted."""
    removed = []
    now = time.time()
    with contextlib.suppress(OSError):
        for entry in os.scandir(folder):
            match = _TEMP_NAME.match(entry.name)
            if match is None or not entry.is_file(follow_symlinks=False):
                continue
            pid = int(match.group(1))
            try:
                age = now - entry.stat(follow_symlinks=False).st_mtime
                if pid != os.getpid() and (not _process_runs(pid) or age > STALE_AFTER_S):
                    os.unlink(entry.path)
                    removed.append(Path(entry.path))
            except OSError:  # removed meanwhile by another run, or not ours to remove
                continue
    return removed


@contextlib.contextmanager
def atomic_write(path):
    """Yield a temporary path next to `path` (ending in its name); on success rename it to `path`, on error delete it.

    An interrupted run never leaves a half-written file under the final name, and stale temporary files of killed
    runs in the folder are removed first (module docstring).

    Raises:
        FileNotFoundError: the destination folder does not exist.
        IsADirectoryError: `path` is an existing folder.
    """
    path = Path(path)
    folder = path.parent
    if not folder.is_dir():
        raise FileNotFoundError(f"{path}: folder {folder} does not exist; create it first")
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a directory; expected a file name")
    if is_temporary(path):  # already an outer atomic_write's temporary file: that one renames it
        yield path
        return
    remove_stale_temporaries(folder)
    temp = temporary_path(folder, path.name)
    with _OWN_LOCK:
        _OWN.add(temp)
    try:
        try:
            descriptor = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies (open())
            os.close(descriptor)
            yield temp
            os.replace(temp, path)
        except OSError as error:
            raise _naming(error, temp, path) from None
    finally:
        with contextlib.suppress(OSError):
            if temp.exists():
                temp.unlink()
        with _OWN_LOCK:
            _OWN.discard(temp)
