"""Training past one process: `dexskills train` in 2 torchrun ranks (gloo on this CPU), as LeRobot
trains on several GPUs through accelerate. The ranks share every update, each is served its own
part of every batch, and the in-memory loader shards exactly as `lerobot-train`'s own does."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from lerobot_dexskills.training import RECOMMENDED_BATCH_SIZE, recommended_train_args, train_command
from tests.sim_dataset import make_sim_dataset

TINY = ["--policy.encoder_dims=[32,32]", "--policy.latent_dim=16", "--policy.label_decoder_dims=[16]", "--policy.skill_bank_hidden_dims=[16]"]
PER_RANK, STEPS = 8, 4  # 2 ranks x 8 x (4 + 1 fetched ahead) = 80 of the dataset's 144 frames: one epoch


def flags(root: Path, output: Path) -> list[str]:
    return ["--policy.type=dexskills", "--policy.device=cpu", "--policy.push_to_hub=false", "--dataset.repo_id=local/ddp",
            f"--dataset.root={root}", f"--output_dir={output}", f"--steps={STEPS}", f"--batch_size={PER_RANK}",
            "--num_workers=0", "--log_freq=1", f"--save_freq={STEPS}", "--wandb.enable=false", *TINY]


def run(cmd: list[str]) -> str:
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=Path(__file__).parents[1],
                          env={**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout + done.stderr


def weights(output: Path) -> dict[str, torch.Tensor]:
    return load_file(output / "checkpoints" / "last" / "pretrained_model" / "model.safetensors")


@pytest.fixture(scope="module")
def two_ranks(tmp_path_factory) -> dict:
    """`dexskills train` and `lerobot-train`, each in 2 ranks on the same data and flags."""
    tmp = tmp_path_factory.mktemp("ddp")
    root = tmp / "skills"
    make_sim_dataset(root)
    ours = train_command(flags(root, tmp / "dexskills"), processes=2)
    at = ours.index("lerobot_dexskills.cli")
    ours[at:at + 2] = ["tests.ddp_train_runner", str(tmp)]  # the same `dexskills train`, keeping each rank's view
    log = run(ours)
    lerobots = run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                    "-m", "lerobot.scripts.lerobot_train", *flags(root, tmp / "lerobot")])
    ranks = [torch.load(tmp / f"rank{r}.pt", weights_only=True) for r in (0, 1)]
    return {"log": log, "lerobot_log": lerobots, "ranks": ranks, "ours": weights(tmp / "dexskills"),
            "lerobot": weights(tmp / "lerobot")}


def test_both_ranks_end_with_the_checkpoints_weights(two_ranks):
    assert f"Effective batch size: {PER_RANK} x 2 = {2 * PER_RANK}" in two_ranks["log"]
    saved = two_ranks["ours"]
    for rank in two_ranks["ranks"]:
        assert set(saved) <= set(rank["state"])
        for k, v in saved.items():
            assert torch.equal(rank["state"][k], v), k
    assert int(saved["train_step"]) == STEPS


def test_each_rank_is_served_its_own_part_of_every_batch(two_ranks):
    served = [rank["served"] for rank in two_ranks["ranks"]]
    assert [len(s) for s in served] == [STEPS + 1, STEPS + 1]  # accelerate's loader fetches one batch ahead
    assert all(len(batch) == PER_RANK for s in served for batch in s)
    frames = [i for s in served for batch in s for i in batch]
    assert len(set(frames)) == len(frames)  # no frame twice: the ranks' parts are disjoint


def test_in_memory_ranks_learn_exactly_what_lerobots_loader_teaches(two_ranks):
    ours, lerobots = two_ranks["ours"], two_ranks["lerobot"]
    assert f"Effective batch size: {PER_RANK} x 2 = {2 * PER_RANK}" in two_ranks["lerobot_log"]
    assert set(ours) == set(lerobots)
    for k, v in ours.items():
        assert torch.equal(v, lerobots[k]), k


def test_the_recipe_splits_its_batch_over_the_ranks(tmp_path):
    one = recommended_train_args(tmp_path, tmp_path / "o", num_frames=19_024)
    two = recommended_train_args(tmp_path, tmp_path / "o", num_frames=19_024, processes=2)
    assert f"--batch_size={RECOMMENDED_BATCH_SIZE}" in one and f"--batch_size={RECOMMENDED_BATCH_SIZE // 2}" in two
    assert [a for a in one if not a.startswith("--batch_size")] == [a for a in two if not a.startswith("--batch_size")]
    steps = {every: int(next(a for a in recommended_train_args(tmp_path, tmp_path / "o", num_frames=19_024, segmenter_update_every=every)
                             if a.startswith("--steps=")).split("=")[1]) for every in (1, 4)}
    assert steps == {1: 558, 4: 2232} and "--policy.segmenter_update_every=4" in one  # 30 segmenter epochs either way
    with pytest.raises(ValueError, match="processes must divide the recommended batch of 1024; got 3"):
        recommended_train_args(tmp_path, tmp_path / "o", num_frames=19_024, processes=3)
    assert train_command(["--x"]) == [sys.executable, "-m", "lerobot_dexskills.cli", "train", "--x"]
    assert train_command(["--x"], 2)[1:6] == ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", "-m"]
