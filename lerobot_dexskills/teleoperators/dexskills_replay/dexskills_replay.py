"""`dexskills_replay`: a recorded dataset's actions as a LeRobot teleoperator, for either
`ur5_allegro` backend (`lerobot-record --teleop.type=dexskills_replay --teleop.dataset_root=...`).

Each `get_action` returns the next frame's `action` (the 18 `[ΔEE, ΔFingertip]` increments,
checked by name), through the chosen episodes back to back; after the last frame it holds
still (zero increments) and says so once. The increments replay open loop: on the robot they
go through its safety limits again, and they reproduce the recording only from the same start
and at the dataset's fps (give `--robot.fps` and `--dataset.fps` that value). LeRobot's episodes
are wall-clock slices the replay cannot see: they match the replayed ones while the loop keeps
real time with `--dataset.episode_time_s` = an episode's frames / fps and `--dataset.reset_time_s=0`.
"""

from __future__ import annotations

import logging

import numpy as np
from lerobot.datasets import LeRobotDataset
from lerobot_dexskills.teleoperators.base import Ur5AllegroTeleoperator
from lerobot.utils.constants import ACTION
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS
from lerobot_dexskills.teleoperators.dexskills_replay.config_dexskills_replay import DexSkillsReplayConfig

logger = logging.getLogger(__name__)


def load_actions(config: DexSkillsReplayConfig) -> tuple[np.ndarray, list[int], int]:
    """The replayed actions (frames, 18) in episode order, each episode's first frame, and the fps."""
    dataset = LeRobotDataset(config.repo_id, root=config.dataset_root, episodes=config.episodes)
    names = dataset.meta.features.get(ACTION, {}).get("names")
    if names != ACTION_KEYS:
        raise ValueError(f"dexskills_replay: {config.dataset_root} has action names {names}, not the ur5_allegro "
                         f"action {ACTION_KEYS}")  # fmt: skip
    columns = dataset.hf_dataset.with_format("numpy")
    actions, episode = np.asarray(columns[ACTION], dtype=float), np.asarray(columns["episode_index"])
    order = config.episodes if config.episodes is not None else sorted(set(episode.tolist()))
    missing = sorted(set(order) - set(episode.tolist()))
    if missing:
        raise ValueError(f"dexskills_replay: episodes {missing} are not in {config.dataset_root}")
    parts = [actions[episode == e] for e in order]
    starts = np.cumsum([0] + [len(p) for p in parts[:-1]]).tolist()
    return np.concatenate(parts), starts, dataset.fps


class DexSkillsReplay(Ur5AllegroTeleoperator):
    """Replays a dataset's `ur5_allegro` actions (see module docstring)."""

    config_class = DexSkillsReplayConfig
    name = "dexskills_replay"

    def __init__(self, config: DexSkillsReplayConfig):
        super().__init__(config)
        self.config = config
        self.actions: np.ndarray | None = None
        self.cursor = 0  # the next frame to replay
        self._starts: list[int] = []
        self.fps = 0

    @property
    def is_connected(self) -> bool:
        return self.actions is not None

    def connect(self, calibrate: bool = True) -> None:
        """Load the dataset's actions (a clear error if they are not the robot's)."""
        if self.is_connected:
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        self.actions, self._starts, self.fps = load_actions(self.config)
        self.cursor = 0
        logger.info("%s: replaying %d frames (%d episodes) at %d fps from %s", self, len(self.actions),
                    len(self._starts), self.fps, self.config.dataset_root)  # fmt: skip

    @property
    def finished(self) -> bool:
        return self.actions is not None and self.cursor >= len(self.actions)

    def get_action(self) -> dict[str, float]:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected: call `connect()` first")
        if self.finished:
            return dict.fromkeys(ACTION_KEYS, 0.0)
        if self.cursor in self._starts:
            logger.info("%s: replaying episode %d of %d", self, self._starts.index(self.cursor) + 1, len(self._starts))
        action = self.actions[self.cursor]
        self.cursor += 1
        if self.finished:
            logger.info("%s: replay finished; holding still from now on", self)
        return dict(zip(ACTION_KEYS, action.tolist(), strict=True))

    def disconnect(self) -> None:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        self.actions = None
