"""`dexskills rollout`: a trained `dexskills` policy acting on the `ur5_allegro` robot, either backend.

LeRobot 0.6.1's `lerobot-rollout` passes the policy only the robot features whose names end in
`.pos` / `.vel` and sends only such action keys: for this robot, 16 hand joints in (no
end-effector pose, no touch) and none of its 18 increments (`ee.delta.*`, `finger{i}.delta.*`)
out. This loop does what its sync inference does (preprocessor, `select_action`,
postprocessor, `send_action`), with this robot's inputs, per control step:

- the robot's observation in the release's layout (`observation.state`, 27;
  `observation.haptic_features`, 83), from `features.HapticFeatureExtractor`, the recorder's;
- the object's pose (`observation.environment_state`), when the policy's skill bank reads it:
  on the sim backend from `sim_task`'s scene (a `DexSkillsSimEnv` wrapping the robot, set up by
  `reset(seed)`, which also says how many of that task's skills met their goal); the rig
  measures no object pose, so such a policy is refused there before the robot moves (train the
  bank without it: `--policy.skill_bank_keys`).

The plan (`plan`, else `sim_task`'s skills) runs in plan mode with the policy's automatic
transitions. On the rig the loop keeps the robot's 20 fps in real time; the simulator advances
one control period per action, so it runs as fast as it computes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from lerobot.policies.factory import make_pre_post_processors
from lerobot.robots import RobotConfig
from lerobot.utils.robot_utils import precise_sleep
from tqdm import tqdm

from lerobot_dexskills.features import HapticFeatureExtractor
from lerobot_dexskills.policies.dexskills.configuration_dexskills import ENV_STATE, HAPTIC_FEATURES, STATE
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, UR5Allegro, UR5AllegroConfig, raw_frame
from lerobot_dexskills.segmentation import load_policy


@dataclass
class RolloutDevices:
    """`--robot.*` of `dexskills rollout`: LeRobot's robot config."""

    robot: RobotConfig = field(default_factory=UR5AllegroConfig)  # backend=auto: the rig when configured


@dataclass
class RolloutStep:
    skill: str  # the policy's current skill when it acted
    action: list[float]  # what the robot sent, after its safety limits (ACTION_KEYS order)
    skills_done: int | None  # sim_task's skills with their goal met, in order (None on the rig)


def rollout(robot: UR5Allegro, policy_path: Path | str, *, steps: int, plan: str | None = None,
            sim_task: str | None = None, seed: int = 0, progress: bool = True) -> list[RolloutStep]:  # fmt: skip
    """Run the policy at `policy_path` on `robot` (not yet connected; disconnected at the end)
    for `steps` control steps (module docstring)."""
    policy, preprocessor = load_policy(policy_path)
    _, postprocessor = make_pre_post_processors(policy.config, pretrained_path=str(policy_path))
    n_action = policy.config.output_features["action"].shape[0]
    if n_action != len(ACTION_KEYS):
        raise ValueError(f"{policy_path}: its action has {n_action} values; ur5_allegro takes {len(ACTION_KEYS)} "
                         "([ΔEE (6), ΔFingertip (4x3)]); a policy trained on the release's teleoperation command "
                         "cannot act on the robot: train it on demonstrations recorded on the robot or in the simulator")  # fmt: skip
    backend = robot.config.resolved_backend
    if sim_task is not None and backend != "sim":
        raise ValueError(f"--sim-task {sim_task!r} sets up a simulated scene; robot {robot} uses the {backend} backend")
    if ENV_STATE in policy.config.bank_keys and sim_task is None:
        raise ValueError(f"{policy_path}: its skill bank reads {ENV_STATE} (the object's pose), which robot {robot} "
                         f"({backend} backend) does not measure: give --sim-task on the sim backend, or train the "
                         f"bank without it (--policy.skill_bank_keys='[{STATE},{HAPTIC_FEATURES}]')")  # fmt: skip
    policy.prepare_acting()  # before the robot runs: building the graphs at its first frame would stall it
    robot.connect()
    env = None
    try:
        if sim_task is not None:
            from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

            env = DexSkillsSimEnv(sim_task, render_mode=None, robot=robot)
            env.reset(seed=seed)
            plan = plan or ",".join(env.task_spec.skills)
        if not plan:
            raise ValueError("--plan: the comma-separated skills to execute (e.g. reach,pre_grasp,grasp)")
        policy.config.mode, policy.config.plan, policy.config.transition = "plan", plan, "auto"
        policy.reset()
        extractor = HapticFeatureExtractor("release")
        trace = []
        for _ in tqdm(range(steps), desc="rollout", unit="step", disable=not progress):
            start = time.perf_counter()
            obs = robot.get_observation()
            if env is not None:
                o = env.observation_of(obs)
                batch = {STATE: o["agent_pos"], HAPTIC_FEATURES: o["haptic_features"], ENV_STATE: o["environment_state"]}
            else:
                state, haptic = extractor.step(raw_frame(obs))
                batch = {STATE: state, HAPTIC_FEATURES: haptic}
            batch = {k: torch.as_tensor(np.asarray(v, dtype=np.float32)).unsqueeze(0) for k, v in batch.items()}
            with torch.inference_mode():
                action = postprocessor(policy.select_action(preprocessor(batch))).squeeze(0).cpu().numpy()
            skill = policy.current_skill[0].name
            sent = robot.send_action(dict(zip(ACTION_KEYS, action.astype(float).tolist(), strict=True)))
            done = None
            if env is not None:
                env.task_spec.is_success(env)  # once per step, as the env's `step` judges it
                done = int(env.task_spec.skills_done)
            trace.append(RolloutStep(skill, [float(sent[k]) for k in ACTION_KEYS], done))
            if backend != "sim":
                precise_sleep(max(0.0, 1.0 / robot.config.fps - (time.perf_counter() - start)))
        return trace
    finally:
        if env is not None:
            env.close()  # leaves the robot connected
        if robot.is_connected:
            robot.disconnect()
