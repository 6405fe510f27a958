"""The experts run at reset, resumed from `PrepCache` where another task's run started alike:
the same episodes value for value as without the cache (real MuJoCo, fresh envs)."""

import logging

import numpy as np
import pytest

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.prep_cache import PrepCache

# One context of task E: the reach and the bottle's flip run at every reset; the lift's start
# extends the pre-grasp's by two skills, the shake's the lift's by one (from a held bottle).
SHORTER, LONGER = "pre_grasp_in_task_e_step2", "lift_with_grasp_in_task_e_step4"
HELD = "shake_up_in_task_e_step5"


@pytest.fixture(autouse=True)
def quiet_safety_log():
    logging.disable(logging.WARNING)  # the safety layer logs the scripted squeeze
    yield
    logging.disable(logging.NOTSET)


def _episode(task: str, seed: int, cache: PrepCache | None, noise: float = 0.0, budget: int | None = None):
    """The start (`prepared`, simulator, robot and feature state) and the scripted expert's episode from it."""
    env = DexSkillsSimEnv(task, render_mode=None)
    env.prep_cache = cache
    if budget is not None:  # every reset rebuilds the chain, not the task: its budget stays
        env._task.prep_budget = budget
    obs, _ = env.reset(seed=seed, options={"action_noise": noise})
    q_target, tactile, _ = env.robot.control_state()
    samples = [v for sample in env._prep_samples for v in sample.values()]  # the velocities it starts with
    start = (env._task.prepared, env.sim.data.qpos.copy(), env.sim.data.qvel.copy(), env.sim.data.time, q_target,
             tactile, *samples)  # fmt: skip
    expert, frames = env._task.expert(), [obs]
    for _ in range(env._task.episode_length):
        obs, _, terminated, _, info = env.step(env.perturbed(expert.act(obs["agent_pos"], obs["environment_state"])))
        frames.append(obs | {"sent_action": info["sent_action"]})
        if terminated:
            break
    env.close()
    return start, frames


def _assert_same(a, b):
    (prepared_a, *sim_a), frames_a = a
    (prepared_b, *sim_b), frames_b = b
    assert prepared_a == prepared_b
    for x, y in zip(sim_a, sim_b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert len(frames_a) == len(frames_b)
    for fa, fb in zip(frames_a, frames_b, strict=True):
        for key in fa:
            np.testing.assert_array_equal(fa[key], fb[key], err_msg=key)


@pytest.mark.parametrize("noise", [0.0, 0.3])
@pytest.mark.parametrize("shorter, longer", [(SHORTER, LONGER), (LONGER, HELD)])
def test_a_reset_resumed_from_another_tasks_run_is_the_run_itself(shorter, longer, noise):
    """The longer start resumes where the shorter one's run ended (in contact, for the held
    bottle), and the episode (its start, every frame) is the one the full run gives, with and
    without action noise."""
    cache = PrepCache()
    _episode(shorter, 1, cache, noise)
    assert len(cache) >= 1  # a boundary per skill of its start met
    resumed = _episode(longer, 1, cache, noise)
    assert cache.resumed_steps > 0
    _assert_same(_episode(longer, 1, None, noise), resumed)


def test_a_start_that_differs_resumes_nothing():
    """Another seed places the bottle elsewhere: its run starts afresh."""
    cache = PrepCache()
    _episode(SHORTER, 1, cache)
    _episode(LONGER, 2, cache)
    assert cache.resumed_steps == 0


def test_a_boundary_past_the_budget_is_not_resumed_from():
    """A start whose budget ends before a stored boundary stops where the full run would
    (the goal missed, `prepared` false) rather than at the boundary."""
    cache = PrepCache()
    _episode(LONGER, 1, cache)
    last = max(b.step for b in cache._boundaries.values())
    full = _episode(LONGER, 1, None, budget=last)
    assert not full[0][0]
    _assert_same(full, _episode(LONGER, 1, cache, budget=last))


def test_checkpoint_restores_the_simulator_bit_for_bit_in_another_env():
    env = DexSkillsSimEnv("grasp", render_mode=None)
    obs, _ = env.reset(seed=0)
    expert = env._task.expert()
    for _ in range(5):
        obs, *_ = env.step(expert.act(obs["agent_pos"], obs["environment_state"]))
    checkpoint, action = env.sim.checkpoint(), env.robot.control_state()[0]
    other = DexSkillsSimEnv("pour", render_mode=None)
    other.sim.restore(checkpoint)
    for sim in (env.sim, other.sim):
        sim.command(action + 0.01)
    for name in ("qpos", "qvel", "sensordata", "xpos", "qacc_warmstart", "tree_asleep"):
        np.testing.assert_array_equal(getattr(env.sim.data, name), getattr(other.sim.data, name), err_msg=name)
    env.close()
    other.close()
