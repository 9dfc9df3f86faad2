"""Hostile input to every command (issue 15): each case exits 2 with exactly one stderr line
`smplx-jax COMMAND: error: ...` naming the file, option or field, no traceback, and writes nothing (the input and
output folders are byte for byte as before, "wrote" is never printed).

Every case must fail before any fit, detection or rendering runs (the file stays well under ~30 s); the inputs are
tiny: the Pose2Sim calibrations and a keypoint file from tests/data, a synthetic fit.npz, 3-frame 64x48 videos. Output
paths are tried as a folder where a file is wanted, a file where a folder is wanted, a path under a file, a missing
folder and an unwritable folder, for every option that names one.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from smplx_jax.cameras import Cameras
from smplx_jax.io import load_cameras, save_cameras, save_fit
from test_cli_fit import run_cli
from test_io_calibration import write_easymocap
from test_io_results import fit_kwargs

DATA = Path(__file__).parent / "data" / "pose2sim_demo"
OTHER_NAMES = ("north", "east", "south", "west")
"""Camera names of `other_names.json`: the demo's four cameras under names that no camera-pairing rule pairs."""
FIT_FPS = 60.0
"""Frame rate of the synthetic fit (`fit_kwargs`) and of the videos made to match it."""
LONG = "x" * 300
"""A file name part over every usual file system's limit (255 bytes)."""


