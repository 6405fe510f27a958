"""`--env.type=dexskills_sim`: the LeRobot env config of the simulated DexSkills setup.

Importing this module registers the config and one gym id per task,
`gym_dexskills_sim/<task>` (the id LeRobot's `EnvConfig.gym_id` forms), so `lerobot-eval`
needs no plugin flag. `task` may list several tasks, comma separated: `create_envs` then
returns one vector env per task, each its own group in `eval_info.json`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_dexskills.envs.dexskills_sim_env import ENV_STATE_DIM
from lerobot_dexskills.envs.tasks import TASKS
from lerobot_dexskills.layout import FEATURE_DIM, FPS, STATE_DIM
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS
from lerobot_dexskills.robots.ur5_allegro.processor import OBS_HAPTIC

# LeRobot's `preprocess_observation` maps `agent_pos` and `environment_state` to these keys and
# passes every other array through as `observation.<key>`: hence `haptic_features` and
# `skills_done` reach a policy as `observation.haptic_features` / `observation.skills_done`.
OBS_SKILLS_DONE = "observation.skills_done"
ENTRY_POINT = "lerobot_dexskills.envs.dexskills_sim_env:DexSkillsSimEnv"


def _register_gym_ids() -> None:
    for task in TASKS:
        env_id = f"gym_dexskills_sim/{task}"
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=ENTRY_POINT, kwargs={"task": task}, max_episode_steps=TASKS[task].episode_length)


@EnvConfig.register_subclass("dexskills_sim")
@dataclass
class DexSkillsSimEnvConfig(EnvConfig):
    """Simulated UR5 + Allegro + tactile fingertips running the DexSkills tasks."""

    # One task name or several, comma separated (`reach,grasp`); see `envs.tasks.TASKS`.
    task: str | None = "lift_with_grasp"
    # Control rate (Hz): the release's 20 Hz.
    fps: int = FPS
    # Episode length in control steps, for every task; None: each task's own (1.5 x its skills'
    # expert durations, `envs.tasks`). Eval reads it as `_max_episode_steps`.
    episode_length: int | None = None
    # LeRobot's eval always renders: "rgb_array" (needs MUJOCO_GL=egl headless).
    render_mode: str = "rgb_array"
    # Size of rendered video frames (pixels).
    observation_width: int = 320
    observation_height: int = 240
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(len(ACTION_KEYS),)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
            "haptic_features": PolicyFeature(type=FeatureType.STATE, shape=(FEATURE_DIM,)),
            "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(ENV_STATE_DIM,)),
            "skills_done": PolicyFeature(type=FeatureType.STATE, shape=(1,)),
        }
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "haptic_features": OBS_HAPTIC,
            "environment_state": OBS_ENV_STATE,
            "skills_done": OBS_SKILLS_DONE,
        }
    )

    def __post_init__(self):
        unknown = [t for t in self.tasks if t not in TASKS]
        if not self.tasks or unknown:
            raise ValueError(f"unknown dexskills_sim task(s) {unknown or self.task!r}; available: {sorted(TASKS)}")
        if self.fps != FPS:
            raise ValueError(f"dexskills_sim runs at the release's {FPS} Hz, got fps={self.fps}")
        if self.episode_length is not None and self.episode_length < 1:
            raise ValueError(f"dexskills_sim episode_length must be >= 1, got {self.episode_length}")
        if self.render_mode != "rgb_array":
            raise ValueError(f"dexskills_sim render_mode must be 'rgb_array', got {self.render_mode!r}")

    @property
    def tasks(self) -> list[str]:
        return [t.strip() for t in (self.task or "").split(",") if t.strip()]

    @property
    def gym_kwargs(self) -> dict:
        return {
            "render_mode": self.render_mode,
            "observation_width": self.observation_width,
            "observation_height": self.observation_height,
        }

    def max_episode_steps(self, task: str) -> int:
        """The episode length of `task`: `episode_length` if set, else the task's own."""
        return self.episode_length or TASKS[task].episode_length

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """One vector env per task: `{task: {0: VectorEnv}}`."""
        env_cls = gym.vector.AsyncVectorEnv if (use_async_envs and n_envs > 1) else gym.vector.SyncVectorEnv
        kwargs = {"context": "forkserver"} if env_cls is gym.vector.AsyncVectorEnv else {}
        envs = {}
        for task in self.tasks:
            make = lambda task=task: gym.make(  # noqa: E731
                f"gym_dexskills_sim/{task}", disable_env_checker=self.disable_env_checker,
                max_episode_steps=self.max_episode_steps(task), **self.gym_kwargs,
            )
            envs[task] = {0: env_cls([make] * n_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP, **kwargs)}
        return envs


_register_gym_ids()
