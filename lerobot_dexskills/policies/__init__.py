"""Policies provided by the plugin (importing registers them with LeRobot)."""

from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig

__all__ = ["DexSkillsConfig"]
