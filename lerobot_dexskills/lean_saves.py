"""LeRobot's `save_episode` without three costs that change nothing in what it writes.

`dexskills record` saves ~1,000 short episodes (45 frames on average), and per episode
`LeRobotDataset.save_episode` spent (profiled, `benchmarks/bench_recording.py`):
- ~0.3 s in `embed_images`, a row-by-row `datasets.Dataset.map(embed_table_storage)` that
  embeds image bytes: an identity without image features;
- ~25 ms in the episode statistics, mostly the quantiles: for each of 5 quantiles and each of
  the ~150 feature dimensions, `RunningQuantileStats._compute_single_quantile` takes the
  cumulative sum of the same 5,000-bin histogram again (9 ms with the two steps below);
- ~5 ms hashing the episode table with dill for the fingerprint of a `datasets.Dataset` that
  lives for one call (it is converted to an arrow table and written; nothing caches it).

Inside `lean_saves(dataset)` the three are skipped or done once: the embedding only for a
dataset without image or video features; the histograms filled by one `searchsorted` per
dimension and the quantiles read from the filled bins, one cumulative sum each (the same
arithmetic on the same numbers: every statistic is bit for bit LeRobot's, tested); and the
transient tables get a random fingerprint (`datasets`' own choice for what it cannot hash).
Every writer of this package's datasets (`dexskills record`, the release conversion, the
teleoperated recording) saves inside it; outside it LeRobot's behaviour is untouched.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np
from datasets import arrow_dataset
from datasets.fingerprint import generate_random_fingerprint
from lerobot.datasets import LeRobotDataset, dataset_writer
from lerobot.datasets.compute_stats import RunningQuantileStats


@contextlib.contextmanager
def lean_saves(dataset: LeRobotDataset) -> Iterator[LeRobotDataset]:
    """Within the block, `dataset.save_episode()` writes what LeRobot writes, faster (module doc)."""
    patches = [(RunningQuantileStats, "_update_histograms", _histograms_by_search),
               (RunningQuantileStats, "_compute_quantiles", _quantiles_from_filled_bins),
               (arrow_dataset, "generate_fingerprint", _random_fingerprint)]
    if not dataset.meta.camera_keys:
        patches.append((dataset_writer, "embed_images", _unchanged))
    originals = [(owner, name, getattr(owner, name)) for owner, name, _ in patches]
    try:
        for owner, name, replacement in patches:
            setattr(owner, name, replacement)
        yield dataset
    finally:
        for owner, name, original in originals:
            setattr(owner, name, original)


def _histograms_by_search(self: RunningQuantileStats, batch: np.ndarray) -> None:
    """`RunningQuantileStats._update_histograms` without `np.histogram`'s per-call checks and
    sort: a value x falls in the bin j with e_j <= x < e_{j+1} (one `searchsorted` in the
    dimension's edges), the last bin also holding x = e_last, values outside the edges dropped:
    `np.histogram`'s bins, duplicate edges included."""
    bins = self._num_quantile_bins
    for hist, edges, values in zip(self._histograms, self._bin_edges, batch.T, strict=True):
        j = np.searchsorted(edges, values, side="right") - 1
        j[values == edges[-1]] = bins - 1
        hist += np.bincount(j[(j >= 0) & (j < bins)], minlength=bins)


def _quantiles_from_filled_bins(self: RunningQuantileStats) -> list[np.ndarray]:
    """`RunningQuantileStats._compute_quantiles` from the filled bins only: an episode of ~45
    frames fills ~45 of a dimension's 5,000 bins, and the cumulative sum changes only there, so
    it is summed once over those. The counts are whole numbers: the searched bin, the count
    before it and the interpolation are the same numbers as LeRobot's dense pass per quantile."""
    targets = [q * self._count for q in self._quantile_list]
    values = [[] for _ in targets]
    for hist, edges in zip(self._histograms, self._bin_edges, strict=True):
        filled = np.flatnonzero(hist)
        cumulative = np.cumsum(hist[filled])
        for out, target, j in zip(values, targets, np.searchsorted(cumulative, targets).tolist(), strict=True):
            if j == len(filled):
                out.append(edges[-1])
                continue
            idx = filled[j]
            if idx == 0:
                out.append(edges[0])
                continue
            before = cumulative[j - 1] if j else np.float64(0.0)
            fraction = (target - before) / (cumulative[j] - before)
            out.append(edges[idx] + fraction * (edges[idx + 1] - edges[idx]))
    return [np.array(v) for v in values]


def _random_fingerprint(dataset: arrow_dataset.Dataset) -> str:
    return generate_random_fingerprint()


def _unchanged(table):
    return table
