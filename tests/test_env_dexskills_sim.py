"""The `dexskills_sim` env: tasks, success, LeRobot's eval contract, `lerobot-eval` end to end."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from lerobot.envs.factory import make_env, make_env_config
from lerobot.envs.utils import preprocess_observation

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.tasks import TASKS


def run(env, policy=None, steps=100, seed=0):
    """Reset `env` with `seed` and act with `policy` (None: the task's scripted expert)."""
    obs, info = env.reset(seed=seed)
    assert "is_success" in info
    if policy is None:
        expert = env._task.expert()
        policy = lambda o: expert.act(o["agent_pos"], o["environment_state"])  # noqa: E731
    for _ in range(steps):
        obs, _, terminated, _, info = env.step(policy(obs))
        assert "is_success" in info
        if terminated:
            break
    return info["is_success"]


@pytest.fixture(scope="module")
def make_task_env():
    """One env per task for the whole module (building one takes ~0.3 s)."""
    made = {}
    yield lambda task: made.setdefault(task, DexSkillsSimEnv(task, render_mode=None))
    for env in made.values():
        env.close()


@pytest.fixture(scope="module")
def lift_env(make_task_env):
    return make_task_env("lift_with_grasp")


@pytest.mark.parametrize("task", ["grasp", "lift_with_grasp"])
def test_scripted_grasp_succeeds_on_nine_of_ten_seeds(make_task_env, task):
    env = make_task_env(task)
    successes = [run(env, steps=env._task.episode_length, seed=seed) for seed in range(10)]
    assert sum(successes) >= 9, successes


@pytest.mark.parametrize("task", ["reach", "wipe_forth", "pour"])
def test_scripted_controller_succeeds(make_task_env, task):
    env = make_task_env(task)
    assert run(env, steps=env._task.episode_length, seed=0)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_do_nothing_fails(make_task_env, task):
    assert not run(make_task_env(task), lambda o: np.zeros(18), steps=40)


def test_skills_done_counts_the_goal_and_start_pose_is_kept(make_task_env):
    env = make_task_env("reach")
    obs, _ = env.reset(seed=3)
    controller = env._task.expert()
    start = obs["environment_state"][:7].copy()
    assert obs["skills_done"][0] == 0 and env.task_description == "reach"
    for _ in range(60):
        obs, _, terminated, _, info = env.step(controller.act(obs["agent_pos"], obs["environment_state"]))
        np.testing.assert_array_equal(obs["environment_state"][7:], start)
        assert obs["skills_done"][0] == float(info["is_success"])
        if terminated:
            break
    assert obs["skills_done"][0] == 1


def test_reset_is_seeded(lift_env):
    a, _ = lift_env.reset(seed=7)
    b, _ = lift_env.reset(seed=7)
    c, _ = lift_env.reset(seed=8)
    np.testing.assert_array_equal(a["environment_state"], b["environment_state"])
    assert not np.allclose(a["environment_state"], c["environment_state"])


def test_eval_contract_and_release_layout():
    cfg = make_env_config("dexskills_sim", task="reach,grasp", episode_length=5)
    envs = make_env(cfg, n_envs=1)
    assert list(envs) == ["reach", "grasp"]
    vec = envs["reach"][0]
    assert vec.call("_max_episode_steps")[0] == 5 and vec.call("task_description")[0] == "reach"  # a plan
    obs, info = vec.reset(seed=0)
    batch = preprocess_observation(obs)
    assert batch["observation.state"].shape == (1, 27)
    assert batch["observation.haptic_features"].shape == (1, 83)
    assert batch["observation.environment_state"].shape == (1, 14) and batch["observation.skills_done"].shape == (1, 1)
    # The env config declares every key the policy receives, under the name it receives it.
    assert {cfg.features_map[k] for k in cfg.features if k != "action"} == set(batch)
    assert cfg.features["action"].shape == (18,) and cfg.features_map["haptic_features"] == "observation.haptic_features"
    for group in envs.values():
        group[0].close()


def test_bad_task_and_action():
    with pytest.raises(ValueError, match="unknown dexskills_sim task"):
        make_env_config("dexskills_sim", task="reach,juggle")
    with pytest.raises(ValueError, match="unknown dexskills_sim task"):
        DexSkillsSimEnv("juggle")
    env = DexSkillsSimEnv("reach", render_mode=None)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(18))
    env.reset(seed=0)
    for bad, expect in ((np.zeros(3), r"shape \(18,\), got \(3,\)"), (np.zeros((2, 9)), r"shape \(18,\), got \(2, 9\)"),
                        (np.array(["0.1"] * 18), "18 numbers"), (np.ones(18, dtype=bool), "18 numbers")):
        with pytest.raises(ValueError, match=expect):
            env.step(bad)
    obs, _, _, _, info = env.step(np.full(18, np.nan))  # refused by the robot: holds still
    assert np.isfinite(obs["agent_pos"]).all() and not info["is_success"]
    env.close()
    with pytest.raises(RuntimeError, match="closed env"):
        env.step(np.zeros(18))
    with pytest.raises(RuntimeError, match="closed env"):
        env.reset(seed=0)


def test_stepping_a_finished_episode_is_refused(make_task_env):
    env = make_task_env("reach")
    obs, _ = env.reset(seed=3)
    controller = env._task.expert()
    for _ in range(env._task.episode_length):
        obs, _, terminated, _, _ = env.step(controller.act(obs["agent_pos"], obs["environment_state"]))
        if terminated:
            break
    assert terminated
    with pytest.raises(RuntimeError, match="episode has ended"):
        env.step(np.zeros(18))
    env.reset(seed=3)  # a new episode steps again
    env.step(np.zeros(18))


def test_render_without_gl_is_a_clear_error():
    code = ("from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv\n"
            "env = DexSkillsSimEnv('reach'); env.reset(seed=0)\n"
            "try:\n    env.render()\nexcept RuntimeError as e:\n    print('CLEAR', e)\n")
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"} | {"MUJOCO_GL": "glx"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert "CLEAR dexskills_sim cannot render" in out.stdout, out.stderr[-2000:]


def test_render_frame_with_egl():
    env = DexSkillsSimEnv("pour", observation_width=64, observation_height=48)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 1


def test_lerobot_eval_end_to_end(tmp_path):
    from lerobot_dexskills.envs.modeling_scripted_grasp import save_scripted_policy

    policy = save_scripted_policy(tmp_path / "policy")
    env = os.environ | {"HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    cmd = [os.path.join(os.path.dirname(sys.executable), "lerobot-eval"), f"--policy.path={policy}",
           "--env.type=dexskills_sim", "--env.task=lift_with_grasp,reach", "--env.episode_length=80",
           "--eval.n_episodes=1", "--eval.batch_size=1", f"--output_dir={tmp_path / 'eval'}"]  # fmt: skip
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=170, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    groups = {t["task_group"]: t["metrics"]["successes"] for t in info["per_task"]}
    assert groups == {"lift_with_grasp": [True], "reach": [True]}
    assert (tmp_path / "eval/videos/lift_with_grasp_0/eval_episode_0.mp4").stat().st_size > 0
