"""lerobot-dexskills: the DexSkills method as a LeRobot plugin.

Importing this package registers with LeRobot everything the plugin provides, so
LeRobot's CLIs find it without flags (see `lerobot_policy_dexskills`).
"""

from lerobot_dexskills import envs, policies, robots, teleoperators  # noqa: F401  registers dexskills_sim, dexskills, ur5_allegro, the teleoperators
from lerobot_dexskills.skills import NUM_SKILLS, SKILLS, TASKS, Skill, skill

__all__ = ["NUM_SKILLS", "SKILLS", "TASKS", "Skill", "skill"]
__version__ = "0.1.0"
