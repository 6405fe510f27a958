"""`dexskills_replay`; LeRobot finds the device class in `dexskills_replay.py` from the config's name."""

from lerobot_dexskills.teleoperators.dexskills_replay.config_dexskills_replay import DexSkillsReplayConfig

__all__ = ["DexSkillsReplayConfig"]
