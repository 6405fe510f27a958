"""Configuration of the `haption_virtuose` teleoperator (`--teleop.type=haption_virtuose`)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig


@TeleoperatorConfig.register_subclass("haption_virtuose")
@dataclass(kw_only=True)
class HaptionVirtuoseConfig(TeleoperatorConfig):
    """The paper's leader devices: a Haption Virtuose 6D for the arm, an HGlove for the hand."""

    # Haption's VirtuoseAPI shared library (a path or a name the loader finds); unset: found
    # by `ctypes.util.find_library("virtuose")`.
    sdk_library: str | None = None
    # VirtuoseAPI addresses ("host#port") of the Virtuose 6D and of the HGlove (unset: no glove).
    arm_address: str = "127.0.0.1#53210"
    glove_address: str | None = None
    # Robot flange travel per leader handle travel (m/m, rad/rad).
    motion_scale: float = 1.0
    # HGlove: joint angles per finger, fingers ordered thumb, index, middle.
    glove_joints_per_finger: int = 4
    # Fingertip travel (m) per radian of a glove finger's summed flexion.
    fingertip_m_per_rad: float = 0.02
    # Force rendered on a glove finger per newton on its robot fingertip(s).
    force_scale: float = 0.5
