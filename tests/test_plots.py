"""The evaluation figures: valid PNGs of a readable size, and clear errors on bad input."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from lerobot_dexskills.evaluation.plots import plot_confusion, plot_timeline, plot_tsne
from lerobot_dexskills.skills import SKILLS

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the IHDR chunk, after checking the PNG signature."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def sequences() -> tuple[np.ndarray, np.ndarray]:
    y_true = np.repeat([-1, 0, 4, -1, 2, 3, 8, 8, 9, -1], [10, 40, 30, 8, 25, 35, 1, 30, 40, 10])
    y_pred = np.repeat([0, 0, 4, 5, 2, 3, 9, 8, 9, 19], [10, 38, 30, 10, 25, 30, 6, 31, 40, 9])
    return y_true, y_pred


def _bar_skills(pixels: np.ndarray, row: int) -> list[int]:
    """The skills whose colours a pixel row crosses, in order (runs of >= 3 pixels)."""
    colours = {tuple(int(c[i : i + 2], 16) for i in (1, 3, 5)): s.index for s in SKILLS for c in [s.color]}
    seen = [colours.get(tuple(p)) for p in pixels[row]]
    out = []
    for value, start in ((v, i) for i, v in enumerate(seen) if v is not None and (i == 0 or seen[i - 1] != v)):
        if seen[start : start + 3] == [value] * 3 and (not out or out[-1] != value):
            out.append(value)
    return out


def test_timeline_png(tmp_path):
    """Two bars, ground truth above prediction, each crossing its skills' colours in time order."""
    from matplotlib.image import imread

    from lerobot_dexskills.evaluation._labels import runs

    y_true, y_pred = sequences()
    out = plot_timeline(y_true, y_pred, tmp_path / "sub" / "timeline.png", title="LH_1", fps=20)
    width, height = png_size(out)
    assert 800 <= width <= 2500 and 150 <= height <= 800
    pixels = np.round(imread(out)[..., :3] * 255).astype(int)
    first = tuple(int(SKILLS[0].color[i : i + 2], 16) for i in (1, 3, 5))
    bar_rows = np.flatnonzero((pixels == first).all(-1).sum(1) > 0.05 * width)  # rows through a long skill-0 run
    bands = np.split(bar_rows, np.flatnonzero(np.diff(bar_rows) > 1) + 1)
    assert len(bands) == 2, [b[[0, -1]] for b in bands]
    for band, labels in zip(bands, (y_true, y_pred)):
        values = runs(labels)[0]
        assert _bar_skills(pixels, int(np.median(band))) == [int(v) for v in values if v >= 0]


def test_confusion_png(tmp_path):
    y_true, y_pred = sequences()
    width, height = png_size(plot_confusion(y_true, y_pred, tmp_path / "confusion.png", title="pooled"))
    assert 300 <= width <= 2000 and 300 <= height <= 2000


def test_tsne_png_subsamples(tmp_path):
    rng = np.random.default_rng(0)
    labels = rng.integers(-1, 6, size=400)
    latents = rng.normal(size=(400, 16)) + 4 * np.eye(16)[labels + 1]
    out = plot_tsne(latents, labels, tmp_path / "tsne.png", max_points=150)
    width, height = png_size(out)
    assert 500 <= width <= 2000 and 400 <= height <= 1500


def test_plots_reject_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="same length"):
        plot_timeline([0, 1, 2], [0, 1], tmp_path / "t.png")
    with pytest.raises(ValueError, match="same length"):
        plot_confusion([0, 1], [0, 1, 2], tmp_path / "c.png")
    with pytest.raises(ValueError, match=r"labels must be \[N\] with N = len\(latents\) = 10"):
        plot_tsne(np.zeros((10, 3)), np.zeros(9, dtype=int), tmp_path / "s.png")
    with pytest.raises(ValueError, match=r"latents must be 2-D \[N, D\]"):
        plot_tsne(np.zeros(10), np.zeros(10, dtype=int), tmp_path / "s.png")
    with pytest.raises(ValueError, match=r"y_pred must hold skill ids 0..19, found 20"):
        plot_timeline([0, 1], [0, 20], tmp_path / "t.png")
    with pytest.raises(ValueError, match="fps must be positive"):
        plot_timeline([0, 1], [0, 1], tmp_path / "t.png", fps=0)
    with pytest.raises(ValueError, match="no labelled frame"):
        plot_confusion([-1, -1], [0, 1], tmp_path / "c.png")
    assert not list(tmp_path.iterdir())
