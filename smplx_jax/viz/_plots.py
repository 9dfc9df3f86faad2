"""A one-page picture of how a fit went (matplotlib, no screen needed): the reprojection error of every view over the
frames with the repaired (swapped) and interpolated frames marked, the body shape against its prior, and, when the
solver's statistics are at hand, the cost of each stage before and after its solve.

matplotlib is optional (the `[view]` extra); `plot_fit_report` raises ValueError naming the extra when it is missing.
"""

from __future__ import annotations

import dataclasses
import io
import warnings
from collections.abc import Sequence

import numpy as np

SWAP_COLOR = "tab:orange"
INTERPOLATED_COLOR = "0.85"
FIGURE_WIDTH_IN = 11.0
DPI = 110


@dataclasses.dataclass(frozen=True)
class StageCost:
    """One solver stage for the report (the fields of `smplx_jax.fitting.StageStats` the plot uses).

    Attributes:
        name: the stage ("start", "joint").
        initial_cost: 0.5 |r|^2 at the stage's start. cost: at its end.
        steps: optimistix steps, summed over the windows. seconds: wall time of the stage.
    """

    name: str
    initial_cost: float
    cost: float
    steps: int = 0
    seconds: float = 0.0


def _pyplot():
    try:
        import matplotlib
    except ModuleNotFoundError as error:
        raise ValueError("plots need matplotlib: pip install 'smplx-jax[view]' (or pip install matplotlib)") from error
    matplotlib.use("Agg")  # no screen; idempotent
    import matplotlib.pyplot as plt

    return plt


def _png(plt, figure) -> bytes:
    """The figure laid out and encoded as PNG bytes, then closed."""
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    plt.close(figure)
    return buffer.getvalue()


