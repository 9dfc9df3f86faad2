"""Job functions for the batch engine tests (importable by Ray and process-pool workers: tests/ is on their path).

``crash_job`` dispatches on the session's name: ``crash-once*`` kills its worker on the first attempt (the marker
folder remembers that it did), ``crash-always*`` on every attempt, ``bad-input*`` raises ValueError, anything else
writes one file. Each attempt first writes a file named after itself, so a test can see which attempt's outputs
survived.
"""

from __future__ import annotations

import os
from pathlib import Path

KILLED_EXIT_CODE = 17
BAD_INPUT = "calibration.json: camera 'cam9' not found; expected one of ['cam0', 'cam1']"


def crash_job(session, folder: Path, *, markers: Path) -> dict:
    marker = markers / session.name.replace("/", "__")
    first = not marker.exists()
    (folder / ("first-attempt.txt" if first else "later-attempt.txt")).write_text(str(os.getpid()))
    if session.name.startswith("crash-always") or (session.name.startswith("crash-once") and first):
        marker.touch()
        os._exit(KILLED_EXIT_CODE)  # the worker dies mid-session, its temporary folder left behind
    if session.name.startswith("bad-input"):
        raise ValueError(BAD_INPUT)
    (folder / "result.txt").write_text(session.name)
    return {"quality": "good", "seconds": {"fit_s": 0.0}}
