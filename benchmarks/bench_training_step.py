"""Where a `dexskills train` step spends its time, by kind of step.

The policy trains its skill bank and termination heads on every batch and its segmenter on one
batch in `segmenter_update_every`, so a run is mostly bank steps with a costlier segmenter step
every few. This times both kinds stage by stage, as `lerobot-train`'s `update_policy` runs them:
the batch (torch's DataLoader over `InMemoryDataset`), the preprocessor, forward, backward, the
gradient clipping and the optimiser step, the latter with LeRobot's plain AdamW beside the
policy's fused one (`FusedAdamWConfig`). Median ms over the timed steps; prints a table.

    python benchmarks/bench_training_step.py --dataset ROOT [--steps 40] [--threads 2] [--policy.FIELD=VALUE ...]

ROOT: a dexskills training dataset (`outputs/converted/primitives` of `./run pipeline`, or a
`dexskills record --tasks skills` output). Extra `--policy.` flags override the config (e.g.
`--policy.encoder_dims=[512,256,256,256,256]`), as `dexskills train` takes them.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import time

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.optim.optimizers import AdamWConfig
from lerobot.policies.factory import make_policy, make_pre_post_processors

from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig
from lerobot_dexskills.training import RECOMMENDED_BATCH_SIZE, InMemoryDataset

STAGES = ("batch", "preprocess", "forward", "backward", "clip", "optimiser")


def config_with(overrides: list[str]) -> DexSkillsConfig:
    """`DexSkillsConfig` with `--policy.FIELD=VALUE` overrides (VALUE as JSON, else a string)."""
    fields = {f.name: f for f in dataclasses.fields(DexSkillsConfig)}
    values = {}
    for flag in overrides:
        name, _, raw = flag.removeprefix("--policy.").partition("=")
        if name not in fields:
            raise SystemExit(f"unknown policy field {name!r} in {flag!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        values[name] = tuple(value) if isinstance(value, list) else value
    return DexSkillsConfig(device="cpu", **values)


def time_steps(policy, preprocess, loader, optimiser, steps: int, clip: float) -> dict[str, dict[str, list[float]]]:
    """Stage times (s) of `steps` training steps after 4 untimed ones, by kind of step."""
    times: dict[str, dict[str, list[float]]] = {"skill bank": {s: [] for s in STAGES}, "segmenter": {s: [] for s in STAGES}}
    batches = itertools.chain.from_iterable(itertools.repeat(loader))  # epoch after epoch, as lerobot-train's cycle
    policy.train()
    for i in range(steps + 4):
        kind = "segmenter" if int(policy.train_step) % policy.config.segmenter_update_every == 0 else "skill bank"
        marks = [time.perf_counter()]
        batch = next(batches)
        marks.append(time.perf_counter())
        batch = preprocess(batch)
        marks.append(time.perf_counter())
        loss, _ = policy.forward(batch)
        marks.append(time.perf_counter())
        loss.backward()
        marks.append(time.perf_counter())
        torch.nn.utils.clip_grad_norm_(policy.parameters(), clip)
        marks.append(time.perf_counter())
        optimiser.step()
        optimiser.zero_grad()
        marks.append(time.perf_counter())
        if i >= 4:
            for stage, t0, t1 in zip(STAGES, marks, marks[1:]):
                times[kind][stage].append(t1 - t0)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True, help="root of a LeRobot dataset with skill tasks")
    parser.add_argument("--steps", type=int, default=40, help="timed steps per optimiser")
    parser.add_argument("--batch-size", type=int, default=RECOMMENDED_BATCH_SIZE)
    parser.add_argument("--threads", type=int, default=2)
    args, overrides = parser.parse_known_args()
    torch.set_num_threads(args.threads)
    cfg = config_with(overrides)
    meta = LeRobotDataset("local/bench", root=args.dataset).meta
    dataset = InMemoryDataset(LeRobotDataset("local/bench", root=args.dataset, delta_timestamps=resolve_delta_timestamps(cfg, meta)))
    rows = [f"| optimiser | step | {' | '.join(STAGES)} | total |", "|---" * (len(STAGES) + 3) + "|"]
    totals = {}
    for name, optimiser_cfg in (("AdamW (LeRobot's)", AdamWConfig), ("fused AdamW (dexskills)", type(cfg.get_optimizer_preset()))):
        torch.manual_seed(0)
        policy = make_policy(cfg, ds_meta=meta)
        preprocess, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
        preset = cfg.get_optimizer_preset()
        optimiser = optimiser_cfg(lr=preset.lr, weight_decay=preset.weight_decay).build(policy.parameters())
        loader = torch.utils.data.DataLoader(dataset, batch_size=args.batch_size, shuffle=True, num_workers=0)
        times = time_steps(policy, preprocess, loader, optimiser, args.steps, preset.grad_clip_norm)
        for kind, stages in times.items():
            ms = [1e3 * float(np.median(stages[s])) for s in STAGES]
            totals[name, kind] = sum(ms)
            rows.append(f"| {name} | {kind} ({len(stages['batch'])}) | {' | '.join(f'{m:.1f}' for m in ms)} | {sum(ms):.1f} |")
    every = cfg.segmenter_update_every
    print(f"dexskills training step, ms (median), batch {args.batch_size}, {args.threads} threads, {len(dataset)} frames\n")
    print("\n".join(rows))
    for name in ("AdamW (LeRobot's)", "fused AdamW (dexskills)"):
        mean = (totals[name, "segmenter"] + (every - 1) * totals[name, "skill bank"]) / every
        print(f"\n{name}: {mean:.0f} ms a step on average (1 segmenter step in {every})", end="")
    print()


if __name__ == "__main__":
    main()
