"""The main job end to end: release -> LeRobot datasets -> trained DexSkills -> segmented recordings.

    python examples/pipeline.py --raw-dir ../shared/dexskills --output outputs [--epochs N]

1. `dexskills convert`: OUTPUT/converted/{primitives,long_horizon}
2. `dexskills train` (LeRobot's training loop, dataset in memory) on the primitives only, the
   segmenter on every batch:
   OUTPUT/train/checkpoints/last/pretrained_model
3. `dexskills segment` + `dexskills evaluate` on the long-horizon recordings, which training
   never sees: OUTPUT/segmentation/{predictions.parquet, metrics.json, *.png}; the table pools
   all recordings and, separately, the test recordings the default recipe was never tuned on.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import pandas as pd

from lerobot_dexskills.cli import main as dexskills
from lerobot_dexskills.evaluation.metrics import pooled_and_per_episode
from lerobot_dexskills.evaluation.paper import DEV_RECORDINGS, TEST_RECORDINGS
from lerobot_dexskills.training import RECOMMENDED_EPOCHS, recommended_train_args

def step(*argv: str) -> None:
    """Run one `dexskills` command; stop the pipeline with its exit code if it fails."""
    if rc := dexskills(list(argv)):
        raise SystemExit(rc)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--raw-dir", required=True, help="the DexSkills release folder")
    parser.add_argument("--output", default="outputs", help="where everything is written")
    parser.add_argument("--epochs", type=int, default=RECOMMENDED_EPOCHS, help="training budget in passes over the primitives")
    args = parser.parse_args()
    out = Path(args.output)
    timings = {}

    t = time.perf_counter()
    step("convert", "--raw-dir", args.raw_dir, "--output", str(out / "converted"), "--overwrite")
    timings["convert"] = time.perf_counter() - t
    primitives = out / "converted" / "primitives"
    num_frames = json.loads((primitives / "meta" / "info.json").read_text())["total_frames"]

    shutil.rmtree(out / "train", ignore_errors=True)
    t = time.perf_counter()
    # This job segments: the segmenter's 30 epochs in 558 steps, learning from every batch. The closed
    # loop's learns from every fourth, so that its skill bank, which learns from every batch, gets 4x
    # the updates; no robot here acts with the release's 9-d command.
    step("train", *recommended_train_args(primitives, out / "train", num_frames=num_frames, epochs=args.epochs,
                                          segmenter_update_every=1))
    timings["train"] = time.perf_counter() - t

    ckpt = out / "train" / "checkpoints" / "last" / "pretrained_model"
    lh = out / "converted" / "long_horizon"
    seg = out / "segmentation"
    t = time.perf_counter()
    step("segment", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(seg))
    step("evaluate", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(seg))
    timings["segment + evaluate"] = time.perf_counter() - t

    metrics = json.loads((seg / "metrics.json").read_text())
    preds = pd.read_parquet(seg / "predictions.parquet")
    labelled = {k: (g["skill_true"].to_numpy(), g["skill_pred"].to_numpy()) for k, g in preds.groupby("episode")
                if k in metrics["per_episode"]}
    rows = [*metrics["per_episode"].items(), ("pooled, all", metrics["pooled"])]
    for name, keys in (("dev", DEV_RECORDINGS), ("test", TEST_RECORDINGS)):
        if subset := {k: v for k, v in labelled.items() if k in keys}:  # a release may hold other recordings
            rows.append((f"pooled, {name} recordings ({len(subset)})", pooled_and_per_episode(subset)["pooled"]))
    print("\n| recording | accuracy | mean IoU | edit | F1@50 | mean IoU, union of classes | edit, all frames | F1@50, all frames |\n"
          "|---|---|---|---|---|---|---|---|")
    for key, m in rows:
        print(f"| {key} | {m['accuracy']:.3f} | {m['mean_iou']:.3f} | {m['edit']:.1f} | {m['f1@50']:.3f} | "
              f"{m['mean_iou_union']:.3f} | {m['edit_all_frames']:.1f} | {m['f1@50_all_frames']:.3f} |")
    print("\n" + "\n".join(f"{k}: {v:.0f} s" for k, v in timings.items()))
    print(f"policy: {ckpt}\nsegmentation: {seg}")


if __name__ == "__main__":
    main()
