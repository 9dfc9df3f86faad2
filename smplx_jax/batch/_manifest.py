"""The manifest of a batch: ``OUT/manifest.jsonl``, one JSON line per session, what became of it.

A line (``docs/formats.md``, "manifest.jsonl")::

    {"session": "lab1/s01", "status": "done", "attempts": 1, "started": "2026-...Z", "finished": "...",
     "seconds": {"detect_s": 0.0, "fit_s": 41.2, "write_s": 0.3, "total_s": 41.9}, "quality": "good",
     "error": null, "worker": "host:pid"}

``status`` is ``done`` (outputs in OUT/<session>/) or ``failed`` (nothing in OUT/<session>/; ``error`` is one line).
The whole file is rewritten atomically (``io.atomic_write``) after every session, sessions in name order, so it is
always complete and a batch killed at any point can be rerun: done sessions are skipped, failed ones are retried
with ``--retry-failed``.
"""

from __future__ import annotations

import dataclasses
import datetime
import fnmatch
import json
from collections.abc import Iterable, Sequence
from pathlib import Path

from smplx_jax.batch._sessions import Session
from smplx_jax.io import atomic_write

MANIFEST_NAME = "manifest.jsonl"
DONE = "done"
FAILED = "failed"
STATUSES = (DONE, FAILED)
FIELDS = ("session", "status", "attempts", "started", "finished", "seconds", "quality", "error", "worker", "outputs")
"""Every line's keys, in the order written."""


def now() -> str:
    """The current UTC time, ISO 8601 to the second (``2026-01-31T12:00:00Z``)."""
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclasses.dataclass(frozen=True)
class Record:
    """One session's line of the manifest.

    Attributes:
        session: its name (path under the batch root).
        status: ``"done"`` or ``"failed"``.
        attempts: how many times it was started in its last run (2 when a worker died and it was retried).
        started, finished: UTC times (:func:`now`).
        seconds: ``detect_s`` (0 for a keypoints session), ``fit_s``, ``write_s``, ``total_s``; empty when it
            failed before they were measured.
        quality: the quality gate's verdict (good, poor, unusable), None when it failed.
        error: one line saying why it failed, None when done.
        worker: ``host:pid`` of the process that ran it.
        outputs: every file written into OUT/<session>/ (path inside it, ``/``-separated) -> its SHA-256; a rerun
            counts the session done only while each of them is there with these bytes (:func:`check_outputs`).
    """

    session: str
    status: str
    attempts: int = 1
    started: str | None = None
    finished: str | None = None
    seconds: dict = dataclasses.field(default_factory=dict)
    quality: str | None = None
    error: str | None = None
    worker: str | None = None
    outputs: dict = dataclasses.field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps({name: getattr(self, name) for name in FIELDS})

    @classmethod
    def from_json(cls, text: str, *, source: Path, line: int) -> Record:
        """A line read back; ValueError naming the file, line and field when it is not one of ours."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise ValueError(f"{source}:{line}: not JSON ({error.msg}); expected one manifest record per line "
                             "(delete the file to start the batch afresh)") from None
        if not isinstance(data, dict):
            raise ValueError(f"{source}:{line}: a JSON {type(data).__name__}; expected an object with {FIELDS}")
        if not isinstance(data.get("session"), str) or not data["session"]:
            raise ValueError(f"{source}:{line}: field 'session' is {data.get('session')!r}; expected a session name")
        if not isinstance(data.get("outputs", {}), dict):
            raise ValueError(f"{source}:{line}: field 'outputs' is {data.get('outputs')!r}; expected an object of "
                             "file names and SHA-256 digests")
        if data.get("status") not in STATUSES:
            raise ValueError(f"{source}:{line}: field 'status' is {data.get('status')!r}; expected one of "
                             f"{list(STATUSES)}")
        return cls(**{name: data[name] for name in FIELDS if name in data})


def manifest_path(out: Path) -> Path:
    return Path(out) / MANIFEST_NAME


def read_manifest(out: Path) -> dict[str, Record]:
    """The records of ``OUT/manifest.jsonl`` by session name ({} when there is none yet)."""
    path = manifest_path(out)
    if not path.is_file():
        return {}
    records: dict[str, Record] = {}
    for number, text in enumerate(path.read_text().splitlines(), start=1):
        if text.strip():
            record = Record.from_json(text, source=path, line=number)
            records[record.session] = record
    return records


def write_manifest(out: Path, records: dict[str, Record]) -> Path:
    """Write every record, sessions in name order, atomically; returns the path."""
    path = manifest_path(out)
    with atomic_write(path) as temp:
        temp.write_text("".join(records[name].to_json() + "\n" for name in sorted(records)))
    return path


def digest_outputs(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (path inside it, ``/``-separated) -> its SHA-256 (what a done record keeps)."""
    folder = Path(folder)
    return {path.relative_to(folder).as_posix(): _sha256(path)
            for path in sorted(folder.rglob("*")) if path.is_file() and not path.is_symlink()}


