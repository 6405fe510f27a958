"""`lean_saves`: LeRobot's `save_episode`, faster, writing exactly what LeRobot writes."""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pandas as pd
import pytest
from datasets import arrow_dataset
from lerobot.datasets import LeRobotDataset, dataset_writer
from lerobot.datasets.compute_stats import RunningQuantileStats, get_feature_stats

from lerobot_dexskills.lean_saves import lean_saves


def _dataset(root, features):
    return LeRobotDataset.create("local/t", 20, features=features, root=root, use_videos=False)


def _save(dataset, frames):
    for frame in frames:
        dataset.add_frame(dict(frame))  # add_frame takes the task out of the dict
    dataset.save_episode()


def test_image_free_dataset_skips_the_embedding_and_reads_back(tmp_path, monkeypatch):
    original, calls = dataset_writer.embed_images, []
    monkeypatch.setattr(dataset_writer, "embed_images", lambda d: (calls.append(1), original(d))[1])
    counting = dataset_writer.embed_images
    feature = {"x": {"dtype": "float32", "shape": (3,), "names": ["a", "b", "c"]}}
    frames = [{"x": np.full(3, i, np.float32), "task": "t"} for i in range(4)]
    with lean_saves(ds := _dataset(tmp_path / "plain", feature)):
        _save(ds, frames)
    _save(ds, frames)  # outside the block: LeRobot's own path again
    ds.finalize()
    assert len(calls) == 1 and dataset_writer.embed_images is counting  # only the second save embedded; restored
    monkeypatch.undo()
    back = LeRobotDataset("local/t", root=tmp_path / "plain")
    np.testing.assert_array_equal(np.stack(back.hf_dataset["x"]), np.stack([f["x"] for f in frames * 2]))


def test_a_dataset_with_images_keeps_the_embedding(tmp_path):
    feature = {"observation.images.cam": {"dtype": "image", "shape": (8, 8, 3), "names": ["height", "width", "channels"]}}
    rng = np.random.default_rng(0)
    frames = [{"observation.images.cam": rng.integers(0, 255, (8, 8, 3), dtype=np.uint8), "task": "t"} for _ in range(3)]
    with lean_saves(ds := _dataset(tmp_path / "images", feature)):
        assert dataset_writer.embed_images.__name__ == "embed_images"
        _save(ds, frames)
    ds.finalize()
    back = LeRobotDataset("local/t", root=tmp_path / "images")
    image = (back[2]["observation.images.cam"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    np.testing.assert_array_equal(image, frames[2]["observation.images.cam"])


def _arrays(rng):
    """Episode columns as recordings give them, and the corner cases of the histogram quantiles:
    constant columns (all bin edges equal), ranges below float32's resolution, repeated values,
    integers, float64, two frames."""
    for n in (2, 3, 17, 45, 400):
        for d in (1, 7):
            yield rng.normal(size=(n, d)).astype(np.float32)
            yield rng.integers(-3, 4, size=(n, d))
            yield np.repeat(rng.normal(size=(1, d)), n, axis=0).astype(np.float32)
            yield (rng.normal(size=(n, d)) * 1e-9).astype(np.float32)
            yield rng.choice([0.0, 1.0, 1e6], size=(n, d)).astype(np.float32)
            yield rng.normal(size=(n, d)) * 1e3
            yield rng.normal(size=n).astype(np.float32)


def test_statistics_are_lerobots_bit_for_bit():
    arrays = list(_arrays(np.random.default_rng(0)))
    expected = [get_feature_stats(a, axis=0, keepdims=a.ndim == 1) for a in arrays]
    with lean_saves(_Plain()):
        got = [get_feature_stats(a, axis=0, keepdims=a.ndim == 1) for a in arrays]
    for array, want, have in zip(arrays, expected, got, strict=True):
        assert want.keys() == have.keys()
        for key in want:
            assert have[key].dtype == want[key].dtype, (array.dtype, array.shape, key)
            np.testing.assert_array_equal(have[key], want[key], err_msg=f"{array.dtype} {array.shape} {key}")


def test_saved_datasets_are_identical(tmp_path):
    rng = np.random.default_rng(1)
    features = {"x": {"dtype": "float32", "shape": (5,), "names": list("abcde")},
                "k": {"dtype": "int64", "shape": (1,), "names": ["k"]}}
    episodes = [[{"x": rng.normal(size=5).astype(np.float32), "k": np.array([i % 3]), "task": f"t{i % 2}"}
                 for i in range(n)] for n in (2, 9, 45)]
    roots = {}
    for name, lean in (("lerobot", False), ("lean", True)):
        ds = _dataset(roots.setdefault(name, tmp_path / name), features)
        with lean_saves(ds) if lean else contextlib.nullcontext():
            for frames in episodes:
                _save(ds, frames)
        ds.finalize()
    assert RunningQuantileStats._compute_quantiles.__module__ == "lerobot.datasets.compute_stats"  # restored
    a, b = roots["lerobot"], roots["lean"]
    assert json.loads((a / "meta/stats.json").read_text()) == json.loads((b / "meta/stats.json").read_text())
    for part in ("data/chunk-000/file-000.parquet", "meta/episodes/chunk-000/file-000.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(a / part), pd.read_parquet(b / part))


def test_lerobot_is_restored_when_the_block_raises(tmp_path):
    before = (RunningQuantileStats._compute_quantiles, arrow_dataset.generate_fingerprint, dataset_writer.embed_images)
    with pytest.raises(RuntimeError), lean_saves(_Plain()):
        raise RuntimeError("a failed save")
    assert (RunningQuantileStats._compute_quantiles, arrow_dataset.generate_fingerprint,
            dataset_writer.embed_images) == before


class _Plain:
    """What `lean_saves` reads of a dataset without cameras."""

    class meta:  # noqa: N801
        camera_keys: list[str] = []

