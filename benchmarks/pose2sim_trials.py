"""Fit every Pose2Sim demo trial under a folder with the command a user types, and compare with Pose2Sim's own
triangulation.

    python benchmarks/pose2sim_trials.py TRIALS_ROOT [--out DIR] [--json benchmarks/results/pose2sim_trials.json]

TRIALS_ROOT holds Pose2Sim demo folders extracted from its repository history (how: docs/formats.md, "Pose2Sim's
demo trials"). A trial is a folder holding `pose/` or `pose-associated/`; its calibration is the first `*.toml`, else
`*.qca.txt`, in a `calibration/` or `*_Calibration/` folder beside it or above it. Each trial is fitted with
`smplx-jax fit --keypoints TRIAL --calib CALIB --out DIR` and nothing else. The reference is Pose2Sim's unfiltered
`pose-3d/*.trc` of the same keypoints: the trial's own, or that of a trial elsewhere under the root whose frame files
are byte for byte the same. The fitted body's Holistic landmarks (`fit_landmarks`, the model's landmark map) are
compared with the TRC markers of the same name (17 common joints: nose, shoulders, elbows, wrists, hips, knees,
ankles, heels, big toes; Pose2Sim's neck, head top and small toes have no counterpart); with several TRCs (one per
person) the nearest is reported. Prints one row per trial with the CPU model and load, writes the JSON.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

TRC_TO_BODY = {"Nose": "nose", "RShoulder": "right_shoulder", "LShoulder": "left_shoulder", "RElbow": "right_elbow",
               "LElbow": "left_elbow", "RWrist": "right_wrist", "LWrist": "left_wrist", "RHip": "right_hip",
               "LHip": "left_hip", "RKnee": "right_knee", "LKnee": "left_knee", "RAnkle": "right_ankle",
               "LAnkle": "left_ankle", "RHeel": "right_heel", "LHeel": "left_heel", "RBigToe": "right_foot_index",
               "LBigToe": "left_foot_index"}
"""Pose2Sim TRC marker -> MediaPipe body landmark of the same place."""
POSE_FOLDERS = ("pose-associated", "pose")


def cpu_model() -> str:
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def find_trials(root: Path) -> list[Path]:
    return sorted({p.parent for name in POSE_FOLDERS for p in root.rglob(name) if p.is_dir()
                   and any(c.is_dir() for c in p.iterdir())})


def find_calibration(trial: Path, root: Path) -> Path | None:
    for folder in [trial, *trial.parents]:
        for sub in sorted(folder.iterdir()):
            if sub.is_dir() and (sub.name == "calibration" or sub.name.endswith("_Calibration")):
                for pattern in ("*.toml", "*.qca.txt"):
                    found = sorted(sub.glob(pattern))
                    if found:
                        return found[0]
        if folder == root:
            break
    return None


def data_hash(trial: Path) -> str:
    """The frame files of the trial's `pose/` (names without folders, contents), stray `del_*` files left out."""
    from smplx_jax.io import camera_key

    digest = hashlib.sha256()
    for path in sorted((trial / "pose").rglob("*.json"), key=lambda p: (camera_key(p.parent.name), p.name)):
        if not path.name.startswith("del_"):
            digest.update(path.read_bytes())
    return digest.hexdigest()


def references(root: Path, trials: list[Path]) -> dict[str, list[Path]]:
    found: dict[str, list[Path]] = {}
    for trial in trials:
        trcs = sorted(p for p in (trial / "pose-3d").glob("*.trc") if "_filt" not in p.name) \
            if (trial / "pose-3d").is_dir() else []
        if trcs and (trial / "pose").is_dir():
            found.setdefault(data_hash(trial), trcs)
    return found