def write_video(path: Path, fps: float, frames: int = 3, size: tuple[int, int] = (64, 48)) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    for index in range(frames):
        writer.write(np.full((size[1], size[0], 3), 40 * index, np.uint8))
    writer.release()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """One folder of valid and damaged input files, shared by every case (each case checks that it is unchanged)."""
    folder = tmp_path_factory.mktemp("inputs")
    shutil.copy(DATA / "Calib.qca.txt", folder / "calib.qca.txt")  # cam01..cam04
    shutil.copy(DATA / "keypoints_3views_12frames.npz", folder / "keypoints.npz")  # cam01..cam03, 12 frames
    cameras = load_cameras(folder / "calib.qca.txt")
    save_cameras(cameras, folder / "calib.json")
    save_cameras(Cameras(OTHER_NAMES, cameras.image_size, cameras.K, cameras.dist, cameras.R, cameras.t),
                 folder / "other_names.json")  # names that pair with none of cam01..cam03, even once normalised
    calibration = json.loads((folder / "calib.json").read_text())
    calibration["cameras"][1]["R"] = [[2, 0, 0], [0, 1, 0], [0, 0, 1]]
    (folder / "not_rotation.json").write_text(json.dumps(calibration))
    (folder / "easymocap").mkdir()
    write_easymocap(cameras, folder / "easymocap")
    text = (folder / "easymocap" / "intri.yml").read_text()
    (folder / "easymocap" / "intri.yml").write_text(text[: len(text) // 2])

    save_fit(folder / "fit.npz", **fit_kwargs())  # cam01, cam02; 4 frames at FIT_FPS
    data = (folder / "fit.npz").read_bytes()
    (folder / "cut.npz").write_bytes(data[: len(data) // 2])
    with np.load(folder / "fit.npz") as fit:
        arrays = {key: fit[key] for key in fit.files}
    np.savez(folder / "string_joints.npz", **{**arrays, "joints": arrays["joints"].astype(str)})
    np.savez(folder / "flat_joints.npz", joints=arrays["joints"].reshape(-1))
    np.savez(folder / "no_joints.npz", vertices=np.zeros((4, 10, 3)))
    np.savez(folder / "gt.npz", joints=np.linspace(0.0, 1.7, 4 * 127 * 3).reshape(4, 127, 3))

    for name in ("cam01", "cam02"):
        write_video(folder / f"{name}.mp4", FIT_FPS)
    (folder / "slow").mkdir()
    write_video(folder / "slow" / "cam01.mp4", FIT_FPS / 2)
    (folder / "garbage.mp4").write_bytes(b"not a video " * 20)
    for real, names in (("real", ("cam01", "cam02", "cam03")), ("pair", ("cam01", "cam02"))):  # for demo --real
        (folder / real / "calibration").mkdir(parents=True)
        (folder / real / "videos").mkdir()
        shutil.copy(DATA / "Calib.qca.txt", folder / real / "calibration" / "calib.qca.txt")
        for name in names:
            write_video(folder / real / "videos" / f"{name}.mp4", FIT_FPS)
    (folder / "broken").mkdir()
    (folder / "broken" / "cam02.mp4").write_bytes(b"not a video " * 20)
    (folder / "afile").write_text("a file, not a folder")
    (folder / "folder.npz").mkdir()  # folders named like the files wanted
    (folder / "folder.obj").mkdir()
    (folder / "folder.mp4").mkdir()
    (folder / "folder.json").mkdir()
    (folder / "empty").mkdir()
    (folder / "taken.npz.partial").write_text("a file where detect keeps its resume folder")
    return folder


def _can_write(folder: Path) -> bool:
    probe = folder / "probe"
    try:
        probe.write_text("")
    except OSError:
        return False
    probe.unlink()
    return True


@pytest.fixture(scope="module")
def unwritable(tmp_path_factory):
    """A folder nobody may write in: a read-only folder, or for root (who writes anywhere) /sys."""
    folder = tmp_path_factory.mktemp("readonly")
    folder.chmod(0o555)
    try:
        if not _can_write(folder):
            yield folder
        elif Path("/sys").is_dir() and not _can_write(Path("/sys")):
            yield Path("/sys")
        else:
            pytest.skip("no unwritable folder on this machine (running as root without /sys)")
    finally:
        folder.chmod(0o755)


def tree(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` with its bytes (None for a folder)."""
    return {str(path.relative_to(folder)): None if path.is_dir() else path.read_bytes()
            for path in sorted(folder.rglob("*"))}


FOLDER_COMMANDS = ("fit", "run", "demo")
"""Commands whose --out is a folder (`check_out_dir` creates it before the slower input checks)."""

# (case id, command line with {i} the inputs folder, {o} an empty output folder and {ro} an unwritable one,
#  fragments the error line must contain)
CASES = [
    # batch ROOT --out OUT
    ("batch: ROOT missing", "batch {i}/absent --out {o}/b", ["batch root", "absent: folder not found"]),
    ("batch: ROOT without sessions", "batch {i}/folder.json --out {o}/b", ["no session found"]),
    ("batch: --workers 0", "batch {i}/folder.json --out {o}/b --workers 0", ["--workers 0"]),
    ("batch: --landmarks-from missing", "batch {i}/folder.json --out {o}/b --landmarks-from {i}/absent.npz",
     ["--landmarks-from", "absent.npz: file not found"]),
    # convert IN OUT
    ("convert: IN missing", "convert {i}/absent.json {o}/c.json", ["absent.json: calibration file not found"]),
    ("convert: IN not a calibration", "convert {i}/fit.npz {o}/c.json", ["fit.npz: not a text file"]),
    ("convert: IN truncated EasyMocap", "convert {i}/easymocap {o}/c.json", ["intri.yml"]),
    ("convert: IN not a rotation", "convert {i}/not_rotation.json {o}/c.json",
     ["not_rotation.json: camera 'cam02' field 'R' is not a rotation"]),
    ("convert: OUT format unknown", "convert {i}/calib.json {o}/c.txt", ["c.txt: cannot tell the calibration format"]),
    ("convert: OUT under a file", "convert {i}/calib.json {i}/afile/c.json", ["OUT ", "afile is a file"]),
    ("convert: OUT folder missing", "convert {i}/calib.json {o}/missing/c.toml", ["OUT ", "missing does not exist"]),
    ("convert: OUT a folder", "convert {i}/calib.json {i}/folder.json --format json",
     ["OUT ", "folder.json: is a directory"]),
    ("convert: OUT EasyMocap folder a file", "convert {i}/calib.json {i}/afile --format easymocap",
     ["OUT ", "afile is a file"]),
    ("convert: OUT unwritable", "convert {i}/calib.json {ro}/c.json", ["OUT ", "cannot write in folder"]),
    ("convert: OUT new EasyMocap folder, parent missing", "convert {i}/calib.json {o}/missing/new --format easymocap",
     ["OUT ", "missing does not exist"]),
    ("convert: OUT new EasyMocap folder, parent unwritable", "convert {i}/calib.json {ro}/new --format easymocap",
     ["OUT ", "cannot write in folder"]),
    # export FIT
    ("export: nothing to export", "export {i}/fit.npz", ["nothing to export"]),
    ("export: FIT missing", "export {i}/absent.npz --trc {o}/j.trc", ["absent.npz: file not found"]),
    ("export: FIT truncated", "export {i}/cut.npz --trc {o}/j.trc", ["cut.npz: not a readable .npz file"]),
    ("export: FIT joints as text", "export {i}/string_joints.npz --trc {o}/j.trc",
     ["string_joints.npz: joints: dtype"]),
    ("export: --trc a folder", "export {i}/fit.npz --trc {o}", ["--trc ", "is a directory"]),
    ("export: --bvh under a file", "export {i}/fit.npz --bvh {i}/afile/a.bvh", ["--bvh ", "afile is a file"]),
    ("export: --glb folder missing", "export {i}/fit.npz --glb {o}/missing/a.glb",
     ["--glb ", "missing does not exist"]),
    ("export: --trc-landmarks unwritable", "export {i}/fit.npz --trc-landmarks {ro}/l.trc",
     ["--trc-landmarks ", "cannot write in folder"]),
    ("export: one file for two exports", "export {i}/fit.npz --trc {o}/a.trc --trc-landmarks {o}/a.trc",
     ["--trc ", "also given to --trc-landmarks"]),
    ("export: TRC in cm", "export {i}/fit.npz --trc {o}/j.trc --units cm", ["--units cm"]),
    ("export: not the fit's model", "export {i}/fit.npz --bvh {o}/a.bvh", ["is not the fit's model", "--model"]),
    ("export: not the fit's model, a TRC first", "export {i}/fit.npz --glb {o}/z.glb --trc {o}/z.trc",
     ["is not the fit's model", "--model"]),
    ("export: not the fit's model, every export", "export {i}/fit.npz --trc {o}/z.trc --bvh {o}/z.bvh "
     "--trc-landmarks {o}/l.trc --glb {o}/z.glb", ["is not the fit's model", "--model"]),
    ("export: one file for two exports, spelt otherwise", "export {i}/fit.npz --trc {o}/a.trc --trc-landmarks "
     "{o}/../out/a.trc", ["--trc ", "also given to --trc-landmarks"]),
    # forward
    ("forward: --out not a mesh", "forward --out {o}/mesh.stl", ["--out ", "expected a .obj or .ply"]),
    ("forward: --out a folder", "forward --out {i}/folder.obj", ["--out ", "folder.obj: is a directory"]),
    ("forward: --out under a file", "forward --out {i}/afile/m.obj", ["--out ", "afile is a file"]),
    ("forward: --out unwritable", "forward --out {ro}/m.obj", ["--out ", "cannot write in folder"]),
    ("forward: --model missing", "forward --out {o}/m.obj --model {i}/absent.npz", ["absent.npz: model file not found"]),
    ("forward: --model not a model", "forward --out {o}/m.obj --model {i}/fit.npz", ["fit.npz: missing key 'v_template'"]),
    # eval
    ("eval: --fit missing", "eval --fit {i}/absent.npz --gt {i}/gt.npz", ["absent.npz does not exist"]),
    ("eval: --gt truncated", "eval --fit {i}/fit.npz --gt {i}/cut.npz", ["cut.npz: not a readable .npz file"]),
    ("eval: --gt without joints", "eval --fit {i}/fit.npz --gt {i}/no_joints.npz", ["no_joints.npz has no 'joints'"]),
    ("eval: --fit joints flat", "eval --fit {i}/flat_joints.npz --gt {i}/gt.npz", ["flat_joints.npz", "joints"]),
    ("eval: --json under a file", "eval --fit {i}/fit.npz --gt {i}/gt.npz --json {i}/afile/m.json",
     ["--json ", "afile is a file"]),
    ("eval: --json folder missing", "eval --fit {i}/fit.npz --gt {i}/gt.npz --json {o}/missing/m.json",
     ["--json ", "missing does not exist"]),
    ("eval: --json unwritable", "eval --fit {i}/fit.npz --gt {i}/gt.npz --json {ro}/m.json",
     ["--json ", "cannot write in folder"]),
    # detect (all refused before MediaPipe starts)
    ("detect: video missing", "detect {i}/absent.mp4 --out {o}/k.npz", ["absent.mp4' does not exist"]),
    ("detect: video not a video", "detect {i}/garbage.mp4 --out {o}/k.npz", ["garbage.mp4' could not be opened"]),
    ("detect: --out not .npz", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {o}/k.txt", ["--out ", "expected a .npz"]),
    ("detect: --out a folder", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {i}/folder.npz",
     ["--out ", "folder.npz: is a directory"]),
    ("detect: --out under a file", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {i}/afile/k.npz",
     ["--out ", "afile is a file"]),
    ("detect: --out unwritable", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {ro}/k.npz",
     ["--out ", "cannot write in folder"]),
    ("detect: resume folder a file", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {i}/taken.npz",
     ["--out ", "taken.npz.partial is a file"]),
    ("detect: --preview not .png", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {o}/k.npz --preview {o}/p.jpg",
     ["--preview ", "expected a .png"]),
    ("detect: --preview under a file", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {o}/k.npz --preview {i}/afile/p.png",
     ["--preview ", "afile is a file"]),
    ("detect: --rotate 45", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {o}/k.npz --rotate 45", ["--rotate", "45"]),
    ("detect: --frames reversed", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {o}/k.npz --frames 2:1", ["--frames"]),
    ("detect: --frames past the end", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {o}/k.npz --frames 0:99",
     ["--frames 0:99", "only 3 frames"]),
    ("detect: --workers 0", "detect {i}/cam01.mp4 {i}/cam02.mp4 --out {o}/k.npz --workers 0", ["--workers 0"]),
    ("detect: same camera twice", "detect {i}/cam01.mp4 {i}/cam01.mp4 --out {o}/k.npz", ["must be distinct"]),
    # render
    ("render: nothing to write", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4",
     ["nothing to write"]),
    ("render: --out not .mp4", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     "--out {o}/o.avi", ["--out ", "expected a .mp4"]),
    ("render: --out a folder", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     "--out {i}/folder.mp4", ["--out ", "folder.mp4: is a directory"]),
    ("render: --out under a file", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     "--out {i}/afile/o.mp4", ["--out ", "afile is a file"]),
    ("render: --out unwritable", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     "--out {ro}/o.mp4", ["--out ", "cannot write in folder"]),
    ("render: --png folder missing", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     "--png {o}/missing/o.png", ["--png ", "missing does not exist"]),
    ("render: --report under a file", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     "--png {o}/o.png --report {i}/afile/r.png", ["--report ", "afile is a file"]),
    ("render: --fit truncated", "render --fit {i}/cut.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     "--png {o}/o.png", ["cut.npz: not a readable .npz file"]),
    ("render: --calib missing", "render --fit {i}/fit.npz --calib {i}/absent.toml --videos {i}/cam01.mp4 "
     "--png {o}/o.png", ["absent.toml: calibration file not found"]),
    ("render: calibration not the fit's", "render --fit {i}/fit.npz --calib {i}/other_names.json --videos "
     "{i}/cam01.mp4 --png {o}/o.png",
     ["other_names.json", "['cam01', 'cam02']", str(list(OTHER_NAMES)), "--by-order"]),
    ("render: video missing", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/absent/cam01.mp4 "
     "--png {o}/o.png", ["cam01.mp4 does not exist"]),
    ("render: video at another frame rate", "render --fit {i}/fit.npz --calib {i}/calib.json "
     "--videos {i}/slow/cam01.mp4 --png {o}/o.png", ["cam01.mp4: 30 frames/s", "60 frames/s"]),
    ("render: --frame past the fit", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     "--png {o}/o.png --frame 9", ["--frame 9", "has frames 0..3"]),
    ("render: --alpha 2", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     "--png {o}/o.png --alpha 2", ["--alpha 2"]),
    ("render: --keypoints truncated", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     "--png {o}/o.png --keypoints {i}/cut.npz", ["cut.npz: not a readable .npz file"]),
    # view (writes nothing; refused before a server starts)
    ("view: FIT missing", "view {i}/absent.npz", ["absent.npz: file not found"]),
    ("view: FIT truncated", "view {i}/cut.npz", ["cut.npz: not a readable .npz file"]),
    ("view: --port out of range", "view {i}/fit.npz --port 70000", ["--port 70000"]),
    ("view: --calib not a calibration", "view {i}/fit.npz --calib {i}/fit.npz", ["fit.npz: not a text file"]),
    ("view: --keypoints-start negative", "view {i}/fit.npz --keypoints-start -1", ["--keypoints-start -1"]),
    # fit (the readers' own cases are in test_io_hostile.py)
    ("fit: --out a file", "fit --calib {i}/calib.json --keypoints {i}/keypoints.npz --out {i}/afile",
     ["--out ", "afile: is a file"]),
    ("fit: --out unwritable", "fit --calib {i}/calib.json --keypoints {i}/keypoints.npz --out {ro}/fit",
     ["--out ", "cannot write there"]),
    ("fit: --frames reversed", "fit --calib {i}/calib.json --keypoints {i}/keypoints.npz --out {o}/f --frames 10:5",
     ["--frames 10:5", "12 frames"]),
    ("fit: --cameras unknown", "fit --calib {i}/calib.json --keypoints {i}/keypoints.npz --out {o}/f --cameras cam09",
     ["--cameras", "cam09", "keypoints.npz"]),
    ("fit: --iterations 0", "fit --calib {i}/calib.json --keypoints {i}/keypoints.npz --out {o}/f --iterations 0",
     ["--iterations 0"]),
    ("fit: --smooth negative", "fit --calib {i}/calib.json --keypoints {i}/keypoints.npz --out {o}/f --smooth -1",
     ["--smooth -1"]),
    ("fit: keypoints are a fit", "fit --calib {i}/calib.json --keypoints {i}/fit.npz --out {o}/f",
     ["fit.npz: missing keys"]),
    ("fit: calibration not a rotation", "fit --calib {i}/not_rotation.json --keypoints {i}/keypoints.npz --out {o}/f",
     ["not_rotation.json", "'R' is not a rotation"]),
    ("fit: cameras not in the calibration", "fit --calib {i}/other_names.json --keypoints {i}/keypoints.npz "
     "--out {o}/f", ["['cam01', 'cam02', 'cam03'] do not pair with those of the calibration", str(list(OTHER_NAMES)),
                     "--by-order"]),
    ("fit: --by-order with other counts", "fit --calib {i}/calib.json --keypoints {i}/keypoints.npz --out {o}/f "
     "--by-order", ["4 cameras", "3"]),
    ("fit: --model not a model", "fit --calib {i}/calib.json --keypoints {i}/keypoints.npz --out {o}/f "
     "--model {i}/fit.npz", ["fit.npz: missing key 'v_template'"]),
    ("fit: --landmarks-from truncated", "fit --calib {i}/calib.json --keypoints {i}/keypoints.npz --out {o}/f "
     "--landmarks-from {i}/cut.npz", ["cut.npz: not a readable .npz file"]),
    # run (refused before detection)
    ("run: one video", "run --calib {i}/calib.json --videos {i}/cam01.mp4 --out {o}/r", ["1 video given"]),
    ("run: video missing", "run --calib {i}/calib.json --videos {i}/cam01.mp4 {i}/absent.mp4 --out {o}/r",
     ["absent.mp4 does not exist"]),
    ("run: camera twice", "run --calib {i}/calib.json --videos {i}/cam01.mp4 {i}/slow/cam01.mp4 --out {o}/r",
     ["['cam01'] repeat"]),
    ("run: videos not in the calibration", "run --calib {i}/other_names.json --videos {i}/cam01.mp4 "
     "{i}/cam02.mp4 --out {o}/r", ["videos (file names without suffix) ['cam01', 'cam02']", "do not pair",
                                   str(list(OTHER_NAMES)), "--by-order"]),
    ("run: video not a video", "run --calib {i}/calib.json --videos {i}/cam01.mp4 {i}/broken/cam02.mp4 --out {o}/r",
     ["cam02.mp4' could not be opened"]),
    ("run: --out a file", "run --calib {i}/calib.json --videos {i}/cam01.mp4 {i}/cam02.mp4 --out {i}/afile",
     ["--out ", "afile: is a file"]),
    ("run: --out unwritable", "run --calib {i}/calib.json --videos {i}/cam01.mp4 {i}/cam02.mp4 --out {ro}/r",
     ["--out ", "cannot write there"]),
    ("run: --frames reversed", "run --calib {i}/calib.json --videos {i}/cam01.mp4 {i}/cam02.mp4 --out {o}/r "
     "--frames 2:1", ["--frames"]),
    ("run: --model not a model", "run --calib {i}/calib.json --videos {i}/cam01.mp4 {i}/cam02.mp4 --out {o}/r "
     "--model {i}/fit.npz", ["fit.npz: missing key 'v_template'"]),
    ("run: --landmarks-from without offsets", "run --calib {i}/calib.json --videos {i}/cam01.mp4 {i}/cam02.mp4 "
     "--out {o}/r --landmarks-from {i}/fit.npz", ["--landmarks-from", "no 'extra/landmark_offsets'"]),
    ("run: --calib missing", "run --calib {i}/absent.toml --videos {i}/cam01.mp4 {i}/cam02.mp4 --out {o}/r",
     ["absent.toml: calibration file not found"]),
    # demo
    ("demo: --out a file", "demo --out {i}/afile", ["--out ", "afile: is a file"]),
    ("demo: --out unwritable", "demo --out {ro}/d", ["--out ", "cannot write there"]),
    ("demo: one camera", "demo --out {o}/d --cameras 1", ["--cameras 1"]),
    ("demo: no frames", "demo --out {o}/d --frames 0", ["--frames 0"]),
    ("demo: negative noise", "demo --out {o}/d --noise -1", ["--noise -1"]),
    ("demo: --real missing", "demo --out {o}/d --real {i}/absent", ["--real ", "absent: folder not found"]),
    ("demo: --real without a calibration", "demo --out {o}/d --real {i}/empty", ["--real ", "no calibration"]),
    ("demo: --real with two videos", "demo --out {o}/d --real {i}/pair", ["--real ", "2 videos found"]),
    ("demo: --held-out unknown", "demo --out {o}/d --real {i}/real --held-out cam09", ["--held-out 'cam09'"]),
    ("demo: --held-out without --real", "demo --out {o}/d --held-out cam01", ["--held-out", "need --real"]),
    ("demo: --model not a model", "demo --out {o}/d --model {i}/fit.npz", ["fit.npz: missing key 'v_template'"]),
    ("demo: --real, --model not a model", "demo --out {o}/d --real {i}/real --model {i}/fit.npz",
     ["fit.npz: missing key 'v_template'"]),
    # names over the file system's limit (issue 23): refused before any work, the option and the limit named
    ("forward: --out name too long", f"forward --out {{o}}/{LONG}.obj", ["--out ", "304 bytes long", "at most 255"]),
    ("convert: OUT name too long", f"convert {{i}}/calib.json {{o}}/{LONG}.json", ["OUT ", "305 bytes long"]),
    ("export: --glb name too long", f"export {{i}}/fit.npz --glb {{o}}/{LONG}.glb", ["--glb ", "304 bytes long"]),
    ("eval: --json name too long", f"eval --fit {{i}}/fit.npz --gt {{i}}/gt.npz --json {{o}}/{LONG}.json",
     ["--json ", "305 bytes long"]),
    ("render: --png name too long", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {i}/cam01.mp4 "
     f"--png {{o}}/{LONG}.png", ["--png ", "304 bytes long"]),
    ("detect: --out name too long", f"detect {{i}}/cam01.mp4 {{i}}/cam02.mp4 --out {{o}}/{LONG}.npz",
     ["--out ", "304 bytes long"]),
    ("fit: --out name too long", f"fit --calib {{i}}/calib.json --keypoints {{i}}/keypoints.npz --out {{o}}/{LONG}",
     ["--out ", "its file name is 300 bytes long"]),
    ("batch: --out name too long", f"batch {{i}}/real --out {{o}}/{LONG}", ["--out ", "its file name is 300 bytes long"]),
]


@pytest.mark.parametrize("command, fragments", [(line, fragments) for _, line, fragments in CASES],
                         ids=[name for name, _, _ in CASES])
def test_refused_in_one_line_and_nothing_written(inputs, tmp_path, request, command, fragments):
    places = {"i": str(inputs), "o": str(tmp_path / "out")}
    if "{ro}" in command:
        places["ro"] = str(request.getfixturevalue("unwritable"))
    (tmp_path / "out").mkdir()
    argv = [part.format(**places) for part in command.split()]
    before = tree(inputs), tree(tmp_path)
    code, out, err = run_cli(argv)
    warning = f"smplx-jax {argv[0]}: warning: "
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith(warning)]
    assert code == 2, (code, err)
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith(f"smplx-jax {argv[0]}: error: "), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert "wrote" not in out + err, out + err
    after = tree(inputs), tree(tmp_path)
    if argv[0] in FOLDER_COMMANDS:  # these create their --out folder once it is checked: it may stay, empty
        made = Path(argv[argv.index("--out") + 1])
        for folder, files_before, files_after in zip((inputs, tmp_path), before, after):
            key = str(made.relative_to(folder)) if made.is_relative_to(folder) else None
            if key not in files_before and files_after.get(key, b"") is None:  # a new folder; files in it differ
                del files_after[key]
    assert after == before, "a refused command wrote or removed files"
    for part in argv:
        if "ro" in places and part.startswith(places["ro"]):
            assert not Path(part).exists(), part


def test_the_suite_reaches_every_command():
    """Every command of the CLI has hostile cases here (the readers' own are in test_io_hostile.py)."""
    from smplx_jax.cli import COMMANDS

    tried = {line.split()[0] for _, line, _ in CASES}
    assert tried == set(COMMANDS), set(COMMANDS) ^ tried


# ---------------------------------------------------------------------------------------------------------------------
# No command replaces one of its own inputs (issue 23): refused in one line naming both, before any work


@pytest.fixture(scope="module")
def own_inputs(inputs, tmp_path_factory) -> Path:
    """io/: inputs named as the commands name their outputs (calibration.json, fit.npz, ...), a valid EasyMocap
    folder, a --real folder whose calibration is calibration.json, a video in a detect resume folder, and link/ -> io/."""
    base = tmp_path_factory.mktemp("own")
    io = base / "io"
    io.mkdir()
    shutil.copy(inputs / "calib.json", io / "calibration.json")
    for name in ("keypoints.npz", "fit.npz", "gt.npz", "cam01.mp4", "cam02.mp4"):
        shutil.copy(inputs / name, io / name)
    (io / "easymocap").mkdir()
    write_easymocap(load_cameras(inputs / "calib.json"), io / "easymocap")
    (io / "real" / "calibration").mkdir(parents=True)
    shutil.copy(inputs / "calib.json", io / "real" / "calibration" / "calibration.json")
    shutil.copytree(inputs / "real" / "videos", io / "real" / "videos")
    (io / "k.npz.partial").mkdir()
    shutil.copy(inputs / "cam01.mp4", io / "k.npz.partial" / "cam01.mp4")
    (base / "link").symlink_to(io, target_is_directory=True)
    return base


OWN_INPUT_CASES = [
    ("fit: --out beside its calibration.json", "fit --calib {t}/io/calibration.json --keypoints {t}/io/keypoints.npz "
     "--out {t}/io", ["--out ", "calibration.json: is the input --calib"]),
    ("fit: --out through a link", "fit --calib {t}/io/calibration.json --keypoints {t}/io/keypoints.npz "
     "--out {t}/link", ["--out ", "is the input --calib"]),
    ("fit: --landmarks-from the fit it replaces", "fit --calib {i}/calib.json --keypoints {i}/keypoints.npz "
     "--out {t}/io --landmarks-from {t}/io/fit.npz", ["--out ", "fit.npz: is the input --landmarks-from"]),
    ("fit: --out inside an EasyMocap calibration", "fit --calib {t}/io/easymocap --keypoints {i}/keypoints.npz "
     "--out {t}/io/easymocap", ["--out ", "lies inside the input --calib"]),
    ("run: --out beside its calibration.json", "run --calib {t}/io/calibration.json --videos {t}/io/cam01.mp4 "
     "{t}/io/cam02.mp4 --out {t}/io", ["--out ", "is the input --calib"]),
    ("demo: --real calibration as --out", "demo --real {t}/io/real --out {t}/io/real/calibration",
     ["--out ", "calibration.json: is the input --real"]),
    ("convert: OUT is IN", "convert {t}/io/calibration.json {t}/io/calibration.json", ["OUT ", "is the input IN"]),
    ("convert: OUT is IN spelt otherwise", "convert {t}/io/calibration.json {t}/link/../io/./calibration.json",
     ["OUT ", "is the input IN"]),
    ("convert: EasyMocap folder onto itself", "convert {t}/io/easymocap {t}/io/easymocap --format easymocap",
     ["OUT ", "intri.yml: lies inside the input IN"]),
    ("export: --trc is FIT", "export {t}/io/fit.npz --trc {t}/io/fit.npz", ["--trc ", "is the input FIT"]),
    ("export: --glb is FIT through a link", "export {t}/io/fit.npz --glb {t}/link/fit.npz",
     ["--glb ", "is the input FIT"]),
    ("eval: --json is --gt", "eval --fit {t}/io/fit.npz --gt {t}/io/gt.npz --json {t}/io/gt.npz",
     ["--json ", "is the input --gt"]),
    ("render: --out is a video", "render --fit {i}/fit.npz --calib {i}/calib.json --videos {t}/io/cam01.mp4 "
     "--out {t}/io/cam01.mp4", ["--out ", "cam01.mp4: is the input --videos"]),
    ("detect: a video in the resume folder", "detect {t}/io/k.npz.partial/cam01.mp4 {t}/io/cam02.mp4 "
     "--out {t}/io/k.npz", ["--out ", "k.npz.partial: holds the input VIDEO"]),
]


@pytest.mark.parametrize("command, fragments", [(line, fragments) for _, line, fragments in OWN_INPUT_CASES],
                         ids=[name for name, _, _ in OWN_INPUT_CASES])
def test_no_command_replaces_its_own_inputs(inputs, own_inputs, command, fragments):
    argv = [part.format(i=inputs, t=own_inputs) for part in command.split()]
    before = tree(own_inputs), tree(inputs)
    code, out, err = run_cli(argv)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and "Traceback" not in err and len(lines) == 1, (code, err)
    assert lines[0].startswith(f"smplx-jax {argv[0]}: error: "), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert (tree(own_inputs), tree(inputs)) == before, "an input was replaced, or something was written"


def test_outputs_beside_inputs_are_not_taken_for_them(tmp_path):
    """The check refuses the same file (spelt otherwise, linked, hard-linked), a folder holding an input and a path
    inside an input folder; neighbours, and an output folder that merely holds the input files, pass."""
    from smplx_jax.cli._pipeline import check_spares_inputs

    (tmp_path / "in").mkdir()
    calib = tmp_path / "in" / "calib.json"
    calib.write_text("{}")
    (tmp_path / "hard.json").hardlink_to(calib)
    (tmp_path / "soft.json").symlink_to(calib)
    for output, how in ((calib, "is"), (tmp_path / "in" / ".." / "in" / "calib.json", "is"),
                        (tmp_path / "soft.json", "is"), (tmp_path / "hard.json", r"is \(a link to\)"),
                        (tmp_path / "in", "holds")):
        with pytest.raises(ValueError, match=rf"^--out {re.escape(str(output))}: {how} the input --calib "):
            check_spares_inputs([("--out", output)], [("--calib", calib)])
    with pytest.raises(ValueError, match=r"x.json: lies inside the input --keypoints .*in; a command never"):
        check_spares_inputs([("--out", tmp_path / "in" / "x.json")], [("--keypoints", tmp_path / "in")])
    check_spares_inputs([("--out", tmp_path / "in" / "fit.npz"), ("--png", None), ("--out", tmp_path / "c.json")],
                        [("--calib", calib), ("--model", None)])


# ---------------------------------------------------------------------------------------------------------------------
# The file system refuses mid-run (issue 23): one line naming the path and the reason, exit 2, earlier files intact


@pytest.mark.parametrize("error, reason", [(28, "No space left on device"), (13, "Permission denied"),
                                           (30, "Read-only file system")])
@pytest.mark.parametrize("where", ["writer", "rename"])
def test_a_file_system_refusal_mid_write_is_one_line(inputs, tmp_path, monkeypatch, error, reason, where):
    """convert's write fails with a full disk, a permission taken away or a file system turned read-only, in the
    writer or at the final rename: the line names the final path (not the temporary one) and the reason; the file
    that was there keeps its bytes and no temporary file stays."""
    import os

    import smplx_jax.io._atomic as atomic
    import smplx_jax.io._calibration as calibration

    out = tmp_path / "c.json"
    out.write_text("the earlier output")
    if where == "writer":
        def refuse(cameras, path, **kwargs):
            raise OSError(error, reason, str(path))
        monkeypatch.setattr(calibration, "save_cameras", refuse)
        import smplx_jax.io
        monkeypatch.setattr(smplx_jax.io, "save_cameras", refuse)
    else:
        def refuse_rename(source, target):
            raise OSError(error, reason, str(source), str(target))
        monkeypatch.setattr(atomic.os, "replace", refuse_rename)
    code, out_text, err = run_cli(["convert", str(inputs / "calib.json"), str(out)])
    monkeypatch.undo()
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"smplx-jax convert: error: {out}") and lines[0].endswith(f": {reason}"), lines[0]
    assert ".smplx-jax-tmp." not in lines[0], "the final path is named, not the temporary one"
    assert os.listdir(tmp_path) == ["c.json"] and out.read_text() == "the earlier output"


def test_a_name_that_fits_is_written_whatever_the_temporary_prefix(tmp_path):
    """A 245-character name is legal (the limit is 255 bytes): the temporary name used to add 31 and fail."""
    name = "m" * 241 + ".obj"
    code, out, err = run_cli(["forward", "--out", str(tmp_path / name)])
    assert code == 0, err
    assert [path.name for path in tmp_path.iterdir()] == [name] and (tmp_path / name).stat().st_size > 1000


# ---------------------------------------------------------------------------------------------------------------------
# A caught signal leaves no temporary file (issue 23)


@pytest.mark.slow  # a real `smplx-jax render` process (imports, poses the model: ~10-30 s)
@pytest.mark.parametrize("signal_name, code", [("SIGTERM", 143), ("SIGINT", 130)])
def test_render_stopped_by_a_signal_leaves_no_temporary(tmp_path, signal_name, code):
    import os
    import signal
    import subprocess
    import sys
    import time

    from fit_rig import make_rig
    from smplx_jax.viz import VideoWriter

    frames = 150
    rig = make_rig(tmp_path, num_frames=frames, fps=30.0)
    videos = []
    for name in rig["cameras"].names:
        videos.append(tmp_path / f"{name}.mp4")
        with VideoWriter(videos[-1], 30.0) as writer:
            for frame in range(frames):
                writer.write(np.full((480, 270, 3), frame % 200, np.uint8))
    out = tmp_path / "out"
    out.mkdir()
    process = subprocess.Popen(
        [sys.executable, "-m", "smplx_jax.cli", "render", "--fit", str(rig["fit"]), "--calib", str(rig["calib"]),
         "--videos", *map(str, videos), "--out", str(out / "o.mp4"), "--workers", "1"],
        stderr=subprocess.PIPE, text=True, env={**os.environ, "SMPLX_JAX_CACHE": "off"})
    try:
        deadline = time.monotonic() + 120
        while not any(path.name.startswith(".smplx-jax-tmp.") for path in out.iterdir()):
            assert process.poll() is None, process.communicate()[1]
            assert time.monotonic() < deadline, "render never began writing"
            time.sleep(0.02)
        time.sleep(0.5)  # inside the encoding loop
        process.send_signal(getattr(signal, signal_name))
        err = process.communicate(timeout=60)[1]
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == code, err
    assert list(out.iterdir()) == [], "neither the video nor its temporary file is left"
    lines = [line for line in err.splitlines() if line.strip() and "render" in line and "frames" not in line]
    assert lines[-1].startswith("smplx-jax render: interrupted"), err


# ---------------------------------------------------------------------------------------------------------------------
# tools/viewer_screenshot.py refuses in one line (issue 23)


@pytest.mark.parametrize("extra, fragment", [((), "chromium is not installed"),
                                             (("--size", "12"), "--size '12': expected WxH")])
def test_viewer_screenshot_without_chromium_is_one_line(inputs, tmp_path, extra, fragment):
    import os
    import subprocess
    import sys

    tool = Path(__file__).resolve().parents[1] / "tools" / "viewer_screenshot.py"
    bare = tmp_path / "bin"  # a PATH with python and no browser
    bare.mkdir()
    (bare / "python").symlink_to(sys.executable)
    result = subprocess.run([sys.executable, str(tool), str(inputs / "fit.npz"), str(tmp_path / "s.png"), *extra],
                            capture_output=True, text=True, timeout=120, env={**os.environ, "PATH": str(bare)})
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert lines[0].startswith("viewer_screenshot: error: ") and fragment in lines[0], lines[0]
    assert not (tmp_path / "s.png").exists()


# ---------------------------------------------------------------------------------------------------------------------
# Cheap refusals first (issue 23)

EMPTY_FRAMES = 20_000
"""Frames of the empty keypoint file (the issue's had 100,000: 93 s and 5.7 GB before its refusal)."""


@pytest.mark.parametrize("confidence", [0.0, 0.5, float("nan")])
def test_keypoints_without_a_torso_are_refused_at_once(inputs, tmp_path, confidence):
    """No frame with a torso landmark above the threshold in two views: refused before any per-frame work (swap
    repair, triangulation, the start), in seconds; the threshold itself does not count (triangulation's rule)."""
    import time

    with np.load(inputs / "keypoints.npz") as data:
        arrays = {key: data[key] for key in data.files}
    for part in ("body", "left_hand", "right_hand", "face"):
        shape = arrays[part].shape
        arrays[part] = np.zeros((shape[0], EMPTY_FRAMES) + shape[2:], np.float32)
    arrays["body"][..., 2] = confidence
    arrays["body"][0, :, :, 2] = 0.9  # one view sees everything: still no second view
    np.savez_compressed(tmp_path / "empty.npz", **arrays)
    began = time.perf_counter()
    code, out, err = run_cli(["fit", "--calib", str(inputs / "calib.json"), "--keypoints", str(tmp_path / "empty.npz"),
                              "--out", str(tmp_path / "fit")])
    seconds = time.perf_counter() - began
    lines = [line for line in err.splitlines() if line.strip() and "warning" not in line]
    assert code == 2 and len(lines) == 1, err
    assert "empty.npz: no frame has the torso" in lines[0] and f"of {EMPTY_FRAMES} frames" in lines[0], lines[0]
    assert seconds < 25, f"refused after {seconds:.1f} s"  # 5.7-13 s here (2 loaded cores); 42 s before
    assert not (tmp_path / "fit" / "fit.npz").exists()
