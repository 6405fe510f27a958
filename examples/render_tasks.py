"""Render the middle frame of each `dexskills_sim` task's expert episode into one montage.

Run: `MUJOCO_GL=egl python examples/render_tasks.py [--seed 0] [--tasks reach,pour]
[--output docs/sim_tasks.png]`. Each task (by default the five of the README's picture)
runs its scripted expert from `reset(seed)` until success (or its episode length); the
frame half-way through the episode is kept, seen from the scene's two
cameras (a column per task: the front camera above, the side camera below), labelled
with the task name. The README's simulation picture is this script's output.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import mujoco
import numpy as np
from PIL import Image, ImageDraw

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.tasks import TASKS

WIDTH, HEIGHT = 320, 240
CAMERAS = ("front", "side")  # the scene's cameras (`sim.scene`)
README_TASKS = ("reach", "grasp", "lift_with_grasp", "wipe_forth", "pour")  # the README's picture


def middle_frames(task: str, seed: int) -> list[np.ndarray]:
    """The scene half-way through the expert's episode of `task`, from each of `CAMERAS`."""
    env = DexSkillsSimEnv(task, observation_width=WIDTH, observation_height=HEIGHT)
    obs, _ = env.reset(seed=seed)
    expert = env._task.expert()
    states = [env.sim.data.qpos.copy()]
    for _ in range(env._task.episode_length):
        obs, _, terminated, _, _ = env.step(expert.act(obs["agent_pos"], obs["environment_state"]))
        states.append(env.sim.data.qpos.copy())
        if terminated:
            break
    env.sim.data.qpos[:] = states[len(states) // 2]
    mujoco.mj_forward(env.sim.model, env.sim.data)
    renderer = mujoco.Renderer(env.sim.model, HEIGHT, WIDTH)
    frames = []
    for camera in CAMERAS:
        renderer.update_scene(env.sim.data, camera=camera)
        frames.append(renderer.render())
    renderer.close()
    env.close()
    return frames


def montage(frames: dict[str, list[np.ndarray]], columns: int | None = None) -> Image.Image:
    """A column per task (its frames top to bottom), each tile labelled with the task; at most
    `columns` tasks side by side, further ones on bands below."""
    columns = columns or len(frames)
    bands = -(-len(frames) // columns)
    sheet = Image.new("RGB", (min(columns, len(frames)) * WIDTH, bands * len(CAMERAS) * HEIGHT), "white")
    for k, (task, views) in enumerate(frames.items()):
        band, col = divmod(k, columns)
        for row, frame in enumerate(views):
            tile = Image.fromarray(frame)
            ImageDraw.Draw(tile).text((8, 6), task, fill="white")
            sheet.paste(tile, (col * WIDTH, (band * len(CAMERAS) + row) * HEIGHT))
    return sheet


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=Path("docs/sim_tasks.png"))
    parser.add_argument("--tasks", default=",".join(README_TASKS), help=f"comma separated, of {sorted(TASKS)}")
    parser.add_argument("--columns", type=int, help="tasks side by side (default: all in one band)")
    args = parser.parse_args()
    logging.disable(logging.WARNING)  # the safety layer logs the scripted squeeze
    sheet = montage({task: middle_frames(task, args.seed) for task in args.tasks.split(",")}, args.columns)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(args.output, optimize=True)
    print(f"wrote {args.output} ({args.output.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main()
