"""Benchmark of the `dexskills_sim` experts: success and contact statistics per task.

Each seed runs on a FRESH env (nothing carried over from other episodes), the expert
acting until success or the task's `episode_length`; primitive and long-horizon tasks
alike (a long-horizon expert is the chain of its skills' experts). Per task it prints the
expert's success over the seeds, the mean number of skills done in order out of the plan,
the mean episode length in steps and the longest run to success, the tactile norm per
fingertip (mean / max over the steps its contact flag is on), the contact fraction
(fingertip-steps in contact), and the deepest penetration into the table of the robot and
of any object (mm). Then, per skill, the longest run of its expert to its goal over every
chain it ran in (`SimSkill.steps`: a task's `episode_length` is 1.5 x the sum of its skills').

Run: `OMP_NUM_THREADS=1 MUJOCO_GL=egl python benchmarks/bench_sim_skills.py [--seeds 50]
[--start 10000] [--tasks reach,pour]`. The default seeds 10000.. are never used by
recordings or tests, so the table measures held-out episodes.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging

import numpy as np
from tqdm import tqdm

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.tasks import TASKS
from lerobot_dexskills.layout import STATE_CONTACT, STATE_TACTILE_NORM
from lerobot_dexskills.sim.scene import OBJECTS


@dataclasses.dataclass
class TaskStats:
    successes: int = 0
    episodes: int = 0
    steps: list[int] = dataclasses.field(default_factory=list)
    steps_to_success: list[int] = dataclasses.field(default_factory=list)
    tactile: list[list[float]] = dataclasses.field(default_factory=lambda: [[], [], [], []])
    contact_steps: int = 0
    robot_depth: float = 0.0
    object_depth: float = 0.0
    skills_done: list[int] = dataclasses.field(default_factory=list)
    skill_steps: dict[str, list[int]] = dataclasses.field(default_factory=dict)


def table_penetration(env: DexSkillsSimEnv) -> tuple[float, float]:
    """Deepest penetration into the table (m) of a robot geom and of an object geom."""
    m, d = env.sim.model, env.sim.data
    table = m.geom("table").id
    objects = {m.body(o.name).id for o in OBJECTS} | {m.body(f"sphere_{i}").id for i in range(6)}
    robot = depth = 0.0
    for g1, g2, dist in zip(d.contact.geom1, d.contact.geom2, d.contact.dist, strict=True):
        if table not in (g1, g2):
            continue
        other = g2 if g1 == table else g1
        if m.geom_bodyid[other] in objects:
            depth = max(depth, -dist)
        else:
            robot = max(robot, -dist)
    return robot, depth


def run_task(task: str, seeds: range) -> TaskStats:
    stats = TaskStats()
    for seed in tqdm(seeds, desc=task, leave=False):
        env = DexSkillsSimEnv(task, render_mode=None)
        length = env._task.episode_length
        obs, info = env.reset(seed=seed)
        expert, done, began = env._task.expert(), 0, 0
        for step in range(1, length + 1):
            action = expert.act(obs["agent_pos"], obs["environment_state"])
            skill = expert.skill
            obs, _, terminated, _, info = env.step(action)
            if int(obs["skills_done"][0]) > done:  # `skill` met its goal on this step
                done = int(obs["skills_done"][0])
                stats.skill_steps.setdefault(skill, []).append(step - began)
                began = step
            state = obs["agent_pos"]
            contact = state[STATE_CONTACT] > 0.5
            for i in np.flatnonzero(contact):
                stats.tactile[i].append(float(state[STATE_TACTILE_NORM][i]))
            stats.contact_steps += int(contact.sum())
            robot, objects = table_penetration(env)
            stats.robot_depth, stats.object_depth = max(stats.robot_depth, robot), max(stats.object_depth, objects)
            if terminated:
                break
        env.close()
        stats.episodes += 1
        stats.steps.append(step)
        stats.skills_done.append(done)
        if info["is_success"]:
            stats.successes += 1
            stats.steps_to_success.append(step)
    return stats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--start", type=int, default=10_000)
    parser.add_argument("--tasks", default=",".join(TASKS))
    args = parser.parse_args()
    logging.disable(logging.WARNING)  # the safety layer logs the scripted squeeze
    seeds = range(args.start, args.start + args.seeds)
    header = (f"{'task':<18} {'success':>9} {'done/plan':>9} {'steps':>6} {'to succ.':>8}  "
              f"{'tactile mean/max per fingertip (in contact)':<46} {'contact':>7} {'robot':>6} {'object':>6}")  # fmt: skip
    rows, skill_steps = [], {}
    for task in args.tasks.split(","):
        s = run_task(task, seeds)
        for name, steps in s.skill_steps.items():
            skill_steps.setdefault(name, []).extend(steps)
        tactile = "  ".join(f"{np.mean(t):.2f}/{np.max(t):.2f}" if t else "  -/-  " for t in s.tactile)
        longest, plan = max(s.steps_to_success, default=0), len(TASKS[task].skills)
        rows.append(f"{task:<18} {s.successes:>3}/{s.episodes:<5} {np.mean(s.skills_done):>5.2f}/{plan:<3} "
                    f"{np.mean(s.steps):>6.1f} {longest:>8}  {tactile:<46} {s.contact_steps / (4 * sum(s.steps)):>7.2f} "
                    f"{1e3 * s.robot_depth:>6.1f} {1e3 * s.object_depth:>6.1f}")  # fmt: skip
    print(f"seeds {seeds.start}..{seeds.stop - 1}, fresh env per seed; penetration into the table in mm")
    print(header)
    print("\n".join(rows))
    print("\nlongest expert run to each skill's goal (steps), over every task it ran in: "
          + ", ".join(f"{k} {max(v)}" for k, v in sorted(skill_steps.items())))


if __name__ == "__main__":
    main()
