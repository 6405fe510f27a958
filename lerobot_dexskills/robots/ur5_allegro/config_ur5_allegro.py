"""Configuration of the `ur5_allegro` robot (`--robot.type=ur5_allegro`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots.config import RobotConfig

from lerobot_dexskills.robots.ur5_allegro.hardware.config import HardwareConfig

BACKENDS = ("auto", "sim", "hardware")


@RobotConfig.register_subclass("ur5_allegro")
@dataclass(kw_only=True)
class UR5AllegroConfig(RobotConfig):
    """UR5 arm + right Allegro hand + four 3-axis tactile fingertips, as in DexSkills.

    Actions are the paper's `[ΔEE, ΔFingertip]` increments; the robot turns them into joint
    targets by inverse kinematics and enforces every safety limit below itself.
    """

    # Which driver runs the robot: "sim" (MuJoCo), "hardware" (UR RTDE + Allegro CAN), or
    # "auto": hardware when `ur5_host` is set, otherwise the simulator (it logs so).
    backend: str = "auto"
    # Control rate (Hz): one `send_action` is one control period; the release is 20 Hz.
    fps: int = 20
    # Hardware only: the UR5 controller's IP address (unset: no hardware configured).
    ur5_host: str | None = None
    # Hardware only: the CAN channel of the Allegro hand (e.g. "can0").
    allegro_can_channel: str | None = None
    # Hardware only: the drivers' settings (servo rate, hand PD gains, tactile source, ...).
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    # Largest end-effector translation per step (m); bigger increments are clipped.
    max_ee_step_m: float = 0.02
    # Largest end-effector rotation per step (rad, rotation-vector norm); clipped above.
    max_ee_step_rad: float = 0.1
    # Largest fingertip translation per step and fingertip (m); clipped above.
    max_fingertip_step_m: float = 0.01
    # Largest joint-target change per step (rad): the damped IK can jump near a singularity
    # even for a small end-effector step. Arm: the UR5's 3.14 rad/s joint speed at 20 Hz;
    # hand: twice the fingertip cap's joint motion, so only jumps are caught.
    max_arm_joint_step_rad: float = 0.157
    max_hand_joint_step_rad: float = 0.4
    # Workspace box for the end-effector (flange) position in the base frame (m):
    # targets outside are clipped onto it.
    workspace_min: tuple[float, float, float] = (0.15, -0.6, 0.05)
    workspace_max: tuple[float, float, float] = (0.85, 0.6, 0.7)
    # Above this fingertip force (N, filtered norm) the part of that fingertip's increment
    # pushing further into the contact is removed.
    max_fingertip_force_n: float = 6.0
    # Arm compliance to the net fingertip force (N, the vector sum over the four fingertips,
    # i.e. what the arm pushes through the hand): above `push_onset_n` the flange moves into
    # the contact at most `push_compliance_m_per_n` x (`max_push_force_n` - force) per step,
    # backing off above the limit. The onset lies above the heaviest object's weight (the
    # 220 g bottle: 2.2 N), so a weight alone never slows a carry (a side-held bottle still
    # reads 7 N: the palm's push is not sensed, README "The simulated robot"). The compliance is a discrete
    # admittance gain: with a contact of stiffness K (N/m) it settles only while
    # compliance x K < 2 (monotonically below 1). The straight fingers on the rigid package
    # measured 4-6 N/mm, where 1 mm/N backed the hand off the object every 4 steps (5 -> 22 N
    # -> no contact) and the wipe slid over it; 0.3 mm/N holds it pressed (chosen on seeds
    # 20000-20019, which recordings and benchmarks do not use: the package wipe 0/20 -> 18/20;
    # 0.2 mm/N 14/20, 0.5 mm/N 15/20).
    max_push_force_n: float = 14.0
    push_onset_n: float = 3.0
    push_compliance_m_per_n: float = 0.0003
    # Force (N) mapped to tactile norm 1; the release's scale is [0.0293, 1].
    tactile_saturation_n: float = 5.0
    # Cutoff (Hz) of the first-order low-pass filter on the tactile force norm.
    tactile_cutoff_hz: float = 5.0
    # Filtered force (N) at and above which a fingertip reports contact.
    contact_threshold_n: float = 0.2
    # LeRobot camera configs by name (`--robot.cameras='{front: {type: opencv, ...}}'`); their
    # frames join the observation. None by default: the haptic layout needs no images.
    cameras: dict[str, CameraConfig] = field(default_factory=dict)

    def __post_init__(self):
        super().__post_init__()
        if self.backend not in BACKENDS:
            raise ValueError(f"ur5_allegro backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.backend == "hardware" and not self.ur5_host:
            raise ValueError("ur5_allegro backend='hardware' needs `ur5_host` (the UR5 controller IP)")
        if self.fps <= 0:
            raise ValueError(f"ur5_allegro fps must be positive, got {self.fps}")
        positive = ("max_ee_step_m", "max_ee_step_rad", "max_fingertip_step_m", "max_arm_joint_step_rad",
                    "max_hand_joint_step_rad", "max_fingertip_force_n",
                    "max_push_force_n", "push_onset_n", "push_compliance_m_per_n", "tactile_saturation_n", "tactile_cutoff_hz",
                    "contact_threshold_n")  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"ur5_allegro {name} must be a positive number, got {value}")
        if len(self.workspace_min) != 3 or len(self.workspace_max) != 3:
            raise ValueError("ur5_allegro workspace_min / workspace_max must have 3 values (x, y, z)")
        bounds = [*self.workspace_min, *self.workspace_max]
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in bounds):
            raise ValueError(f"ur5_allegro workspace bounds must be finite numbers, got {self.workspace_min}, {self.workspace_max}")
        if any(not lo < hi for lo, hi in zip(self.workspace_min, self.workspace_max, strict=True)):
            raise ValueError(
                f"ur5_allegro workspace_min {self.workspace_min} must be below workspace_max {self.workspace_max}"
            )
        if self.push_onset_n >= self.max_push_force_n:
            raise ValueError("ur5_allegro push_onset_n must be below max_push_force_n")
        if self.contact_threshold_n >= self.tactile_saturation_n:
            raise ValueError("ur5_allegro contact_threshold_n must be below tactile_saturation_n")

    @property
    def resolved_backend(self) -> str:
        """The backend `auto` stands for: hardware when configured, else the simulator."""
        if self.backend != "auto":
            return self.backend
        return "hardware" if self.ur5_host else "sim"
