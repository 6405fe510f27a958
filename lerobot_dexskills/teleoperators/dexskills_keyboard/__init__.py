"""`dexskills_keyboard`; LeRobot finds the device class in `dexskills_keyboard.py` from the config's name."""

from lerobot_dexskills.teleoperators.dexskills_keyboard.config_dexskills_keyboard import DexSkillsKeyboardConfig

__all__ = ["DexSkillsKeyboardConfig"]
