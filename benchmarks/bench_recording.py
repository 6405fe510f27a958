"""Recording speed of `dexskills record` (headless, run it with OMP_NUM_THREADS=1 for one core).

Per task: N attempts recorded into a fresh dataset (simulation, feature extraction and LeRobot's
`add_frame` / `save_episode` / `finalize` included), and the same attempts simulated without
writing, so the table shows where the time goes; each from a cold start (`PrepCache` cleared).
Then every task recorded into one dataset, as `dexskills record --tasks ...` does: there the
experts that prepare a task's start resume where another task's run started alike
(`envs.prep_cache`), and the row below it with the cache off shows what that saves. With
`--workers K`, a last row records them with K worker processes (`dexskills record --workers K`:
one core each). Real time is 20 frames/s.

    OMP_NUM_THREADS=1 python benchmarks/bench_recording.py [--episodes 10] [--tasks skills] [--workers 2]
    OMP_NUM_THREADS=1 python benchmarks/bench_recording.py --tasks all --episodes 10   # the issue's figure
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import datasets

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.prep_cache import PREP_CACHE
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
    tasks = resolve_tasks(args.tasks)
    for task in tasks:
        PREP_CACHE.clear()
        with tempfile.TemporaryDirectory() as tmp:
            result = record([task], args.episodes, 0, Path(tmp) / "out", progress=False)
        PREP_CACHE.clear()
        env = DexSkillsSimEnv(task, render_mode=None, features_per_step=False)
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
    rows.append(f"| sum of the above | | {int(total_frames)} | {total_s:.2f} | {total_frames / total_s:.0f} "
                f"| {total_frames / total_s / FPS:.1f} | |")
    capacity = PREP_CACHE.capacity
    runs = [("one recording, prep cache off", 0, 1), ("one recording", capacity, 1)]
    runs += [(f"one recording, {args.workers} workers", capacity, args.workers)] if args.workers else []
    for label, cache_capacity, workers in runs:  # (the workers' own caches keep the default)
        PREP_CACHE.clear()
        PREP_CACHE.capacity = cache_capacity  # 0: nothing kept, every start runs in full
        with tempfile.TemporaryDirectory() as tmp:
            result = record(tasks, args.episodes, 0, Path(tmp) / "out", progress=False, workers=workers)
        rate = result.frames / result.seconds
        kept = sum(c["successes"] for c in result.counts.values())
        rows.append(f"| {label} | {kept} / {len(result.counts) * args.episodes} | {result.frames} "
                    f"| {result.seconds:.2f} | {rate:.0f} | {rate / FPS:.1f} | |")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
