"""LeRobot teleoperators of the plugin; importing registers their configs (`--teleop.type=...`).

Each lives in LeRobot's layout, `<name>/config_<name>.py` + `<name>/<name>.py`: LeRobot
imports the device module from the config's name only when the teleoperator is made.
"""

from lerobot_dexskills.teleoperators.dexskills_expert import DexSkillsExpertConfig
from lerobot_dexskills.teleoperators.dexskills_keyboard import DexSkillsKeyboardConfig
from lerobot_dexskills.teleoperators.dexskills_replay import DexSkillsReplayConfig
from lerobot_dexskills.teleoperators.haption_virtuose import HaptionVirtuoseConfig

__all__ = ["DexSkillsExpertConfig", "DexSkillsKeyboardConfig", "DexSkillsReplayConfig", "HaptionVirtuoseConfig"]
