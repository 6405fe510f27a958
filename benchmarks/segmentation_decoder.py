"""Offline decoders of the policy, chosen and scored honestly: leave one recording out.

    python benchmarks/segmentation_decoder.py --policy CKPT [CKPT ...] --dataset CONVERTED/long_horizon

For every candidate (the paper's smoothing and a grid of semi-Markov settings, all through
the policy's own `offline_decoder` code, `segmentation.offline_labels`) and every recording R,
the candidate is chosen on the other recordings (highest mean of pooled accuracy and mean IoU)
and scored on R alone: a recording's number never comes from a choice it took part in. Per
checkpoint it prints the held-out score of "choose by LORO" beside the paper's decoder (per
recording, mean, worst), then what the choice is on all recordings (the config to ship).
The segmenter's probabilities are computed once per checkpoint.
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import replace

import numpy as np

from lerobot_dexskills.evaluation.metrics import pooled_and_per_episode
from lerobot_dexskills.segmentation import load_policy, offline_labels, read_episodes, predict_episode

GRID = {
    "decoder_duration_log_std": (0.4, 0.6, 0.9),
    "decoder_duration_weight": (1.0, 3.0, 10.0),
    "decoder_prior_weight": (0.0, 1.0),
    "decoder_pre_bonus": (1.0, 5.0),
}


def candidates() -> list[dict]:
    grid = [dict(zip(GRID, values), offline_decoder="semi_markov") for values in itertools.product(*GRID.values())]
    return [{"offline_decoder": "paper"}, *grid]


def score(episodes: dict) -> float:
    pooled = pooled_and_per_episode(episodes)["pooled"]
    return (pooled["accuracy"] + pooled["mean_iou"]) / 2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", nargs="+", required=True, help="one or more trained checkpoints (e.g. training seeds)")
    parser.add_argument("--dataset", required=True, help="converted long-horizon dataset")
    args = parser.parse_args()
    cands = candidates()
    for path in args.policy:
        policy, pre = load_policy(path)
        base = policy.config
        shapes = {k: tuple(ft.shape) for k, ft in base.input_features.items()}
        data = read_episodes(args.dataset, list(base.input_features), None, shapes)
        probs = {k: predict_episode(policy, pre, cols, k).probs for k, cols in data.items()}
        truth = {k: cols["skill.index"].astype(np.int64) for k, cols in data.items()}
        keys = [k for k in data if (truth[k] >= 0).any()]
        labels = []  # per candidate: {key: predicted labels}
        for cand in cands:
            policy.config = replace(base, **cand)
            labels.append({k: offline_labels(policy, probs[k])[0] for k in keys})
        policy.config = base
        held_out, chosen = {}, {}
        for r in keys:
            others = [k for k in keys if k != r]
            best = max(range(len(cands)), key=lambda i: score({k: (truth[k], labels[i][k]) for k in others}))
            chosen[r], held_out[r] = best, (truth[r], labels[best][r])
        loro = pooled_and_per_episode(held_out)
        paper = pooled_and_per_episode({k: (truth[k], labels[0][k]) for k in keys})
        print(f"\n{path}\n| recording | paper acc / IoU | LORO-chosen acc / IoU | chosen |\n|---|---|---|---|")
        for r in keys:
            p, q = paper["per_episode"][r], loro["per_episode"][r]
            print(f"| {r} | {p['accuracy']:.3f} / {p['mean_iou']:.3f} | {q['accuracy']:.3f} / {q['mean_iou']:.3f} | {cands[chosen[r]]} |")
        for name, m in (("paper", paper), ("LORO-chosen", loro)):
            per = m["per_episode"].values()
            worst = min(per, key=lambda x: x["accuracy"])
            print(f"{name}: pooled acc {m['pooled']['accuracy']:.3f} IoU {m['pooled']['mean_iou']:.3f} edit {m['pooled']['edit']:.1f} "
                  f"F1@50 {m['pooled']['f1@50']:.3f} | IoU(union) {m['pooled']['mean_iou_union']:.3f} edit(all) "
                  f"{m['pooled']['edit_all_frames']:.1f} | worst recording acc {worst['accuracy']:.3f} IoU {worst['mean_iou']:.3f}")
        best_all = max(range(len(cands)), key=lambda i: score({k: (truth[k], labels[i][k]) for k in keys}))
        print(f"chosen on all {len(keys)} recordings: {cands[best_all]}")


if __name__ == "__main__":
    main()
