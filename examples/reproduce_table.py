"""Reproduce the paper's Table III ("Comparative Performance Evaluation") with the dexskills policy.

    python examples/reproduce_table.py --primitives OUT/converted/primitives \\
        --long-horizon OUT/converted/long_horizon --output DIR [--methods dexskills,...] [--quick]

Each method is a `--policy.variant` of the same policy, trained with `dexskills train` on the
primitive demonstrations only, with the same budget in epochs, then scored on the long-horizon
recordings with `dexskills evaluate` (the authors' protocol). Writes per method
`DIR/<method>/pretrained_model/`, `metrics.json`, `predictions.parquet`, and `DIR/table.md`:
the paper's numbers beside the measured ones, pooled over all recordings and over the test
recordings alone (never looked at while choosing the recipe: `evaluation.paper.TEST_RECORDINGS`).
`--quick` trains a tiny network for a fraction of an epoch: a smoke test for CI, not a result.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from lerobot_dexskills.evaluation.metrics import pooled_and_per_episode
from lerobot_dexskills.evaluation.paper import TABLE_III, TABLE_III_METRICS, TEST_RECORDINGS, TITLES
from lerobot_dexskills.policies.dexskills.configuration_dexskills import VARIANTS
from lerobot_dexskills.segmentation import predictions_frame, segment_dataset
from lerobot_dexskills.training import RECOMMENDED_EPOCHS, recommended_train_args

QUICK = ("--policy.encoder_dims=[64,64]", "--policy.latent_dim=32", "--policy.label_decoder_dims=[32]", "--policy.skill_bank_hidden_dims=[16]")


def train(method: str, primitives: Path, out: Path, epochs: float, quick: bool) -> float:
    num_frames = json.loads((primitives / "meta" / "info.json").read_text())["total_frames"]
    extra = (f"--policy.variant={method}", *(QUICK if quick else ()))
    args = recommended_train_args(primitives, out / "train", num_frames=num_frames, epochs=epochs, segmenter_update_every=1,
                                  extra=extra)  # segmentation only, as the pipeline's
    if method == "pretrained_ae":  # half the budget for the autoencoder, half for the label decoder
        steps = int(next(a for a in args if a.startswith("--steps=")).split("=")[1])
        args.append(f"--policy.pretrain_steps={steps // 2}")
    t = time.perf_counter()
    subprocess.run([str(Path(sys.executable).with_name("dexskills")), "train", *args], check=True)
    return time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--primitives", type=Path, required=True)
    parser.add_argument("--long-horizon", type=Path, required=True)
    parser.add_argument("--output", type=Path, required=True)
    parser.add_argument("--methods", default=",".join(VARIANTS), help=f"comma-separated, from {list(VARIANTS)}")
    parser.add_argument("--epochs", type=float, default=RECOMMENDED_EPOCHS, help="the same budget for every method")
    parser.add_argument("--quick", action="store_true", help="tiny network, 0.2 epochs: for CI")
    args = parser.parse_args()
    methods = args.methods.split(",")
    if unknown := [m for m in methods if m not in VARIANTS]:
        parser.error(f"unknown method(s) {unknown}; expected names from {list(VARIANTS)}")
    epochs = 0.2 if args.quick else args.epochs
    results = {}
    for method in methods:
        out = args.output / method
        shutil.rmtree(out, ignore_errors=True)
        seconds = train(method, args.primitives, out, epochs, args.quick)
        ckpt = out / "train" / "checkpoints" / "last" / "pretrained_model"
        shutil.copytree(ckpt, out / "pretrained_model")
        shutil.rmtree(out / "train")
        preds = segment_dataset(out / "pretrained_model", args.long_horizon)
        predictions_frame(preds).to_parquet(out / "predictions.parquet", index=False)
        labelled = {p.key: (p.skill_true, p.skill_pred) for p in preds if (p.skill_true >= 0).any()}
        metrics = pooled_and_per_episode(labelled)
        test = {k: v for k, v in labelled.items() if k in TEST_RECORDINGS}
        metrics["pooled_test_recordings"] = pooled_and_per_episode(test)["pooled"] if test else None
        metrics["train_seconds"] = seconds
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
        results[method] = metrics
        print(f"{method}: accuracy {metrics['pooled']['accuracy']:.3f}, mean IoU {metrics['pooled']['mean_iou']:.3f}, trained in {seconds:.0f} s")

    keys = TABLE_III_METRICS
    lines = [f"# Table III, reproduced ({'quick smoke run' if args.quick else f'{epochs:g} epochs each'})", "",
             "paper / measured on all recordings / measured on the test recordings " + ", ".join(TEST_RECORDINGS), "",
             "| metric | " + " | ".join(TITLES[m] for m in methods) + " |", "|---" * (len(methods) + 1) + "|"]
    for i, key in enumerate(keys):
        cells = []
        for m in methods:
            test = results[m]["pooled_test_recordings"]
            cells.append(f"{TABLE_III[m][i]:.2f} / {results[m]['pooled'][key]:.2f} / {test[key]:.2f}" if test else f"{TABLE_III[m][i]:.2f} / {results[m]['pooled'][key]:.2f} / –")
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    for key in ("edit", "f1@10", "f1@25", "f1@50"):
        lines.append(f"| {key} | " + " | ".join(f"– / {results[m]['pooled'][key]:.2f}" for m in methods) + " |")
    lines.append("| train time (s) | " + " | ".join(f"{results[m]['train_seconds']:.0f}" for m in methods) + " |")
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