def compare(fit_path: Path, trc_paths: list[Path]) -> tuple[float, str, int]:
    """(mean distance in metres over common joints and frames, the nearest TRC's name, joints compared)."""
    from smplx_jax.io import load_fit, load_fit_model
    from smplx_jax.io._fit_exports import fit_landmarks
    from smplx_jax.io._trc import load_trc
    from smplx_jax.landmarks import BODY_LANDMARK_NAMES

    fit = load_fit(fit_path)
    landmarks = fit_landmarks(fit, load_fit_model(fit))[:, :33]  # Z-up world metres
    yup = landmarks[..., [1, 2, 0]]  # Pose2Sim's TRC axes: (X, Y, Z) = Z-up (y, z, x)
    best = (np.inf, "", 0)
    for trc in trc_paths:
        names, markers, _ = load_trc(trc)
        common = [n for n in names if n in TRC_TO_BODY]
        ours = yup[:, [BODY_LANDMARK_NAMES.index(TRC_TO_BODY[n]) for n in common]]
        theirs = markers[:, [names.index(n) for n in common]]
        frames = min(len(ours), len(theirs))
        distance = np.linalg.norm(ours[:frames] - theirs[:frames], axis=-1)
        mean = float(np.nanmean(distance))
        if mean < best[0]:
            best = (mean, trc.name, len(common))
    return best


def run_trial(trial: Path, calib: Path, out: Path) -> dict:
    command = ["smplx-jax", "fit", "--keypoints", str(trial), "--calib", str(calib), "--out", str(out), "--quiet"]
    began = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    seconds = time.perf_counter() - began
    text = done.stdout + done.stderr
    layout = re.search(r"layout (\S+) \((.*?)\), person (.*?)(?:, \d+ non-frame|\n|$)", text)
    verdict = re.search(r"fit quality: (\w+)", text)
    stature = re.search(r"stature ([\d.]+) m", text)
    return {"command": " ".join(command), "exit": done.returncode, "seconds": round(seconds, 1),
            "layout": layout[1] if layout else None, "layout_reason": layout[2] if layout else None,
            "person": layout[3] if layout else None, "verdict": verdict[1] if verdict else None,
            "stature_m": float(stature[1]) if stature else None,
            "left_out": len(re.findall(r"left out (\d+) JSON", text)) and int(re.findall(r"left out (\d+) JSON",
                                                                                         text)[0]),
            "last_lines": text.strip().splitlines()[-3:] if done.returncode else []}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", type=Path, help="folder holding the extracted Pose2Sim demo folders")
    parser.add_argument("--out", type=Path, default=Path("/tmp/pose2sim_trials"), help="fit output folders")
    parser.add_argument("--json", type=Path, default=Path(__file__).parent / "results" / "pose2sim_trials.json")
    args = parser.parse_args()
    root = args.root.resolve()
    trials = find_trials(root)
    refs = references(root, trials)
    load = os.getloadavg()
    print(f"CPU {cpu_model()}, {os.cpu_count()} cores, load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
          f"{len(trials)} trials under {root}")
    rows = []
    header = f"{'trial':78s} {'exit':>4s} {'layout':8s} {'verdict':8s} {'TRC dist':>8s}  person / reference"
    print(header)
    for trial in trials:
        name = str(trial.relative_to(root))
        calib = find_calibration(trial, root)
        if calib is None:
            rows.append({"trial": name, "error": "no calibration found"})
            print(f"{name:78s} no calibration found")
            continue
        out = args.out / re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
        row = {"trial": name, "calib": str(calib.relative_to(root)), **run_trial(trial, calib, out)}
        trcs = refs.get(data_hash(trial)) if (trial / "pose").is_dir() else None
        if row["exit"] in (0, 3) and trcs:
            mean, reference, joints = compare(out / "fit.npz", trcs)
            row.update(trc_mean_cm=round(100 * mean, 2), reference=reference, joints=joints)
        rows.append(row)
        dist = f"{row['trc_mean_cm']:.2f} cm" if "trc_mean_cm" in row else "n/a"
        print(f"{name:78s} {row['exit']:4d} {row['layout'] or '-':8s} {row['verdict'] or '-':8s} {dist:>8s}  "
              f"{row['person']} / {row.get('reference', '-')} ({row['seconds']} s)")
        for line in row["last_lines"]:
            print(f"    {line}")
    result = {"cpu": cpu_model(), "cores": os.cpu_count(), "load_before": load, "load_after": os.getloadavg(),
              "python": sys.version.split()[0], "root": str(root), "trials": rows}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}")
    ok = all(r.get("exit") == 0 and r.get("verdict") == "good" and r.get("trc_mean_cm", 0) <= 4 for r in rows)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
