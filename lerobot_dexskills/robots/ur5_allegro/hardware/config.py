"""Hardware settings of `ur5_allegro` (`--robot.hardware.*`), beside the shared robot config."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot_dexskills.robots.ur5_allegro.hardware.allegro_codec import PWM_PER_NM


def _per_joint(finger: tuple[float, float, float, float], thumb: tuple[float, float, float, float]) -> tuple[float, ...]:
    """16 values (index, middle, ring: roll, near, middle, far; then the thumb's four) from PWM units
    to N m: the vendor's driver states its gains and limits as PWM, we as torque."""
    return tuple(v / PWM_PER_NM for v in (*finger * 3, *thumb))


# The vendor's open v4 driver (SimLab's allegro_hand_ros: `allegro_node_pd.cpp`'s default k_p and
# k_d, which give PWM directly from rad and rad/s; `AllegroHandDrv.cpp`'s per-joint PWM limits).
VENDOR_KP = _per_joint((600.0, 600.0, 600.0, 1000.0), (1000.0, 1000.0, 1000.0, 600.0))
VENDOR_KD = _per_joint((15.0, 20.0, 15.0, 15.0), (30.0, 20.0, 20.0, 15.0))
VENDOR_TORQUE_LIMIT = _per_joint((375.0, 675.0, 450.0, 285.0), (525.0, 405.0, 270.0, 270.0))


@dataclass
class HardwareConfig:
    """Drivers of the real rig; unused by the simulator. Safety limits on actions are the
    robot's (`UR5AllegroConfig`); these bound what each driver does between actions."""

    # UR5: servo rate (Hz) of the stream; unset: 125 on CB3, 500 on e-Series (from the
    # controller's software version).
    ur_servo_hz: float | None = None
    # Largest joint speed the servo thread commands (rad/s): the per-tick step cap toward
    # the latest 20 Hz target.
    ur_max_joint_speed: float = 1.0
    # servoJ look-ahead (s, 0.03-0.2) and gain (100-2000), as the controller defines them.
    ur_lookahead_s: float = 0.1
    ur_gain: float = 300.0
    # RTDE watchdog: the controller stops the program when not kicked at this rate (Hz).
    ur_watchdog_hz: float = 10.0
    # Allegro hand: python-can interface of `allegro_can_channel` and the hand's device id.
    allegro_can_interface: str = "socketcan"
    allegro_device_id: int = 0
    # Position broadcast period (ms): the PD loop runs once per broadcast (333 Hz at 3 ms).
    allegro_period_ms: int = 3
    # Joint PD gains (N m/rad, N m s/rad) and torque limit (N m, within the hand's +-1 N m PWM
    # range), one per joint in the hand's order: the vendor driver's, which the hand's makers
    # tuned on it (a joint 0.1 rad off its target gets 60 PWM on a finger's roll joint).
    allegro_kp: tuple[float, ...] = VENDOR_KP
    allegro_kd: tuple[float, ...] = VENDOR_KD
    allegro_torque_limit_nm: tuple[float, ...] = VENDOR_TORQUE_LIMIT
    # Hand data older than this (s; about 3 broadcast periods) is a fault.
    allegro_stale_s: float = 0.01
    # A joint reading this far outside its limits (rad) is a fault (sensor or bus error).
    allegro_range_margin_rad: float = 0.2
    # Tactile fingertips: "xela" (websocket URL) or "serial" (pyserial URL or port).
    tactile_source: str = "xela"
    tactile_url: str = "ws://127.0.0.1:5000"
    tactile_baudrate: int = 115200
    # Xela sensor ids of the four fingertips, in the release's finger0..finger3 order.
    tactile_sensor_ids: tuple[str, str, str, str] = ("1", "2", "3", "4")
    # No new tactile frame for this long (s) is a fault.
    tactile_timeout_s: float = 0.1

    def __post_init__(self):
        if self.tactile_source not in ("xela", "serial"):
            raise ValueError(f"tactile_source must be 'xela' or 'serial', got {self.tactile_source!r}")
        positive = ("ur_max_joint_speed", "ur_lookahead_s", "ur_gain", "ur_watchdog_hz", "allegro_period_ms",
                    "allegro_stale_s", "allegro_range_margin_rad", "tactile_timeout_s")  # fmt: skip
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"ur5_allegro hardware.{name} must be positive, got {getattr(self, name)}")
        for name in ("allegro_kp", "allegro_kd", "allegro_torque_limit_nm"):
            values = tuple(getattr(self, name))
            if len(values) != 16 or not all(v > 0 for v in values):
                raise ValueError(f"ur5_allegro hardware.{name} needs 16 positive values (one per hand joint), got {values}")
            setattr(self, name, values)
        if max(self.allegro_torque_limit_nm) > 1.0:
            raise ValueError("allegro_torque_limit_nm above 1 N m exceeds the hand's PWM range (+-1200)")
        if len(self.tactile_sensor_ids) != 4:
            raise ValueError("tactile_sensor_ids needs one id per fingertip (4)")
