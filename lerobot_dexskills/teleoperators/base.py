"""What every `ur5_allegro` teleoperator of the plugin shares, written once."""

from __future__ import annotations

from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS


class Ur5AllegroTeleoperator(Teleoperator):
    """Emits the robot's 18 action keys `[ΔEE (6), ΔFingertip (4x3)]`; by default needs no
    calibration or configuration and takes no feedback (a subclass overrides what it has)."""

    @property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(ACTION_KEYS, float)

    @property
    def feedback_features(self) -> dict[str, type]:
        return {}

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to calibrate."""

    def configure(self) -> None:
        """Nothing to configure beyond the config."""

    def send_feedback(self, feedback: dict) -> None:
        """No feedback channel."""
