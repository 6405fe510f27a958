"""Figures for skill segmentation: timelines, confusion matrices and t-SNE of latents.

Built on `matplotlib.figure.Figure` (Agg canvas) rather than pyplot, so nothing here
touches the global backend or leaks open figures. Skills use the taxonomy's colours and
paper names; unlabelled frames (UNLABELLED) are drawn white with a grey hatch.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from numpy.typing import ArrayLike
from sklearn.manifold import TSNE

from lerobot_dexskills.evaluation._labels import as_label_pair, as_labels, runs
from lerobot_dexskills.skills import NUM_SKILLS, SKILLS, UNLABELLED

_UNLABELLED_GREY = "#9e9e9e"
_UNLABELLED_STYLE = {"facecolor": "white", "edgecolor": _UNLABELLED_GREY, "hatch": "///", "linewidth": 0.0}


def _check_skill_ids(labels: np.ndarray, name: str) -> None:
    if labels.size and labels.max() >= NUM_SKILLS:
        raise ValueError(f"{name} must hold skill ids 0..{NUM_SKILLS - 1}, found {int(labels.max())}")


def _legend_handles(present: np.ndarray, unlabelled_style: dict) -> list[Patch]:
    handles = [Patch(color=SKILLS[c].color, label=SKILLS[c].paper_name) for c in present if c != UNLABELLED]
    if UNLABELLED in present:
        handles.append(Patch(label="unlabelled", **unlabelled_style))
    return handles


def _save(fig: Figure, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", dpi=120, bbox_inches="tight")
    return out


def plot_timeline(
    y_true: ArrayLike, y_pred: ArrayLike, path: str | Path, title: str = "", fps: float = 20.0
) -> Path:
    """Ground-truth bar above predicted bar over time in seconds; returns the PNG path."""
    true, pred = as_label_pair(y_true, y_pred)
    if true.size == 0:
        raise ValueError("y_true and y_pred must hold at least one frame")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps!r}")
    for arr, name in ((true, "y_true"), (pred, "y_pred")):
        _check_skill_ids(arr, name)
    fig = Figure(figsize=(12, 2.6))
    ax = fig.add_subplot()
    for row, labels in ((1, true), (0, pred)):
        values, starts, ends = runs(labels)
        for value in np.unique(values):  # one artist per skill keeps long, flickery recordings fast
            at = values == value
            style = _UNLABELLED_STYLE if value == UNLABELLED else {"facecolor": SKILLS[value].color}
            bars = list(zip(starts[at] / fps, (ends[at] - starts[at]) / fps))
            ax.broken_barh(bars, (row - 0.4, 0.8), **style)
    ax.set_xlim(0, true.size / fps)
    ax.set_ylim(-0.5, 1.5)
    ax.set_yticks([1, 0], ["ground truth", "predicted"])
    ax.set_xlabel("time [s]")
    if title:
        ax.set_title(title)
    handles = _legend_handles(np.unique(np.concatenate((true, pred))), _UNLABELLED_STYLE)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.35), ncol=min(len(handles), 7),
              frameon=False, fontsize="small")
    return _save(fig, path)


def plot_confusion(y_true: ArrayLike, y_pred: ArrayLike, path: str | Path, title: str = "") -> Path:
    """Row-normalised confusion (% of each true skill's labelled frames); returns the PNG path.

    Rows are the skills in the ground truth, columns the skills in ground truth or
    predictions, so a skill that is only predicted shows as a column without a row.
    """
    true, pred = as_label_pair(y_true, y_pred)
    keep = true != UNLABELLED
    true, pred = true[keep], pred[keep]
    if true.size == 0:
        raise ValueError("y_true has no labelled frame; nothing to plot")
    _check_skill_ids(pred, "y_pred")
    _check_skill_ids(true, "y_true")
    rows, cols = np.unique(true), np.unique(np.concatenate((true, pred)))
    counts = np.zeros((len(rows), len(cols)))
    np.add.at(counts, (np.searchsorted(rows, true), np.searchsorted(cols, pred)), 1)
    percent = 100.0 * counts / counts.sum(axis=1, keepdims=True)
    size = 1.5 + 0.55 * max(len(rows), len(cols))
    fig = Figure(figsize=(size + 1.5, size))
    ax = fig.add_subplot()
    image = ax.imshow(percent, cmap="Blues", vmin=0, vmax=100)
    for (i, j), value in np.ndenumerate(percent):
        if value >= 0.5:
            ax.text(j, i, f"{value:.0f}", ha="center", va="center", fontsize="small",
                    color="white" if value > 60 else "black")
    ax.set_xticks(range(len(cols)), [SKILLS[c].paper_name for c in cols], rotation=45, ha="right")
    ax.set_yticks(range(len(rows)), [SKILLS[c].paper_name for c in rows])
    ax.set_xlabel("predicted skill")
    ax.set_ylabel("true skill")
    if title:
        ax.set_title(title)
    fig.colorbar(image, ax=ax, label="% of true skill's frames", shrink=0.8)
    return _save(fig, path)


def plot_tsne(
    latents: ArrayLike, labels: ArrayLike, path: str | Path, title: str = "",
    max_points: int = 3000, seed: int = 0,
) -> Path:
    """2-D t-SNE of `latents [N, D]` coloured by skill `labels [N]`; returns the PNG path.

    At most `max_points` points (a seeded random subset) keep t-SNE tractable on a CPU;
    the same seed drives subsampling and t-SNE, so a figure is reproducible.
    """
    x = np.asarray(latents, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"latents must be 2-D [N, D], got shape {x.shape}")
    y = as_labels(labels, "labels", allow_unlabelled=True)
    _check_skill_ids(y, "labels")
    if len(y) != len(x):
        raise ValueError(f"labels must be [N] with N = len(latents) = {len(x)}, got {len(y)}")
    if len(x) < 5:
        raise ValueError(f"latents must hold at least 5 points for t-SNE, got {len(x)}")
    if max_points < 5:
        raise ValueError(f"max_points must be at least 5, got {max_points}")
    total = len(x)
    if total > max_points:
        pick = np.sort(np.random.default_rng(seed).choice(total, size=max_points, replace=False))
        x, y = x[pick], y[pick]
    perplexity = min(30.0, (len(x) - 1) / 3)
    embedded = TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(x)
    fig = Figure(figsize=(8, 6))
    ax = fig.add_subplot()
    present = np.unique(y)
    for c in present:
        at = y == c
        color = _UNLABELLED_GREY if c == UNLABELLED else SKILLS[c].color
        ax.scatter(embedded[at, 0], embedded[at, 1], s=6, color=color, alpha=0.8, linewidths=0)
    ax.set_xticks([])
    ax.set_yticks([])
    shown = f"{len(x)} latents" if len(x) == total else f"a random {len(x)} of {total} latents"
    ax.set_title(title or f"t-SNE of {shown}")
    handles = _legend_handles(present, {"color": _UNLABELLED_GREY})
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize="small")
    return _save(fig, path)
