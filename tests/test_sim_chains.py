"""Skills chained in the simulator: start conditions reached by experts, goals judged from the
state each skill began in, long-horizon tasks counted in order, per-frame ground truth of a
recorded long-horizon demonstration (real MuJoCo, fresh envs, no mocks)."""

import logging

import numpy as np
import pytest

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.tasks import TASKS
from lerobot_dexskills.layout import FEATURE_NAMES
from lerobot_dexskills.recording import record_episode, task_groups
from lerobot_dexskills.skills import TASKS as TABLE_II
from lerobot_dexskills.skills import skill


@pytest.fixture(autouse=True)
def quiet_safety_log():
    logging.disable(logging.WARNING)  # the safety layer logs the scripted squeeze
    yield
    logging.disable(logging.NOTSET)


def test_tasks_come_from_the_taxonomy():
    groups = task_groups()
    for name in groups["long_horizon"]:
        task, table = TASKS[name], TABLE_II[name.removeprefix("task_").upper()]
        assert task.skills == list(table.skills) and task.object_name == table.object
        assert not any(s in task.description for s in task.skills), task.description  # names the task, not its plan
    for name in groups["skills"]:
        (skill,) = TASKS[name].skills
        assert TASKS[name].description == skill and name.startswith(skill)
    # Every skill of a long-horizon task is demonstrated alone from the start that task gives it:
    # the task's own start and its skills before it run at reset.
    starts = {(TASKS[n].skills[0], TASKS[n].object_name, tuple(TASKS[n].prep)) for n in groups["skills"]}
    for name in groups["long_horizon"]:
        task = TASKS[name]
        for i, s in enumerate(task.skills):
            assert (s, task.object_name, (*task.prep, *task.skills[:i])) in starts, (name, s)
    assert {"task_d", "task_h", "task_i", "task_k", "task_m"} <= set(groups["long_horizon"])


# wrist turn, drop, shakes, rotate then twist, the bottle stood up then poured, the sponge flipped then grasped,
# the rigid package touched and wiped back, the package poured then stood up away from the bowl
@pytest.mark.parametrize("task", ["task_k", "task_m", "task_h", "task_l", "task_e", "task_q", "task_b", "task_p"])
def test_long_horizon_expert_meets_every_goal_in_order(task):
    """skills_done rises by one at a time up to the plan's length; doing nothing meets none."""
    for seed in (0, 1):
        env = DexSkillsSimEnv(task, render_mode=None)
        obs, _ = env.reset(seed=seed)
        assert env._task.prepared and obs["skills_done"][0] == 0
        expert, done = env._task.expert(), [0]
        for _ in range(env._task.episode_length):
            obs, _, terminated, _, info = env.step(expert.act(obs["agent_pos"], obs["environment_state"]))
            done.append(int(obs["skills_done"][0]))
            if terminated:
                break
        env.close()
        assert info["is_success"] and done[-1] == len(TASKS[task].skills), (task, seed, done[-1])
        assert set(np.diff(done)) <= {0, 1}
    env = DexSkillsSimEnv(task, render_mode=None)
    obs, _ = env.reset(seed=0)
    for _ in range(40):
        obs, *_ = env.step(np.zeros(18))
    assert obs["skills_done"][0] == 0
    env.close()


def test_recorded_long_horizon_demonstration_labels_each_frame_with_the_skill_executing():
    env = DexSkillsSimEnv("task_m", render_mode=None, features_per_step=False)
    frames = record_episode(env, "task_m", seed=2)
    env.close()
    assert frames is not None
    labels = [int(f["skill.index"][0]) for f in frames]
    done = [int(f["observation.skills_done"][0]) for f in frames]
    plan = [skill(s).index for s in TASKS["task_m"].skills]
    # Each frame's skill is the plan's skill number `skills_done` (the skill being executed).
    assert labels == [plan[d] for d in done]
    assert [labels[0]] + [b for a, b in zip(labels, labels[1:]) if a != b] == plan
    assert {f["task"] for f in frames} == {"task M (sponge)"}


def test_primitive_start_is_reached_by_the_experts_not_teleported():
    """`place` starts with the package carried forward in the hand, `release` with it placed:
    the preceding skills' experts ran at reset, fingers on the object, nothing welded."""
    env = DexSkillsSimEnv("place", render_mode=None)
    env.reset(seed=4)
    skill_now = env._task.current
    assert env._task.prepared and skill_now.held(env, 3) and skill_now.gap(env) > 0.05
    env.close()
    env = DexSkillsSimEnv("release", render_mode=None)
    env.reset(seed=4)
    skill_now = env._task.current
    assert env._task.prepared and skill_now.held(env, 2) and skill_now.gap(env) < 0.005
    env.close()


def test_a_goal_is_judged_from_where_its_skill_began():
    """Shake Up starts with the package lifted (its lift's rise is no stroke): holding it up
    there meets nothing; Lift with Grasp after Grasp needs 5 cm above the grasp's height."""
    env = DexSkillsSimEnv("shake_up", render_mode=None)
    obs, _ = env.reset(seed=5)
    current = env._task.current
    assert current.gap(env) > 0.1 and abs(current.raised(env)) < 1e-3
    for _ in range(30):
        obs, *_ = env.step(np.zeros(18))
    assert obs["skills_done"][0] == 0
    env.close()
    env = DexSkillsSimEnv("lift_with_grasp", render_mode=None)
    env.reset(seed=5)
    current = env._task.current
    assert current.ref_pos[2] > current.half_height + 0.01  # the grasp left it raised 1 cm
    env.close()


@pytest.mark.parametrize("task", ["grasp", "wipe_forth_in_task_d_step3"])
def test_primitive_starts_with_the_velocities_its_preceding_experts_leave(task):
    """The experts run at reset hand over mid-motion, as the previous skill of a long-horizon task
    does: the first frame's EE velocity is that motion's (continuous with the next frame's),
    never the zeros of a recording that starts at rest. A task without preceding skills starts
    at rest."""
    vel = [FEATURE_NAMES.index(f"ee_vel_{a}") for a in "xyz"]
    env = DexSkillsSimEnv(task, render_mode=None)
    obs, _ = env.reset(seed=3)
    expert = env.task_spec.expert()
    first = obs["haptic_features"][vel]
    obs, *_ = env.step(expert.act(obs["agent_pos"], obs["environment_state"]))
    second = obs["haptic_features"][vel]
    assert np.linalg.norm(first) > 0.1, first
    assert np.linalg.norm(second - first) < 0.5 * np.linalg.norm(first), (first, second)
    env.close()
    env = DexSkillsSimEnv("reach", render_mode=None)
    obs, _ = env.reset(seed=3)
    assert np.abs(obs["haptic_features"][vel]).max() < 1e-6
    env.close()
