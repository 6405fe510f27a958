"""`dexskills train`: LeRobot's own training loop (`lerobot-train`, same flags, same outputs) fed
from memory.

LeRobot's loader assembles every item from the Arrow table row by row (a few hundred windows
per second on 2 CPU cores), which starves a small haptic model. `InMemoryDataset` holds the
dataset's columns as tensors and precomputes the delta-timestamp indices, then serves exactly
the items `LeRobotDataset.__getitem__` would (`tests/test_policy_sim.py` compares every key of
every item, over every episode boundary). A batch is gathered once per column and handed to
torch's `default_collate` as rows that point into it (`GatheredRow`), which it returns whole
instead of cutting it into items and stacking them again (a third of a training step's time
on the release before). Everything else (sampler, policy, processors, optimiser, checkpoints,
logging) is `lerobot-train`'s.
Only datasets without cameras fit this path; others should use `lerobot-train` directly.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data._utils.collate import default_collate, default_collate_fn_map

from lerobot.datasets import LeRobotDataset
from lerobot.datasets.feature_utils import get_delta_indices

from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig


RECOMMENDED_EPOCHS = 30  # segmenter passes over the primitives: the recipe behind the policy's defaults
RECOMMENDED_BATCH_SIZE = 1024


def recommended_train_args(primitives: Path, output: Path, *, num_frames: int, epochs: float = RECOMMENDED_EPOCHS,
                           processes: int = 1, segmenter_update_every: int = DexSkillsConfig.segmenter_update_every,
                           extra: tuple[str, ...] = ()) -> list[str]:
    """`dexskills train` flags for `epochs` segmenter passes over a primitives dataset of `num_frames`
    frames (`segmenter_update_every` times as many batches: the skill bank learns from every one; the
    cosine schedule decays over the whole run; one checkpoint at the end). 1 trains the segmenter as
    the default does with a quarter of the bank's updates, in about 40 % of the time: for a run
    that only segments (the release, whose 9-d command no robot here executes). With `processes`
    ranks (`train_command`) each takes an equal share of the batch, so the effective batch, the
    steps and the schedule are the single process's."""
    if processes < 1 or RECOMMENDED_BATCH_SIZE % processes:
        raise ValueError(f"processes must divide the recommended batch of {RECOMMENDED_BATCH_SIZE}; got {processes}")
    if segmenter_update_every < 1:
        raise ValueError(f"segmenter_update_every must be >= 1, got {segmenter_update_every}")
    every = segmenter_update_every
    epoch = math.ceil(num_frames / RECOMMENDED_BATCH_SIZE) * every  # batches per segmenter epoch
    steps = math.ceil(epochs * num_frames / RECOMMENDED_BATCH_SIZE) * every
    return [
        "--policy.type=dexskills", "--policy.device=cpu", "--policy.push_to_hub=false",
        "--dataset.repo_id=local/dexskills_primitives", f"--dataset.root={primitives}",
        f"--output_dir={output}", f"--steps={steps}", f"--batch_size={RECOMMENDED_BATCH_SIZE // processes}", "--num_workers=0",
        f"--policy.segmenter_update_every={every}",
        f"--policy.scheduler_warmup_steps={epoch}", f"--policy.scheduler_decay_steps={steps}", f"--save_freq={steps}",
        "--log_freq=20", "--wandb.enable=false", *extra,
    ]


def train_command(args: list[str], processes: int = 1) -> list[str]:
    """The command line running `dexskills train ARGS` in `processes` ranks: torchrun's, whose
    environment LeRobot's accelerate reads (gloo on CPU, NCCL on GPUs). Each rank builds the same
    `InMemoryDataset`, and `lerobot-train`'s sampler, sharded by accelerate, gives each its part of
    every batch, exactly as `lerobot-train` itself would."""
    train = ["-m", "lerobot_dexskills.cli", "train", *args]
    if processes == 1:
        return [sys.executable, *train]
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={processes}", *train]


