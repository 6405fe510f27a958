"""The simulator's physics and experts: friction-only grasps, arm collisions, the arm's
force limit, reset purity, and every task's expert on fresh envs (real MuJoCo, no mocks)."""

import logging

import mujoco
import numpy as np
import pytest

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.layout import STATE_CONTACT
from lerobot_dexskills.recording import task_groups
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS
from lerobot_dexskills.envs.pour_skills import spheres_in_bowl
from lerobot_dexskills.sim.scene import ARM_COLLISION_LINKS, BOTTLE, N_SPHERES, OBJECTS, PACKAGE, build_model


def run_expert(env, seed, policy=None):
    """Reset `env` with `seed` and act with the task's expert (or `policy`) until success or
    the task's episode length; returns the last info."""
    obs, info = env.reset(seed=seed)
    expert = env._task.expert()
    act = policy or (lambda o: expert.act(o["agent_pos"], o["environment_state"]))
    for _ in range(env._task.episode_length):
        obs, _, terminated, _, info = env.step(act(obs))
        if terminated:
            break
    return info


def send(env, action):
    """One action straight to the env's robot (after an episode has ended)."""
    env.robot.send_action(dict(zip(ACTION_KEYS, action, strict=True)))


@pytest.fixture(autouse=True)
def quiet_safety_log():
    logging.disable(logging.WARNING)  # the safety layer logs the scripted squeeze
    yield
    logging.disable(logging.NOTSET)


@pytest.mark.parametrize("task", task_groups()["skills"])  # long-horizon tasks: tests/test_sim_chains.py
def test_expert_succeeds_on_fresh_envs_and_doing_nothing_fails(task):
    for seed in (0, 1, 2):
        env = DexSkillsSimEnv(task, render_mode=None)
        assert run_expert(env, seed)["is_success"], (task, seed)
        env.close()
    env = DexSkillsSimEnv(task, render_mode=None)
    assert not run_expert(env, 0, policy=lambda o: np.zeros(len(ACTION_KEYS)))["is_success"]
    env.close()


