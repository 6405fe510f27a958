"""Offline decoders of the policy, chosen and scored honestly: leave one recording out.

    python benchmarks/segmentation_decoder.py --policy CKPT [CKPT ...] --dataset CONVERTED/long_horizon

For every candidate of `dexskills choose-decoder` (`decoder_choice.candidates()`: the paper's
smoothing and a grid of semi-Markov settings, all through the policy's own `offline_labels`) and
every recording R, the candidate is chosen on the other recordings (its `score`, as the command)
and scored on R alone: a recording's number never comes from a choice it took part in. Per
checkpoint it prints the held-out score of "choose by LORO" beside the paper's decoder (per
recording, mean, worst), then what the choice is on all recordings (the config to ship).
The segmenter's probabilities are computed once per checkpoint.
"""

from __future__ import annotations

import argparse

import numpy as np

from lerobot_dexskills.decoder_choice import candidates, decoded, score
from lerobot_dexskills.evaluation.metrics import pooled_and_per_episode
from lerobot_dexskills.segmentation import load_policy, predict_episode, read_episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", nargs="+", required=True, help="one or more trained checkpoints (e.g. training seeds)")
    parser.add_argument("--dataset", required=True, help="converted long-horizon dataset")
    args = parser.parse_args()
    cands = candidates()
    for path in args.policy:
        policy, pre = load_policy(path)
        base = policy.config
        shapes = {k: tuple(base.input_features[k].shape) for k in base.segmenter_keys}
        data = read_episodes(args.dataset, list(shapes), None, shapes)
        probs = {k: predict_episode(policy, pre, cols, k).probs for k, cols in data.items()}
        truth = {k: cols["skill.index"].astype(np.int64) for k, cols in data.items()}
        keys = [k for k in data if (truth[k] >= 0).any()]
        labels = [decoded(policy, {k: probs[k] for k in keys}, cand) for cand in cands]  # per candidate: {key: labels}

        def fit(i: int, on: list[str]) -> float:  # candidate i's score on the recordings `on`
            return score(pooled_and_per_episode({k: (truth[k], labels[i][k]) for k in on})["pooled"])

        held_out, chosen = {}, {}
        for r in keys:
            best = max(range(len(cands)), key=lambda i: fit(i, [k for k in keys if k != r]))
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
        best_all = max(range(len(cands)), key=lambda i: fit(i, keys))
        print(f"chosen on all {len(keys)} recordings: {cands[best_all]}")


if __name__ == "__main__":
    main()
