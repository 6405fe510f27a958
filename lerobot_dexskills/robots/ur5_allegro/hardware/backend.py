"""The hardware backend of `ur5_allegro`: UR5 (RTDE) + Allegro (CAN) + tactile fingertips.

It only moves and reads: every safety limit on actions is applied by the robot before
`command()` (the one path both backends share). What it adds is what only hardware
needs: the first device fault stops the arm's stream and turns the hand's torque off
before the error (`HardwareFault`) reaches the caller, and `disconnect()` always leaves
the arm stopped and the torque off.
"""

from __future__ import annotations

import logging
import time

import can
import numpy as np

from lerobot_dexskills.robots.ur5_allegro.backend import BackendReading
from lerobot_dexskills.robots.ur5_allegro.hardware.allegro_can import AllegroHand
from lerobot_dexskills.robots.ur5_allegro.hardware.arm_rtde import UR5Arm, ur_rtde_factories
from lerobot_dexskills.robots.ur5_allegro.hardware.errors import HardwareFault
from lerobot_dexskills.robots.ur5_allegro.hardware.tactile_sources import (
    SerialTactileSource,
    TactileCalibration,
    TactileSource,
    XelaWebsocketSource,
)

logger = logging.getLogger(__name__)

N_ARM = 6
ZERO_SAMPLES = 20
# How long `connect` waits for the hand's and the fingertips' data to be fresh again: ur_rtde's
# constructors hold the GIL while they connect, so the reader threads of the devices connected
# before the arm stall meanwhile (measured on the fakes under load: hand data 571 ms old at the
# first reading, against a 10 ms limit on the rig).
FRESH_WAIT_S = 1.0


class HardwareBackend:
    """The rig's three drivers behind the robot's backend interface."""

    name = "hardware"

    def __init__(self, arm: UR5Arm, hand: AllegroHand, tactile: TactileSource, calibration: TactileCalibration):
        self.arm, self.hand, self.tactile = arm, hand, tactile
        self.calibration = calibration
        self.stamps: dict[str, float] = {}  # of the last reading: arm (controller s), hand, tactile (monotonic s)

    @property
    def is_connected(self) -> bool:
        return self.arm.is_connected and self.hand.is_connected and self.tactile.is_connected

    def connect(self) -> None:
        """Tactile, then hand, then arm (what moves last); returns once every reading is fresh; on
        any failure what was opened is closed safely."""
        try:
            for device in (self.tactile, self.hand, self.arm):
                device.connect()
            self._wait_fresh()
        except BaseException:
            self.disconnect()
            raise

    def _wait_fresh(self) -> None:
        """Return once the hand's and the tactile data are within their staleness limits."""
        deadline = time.monotonic() + FRESH_WAIT_S
        while self.hand.age() > self.hand.stale_s or self.tactile.age() > self.tactile.timeout_s:
            if time.monotonic() > deadline:
                raise HardwareFault(f"no fresh data {FRESH_WAIT_S:.0f} s after connecting: hand data "
                                    f"{1e3 * self.hand.age():.0f} ms old (limit {1e3 * self.hand.stale_s:.0f} ms), "
                                    f"tactile {1e3 * self.tactile.age():.0f} ms (limit {1e3 * self.tactile.timeout_s:.0f} ms)")  # fmt: skip
            time.sleep(0.001)

    def _guarded(self, call):
        try:
            return call()
        except HardwareFault:
            self.safe_stop()
            raise

    def raw_tactile(self) -> np.ndarray:
        return self._guarded(self.tactile.read)[0]

    def read(self) -> BackendReading:
        def read_all() -> BackendReading:
            q_arm, dq_arm, t_arm = self.arm.read()
            q_hand, dq_hand, t_hand = self.hand.read()
            raw, t_tactile = self.tactile.read()
            self.stamps = {"arm": t_arm, "hand": t_hand, "tactile": t_tactile}
            return BackendReading(q=np.concatenate([q_arm, q_hand]), dq=np.concatenate([dq_arm, dq_hand]),
                                  fingertip_force=self.calibration.apply(raw))  # fmt: skip

        return self._guarded(read_all)

    def command(self, q_target: np.ndarray) -> None:
        """Hand the targets to the servo thread and the PD loop and return at once: on the
        rig the caller's loop (e.g. `lerobot-record`'s) keeps the control period."""

        def set_all() -> None:
            self.arm.set_target(q_target[:N_ARM])
            self.hand.set_target(q_target[N_ARM:])

        self._guarded(set_all)

    def zero_tactile(self) -> None:
        """New zero offsets: the mean of `ZERO_SAMPLES` fresh readings (nothing may touch the fingertips)."""
        samples, last = [], None
        while len(samples) < ZERO_SAMPLES:
            raw, stamp = self._guarded(self.tactile.read)
            if stamp != last:
                samples.append(raw)
                last = stamp
        self.calibration.offsets = np.mean(samples, axis=0)

    def safe_stop(self) -> None:
        """Stop the arm's stream and turn the hand's torque off (idempotent)."""
        self.arm.stop()
        self.hand.torque_off()

    def disconnect(self) -> None:
        """Arm stopped, torque off, every connection closed: always, whatever failed before."""
        errors = []
        for device in (self.arm, self.hand, self.tactile):
            try:
                device.disconnect()
            except (HardwareFault, RuntimeError, OSError, can.CanError) as exc:
                errors.append(f"{type(device).__name__}: {exc}")
        if errors:
            logger.error("ur5_allegro hardware disconnect: %s", "; ".join(errors))


def make_hardware_backend(config, hand_lower: np.ndarray, hand_upper: np.ndarray,
                          calibration: TactileCalibration) -> HardwareBackend:  # fmt: skip
    """The rig as `UR5AllegroConfig` (`config.hardware`) describes it."""
    h = config.hardware
    arm = UR5Arm(config.ur5_host, **ur_rtde_factories(), servo_hz=h.ur_servo_hz, max_joint_speed=h.ur_max_joint_speed,
                 lookahead_s=h.ur_lookahead_s, gain=h.ur_gain, watchdog_hz=h.ur_watchdog_hz)  # fmt: skip
    if not config.allegro_can_channel:
        raise ValueError("ur5_allegro hardware needs `allegro_can_channel` (e.g. can0)")
    hand = AllegroHand(lambda: can.Bus(channel=config.allegro_can_channel, interface=h.allegro_can_interface,
                                       bitrate=1_000_000),
                       hand_lower, hand_upper, kp=h.allegro_kp, kd=h.allegro_kd,
                       torque_limit_nm=h.allegro_torque_limit_nm, period_ms=h.allegro_period_ms,
                       device_id=h.allegro_device_id, stale_s=h.allegro_stale_s,
                       range_margin_rad=h.allegro_range_margin_rad)  # fmt: skip
    if h.tactile_source == "xela":
        tactile = XelaWebsocketSource(h.tactile_url, h.tactile_sensor_ids, h.tactile_timeout_s)
    else:
        tactile = SerialTactileSource(h.tactile_url, h.tactile_baudrate, h.tactile_timeout_s)
    return HardwareBackend(arm, hand, tactile, calibration)