def plot_fit_report(errors: np.ndarray, names: Sequence[str], *, frame_numbers: np.ndarray | None = None,
                    swapped: np.ndarray | None = None, interpolated: np.ndarray | None = None,
                    betas: np.ndarray | None = None, stages: Sequence[StageCost] = (), title: str = "",
                    disagreeing: np.ndarray | None = None, error_kind: str = "mean") -> bytes:
    """The report as PNG bytes.

    Args:
        errors: (F, C) reprojection error per frame and view, pixels (NaN: the view saw nothing): the median of the
            confident body landmarks (what the robust fit answers to; ``error_kind="median"``) or their mean.
        names: (C,) view names.
        frame_numbers: (F,) video frame of each fit frame (default 0..F-1).
        swapped: optional (C, F) bool, view-frames whose left/right labels were repaired (marked on that view).
        interpolated: optional (F,) bool, frames filled from their neighbours (shaded).
        betas: optional (B,) the fitted body shape; drawn against its prior, the standard normal (bands at 1 and 2).
        stages: the solver stages, for a panel of the cost before and after each (none: no panel).
        title: a line above the panels.
        disagreeing: optional (C, F) bool, view-frames whose detections disagree with the fit (crosses).
        error_kind: "median" or "mean", what ``errors`` is (axis label).
    """
    plt = _pyplot()
    errors = np.asarray(errors, np.float64)
    if errors.ndim != 2 or errors.shape[1] != len(names):
        raise ValueError(f"errors: shape {errors.shape} found, expected (F, {len(names)}) for views {list(names)}")
    num_frames = errors.shape[0]
    x = np.arange(num_frames) if frame_numbers is None else np.asarray(frame_numbers).reshape(-1)
    if x.shape != (num_frames,):
        raise ValueError(f"frame_numbers: shape {x.shape} found, expected ({num_frames},)")
    panels = 1 + (betas is not None) + bool(stages)
    widths = [3] + [1] * (panels - 1)
    figure, axes = plt.subplots(1, panels, figsize=(FIGURE_WIDTH_IN, 3.6), gridspec_kw={"width_ratios": widths},
                                squeeze=False)
    axes = list(axes[0])
    ax = axes.pop(0)
    if interpolated is not None and np.any(interpolated):
        for frame in np.flatnonzero(np.asarray(interpolated, bool).reshape(-1)):
            ax.axvspan(x[frame] - 0.5, x[frame] + 0.5, color=INTERPOLATED_COLOR, lw=0)
        ax.plot([], [], color=INTERPOLATED_COLOR, lw=6, label="interpolated frames")
    for c, name in enumerate(names):
        (line,) = ax.plot(x, errors[:, c], lw=1.2, label=f"{name} (median {np.nanmedian(errors[:, c]):.1f} px)"
                          if np.isfinite(errors[:, c]).any() else f"{name} (not seen)")
        if swapped is not None:
            marks = np.flatnonzero(np.asarray(swapped, bool)[c])
            if marks.size:
                ax.plot(x[marks], errors[marks, c], "o", ms=3.5, mfc="none", color=SWAP_COLOR)
        if disagreeing is not None:
            marks = np.flatnonzero(np.asarray(disagreeing, bool)[c])
            if marks.size:
                ax.plot(x[marks], errors[marks, c], "x", ms=4.5, color=line.get_color())
    if swapped is not None and np.any(swapped):
        ax.plot([], [], "o", ms=3.5, mfc="none", color=SWAP_COLOR, label="left/right swap repaired")
    if disagreeing is not None and np.any(disagreeing):
        ax.plot([], [], "x", ms=4.5, color="0.3", label="detections disagree with the fit")
    ax.set_xlabel("video frame")
    ax.set_ylabel(f"{error_kind} reprojection error, px")
    ax.set_title("reprojection error per view")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    if betas is not None:
        ax = axes.pop(0)
        betas = np.asarray(betas, np.float64).reshape(-1)
        index = np.arange(betas.size)
        ax.axhspan(-2, 2, color="0.92", lw=0, label="N(0, 1) prior: ±2")
        ax.axhspan(-1, 1, color="0.82", lw=0, label="±1")
        ax.bar(index, betas, color="tab:blue")
        ax.set_xticks(index)
        ax.set_xlabel("shape component")
        ax.set_title("body shape (betas)")
        ax.set_ylim(min(-3.0, betas.min() - 0.5), max(3.0, betas.max() + 0.5))
        ax.legend(fontsize=7, loc="upper right")
    if stages:
        ax = axes.pop(0)
        index = np.arange(len(stages))
        ax.bar(index - 0.2, [s.initial_cost for s in stages], 0.4, label="start", color="0.6")
        ax.bar(index + 0.2, [s.cost for s in stages], 0.4, label="end", color="tab:green")
        ax.set_yscale("log")
        ax.set_xticks(index, [f"{s.name}\n{s.steps} steps, {s.seconds:.1f} s" for s in stages], fontsize=7)
        ax.set_title("cost per stage (0.5 |r|²)")
        ax.legend(fontsize=7)
    if title:
        figure.suptitle(title, fontsize=9)
    return _png(plt, figure)


def plot_joint_errors(errors_mm: np.ndarray, names: Sequence[str], *, title: str = "") -> bytes:
    """Per-joint error bars as PNG bytes: for each joint the mean distance to the ground truth over the frames, with
    the 10th-90th percentile range.

    Args:
        errors_mm: (F, J) distance per frame and joint, millimetres (NaN where the ground truth has none).
        names: (J,) joint names.
        title: a line above the plot.
    """
    plt = _pyplot()
    errors_mm = np.asarray(errors_mm, np.float64)
    if errors_mm.ndim != 2 or errors_mm.shape[1] != len(names):
        raise ValueError(f"errors_mm: shape {errors_mm.shape} found, expected (F, {len(names)})")
    with np.errstate(all="ignore"), warnings.catch_warnings():  # joints without ground truth are all NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(errors_mm, axis=0)
        low, high = np.nanpercentile(errors_mm, [10, 90], axis=0)
    index = np.arange(len(names))
    figure, ax = plt.subplots(figsize=(FIGURE_WIDTH_IN, 3.8))
    ax.bar(index, mean, color="tab:blue", yerr=np.stack([mean - low, high - mean]), capsize=1.5,
           error_kw={"elinewidth": 0.6})
    ax.set_xticks(index, list(names), rotation=90, fontsize=5.5)
    ax.set_ylabel("error, mm (mean; bars 10th-90th percentile)")
    ax.set_xlim(-0.7, len(names) - 0.3)
    if title:
        ax.set_title(title, fontsize=9)
    return _png(plt, figure)
