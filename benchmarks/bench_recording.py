"""Recording speed of `dexskills record` (headless, run it with OMP_NUM_THREADS=1 for one core).

Per task: N attempts recorded into a fresh dataset (simulation, feature extraction and LeRobot's
`add_frame` / `save_episode` / `finalize` included), and the same attempts simulated without
writing, so the table shows where the time goes. Real time is 20 frames/s. With `--workers K`,
a last row records every task into one dataset with K worker processes (`dexskills record
--workers K`: one core each).

    OMP_NUM_THREADS=1 python benchmarks/bench_recording.py [--episodes 10] [--tasks skills] [--workers 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import datasets

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.layout import FPS
from lerobot_dexskills.recording import quiet_robot, record, record_episode, resolve_tasks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--tasks", default="skills")
    parser.add_argument("--workers", type=int, default=0, help="also record every task at once in K processes")
    args = parser.parse_args()
    datasets.disable_progress_bars()
    rows = ["| task | demos / attempts | frames | record (s) | frames/s | × real time | sim only frames/s |",
            "|---|---|---|---|---|---|---|"]
    total_frames = total_s = 0.0
    for task in resolve_tasks(args.tasks):
        with tempfile.TemporaryDirectory() as tmp:
            result = record([task], args.episodes, 0, Path(tmp) / "out", progress=False)
        env = DexSkillsSimEnv(task, render_mode=None)
        start, frames = time.perf_counter(), 0
        with quiet_robot():
            for seed in range(args.episodes):
                frames += len(record_episode(env, task, seed) or [])
        sim_s = time.perf_counter() - start
        env.close()
        c = result.counts[task]
        rate = result.frames / result.seconds
        rows.append(f"| {task} | {c['successes']} / {c['attempts']} | {result.frames} | {result.seconds:.2f} | {rate:.0f} "
                    f"| {rate / FPS:.1f} | {frames / sim_s:.0f} |")
        total_frames += result.frames
        total_s += result.seconds
    rows.append(f"| all | | {int(total_frames)} | {total_s:.2f} | {total_frames / total_s:.0f} | {total_frames / total_s / FPS:.1f} | |")
    if args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            result = record(resolve_tasks(args.tasks), args.episodes, 0, Path(tmp) / "out", progress=False, workers=args.workers)
        rate = result.frames / result.seconds
        kept = sum(c["successes"] for c in result.counts.values())
        rows.append(f"| all, {args.workers} workers | {kept} / {len(result.counts) * args.episodes} | {result.frames} "
                    f"| {result.seconds:.2f} | {rate:.0f} | {rate / FPS:.1f} | |")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
