"""``fit_speed.py --compare REV``: the reference case timed with this checkout's code and with commit REV's, in the
same run on the same machine.

REV is checked out in a temporary ``git worktree add --detach`` (removed afterwards, also on error). Two child
processes run ``benchmarks/_time_fit.py``, one with ``PYTHONPATH`` set to this checkout, one to the worktree (each
reports the ``smplx_jax.__file__`` it imported and any ``smplx_jax`` module that came from elsewhere, and the run
stops if either is off: the editable install would otherwise fill in modules missing from the old tree). Both build
the same synthetic case (their digests of it are compared) and wait for commands, so the timings interleave: the two
first calls back to back, then the steady calls alternating (ours, REV, REV, ours, ...: ABBA, so that a drift of the
machine's load weighs on both alike). Both children inherit this process's environment, so the persistent
compilation cache is on or off for both alike (``_cache.py``).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Iterator

from _time_fit import MARK

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def resolve(rev: str) -> str:
    """The full commit id of ``rev``; ValueError naming it if git does not know it."""
    done = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"], cwd=ROOT,
                          capture_output=True, text=True)
    if done.returncode != 0 or not done.stdout.strip():
        raise ValueError(f"--compare {rev}: not a commit of {ROOT} (expected a commit id, tag or branch)")
    return done.stdout.strip()


@contextlib.contextmanager
def worktree(commit: str) -> Iterator[Path]:
    """A detached worktree of ``commit`` in a temporary folder, removed (and pruned) on exit."""
    parent = Path(tempfile.mkdtemp(prefix="smplx_jax_compare_"))
    path = parent / "tree"
    try:
        done = subprocess.run(["git", "worktree", "add", "--detach", "--quiet", str(path), commit], cwd=ROOT,
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"git worktree add {commit} failed: {done.stderr.strip()}")
        yield path
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(path)], cwd=ROOT, capture_output=True)
        subprocess.run(["git", "worktree", "prune"], cwd=ROOT, capture_output=True)
        shutil.rmtree(parent, ignore_errors=True)


class Child:
    """One ``_time_fit.py`` process importing ``smplx_jax`` from ``tree``; its stderr goes to a temporary file."""

    def __init__(self, label: str, tree: Path, case_args: list[str]):
        self.label, self.tree = label, Path(tree)
        self.log = tempfile.TemporaryFile(mode="w+")
        env = {**os.environ, "PYTHONPATH": str(self.tree)}
        self.process = subprocess.Popen([sys.executable, str(HERE / "_time_fit.py"), "--tree", str(self.tree),
                                         *case_args], cwd=self.tree,
                                        env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.log,
                                        text=True, bufsize=1)
        try:
            self.ready = self._answer("ready")
            imported = Path(self.ready["smplx_jax_file"]).resolve()
            if self.tree.resolve() not in imported.parents:
                raise RuntimeError(f"{label}: imported smplx_jax from {imported}, expected it under {self.tree} "
                                   "(PYTHONPATH did not take precedence over the installed package)")
            if self.ready["foreign_modules"]:
                raise RuntimeError(f"{label}: smplx_jax modules loaded from outside {self.tree}: "
                                   f"{self.ready['foreign_modules']}")
        except BaseException:
            self.process.kill()
            self.process.wait()
            self.log.close()
            raise

    def _answer(self, event: str) -> dict[str, Any]:
        for line in self.process.stdout:
            if line.startswith(MARK):
                message = json.loads(line[len(MARK):])
                if message.get("event") != event:
                    raise RuntimeError(f"{self.label}: expected '{event}', got {message}")
                return message
        self.process.wait()
        self.log.seek(0)
        tail = "".join(self.log.readlines()[-25:])
        raise RuntimeError(f"{self.label}: the timing process ended (exit {self.process.returncode}) before "
                           f"answering '{event}'; its stderr ends:\n{tail}")

    def call(self, command: str) -> dict[str, Any]:
        self.process.stdin.write(command + "\n")
        self.process.stdin.flush()
        return self._answer(command)

    def close(self) -> None:
        if self.process.poll() is None:
            try:
                self.process.stdin.write("quit\n")
                self.process.stdin.close()
                self.process.wait(timeout=60)
            except (OSError, subprocess.TimeoutExpired):
                self.process.kill()
                self.process.wait()
        self.log.close()


def _row(label: str, commit: str, child: Child, first: dict, steady: list[dict], frames: int) -> dict[str, Any]:
    times = [s["seconds"] for s in steady]
    median = statistics.median(times) if times else None
    return {"code": label, "commit": commit, "smplx_jax_file": child.ready["smplx_jax_file"],
            "first_call_s": first["seconds"], "steady_s": median, "steady_times_s": times,
            "compile_s": None if median is None else max(first["seconds"] - median, 0.0),
            "fps": None if not median else frames / median, "mpjpe_mm": first["mpjpe_mm"],
            "case_sha256": child.ready["case_sha256"],
            "persistent_cache": child.ready["persistent_cache"] or first["persistent_cache"],
            "device": child.ready["device"], "jax_version": child.ready["jax_version"]}


def compare(rev: str, *, views: int, frames: int, fit_hands: bool, fit_face: bool, seed: int, repeats: int,
            ours_commit: str | None, cache_dir: str | None = None, ours_args: tuple[str, ...] = (), log=print
            ) -> dict[str, Any]:
    """Time the case with this checkout's code ("ours") and REV's; returns both rows and the ratios ours / REV.
    ``ours_args``: extra ``_time_fit.py`` options for ours only (``--no-landmark-offsets``)."""
    commit = resolve(rev)
    case_args = ["--views", str(views), "--frames", str(frames), "--fit-hands", str(int(fit_hands)),
                 "--fit-face", str(int(fit_face)), "--seed", str(seed)]
    if cache_dir:
        case_args += ["--cache-dir", cache_dir]
    with worktree(commit) as tree, contextlib.ExitStack() as stack:
        log(f"  compare: {rev} ({commit[:12]}) checked out in {tree}")
        ours = Child("ours", ROOT, case_args + list(ours_args))
        stack.callback(ours.close)
        theirs = Child(rev, tree, case_args)
        stack.callback(theirs.close)
        for child in (ours, theirs):
            log(f"  compare: {child.label} imports {child.ready['smplx_jax_file']}")
        first = {"ours": ours.call("first"), "rev": theirs.call("first")}
        log(f"  compare: first call ours {first['ours']['seconds']:.1f} s, {rev} {first['rev']['seconds']:.1f} s")
        steady: dict[str, list] = {"ours": [], "rev": []}
        for i in range(repeats):
            order = (("ours", ours), ("rev", theirs)) if i % 2 == 0 else (("rev", theirs), ("ours", ours))
            for key, child in order:
                steady[key].append(child.call("steady"))
        rows = [_row("ours", ours_commit, ours, first["ours"], steady["ours"], frames),
                _row(rev, commit, theirs, first["rev"], steady["rev"], frames)]

    def ratio(key):
        a, b = rows[0][key], rows[1][key]
        return None if a is None or not b else a / b

    return {"rev": rev, "rev_commit": commit, "views": views, "frames": frames, "fit_hands": fit_hands,
            "fit_face": fit_face, "seed": seed, "repeats": repeats, "rows": rows, "ours_args": list(ours_args),
            "ratio_steady": ratio("steady_s"), "ratio_first_call": ratio("first_call_s"),
            "same_case": rows[0]["case_sha256"] == rows[1]["case_sha256"],
            "order": "first calls ours then REV; steady calls alternating ABBA (ours, REV, REV, ours, ...)"}
