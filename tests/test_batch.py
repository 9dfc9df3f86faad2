"""`smplx-jax batch` and the batch engine (``smplx_jax.batch``): sessions, manifest, Ray and the local process pool.

One local Ray instance serves the module (start-up costs seconds; its two workers keep their compiled fit between
the batch runs). The CLI test fits six tiny synthetic keypoint sessions (2 views x 8 frames, body only: one compiled
shape), one of them broken (its calibration names other cameras): 5 done, 1 failed with its error line, a rerun does
nothing, ``--retry-failed`` runs the one again. The engine tests use cheap job functions (``batch_jobs.py``) that
kill their worker mid-session, on Ray and on the local pool.
"""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import numpy as np
import pytest

import batch_jobs
from smplx_jax.batch import (DONE, FAILED, Record, Resources, Session, choose_engine, find_sessions,
                             partial_folders, plan_batch, read_manifest, run_batch, session_inputs, write_manifest)
from smplx_jax.batch import _engine
from test_cli_fit import run_cli

ray = pytest.importorskip("ray")  # in the test extra (pip install -e ".[test]")

TESTS = Path(__file__).resolve().parent
NUM_SESSIONS, NUM_CAMERAS, NUM_FRAMES = 6, 2, 8
BROKEN = "lab/s03"
FIT_ARGS = ("--no-hands", "--no-face", "--quiet", "--accept-poor")


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance with two workers for the whole module; tests/ on the workers' path (batch_jobs)."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=_engine.OBJECT_STORE_BYTES,
             runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])
                                       .rstrip(os.pathsep)}})
    yield
    ray.shutdown()