@pytest.mark.parametrize("task", ["lift_with_grasp", "pour"])
def test_reset_is_a_function_of_task_and_seed(task):
    used = DexSkillsSimEnv(task, render_mode=None)
    run_expert(used, seed=5)
    send(used, np.full(len(ACTION_KEYS), 0.01))
    used.reset(seed=7)
    fresh = DexSkillsSimEnv(task, render_mode=None)
    fresh.reset(seed=7)
    np.testing.assert_allclose(used.sim.data.qpos, fresh.sim.data.qpos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(used.sim.data.qvel, fresh.sim.data.qvel, rtol=0, atol=1e-9)
    other = DexSkillsSimEnv(task, render_mode=None)
    other.reset(seed=8)
    assert not np.allclose(other.sim.data.qpos, fresh.sim.data.qpos)


def _spheres_inside(env, container: str = BOTTLE.name) -> int:
    rot, centre = env.object_rot(container), env.object_pos(container)
    half = np.array(next(o for o in OBJECTS if o.name == container).size) / 2
    return sum(bool(np.all(np.abs(rot.T @ (env.object_pos(f"sphere_{i}") - centre)) < half)) for i in range(N_SPHERES))


def test_the_package_keeps_its_spheres_until_it_is_poured():
    """Task P's container: grasped and lifted at reset with the spheres inside, it keeps them
    while held level and carried; the pour tips them out of its open end into the bowl."""
    for seed in (3, 4):
        env = DexSkillsSimEnv("pour_package", render_mode=None)
        env.reset(seed=seed)
        assert env._task.prepared and _spheres_inside(env, PACKAGE.name) == N_SPHERES
        assert _spheres_inside(env, BOTTLE.name) == 0
        carry = np.zeros(len(ACTION_KEYS))
        carry[1] = -0.015  # 15 cm towards the bowl at 30 cm/s, then still
        for k in range(20):
            obs, *_ = env.step(carry if k < 10 else np.zeros(len(ACTION_KEYS)))
        assert _spheres_inside(env, PACKAGE.name) == N_SPHERES and spheres_in_bowl(env) == 0
        assert obs["skills_done"][0] == 0
        assert run_expert(env, seed)["is_success"]
        assert spheres_in_bowl(env) >= N_SPHERES / 2 and env.fingertips_on(PACKAGE.name) >= 3
        env.close()


@pytest.mark.parametrize("task", ["flip", "flip_sponge"])
def test_flip_turns_the_object_over_and_lets_go(task):
    """The bottle starts on its side and ends standing, its spheres still inside; the sponge
    ends face down; neither is touched once the goal is met (seen on the object, not the expert)."""
    for seed in (3, 4):
        env = DexSkillsSimEnv(task, render_mode=None)
        env.reset(seed=seed)
        obj = env._task.object_name
        up_before = env.object_rot(obj)[2, 2]
        info = run_expert(env, seed)
        up_after = env.object_rot(obj)[2, 2]
        assert info["is_success"], (task, seed)
        assert env.fingertips_on(obj) == 0 and not env.contacts().any()
        if obj == "bottle":
            assert abs(up_before) < 0.1 and up_after > np.cos(np.deg2rad(10))
            assert _spheres_inside(env) == N_SPHERES
        else:
            assert up_before > 0.99 and up_after < -np.cos(np.deg2rad(10))
        env.close()


def test_lifted_package_stays_in_the_hand_when_lifting_goes_on():
    env = DexSkillsSimEnv("lift_with_grasp", render_mode=None)
    assert run_expert(env, seed=3)["is_success"]
    skill = env._task.current
    start = skill.raised(env)
    up = np.zeros(len(ACTION_KEYS))
    up[2] = 0.01
    for _ in range(15):  # 15 cm more at 20 cm/s, past the episode's end
        send(env, up)
    assert skill.raised(env) > start + 0.14 and skill.held(env)


def test_no_weld_or_equality_and_the_robot_never_collides_with_itself():
    m = build_model()
    assert m.neq == 0
    robot = [g for g in range(m.ngeom) if m.body_rootid[m.geom_bodyid[g]] == m.body("base_link").id]
    ct, ca = m.geom_contype[robot], m.geom_conaffinity[robot]
    assert not np.any((ct[:, None] & ca[None, :]) | (ca[:, None] & ct[None, :]))
    assert ct.any()  # yet it collides: with the world


def _lowest_arm_point(m, d) -> float:
    """Lowest point of the arm's collision capsules (m)."""
    low = np.inf
    for link in ARM_COLLISION_LINKS:
        g = m.geom(f"{link}_collision").id
        axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
        radius, half = m.geom_size[g, :2]
        low = min(low, d.geom_xpos[g][2] - radius - half * abs(axis[2]))
    return low


@pytest.mark.parametrize("collide", [True, False])
def test_arm_driven_into_the_table_stays_above_it(collide):
    env = DexSkillsSimEnv("reach", render_mode=None)
    env.reset(seed=0)
    m, d = env.sim.model, env.sim.data
    capsules = [m.geom(f"{link}_collision").id for link in ARM_COLLISION_LINKS]
    robot = [g for g in range(m.ngeom) if m.geom_contype[g] == 2 and g not in capsules]
    m.geom_contype[robot] = 0  # the hand passes through: only the arm's capsules can stop it
    if not collide:  # the same motion without arm collisions goes through the table
        m.geom_contype[capsules] = 0
    q = env.sim.read().q
    lowest = np.inf
    for step in range(40):
        q[1] += 0.05 if step < 24 else 0.0  # shoulder down 1.2 rad: forearm and wrist swing into the table
        env.sim.command(q)
        lowest = min(lowest, _lowest_arm_point(m, d))
    if collide:
        assert lowest > -0.01
    else:
        assert lowest < -0.05


@pytest.mark.parametrize("task", ["wipe_forth", "wipe_back_in_task_b_step2"])  # the soft sponge, the rigid package
def test_push_force_limit_holds_pressing_into_the_object(task):
    env = DexSkillsSimEnv(task, render_mode=None)
    obs, _ = env.reset(seed=0)
    limit = env.robot.config.max_push_force_n
    down = np.zeros(len(ACTION_KEYS))
    down[2] = -0.005  # 5 mm per step into the object and the table under it: 2.5x the expert's press
    net, touching = [], []
    for _ in range(40):
        obs, *_ = env.step(down)
        reading = env.sim.read()
        net.append(np.linalg.norm(reading.fingertip_force, axis=1).sum())
        touching.append(int(obs["agent_pos"][STATE_CONTACT].sum()))
    assert max(net[-25:]) < 2.0 * limit and np.mean(net[-25:]) < 1.3 * limit
    # The admittance settles instead of cycling: against a stiff contact too much compliance
    # backed the hand off the object every few steps.
    assert min(touching[-25:]) >= 2 and min(net[-25:]) > 0.3 * limit
    assert env._task.current.tilt(env) < np.deg2rad(5)
    table = env.sim.model.geom("table").id
    depth = [-c.dist for c in env.sim.data.contact if table in (c.geom1, c.geom2)]
    assert max(depth, default=0.0) < 0.005  # the sponge pressed on the table does not sink in


def test_bowl_and_floor_catch_what_falls():
    m = build_model()
    d = mujoco.MjData(m)
    ball = m.joint("sphere_0_free").qposadr[0]
    bowl = m.body("bowl").pos
    d.qpos[ball : ball + 3] = (bowl[0], bowl[1], 0.2)
    for _ in range(400):
        mujoco.mj_step(m, d)
    assert np.linalg.norm(d.body("sphere_0").xpos[:2] - bowl[:2]) < 0.08 and 0 < d.body("sphere_0").xpos[2] < 0.04
    d.qpos[ball : ball + 3] = (1.2, 0.0, 0.2)  # beside the table
    for _ in range(600):
        mujoco.mj_step(m, d)
    assert d.body("sphere_0").xpos[2] > m.geom("floor").pos[2]
