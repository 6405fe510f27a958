"""`dexskills train` in one process against several ranks at the same effective batch.

LeRobot trains on several GPUs through accelerate; `lerobot_dexskills.training.train_command`
starts the ranks with torchrun (gloo on CPU). Each configuration runs the recommended recipe
(`recommended_train_args`: 30 segmenter epochs, effective batch 1024, the per-rank batch
1024 / processes), then `dexskills evaluate` scores the checkpoint on the long-horizon
recordings. Prints one table: wall time, samples per second and the pooled segmentation metrics.
On a 2-core CPU no speed-up is expected; the check is that quality holds.

    python benchmarks/bench_multiprocess_training.py --primitives out/converted/primitives \\
        --long-horizon out/converted/long_horizon --output /tmp/bench_ddp [--processes 1 2] [--epochs 30]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from pathlib import Path

from lerobot_dexskills.cli import main as dexskills
from lerobot_dexskills.training import RECOMMENDED_BATCH_SIZE, RECOMMENDED_EPOCHS, recommended_train_args, train_command


def train_and_score(primitives: Path, long_horizon: Path, out: Path, processes: int, epochs: float) -> dict:
    """Train with `processes` ranks into `out`, evaluate; wall time, steps and pooled metrics."""
    num_frames = json.loads((primitives / "meta" / "info.json").read_text())["total_frames"]
    args = recommended_train_args(primitives, out / "train", num_frames=num_frames, epochs=epochs, processes=processes)
    env = {**os.environ, "OMP_NUM_THREADS": str(max(1, (os.cpu_count() or 1) // processes))}
    start = time.perf_counter()
    subprocess.run(train_command(args, processes), check=True, env=env)
    wall = time.perf_counter() - start
    ckpt = out / "train" / "checkpoints" / "last" / "pretrained_model"
    if rc := dexskills(["evaluate", "--policy", str(ckpt), "--dataset", str(long_horizon), "--output", str(out / "eval")]):
        raise SystemExit(rc)
    steps = int(next(a for a in args if a.startswith("--steps=")).split("=")[1])
    return {"wall_s": wall, "steps": steps, "pooled": json.loads((out / "eval" / "metrics.json").read_text())["pooled"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--primitives", type=Path, required=True, help="converted primitives (dexskills convert)")
    parser.add_argument("--long-horizon", type=Path, required=True, help="converted long-horizon recordings")
    parser.add_argument("--output", type=Path, required=True, help="a new folder for the runs")
    parser.add_argument("--processes", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--epochs", type=float, default=RECOMMENDED_EPOCHS)
    args = parser.parse_args()
    if args.output.exists():
        raise SystemExit(f"{args.output} exists: give a new folder")
    rows = ["| processes | batch per rank | steps | wall (s) | samples / s | accuracy | mean IoU | edit | F1@50 |",
            "|---|---|---|---|---|---|---|---|---|"]
    for n in args.processes:
        r = train_and_score(args.primitives, args.long_horizon, args.output / f"processes_{n}", n, args.epochs)
        m = r["pooled"]
        rows.append(f"| {n} | {RECOMMENDED_BATCH_SIZE // n} | {r['steps']} | {r['wall_s']:.0f} | "
                    f"{r['steps'] * RECOMMENDED_BATCH_SIZE / r['wall_s']:,.0f} | {m['accuracy']:.3f} | {m['mean_iou']:.3f} | "
                    f"{m['edit']:.1f} | {m['f1@50']:.3f} |")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
