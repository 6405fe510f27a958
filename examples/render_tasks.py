"""Render the middle frame of each `dexskills_sim` task's expert episode into one montage.

Run: `MUJOCO_GL=egl python examples/render_tasks.py [--seed 0] [--output docs/sim_tasks.png]`.
Each task runs its scripted expert from `reset(seed)` until success (or its episode
length); the frame half-way through the episode is kept, labelled with the task name.
The README's simulation picture is this script's output.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.tasks import TASKS

WIDTH, HEIGHT = 400, 300


def middle_frame(task: str, seed: int) -> np.ndarray:
    """The frame half-way through the expert's episode of `task`."""
    env = DexSkillsSimEnv(task, observation_width=WIDTH, observation_height=HEIGHT)
    obs, _ = env.reset(seed=seed)
    expert = env._task.expert()
    frames = [env.render()]
    for _ in range(env._task.episode_length):
        obs, _, terminated, _, _ = env.step(expert.act(obs["agent_pos"], obs["environment_state"]))
        frames.append(env.render())
        if terminated:
            break
    env.close()
    return frames[len(frames) // 2]


def montage(frames: dict[str, np.ndarray], columns: int = 3) -> Image.Image:
    """The frames on a grid, each labelled with its task."""
    rows = -(-len(frames) // columns)
    sheet = Image.new("RGB", (columns * WIDTH, rows * HEIGHT), "white")
    for k, (task, frame) in enumerate(frames.items()):
        tile = Image.fromarray(frame)
        ImageDraw.Draw(tile).text((8, 6), task, fill="white")
        sheet.paste(tile, ((k % columns) * WIDTH, (k // columns) * HEIGHT))
    return sheet


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=Path("docs/sim_tasks.png"))
    args = parser.parse_args()
    logging.disable(logging.WARNING)  # the safety layer logs the scripted squeeze
    sheet = montage({task: middle_frame(task, args.seed) for task in TASKS})
    args.output.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(args.output, optimize=True)
    print(f"wrote {args.output} ({args.output.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main()