def _write_session(folder: Path, model, seed: int, *, rename_cameras: bool = False) -> None:
    from smplx_jax import Cameras
    from smplx_jax.evaluation import synthetic_sequence
    from smplx_jax.io import save_cameras, save_keypoints

    sequence = synthetic_sequence(model, num_cameras=NUM_CAMERAS, num_frames=NUM_FRAMES, swap_view=None, seed=seed)
    cameras = sequence.cameras
    if rename_cameras:
        cameras = Cameras(tuple(f"other{c}" for c in range(NUM_CAMERAS)), cameras.image_size, cameras.K,
                          cameras.dist, cameras.R, cameras.t)
    (folder / "calibration").mkdir(parents=True)
    save_cameras(cameras, folder / "calibration" / "calibration.json")
    save_keypoints(sequence.keypoints, folder / "keypoints.npz")


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Six keypoint sessions under lab/ (one broken), plus a folder that is no session."""
    import smplx_jax

    model = smplx_jax.load_model()
    base = tmp_path_factory.mktemp("sessions")
    for index in range(NUM_SESSIONS):
        name = f"lab/s{index:02d}"
        _write_session(base / name, model, seed=index, rename_cameras=name == BROKEN)
    (base / "notes").mkdir()
    (base / "notes" / "readme.txt").write_text("not a session")
    return base


@pytest.fixture(scope="module")
def batch(ray_instance, root, tmp_path_factory):
    """The first batch run, then a rerun, then the broken session repaired and --retry-failed."""
    out = tmp_path_factory.mktemp("batch_out")
    cache = tmp_path_factory.mktemp("jax_cache")
    args = ["batch", str(root), "--out", str(out), "--cache-dir", str(cache), *FIT_ARGS]
    first = run_cli(args)
    after_first = read_manifest(out)
    mtimes = {name: (out / name / "fit.npz").stat().st_mtime_ns for name in after_first if (out / name).is_dir()}
    broken_folder = (out / BROKEN).exists()
    again = run_cli(args)
    after_again = read_manifest(out)
    import smplx_jax

    broken = root / BROKEN
    for path in (broken / "calibration").iterdir():
        path.unlink()
    (broken / "calibration").rmdir()
    (broken / "keypoints.npz").unlink()
    _write_session(broken, smplx_jax.load_model(), seed=3)
    retried = run_cli([*args, "--retry-failed"])
    return {"out": out, "cache": cache, "first": first, "after_first": after_first, "mtimes": mtimes,
            "broken_folder": broken_folder, "again": again, "after_again": after_again, "retried": retried, "after_retry": read_manifest(out)}


def test_batch_fits_every_session_and_records_the_broken_one(batch):
    code, out, err = batch["first"]
    records = batch["after_first"]
    assert code == 1, err  # a session failed
    assert sorted(records) == [f"lab/s{i:02d}" for i in range(NUM_SESSIONS)]
    done = [name for name, record in records.items() if record.status == DONE]
    assert len(done) == NUM_SESSIONS - 1 and BROKEN not in done
    for name in done:
        folder = batch["out"] / name
        assert {"fit.npz", "amass.npz", "calibration.json"} <= {p.name for p in folder.iterdir()}
        assert records[name].quality in ("good", "poor", "unusable")
        seconds = records[name].seconds
        assert seconds["fit_s"] > 0 and seconds["total_s"] >= seconds["fit_s"] + seconds["write_s"]
        with np.load(folder / "fit.npz") as fit:
            assert fit["joints"].shape == (NUM_FRAMES, 127, 3) and np.isfinite(fit["joints"]).all()
    broken = records[BROKEN]
    assert broken.status == FAILED and broken.quality is None
    assert broken.error.startswith("ValueError: ") and "other0" in broken.error, broken.error
    assert "\n" not in broken.error
    assert not batch["broken_folder"], "a failed session leaves nothing under OUT/<session>"
    assert f"{BROKEN}: failed: ValueError" in out
    assert "1 sessions failed" in err and "--retry-failed" in err


def test_manifest_is_one_json_line_per_session(batch):
    lines = (batch["out"] / "manifest.jsonl").read_text().splitlines()
    assert len(lines) == NUM_SESSIONS
    parsed = [json.loads(line) for line in lines]
    assert [p["session"] for p in parsed] == sorted(p["session"] for p in parsed)
    assert {"session", "status", "attempts", "started", "finished", "seconds", "quality", "error", "worker",
            "outputs"} == set(parsed[0])
    assert not [p for p in (batch["out"]).rglob("*") if p.name.startswith(".smplx-jax-tmp.")], \
        "no temporary file or folder is left behind"


def test_rerun_does_nothing(batch):
    code, out, err = batch["again"]
    assert code == 1  # the failed session is still failed
    assert "0 to run" in out and "5 done already" in out and "1 failed before" in out
    assert batch["after_again"] == batch["after_first"]
    for name, mtime in batch["mtimes"].items():
        assert (batch["out"] / name / "fit.npz").stat().st_mtime_ns == mtime, f"{name} was written again"


def test_retry_failed_runs_the_failed_session_only(batch):
    code, out, err = batch["retried"]
    assert code == 0, err
    assert "1 to run" in out and "5 done already" in out
    records = batch["after_retry"]
    assert records[BROKEN].status == DONE and records[BROKEN].error is None
    assert (batch["out"] / BROKEN / "fit.npz").is_file()
    for name in records:
        if name != BROKEN:
            assert records[name] == batch["after_first"][name]


def test_workers_share_the_compilation_cache_folder(batch):
    assert any(batch["cache"].iterdir()), "the workers wrote their compiled programs into --cache-dir"


# ---------------------------------------------------------------------------------------------------------------------
# Worker deaths, on Ray and on the local pool


def _crash_sessions(tmp_path: Path) -> list[Session]:
    return [Session(name, tmp_path) for name in ("crash-once", "crash-always", "bad-input", "plain")]


def _check_crash_outcome(out: Path, records: dict[str, Record]) -> None:
    once, always, bad, plain = (records[name] for name in ("crash-once", "crash-always", "bad-input", "plain"))
    assert once.status == DONE and once.attempts == 2
    assert {p.name for p in (out / "crash-once").iterdir()} == {"later-attempt.txt", "result.txt"}, \
        "the killed attempt's files are gone"
    assert always.status == FAILED and always.attempts == 2 and "worker died" in always.error
    assert not (out / "crash-always").exists() and not partial_folders(out, "crash-always")
    assert bad.status == FAILED and bad.attempts == 1 and bad.error == f"ValueError: {batch_jobs.BAD_INPUT}"
    assert plain.status == DONE and (out / "plain" / "result.txt").read_text() == "plain"
    assert read_manifest(out) == records


def test_a_worker_that_dies_is_retried_once_on_ray(ray_instance, tmp_path):
    out, markers = tmp_path / "out", tmp_path / "markers"
    out.mkdir(), markers.mkdir()
    job = functools.partial(batch_jobs.crash_job, markers=markers)
    records = run_batch(_crash_sessions(tmp_path), job, out, engine="ray", quiet=True)
    _check_crash_outcome(out, records)


def test_a_worker_that_dies_is_retried_once_in_the_local_pool(tmp_path):
    out, markers = tmp_path / "out", tmp_path / "markers"
    out.mkdir(), markers.mkdir()
    job = functools.partial(batch_jobs.crash_job, markers=markers)
    seen: list[str] = []
    records = run_batch(_crash_sessions(tmp_path), job, out, engine="local", workers=1, quiet=True,
                        on_record=lambda record: seen.append(record.session))
    _check_crash_outcome(out, records)
    assert sorted(seen) == sorted(records)


# ---------------------------------------------------------------------------------------------------------------------
# Sessions, plans, manifests and options


def test_sessions_are_found_at_any_depth(tmp_path):
    for name in ("a", "deep/er/b"):
        (tmp_path / name / "calibration").mkdir(parents=True)
    (tmp_path / "a" / "calibration" / "calib.toml").write_text("")
    (tmp_path / "a" / "keypoints.npz").write_bytes(b"")
    (tmp_path / "empty").mkdir()
    sessions = find_sessions(tmp_path)
    assert [s.name for s in sessions] == ["a", "deep/er/b"]
    inputs = session_inputs(sessions[0])
    assert inputs.calibration.name == "calib.toml" and inputs.keypoints.name == "keypoints.npz"
    with pytest.raises(FileNotFoundError, match=r"no calibration .*\.toml"):
        session_inputs(sessions[1])
    (tmp_path / "deep/er/b/calibration.json").write_text("{}")
    (tmp_path / "deep/er/b/videos").mkdir()
    (tmp_path / "deep/er/b/videos/cam0.mp4").write_bytes(b"")
    with pytest.raises(ValueError, match=r"1 videos in .*videos and no keypoints.npz; expected"):
        session_inputs(Session("deep/er/b", tmp_path / "deep/er/b"))
    (tmp_path / "deep/er/b/videos/cam1.mp4").write_bytes(b"")
    videos = session_inputs(Session("deep/er/b", tmp_path / "deep/er/b")).videos
    assert [v.name for v in videos] == ["cam0.mp4", "cam1.mp4"]


def test_a_root_without_sessions_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="batch root .*: folder not found"):
        find_sessions(tmp_path / "missing")
    (tmp_path / "x").mkdir()
    with pytest.raises(ValueError, match="no session found; expected folders with calibration/"):
        find_sessions(tmp_path)


def test_plan_skips_done_and_failed_sessions(tmp_path):
    from smplx_jax.batch._manifest import digest_outputs

    sessions = [Session(name, tmp_path) for name in ("a/1", "a/2", "b/1", "b/2")]
    (tmp_path / "a" / "1").mkdir(parents=True)  # b/1 is done but its folder is gone: it runs again
    (tmp_path / "a" / "1" / "fit.npz").write_bytes(b"a fit")
    records = {"a/1": Record("a/1", DONE, outputs=digest_outputs(tmp_path / "a" / "1")),
               "a/2": Record("a/2", FAILED), "b/1": Record("b/1", DONE, outputs={"fit.npz": "0" * 64})}
    plan = plan_batch(sessions, records, tmp_path)
    assert [s.name for s in plan.run] == ["b/1", "b/2"]
    assert [s.name for s in plan.done] == ["a/1"] and [s.name for s in plan.failed] == ["a/2"]
    assert list(plan.stale) == ["b/1"] and plan.stale["b/1"].endswith("b/1 is gone")
    plan = plan_batch(sessions, records, tmp_path, retry_failed=True, only=["a/*"])
    assert [s.name for s in plan.run] == ["a/2"] and [s.name for s in plan.excluded] == ["b/1", "b/2"]
    with pytest.raises(ValueError, match=r"--only 'c\*': matches no session"):
        plan_batch(sessions, records, tmp_path, only=["c*"])


def test_manifest_round_trip_and_bad_lines(tmp_path):
    records = {"s": Record("s", DONE, attempts=2, seconds={"fit_s": 1.5}, quality="good", worker="h:1"),
               "t": Record("t", FAILED, error="ValueError: x")}
    path = write_manifest(tmp_path, records)
    assert read_manifest(tmp_path) == records
    path.write_text(path.read_text() + "not json\n")
    with pytest.raises(ValueError, match=r"manifest.jsonl:3: not JSON"):
        read_manifest(tmp_path)
    path.write_text(json.dumps({"session": "s", "status": "running"}) + "\n")
    with pytest.raises(ValueError, match=r"manifest.jsonl:1: field 'status' is 'running'; expected one of"):
        read_manifest(tmp_path)
    path.write_text(json.dumps({"status": "done"}) + "\n")
    with pytest.raises(ValueError, match=r"manifest.jsonl:1: field 'session' is None"):
        read_manifest(tmp_path)
    path.write_text("[1]\n")
    with pytest.raises(ValueError, match=r"manifest.jsonl:1: a JSON list"):
        read_manifest(tmp_path)


def test_engine_and_resource_options_are_checked(monkeypatch):
    with pytest.raises(ValueError, match="--engine 'spark': expected one of"):
        choose_engine("spark", None)
    with pytest.raises(ValueError, match="--address ray://h:1: a cluster needs the Ray engine"):
        choose_engine("local", "ray://h:1")
    with pytest.raises(ValueError, match="--cpus-per-session 0: expected"):
        Resources(cpus=0)
    with pytest.raises(ValueError, match="--gpus-per-session -1: expected"):
        Resources(gpus=-1)
    with pytest.raises(ValueError, match="--workers 0: expected at least 1"):
        run_batch([], batch_jobs.crash_job, Path("."), engine="local", workers=0)
    monkeypatch.setattr(_engine, "ray_available", lambda: False)
    assert choose_engine("auto", None) == "local", "without Ray the default is the local pool"
    with pytest.raises(ValueError, match="Ray is not installed; pip install 'smplx-jax\\[cluster\\]'"):
        choose_engine("ray", None)


def test_cli_errors_are_one_line(tmp_path, root):
    code, _, err = run_cli(["batch", str(tmp_path / "none"), "--out", str(tmp_path / "o")])
    assert code == 2 and "smplx-jax batch: error: batch root" in err and "folder not found" in err
    code, _, err = run_cli(["batch", str(root), "--out", str(tmp_path / "o"), "--only", "zzz*"])
    assert code == 2 and "--only 'zzz*': matches no session" in err
    code, _, err = run_cli(["batch", str(root), "--out", str(tmp_path / "o"), "--workers", "0"])
    assert code == 2 and "--workers 0: expected at least 1" in err
    assert "Traceback" not in err



# ---------------------------------------------------------------------------------------------------------------------
# No child outlives the command (issue 23): a real `smplx-jax batch` process, its children read from /proc


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (zombies not counted), read from /proc."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z":
                parents[int(entry.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


def _cmdline(pid: int) -> str:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


@pytest.mark.slow  # starts a real batch (spawn worker importing JAX): ~15-30 s
@pytest.mark.parametrize("signal_name", ["SIGKILL", "SIGTERM"])
def test_batch_workers_end_with_the_command(root, tmp_path, signal_name):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "smplx_jax.cli", "batch", str(root), "--out", str(out),
                                "--engine", "local", "--workers", "1", "--only", "lab/s00", *FIT_ARGS],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "SMPLX_JAX_CACHE": "off"})
    try:
        deadline = time.monotonic() + 120
        while True:  # the spawn worker has started its session (its temporary folder is there)
            children = _children(process.pid)
            started = out.is_dir() and any(p.name.startswith(".smplx-jax-tmp.") for p in (out / "lab").glob("*")) \
                if (out / "lab").is_dir() else False
            if started and any("multiprocessing" in _cmdline(pid) for pid in children):
                break
            assert process.poll() is None, process.communicate()[1]
            assert time.monotonic() < deadline, "the batch worker never started its session"
            time.sleep(0.1)
        children = _children(process.pid)
        assert any("spawn_main" in _cmdline(pid) for pid in children), [_cmdline(pid) for pid in children]
        process.send_signal(getattr(signal, signal_name))
        err = process.communicate(timeout=60)[1]
        deadline = time.monotonic() + 15
        while _alive(children) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = _alive(children)
    finally:
        for pid in _alive(_children(process.pid)) | ({process.pid} if process.poll() is None else set()):
            os.kill(pid, signal.SIGKILL)
        process.wait()
    assert not left, f"alive after the batch ended: {[_cmdline(pid) for pid in left]}"
    if signal_name == "SIGTERM":
        assert process.returncode == 143 and "smplx-jax batch: interrupted" in err, err
        assert not [p for p in out.rglob("*") if p.name.startswith(".smplx-jax-tmp.")], "the session's temporary " \
            "folder is removed"
        assert "lab/s00" not in read_manifest(out) or read_manifest(out)["lab/s00"].status != DONE


# ---------------------------------------------------------------------------------------------------------------------
# A rerun trusts the disk, not the manifest; walking ROOT is safe for any tree (issue 23)


def test_a_rerun_runs_the_sessions_whose_outputs_are_gone_or_changed(tmp_path):
    """After `rm OUT/s5/...; echo garbage > OUT/s6/...` (and a manifest line without outputs, and a deleted
    folder), those sessions are not done: they run again, each with the reason; the untouched ones stay done."""
    from smplx_jax.batch import check_outputs

    out, markers = tmp_path / "out", tmp_path / "markers"
    out.mkdir(), markers.mkdir()
    names = ["plain-1", "plain-2", "plain-3", "plain-4", "plain-5"]
    job = functools.partial(batch_jobs.crash_job, markers=markers)
    records = run_batch([Session(name, tmp_path) for name in names], job, out, engine="local", workers=1,
                        quiet=True)
    assert all(records[name].status == DONE for name in names)
    assert set(records["plain-1"].outputs) == {"first-attempt.txt", "result.txt"}
    sessions = [Session(name, tmp_path) for name in names]
    assert [s.name for s in plan_batch(sessions, read_manifest(out), out).run] == []
    (out / "plain-2" / "result.txt").unlink()
    (out / "plain-3" / "result.txt").write_text("garbage")
    import shutil
    shutil.rmtree(out / "plain-4")
    manifest = read_manifest(out)
    manifest["plain-5"] = Record("plain-5", DONE)  # a line of an older manifest: no outputs to check against
    write_manifest(out, manifest)
    plan = plan_batch(sessions, read_manifest(out), out)
    assert [s.name for s in plan.run] == ["plain-2", "plain-3", "plain-4", "plain-5"]
    assert [s.name for s in plan.done] == ["plain-1"]
    assert plan.stale["plain-2"].endswith("result.txt is missing")
    assert plan.stale["plain-3"].endswith("result.txt has changed since it was written")
    assert plan.stale["plain-4"].endswith("plain-4 is gone")
    assert "lists no outputs" in plan.stale["plain-5"]
    assert check_outputs(out / "plain-1", read_manifest(out)["plain-1"]) is None


def test_manifest_outputs_field_is_checked(tmp_path):
    write_manifest(tmp_path, {})
    (tmp_path / "manifest.jsonl").write_text(json.dumps({"session": "s", "status": "done", "outputs": [1]}) + "\n")
    with pytest.raises(ValueError, match=r"manifest.jsonl:1: field 'outputs' is \[1\]; expected an object"):
        read_manifest(tmp_path)


def _session(folder: Path) -> None:
    (folder / "calibration").mkdir(parents=True)
    (folder / "calibration" / "calibration.json").write_text("{}")
    (folder / "keypoints.npz").write_bytes(b"")


def test_walking_root_survives_links_out_and_nested_sessions(tmp_path):
    root = tmp_path / "root"
    for name in ("a/s1", "b/s2"):
        _session(root / name)
    _session(root / "a" / "s1" / "inner")  # a session inside a session: part of the outer one
    (root / "a" / "loop").symlink_to(root, target_is_directory=True)  # a link back up the tree
    (root / "b" / "again").symlink_to(root / "b" / "s2", target_is_directory=True)  # a second way to one session
    (root / "broken").symlink_to(tmp_path / "nowhere", target_is_directory=True)
    out = root / "out"  # OUT inside ROOT, holding a finished session (calibration.json, keypoints.npz, ...)
    (out / "a" / "s1").mkdir(parents=True)
    (out / "a" / "s1" / "calibration.json").write_text("{}")
    (out / "a" / "s1" / "keypoints.npz").write_bytes(b"")
    names = [s.name for s in find_sessions(root, exclude=[out])]
    assert names in (["a/s1", "b/again"], ["a/s1", "b/s2"]), names
    assert "out/a/s1" in [s.name for s in find_sessions(root)], "without exclude OUT's folders look like sessions"


def test_batch_does_not_take_its_out_for_sessions(tmp_path):
    root = tmp_path / "root"
    _session(root / "s1")
    (root / "out" / "s1").mkdir(parents=True)  # a finished session's outputs under OUT inside ROOT
    (root / "out" / "s1" / "calibration.json").write_text("{}")
    code, _, err = run_cli(["batch", str(root), "--out", str(root / "out"), "--only", "zzz"])
    assert code == 2 and "the sessions are ['s1']" in err, err


@pytest.mark.parametrize("out, how", [("{r}", "is the input ROOT session s1"),
                                      ("{r}/s1/out", "lies inside the input ROOT session s1"),
                                      ("{r}/s1/..", "is the input ROOT session s1")])
def test_batch_refuses_an_out_that_replaces_its_sessions(tmp_path, out, how):
    root = tmp_path / "root"
    _session(root / "s1")
    _session(root / "s2")
    before = sorted(str(p) for p in root.rglob("*"))
    code, stdout, err = run_cli(["batch", str(root), "--out", out.format(r=root)])
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and how in lines[0] and "Traceback" not in err, err
    assert sorted(str(p) for p in root.rglob("*")) == before, "nothing written, nothing replaced"