class InMemoryDataset(torch.utils.data.Dataset):
    """A `LeRobotDataset`'s items, served from tensors; other attributes pass through to it."""

    def __init__(self, dataset: LeRobotDataset) -> None:
        if dataset.meta.video_keys or dataset.meta.image_keys:
            raise ValueError("InMemoryDataset serves tabular datasets only; this one has cameras (use lerobot-train)")
        self.dataset = dataset
        hf = dataset.hf_dataset.with_format("torch")
        self.columns = {k: hf[k][:] for k in hf.column_names}  # whole columns as tensors
        self.tasks = list(dataset.meta.tasks.index)
        absolute = self.columns["index"].numpy()
        to_relative = np.full(absolute.max() + 1, -1, dtype=np.int64)
        to_relative[absolute] = np.arange(len(absolute))
        episodes = dataset.meta.episodes
        ep = self.columns["episode_index"].numpy()
        start = np.asarray(episodes["dataset_from_index"])[ep]
        end = np.asarray(episodes["dataset_to_index"])[ep]
        self.query: dict[str, torch.Tensor] = {}
        self.padding: dict[str, torch.Tensor] = {}
        deltas_of = get_delta_indices(dataset.delta_timestamps, dataset.meta.fps) if dataset.delta_timestamps else {}
        for key, deltas in deltas_of.items():
            wanted = absolute[:, None] + np.asarray(deltas)[None]
            clamped = np.clip(wanted, start[:, None], end[:, None] - 1)
            self.query[key] = torch.from_numpy(to_relative[clamped])
            self.padding[f"{key}_is_pad"] = torch.from_numpy((wanted != clamped))

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        return dict(self.__getitems__([idx])[0])

    def __getitems__(self, indices: list[int]) -> list[GatheredRow]:
        """The items at `indices`, as torch's DataLoader asks for a batch: one gather per column
        for the whole batch instead of one per item and column."""
        at = torch.as_tensor(indices, dtype=torch.long)
        batch: dict[str, Any] = {k: (col[self.query[k][at]] if k in self.query else col[at]) for k, col in self.columns.items()}
        batch.update({k: pad[at] for k, pad in self.padding.items()})
        batch["task"] = [self.tasks[t] for t in batch["task_index"].tolist()]
        return [GatheredRow(batch, i) for i in range(len(indices))]

    def __getattr__(self, name: str) -> Any:  # meta, episodes, num_frames, ... of the wrapped dataset
        if name == "dataset":
            raise AttributeError(name)
        return getattr(self.dataset, name)


def main(argv: list[str] | None = None) -> None:
    """Run `lerobot-train` with `argv` (its own flags), the training dataset held in memory."""
    import lerobot.scripts.lerobot_train as lerobot_train

    make_datasets = lerobot_train.make_train_eval_datasets

    def in_memory(cfg):
        train, evaluation = make_datasets(cfg)
        return InMemoryDataset(train), evaluation

    lerobot_train.make_train_eval_datasets = in_memory
    saved_argv = sys.argv
    sys.argv = ["dexskills train", *(sys.argv[1:] if argv is None else argv)]  # LeRobot's parser reads sys.argv
    try:
        lerobot_train.main()
    finally:
        lerobot_train.make_train_eval_datasets = make_datasets
        sys.argv = saved_argv


class GatheredRow(Mapping):
    """Item `i` of a batch that `InMemoryDataset.__getitems__` gathered column by column: a
    read-only view whose values are that batch's row `i`."""

    __slots__ = ("batch", "i")

    def __init__(self, batch: dict[str, Any], i: int) -> None:
        self.batch, self.i = batch, i

    def __getitem__(self, key: str) -> Any:
        return self.batch[key][self.i]

    def __iter__(self) -> Iterator[str]:
        return iter(self.batch)

    def __len__(self) -> int:
        return len(self.batch)


def collate_gathered(rows: list[GatheredRow], *, collate_fn_map=None) -> dict[str, Any]:
    """torch's collate for `GatheredRow`s: the gathered batch itself when the rows are all of it,
    in order (what the DataLoader asks for); any other selection item by item, as for dicts."""
    batch = rows[0].batch
    if len(rows) == len(batch["task"]) and all(r.batch is batch and r.i == i for i, r in enumerate(rows)):
        return batch
    return default_collate([dict(r) for r in rows])


default_collate_fn_map[GatheredRow] = collate_gathered  # torch's documented way to extend default_collate
