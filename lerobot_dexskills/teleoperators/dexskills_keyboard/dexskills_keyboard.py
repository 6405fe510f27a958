"""`dexskills_keyboard`: LeRobot's keyboard teleoperator (its pynput listener, unchanged)
emitting the `ur5_allegro` action through `teleoperators.mapping`. Needs pynput and a
desktop session (X11, Windows, macOS), as LeRobot's `keyboard` does; untested here (the
mapping is tested without a device)."""

from __future__ import annotations

from lerobot.teleoperators.keyboard import KeyboardTeleop

from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS
from lerobot_dexskills.teleoperators.dexskills_keyboard.config_dexskills_keyboard import DexSkillsKeyboardConfig
from lerobot_dexskills.teleoperators.mapping import StepSizes, delta_action, keys_to_command


class DexSkillsKeyboard(KeyboardTeleop):
    """Held keys -> `[ΔEE, ΔFingertip]` (w/s a/d r/f translate, i/k j/l u/o rotate, c/v close/open)."""

    config_class = DexSkillsKeyboardConfig
    name = "dexskills_keyboard"

    def __init__(self, config: DexSkillsKeyboardConfig):
        super().__init__(config)
        self.steps = StepSizes(config.ee_step_m, config.ee_step_rad, config.fingertip_step_m)

    @property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(ACTION_KEYS, float)

    def get_action(self) -> dict[str, float]:
        pressed = super().get_action()  # {key: None} for the keys held down; special keys are not str
        return delta_action(*keys_to_command(k for k in pressed if isinstance(k, str)), self.steps)
