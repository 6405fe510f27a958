"""Hardware settings of `ur5_allegro` (`--robot.hardware.*`), beside the shared robot config."""

from __future__ import annotations

from dataclasses import dataclass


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
    # Joint PD gains (N m/rad, N m s/rad) and torque limit per joint (N m, within the
    # hand's +-1 N m PWM range).
    allegro_kp: float = 3.0
    allegro_kd: float = 0.1
    allegro_torque_limit_nm: float = 0.7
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
                    "allegro_kp", "allegro_kd", "allegro_torque_limit_nm", "allegro_stale_s",
                    "allegro_range_margin_rad", "tactile_timeout_s")  # fmt: skip
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"ur5_allegro hardware.{name} must be positive, got {getattr(self, name)}")
        if self.allegro_torque_limit_nm > 1.0:
            raise ValueError("allegro_torque_limit_nm above 1 N m exceeds the hand's PWM range")
        if len(self.tactile_sensor_ids) != 4:
            raise ValueError("tactile_sensor_ids needs one id per fingertip (4)")
