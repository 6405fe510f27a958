"""Choosing a checkpoint's offline decoder on labelled development recordings
(`dexskills choose-decoder`).

Which offline decoder suits a segmenter depends on the recordings. On the release's, the
paper's look-ahead smoothing won every leave-one-recording-out choice
(`benchmarks/segmentation_decoder.py`). On the simulator's scripted demonstrations, whose skills
last about as long every time, a semi-Markov decoder with a tight duration prior is far ahead
(README, "One-shot imitation"). So the choice is made on data: development recordings with
ground truth, never the ones a result is reported on. Every candidate of `candidates()` (the
paper's smoothing and the `GRID` of semi-Markov settings, each at every lag of `LAGS`: how many
frames the segmenter's posterior trails the labels) decodes the same segmenter
probabilities through the policy's own `offline_labels`. The highest `score` wins; on a tie the
first in `candidates()` order wins. The winner is written into a copy of the checkpoint, and
`segment`, `evaluate` and `annotate` use it from then on.
"""

from __future__ import annotations

import itertools
import json
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from lerobot_dexskills.atomic_output import atomic_output
from lerobot_dexskills.evaluation.metrics import pooled_and_per_episode
from lerobot_dexskills.segmentation import load_policy, offline_labels, segment_with

REPORT = "decoder_choice.json"  # in the written checkpoint: every candidate's development scores
GRID = {  # the semi-Markov decoder's settings (`DexSkillsConfig.decoder_*`) tried on a product grid
    "decoder_duration_log_std": (0.2, 0.3, 0.4, 0.6, 0.9),
    "decoder_duration_weight": (1.0, 3.0, 10.0),
    "decoder_prior_weight": (0.0, 1.0),
    "decoder_pre_bonus": (1.0, 5.0),
}
LAGS = (0, 1, 2)  # `decoder_lag_frames` tried with every decoder


def candidates() -> list[dict]:
    """Config overrides: per lag (0 first), the paper's smoothing, then every `GRID` point."""
    grid = [dict(zip(GRID, values), offline_decoder="semi_markov") for values in itertools.product(*GRID.values())]
    return [{**decoder, "decoder_lag_frames": lag} for lag in LAGS for decoder in [{"offline_decoder": "paper"}, *grid]]


def score(pooled: dict[str, float]) -> float:
    """What a choice maximises: the mean of pooled frame accuracy and mean IoU (the "pooled"
    part of `pooled_and_per_episode`)."""
    return (pooled["accuracy"] + pooled["mean_iou"]) / 2


def decoded(policy, probs: dict[str, np.ndarray], candidate: dict) -> dict[str, np.ndarray]:
    """Each recording's labels under `candidate` (config overrides), the policy left as it was."""
    base = policy.config
    policy.config = replace(base, **candidate)
    try:
        return {k: offline_labels(policy, p)[0] for k, p in probs.items()}
    finally:
        policy.config = base


@dataclass
class DecoderChoice:
    output: Path | None  # the checkpoint written (`choose_decoder`), None from `choose`
    chosen: dict  # the winning candidate's config overrides
    table: list[dict]  # per candidate: its overrides and pooled accuracy, mean IoU, edit, F1@50, score


def choose(policy, probs: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> DecoderChoice:
    """The candidate with the highest `score` on the recordings `probs` (segmenter
    probabilities [T, C]) with ground truth `truth` ([T], -1 unlabelled)."""
    keys = [k for k in probs if (truth[k] >= 0).any()]
    if not keys:
        raise ValueError("no labelled frames to choose a decoder on: skill.index is -1 everywhere")
    table = []
    for cand in candidates():
        labels = decoded(policy, {k: probs[k] for k in keys}, cand)
        episodes = {k: (truth[k], labels[k]) for k in keys}
        pooled = pooled_and_per_episode(episodes)["pooled"]
        table.append({"candidate": cand, **{m: pooled[m] for m in ("accuracy", "mean_iou", "edit", "f1@50")},
                      "score": score(pooled)})
    best = max(range(len(table)), key=lambda i: table[i]["score"])  # the first on a tie
    return DecoderChoice(None, table[best]["candidate"], table)


def choose_decoder(policy_path: str | Path, dataset_root: str | Path, output: str | Path, *,
                   episodes: list[str] | None = None, overwrite: bool = False) -> DecoderChoice:
    """Write at `output` a copy of the checkpoint at `policy_path` whose offline decoder is the
    one `choose` picks on the labelled episodes of the LeRobot dataset at `dataset_root` (all, or
    those keyed in `episodes`), with every candidate's scores in `output/REPORT`. Atomic."""
    policy_path = Path(policy_path)
    with atomic_output(output, [policy_path, Path(dataset_root)], overwrite=overwrite) as root:
        policy, preprocessor = load_policy(policy_path)
        preds = segment_with(policy, preprocessor, dataset_root, episodes, name=str(policy_path))
        result = choose(policy, {p.key: p.probs for p in preds}, {p.key: p.skill_true for p in preds})
        shutil.copytree(policy_path, root)
        replace(policy.config, **result.chosen)._save_pretrained(root)
        report = {"policy": str(policy_path), "dataset": str(dataset_root), "episodes": [p.key for p in preds if (p.skill_true >= 0).any()],
                  "chosen": result.chosen, "candidates": result.table}
        (root / REPORT).write_text(json.dumps(report, indent=2))
    return replace(result, output=Path(output))