def _sha256(path: Path) -> str:
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_outputs(folder: Path, record: Record) -> str | None:
    """Why the done session ``record`` is not done on disk (None when every output it lists is in ``folder`` with
    the bytes it had): a missing folder or file, a file changed since, or a record that lists no outputs (a
    manifest of an older version, or edited)."""
    folder = Path(folder)
    if not folder.is_dir():
        return f"{folder} is gone"
    if not record.outputs:
        return f"its manifest record lists no outputs to check {folder} against"
    for name, expected in sorted(record.outputs.items()):
        path = folder / name
        if not path.is_file():
            return f"{path} is missing"
        try:
            if _sha256(path) != expected:
                return f"{path} has changed since it was written"
        except OSError as error:
            return f"{path} cannot be read ({error.strerror or error})"
    return None


@dataclasses.dataclass(frozen=True)
class Plan:
    """What a batch run does: ``run`` these sessions; ``done`` and ``failed`` are skipped (already done; failed
    before and ``--retry-failed`` not given); ``excluded`` are left out by ``--only``; ``stale`` are the sessions
    of ``run`` that the manifest calls done but whose outputs are not all there (session name -> why)."""

    run: tuple[Session, ...]
    done: tuple[Session, ...]
    failed: tuple[Session, ...]
    excluded: tuple[Session, ...]
    stale: dict = dataclasses.field(default_factory=dict)


def select_sessions(sessions: Sequence[Session], patterns: Iterable[str]) -> list[Session]:
    """The sessions whose name matches one of the shell patterns (``fnmatch``: ``lab1/*``, ``s0?``).

    Raises ValueError naming a pattern that matches no session.
    """
    patterns = list(patterns)
    for pattern in patterns:
        if not any(fnmatch.fnmatchcase(session.name, pattern) for session in sessions):
            raise ValueError(f"--only {pattern!r}: matches no session; the sessions are "
                             f"{[session.name for session in sessions][:20]}")
    return [session for session in sessions if any(fnmatch.fnmatchcase(session.name, p) for p in patterns)]


def plan_batch(sessions: Sequence[Session], records: dict[str, Record], out: Path, *,
               only: Sequence[str] | None = None, retry_failed: bool = False) -> Plan:
    """Which sessions to run: those not done yet (a done session counts as not done unless every output its record
    lists is on disk with the same bytes: :func:`check_outputs`), failed ones only with ``retry_failed``, within
    ``only`` (shell patterns) when given."""
    chosen = select_sessions(sessions, only) if only else list(sessions)
    names = {session.name for session in chosen}
    run, done, failed = [], [], []
    stale: dict[str, str] = {}
    for session in chosen:
        record = records.get(session.name)
        why = check_outputs(Path(out) / session.name, record) if record is not None and record.status == DONE \
            else None
        if why is not None:
            stale[session.name] = why
        if record is not None and record.status == DONE and why is None:
            done.append(session)
        elif record is not None and record.status == FAILED and not retry_failed:
            failed.append(session)
        else:
            run.append(session)
    excluded = tuple(session for session in sessions if session.name not in names)
    return Plan(run=tuple(run), done=tuple(done), failed=tuple(failed), excluded=excluded, stale=stale)
