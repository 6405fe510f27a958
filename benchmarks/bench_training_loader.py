"""Training batches per second: LeRobot's loader against `dexskills train`'s in-memory one.

A batch is what `lerobot-train` feeds the policy: `--batch_size` items with the policy's delta
timestamps (the segmenter's windows and their padding flags), collated by torch's default collate.
Three ways to build it from the same dataset: `LeRobotDataset` item by item (LeRobot's loader),
`InMemoryDataset` item by item, and `InMemoryDataset.__getitems__` (one gather per column for the
whole batch, which torch's DataLoader calls when the dataset has it). Prints a table.

    OMP_NUM_THREADS=1 python benchmarks/bench_training_loader.py --dataset ROOT [--batch-size 1024] [--batches 5]

ROOT: any dexskills training dataset, e.g. `outputs/converted/primitives` of `./run pipeline` or a
`dexskills record --tasks skills` output.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from torch.utils.data import default_collate

from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig
from lerobot_dexskills.training import InMemoryDataset


def seconds_per_batch(build: Callable[[list[int]], object], batches: list[list[int]]) -> float:
    build(batches[0])  # warm-up
    start = time.perf_counter()
    for indices in batches:
        build(indices)
    return (time.perf_counter() - start) / len(batches)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True, help="root of a LeRobot dataset with skill tasks")
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--batches", type=int, default=5)
    args = parser.parse_args()
    meta = LeRobotDataset("local/bench", root=args.dataset).meta
    lerobot = LeRobotDataset("local/bench", root=args.dataset, delta_timestamps=resolve_delta_timestamps(DexSkillsConfig(), meta))
    memory = InMemoryDataset(lerobot)
    generator = torch.Generator().manual_seed(0)
    batches = [torch.randperm(len(lerobot), generator=generator)[: args.batch_size].tolist() for _ in range(args.batches)]
    ways = {
        "LeRobotDataset, item by item": lambda ix: default_collate([lerobot[i] for i in ix]),
        "InMemoryDataset, item by item": lambda ix: default_collate([memory[i] for i in ix]),
        "InMemoryDataset.__getitems__": lambda ix: default_collate(memory.__getitems__(ix)),
    }
    rows = [f"| loader ({len(lerobot)} frames, batch {args.batch_size}) | s / batch | items / s |", "|---|---|---|"]
    for name, build in ways.items():
        s = seconds_per_batch(build, batches[:1] if name.startswith("LeRobot") else batches)  # LeRobot's: seconds a batch
        rows.append(f"| {name} | {s:.4f} | {args.batch_size / s:,.0f} |")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
