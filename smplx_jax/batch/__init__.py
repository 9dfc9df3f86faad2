"""Batches of sessions: finding them under a root, the manifest, and running them on Ray or a local process pool.

Imports the io floor (atomic writes), fitting (the compilation cache's setting) and the progress line. What one
session does is the caller's job function (the command line's is ``smplx_jax.cli._batch.fit_session``: detect, fit
and export), so this floor knows no detector and no file format of its own beyond the manifest.
"""

from smplx_jax.batch._engine import (ENGINES, MAX_RETRIES, Resources, choose_engine, default_workers, ray_available,
                                     run_batch)
from smplx_jax.batch._manifest import (DONE, FAILED, MANIFEST_NAME, Plan, Record, check_outputs, digest_outputs,
                                       manifest_path, plan_batch, read_manifest, select_sessions, write_manifest)
from smplx_jax.batch._sessions import Session, SessionInputs, find_calibration, find_sessions, session_inputs
from smplx_jax.batch._worker import Job, error_line, partial_folders, remove_partial, run_session

__all__ = [
    "DONE",
    "ENGINES",
    "FAILED",
    "MANIFEST_NAME",
    "MAX_RETRIES",
    "Job",
    "Plan",
    "Record",
    "Resources",
    "Session",
    "SessionInputs",
    "check_outputs",
    "choose_engine",
    "digest_outputs",
    "default_workers",
    "error_line",
    "find_calibration",
    "find_sessions",
    "manifest_path",
    "partial_folders",
    "plan_batch",
    "ray_available",
    "read_manifest",
    "remove_partial",
    "run_batch",
    "run_session",
    "select_sessions",
    "session_inputs",
    "write_manifest",
]
