"""Configuration of the `dexskills_keyboard` teleoperator (`--teleop.type=dexskills_keyboard`)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig
from lerobot.teleoperators.keyboard import KeyboardTeleopConfig


@TeleoperatorConfig.register_subclass("dexskills_keyboard")
@dataclass
class DexSkillsKeyboardConfig(KeyboardTeleopConfig):
    """The keyboard as a 6-DoF device for `ur5_allegro` (keys in `teleoperators.mapping`)."""

    # Flange translation per control step while a key is held (m).
    ee_step_m: float = 0.005
    # Flange rotation per control step while a key is held (rad).
    ee_step_rad: float = 0.05
    # Fingertip travel per control step while c (close) or v (open) is held (m).
    fingertip_step_m: float = 0.003
