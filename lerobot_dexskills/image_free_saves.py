"""LeRobot's `save_episode` without its per-row image embedding, for datasets without images.

`LeRobotDataset.save_episode` passes every episode through `embed_images`, a row-by-row
`datasets.Dataset.map(embed_table_storage)` that embeds image bytes into the table. Without
image features that map is an identity, yet it cost 0.3 s an episode here (21 % of a
simulated recording's time, `benchmarks/bench_recording.py`). Every writer of this package's
image-free datasets (`dexskills record`, the release conversion) saves episodes inside
`image_free_saves(dataset)`; a dataset with camera features keeps LeRobot's behaviour.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from lerobot.datasets import LeRobotDataset, dataset_writer


@contextlib.contextmanager
def image_free_saves(dataset: LeRobotDataset) -> Iterator[LeRobotDataset]:
    """Within the block, `dataset.save_episode()` skips `embed_images` if `dataset` has no
    image or video feature (nothing to embed); otherwise nothing changes."""
    if dataset.meta.camera_keys:
        yield dataset
        return
    original = dataset_writer.embed_images
    dataset_writer.embed_images = _unchanged
    try:
        yield dataset
    finally:
        dataset_writer.embed_images = original


def _unchanged(table):
    return table
