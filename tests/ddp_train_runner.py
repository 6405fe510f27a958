"""torchrun entry point for `test_multiprocess_training.py`: `dexskills train ARGS` on this rank,
then this rank's final weights and the frame indices of every batch it was served, saved to
OUT/rank<RANK>.pt.

    torchrun --nproc_per_node=2 -m tests.ddp_train_runner OUT ARGS...
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import torch

import lerobot.scripts.lerobot_train as lerobot_train
from lerobot_dexskills import training


def main() -> None:
    out, argv = Path(sys.argv[1]), sys.argv[2:]
    kept: dict = {}
    served: list[list[int]] = []
    make_policy, getitems = lerobot_train.make_policy, training.InMemoryDataset.__getitems__

    def keep_policy(*args, **kwargs):
        kept["policy"] = make_policy(*args, **kwargs)
        return kept["policy"]

    def record_batch(self, indices):
        served.append([int(i) for i in indices])
        return getitems(self, indices)

    lerobot_train.make_policy = keep_policy
    training.InMemoryDataset.__getitems__ = record_batch
    training.main(argv)
    state = {k: v.detach().clone() for k, v in kept["policy"].state_dict().items()}
    torch.save({"state": state, "served": served}, out / f"rank{os.environ['RANK']}.pt")


if __name__ == "__main__":
    main()
