"""`dexskills_expert`; LeRobot finds the device class in `dexskills_expert.py` from the config's name."""

from lerobot_dexskills.teleoperators.dexskills_expert.config_dexskills_expert import DexSkillsExpertConfig

__all__ = ["DexSkillsExpertConfig"]
