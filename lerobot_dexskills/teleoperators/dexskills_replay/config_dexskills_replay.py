"""Configuration of the `dexskills_replay` teleoperator (`--teleop.type=dexskills_replay`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lerobot.teleoperators.config import TeleoperatorConfig


@TeleoperatorConfig.register_subclass("dexskills_replay")
@dataclass(kw_only=True)
class DexSkillsReplayConfig(TeleoperatorConfig):
    """Replays the `ur5_allegro` actions of a recorded LeRobot dataset, frame by frame."""

    # Root folder of the LeRobot dataset to replay (its `meta/info.json` is there).
    dataset_root: Path | None = None
    # The dataset's repo id (only a label for a local root).
    repo_id: str = "local/dexskills_replay"
    # The episodes to replay, in this order (`--teleop.episodes='[0, 2]'`); all by default.
    episodes: list[int] | None = None

    def __post_init__(self):
        if self.dataset_root is None:
            raise ValueError("dexskills_replay needs --teleop.dataset_root (the LeRobot dataset to replay)")
        self.dataset_root = Path(self.dataset_root)
