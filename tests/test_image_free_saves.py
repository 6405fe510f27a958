"""`image_free_saves`: LeRobot's per-row image embedding skipped only where there is nothing to embed."""

from __future__ import annotations

import numpy as np
from lerobot.datasets import LeRobotDataset, dataset_writer

from lerobot_dexskills.image_free_saves import image_free_saves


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
    with image_free_saves(ds := _dataset(tmp_path / "plain", feature)):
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
    with image_free_saves(ds := _dataset(tmp_path / "images", feature)):
        assert dataset_writer.embed_images.__name__ == "embed_images"
        _save(ds, frames)
    ds.finalize()
    back = LeRobotDataset("local/t", root=tmp_path / "images")
    image = (back[2]["observation.images.cam"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    np.testing.assert_array_equal(image, frames[2]["observation.images.cam"])
