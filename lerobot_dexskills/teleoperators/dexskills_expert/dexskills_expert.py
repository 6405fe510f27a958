"""`dexskills_expert`: a `dexskills_sim` task's scripted expert as a LeRobot teleoperator.

`lerobot-record --robot.type=ur5_allegro --robot.backend=sim --teleop.type=dexskills_expert
--teleop.task=reach` runs it headless in real time: a smoke path of LeRobot's own recorder,
not the demonstration recorder (`dexskills record`). LeRobot builds the robot and the
teleoperator separately and hands the teleoperator nothing, so the expert finds the one
connected sim `ur5_allegro` of the process (`ur5_allegro.connected_robots`) at its first
`get_action` (the robot connects after the teleoperator) and acts through a
`DexSkillsSimEnv` wrapping that robot: the env's task reset, expert, success judge, object
pose and release-layout observation, on the observation the record loop just took
(`robot.last_observation`), so the expert sees what it sees under `dexskills record`.

Attempt k starts from the task's `reset(seed + k)` and lasts the task's `episode_length`
steps; the step that resets the scene returns a zero action. LeRobot's episodes are wall-clock
slices (`--dataset.episode_time_s`) the expert cannot see, so attempts line up with them only
while the loop keeps real time with `episode_time_s = episode_length / fps` and
`--dataset.reset_time_s=0`.
"""

from __future__ import annotations

import logging

import numpy as np
from lerobot_dexskills.teleoperators.base import Ur5AllegroTeleoperator
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.scripted import ScriptedController
from lerobot_dexskills.envs.tasks import make_task
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, UR5Allegro
from lerobot_dexskills.robots.ur5_allegro.ur5_allegro import connected_robots
from lerobot_dexskills.teleoperators.dexskills_expert.config_dexskills_expert import DexSkillsExpertConfig

logger = logging.getLogger(__name__)


def connected_sim_robot() -> UR5Allegro:
    """The one connected sim `ur5_allegro` of this process; a clear error otherwise."""
    robots = [r for r in connected_robots() if r.backend.name == "sim"]
    if len(robots) != 1:
        raise RuntimeError(f"dexskills_expert acts in the simulator: it needs exactly one connected ur5_allegro with "
                           f"the sim backend in this process (--robot.type=ur5_allegro --robot.backend=sim), found "
                           f"{len(robots)}")  # fmt: skip
    return robots[0]


class DexSkillsExpert(Ur5AllegroTeleoperator):
    """The scripted expert of `config.task` (see module docstring)."""

    config_class = DexSkillsExpertConfig
    name = "dexskills_expert"

    def __init__(self, config: DexSkillsExpertConfig):
        super().__init__(config)
        self.config = config
        self.episode_length = make_task(config.task).episode_length
        self.attempts = 0  # attempts started
        self._connected = False
        self._env: DexSkillsSimEnv | None = None
        self._expert: ScriptedController | None = None
        self._steps = 0

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self, calibrate: bool = True) -> None:
        """Nothing to open: the robot it acts on is found at the first `get_action`."""
        if self._connected:
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        self._connected = True

    def _start_attempt(self) -> None:
        if self._env is None:
            self._env = DexSkillsSimEnv(self.config.task, render_mode=None, robot=connected_sim_robot())
        seed = self.config.seed + self.attempts
        self._env.reset(seed=seed)
        self._expert = self._env.task_spec.expert()
        self.attempts += 1
        self._steps = 0
        logger.info("%s: attempt %d of %s from reset(seed=%d)", self, self.attempts, self.config.task, seed)

    def get_action(self) -> dict[str, float]:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected: call `connect()` first")
        if self._expert is None or self._steps >= self.episode_length:
            self._start_attempt()
            return dict.fromkeys(ACTION_KEYS, 0.0)
        obs = self._env.observation_of(self._env.robot.last_observation)
        self._env.task_spec.is_success(self._env)  # once per step, as `step` does: a chain's expert hands over on it
        self._steps += 1
        action = self._expert.act(obs["agent_pos"], obs["environment_state"])
        return dict(zip(ACTION_KEYS, np.asarray(action, dtype=float).tolist(), strict=True))

    def disconnect(self) -> None:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        if self._env is not None:
            self._env.close()  # leaves the robot, which is lerobot-record's, connected
            self._env = None
        self._connected = False
