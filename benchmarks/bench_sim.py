"""Benchmark of the `dexskills_sim` scene: env steps per second at the 20 Hz control rate
(full scene, one core, rendering off), the IK solve time, and the step time with rendering.

Run: `OMP_NUM_THREADS=1 MUJOCO_GL=egl python benchmarks/bench_sim.py`. Targets (printed,
never asserted): >= 20x real time without rendering. Times are this process's CPU time
(`time.process_time`), best of `REPEATS` runs, so other load on a shared machine inflates
them less than wall-clock time would.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.scripted import GraspController

STEPS = 200
REPEATS = 3


def _episode_rate(env: DexSkillsSimEnv, render: bool) -> float:
    """CPU seconds per env step over scripted grasp-and-lift episodes (contacts included)."""
    return min(_episodes(env, render) for _ in range(REPEATS))


def _episodes(env: DexSkillsSimEnv, render: bool) -> float:
    obs, _ = env.reset(seed=0)
    controller, total, steps = GraspController(), 0.0, 0
    while steps < STEPS:
        action = controller.act(obs["agent_pos"], obs["environment_state"])
        start = time.process_time()
        obs, _, terminated, _, _ = env.step(action)
        if render:
            env.render()
        total += time.process_time() - start
        steps += 1
        if terminated:
            obs, _ = env.reset(seed=steps)
            controller.reset()
    return total / steps


def _ik_time(env: DexSkillsSimEnv, n: int = 300) -> float:
    k = env.robot.kinematics
    q = env.sim.read().q
    s = k.state(q)
    rng = np.random.default_rng(0)
    start = time.process_time()
    for _ in range(n):
        k.solve(q, s.ee_pos + rng.uniform(-0.02, 0.02, 3), s.ee_rot, s.tips_in_palm + rng.uniform(-0.01, 0.01, (4, 3)))
    return (time.process_time() - start) / n


def main() -> None:
    logging.disable(logging.WARNING)  # the safety layer logs the scripted squeeze
    env = DexSkillsSimEnv("lift_with_grasp", render_mode="rgb_array")
    fps = env.metadata["render_fps"]
    t_off = _episode_rate(env, render=False)
    t_ik = _ik_time(env)
    t_on = _episode_rate(env, render=True)
    env.close()
    rows = [
        ("env step, rendering off", f"{t_off * 1e3:.2f} ms", f"{1 / t_off:.0f} steps/s", f"{1 / (t_off * fps):.1f}x real time (target >= 20x)"),
        ("IK solve (arm + 4 fingers)", f"{t_ik * 1e3:.2f} ms", f"{1 / t_ik:.0f} solves/s", ""),
        ("env step + render 320x240", f"{t_on * 1e3:.2f} ms", f"{1 / t_on:.0f} steps/s", f"{1 / (t_on * fps):.1f}x real time"),
    ]  # fmt: skip
    print(f"{'measure':<28} {'time':>10} {'rate':>16}  note")
    for name, t, rate, note in rows:
        print(f"{name:<28} {t:>10} {rate:>16}  {note}")


if __name__ == "__main__":
    main()
