"""LeRobot envs of the plugin; importing registers `dexskills_sim` and its gym ids."""

from lerobot_dexskills.envs.configs import DexSkillsSimEnvConfig
from lerobot_dexskills.envs.configuration_scripted_grasp import ScriptedGraspConfig

__all__ = ["DexSkillsSimEnvConfig", "ScriptedGraspConfig"]
