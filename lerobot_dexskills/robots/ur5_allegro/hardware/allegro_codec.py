"""Allegro Hand v4 CAN protocol: frame ids and payloads, as pure functions.

Standard 11-bit ids are `(command << 2) | device_id`; payloads are little endian. What
the driver needs (Wonik's v4 protocol, the frames its own drivers exchange):

- 0x40 / 0x41 system (servo) on / off, no data;
- 0x81 set period: 3 bytes, the broadcast periods (ms) of positions, IMU, temperature
  (`{3, 0, 0}`: positions every 3 ms, nothing else);
- 0x20-0x23 finger positions, one frame per finger, 4 x int16 counts,
  rad = count * 333.3 / 65536 * pi / 180;
- 0x60-0x63 finger torques, 4 x int16 PWM, PWM = torque (N m) * 1200, within +-1200;
- 0x80 hand info: int16 hardware version, int16 firmware version, int8 left hand,
  uint8 palm temperature (deg C), uint8 status bits (`STATUS_*`).
"""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np

CMD_SYSTEM_ON = 0x40
CMD_SYSTEM_OFF = 0x41
CMD_SET_PERIOD = 0x81
CMD_POSITION = 0x20  # + finger (0..3)
CMD_TORQUE = 0x60  # + finger (0..3)
CMD_INFO = 0x80

N_FINGERS = 4
RAD_PER_COUNT = 333.3 / 65536 * math.pi / 180
PWM_PER_NM = 1200.0  # v4 hands
PWM_MAX = 1200

STATUS_SERVO_ON = 0x01
STATUS_JOINT_TEMPERATURE_FAULT = 0x02
STATUS_TEMPERATURE_THROTTLE = 0x04
STATUS_JOINT_COMMUNICATION_FAULT = 0x08
STATUS_PALM_TEMPERATURE_FAULT = 0x10
STATUS_FAULTS = STATUS_JOINT_TEMPERATURE_FAULT | STATUS_JOINT_COMMUNICATION_FAULT | STATUS_PALM_TEMPERATURE_FAULT


def arbitration_id(command: int, device_id: int = 0) -> int:
    return (command << 2) | device_id


def split_id(arbitration: int) -> tuple[int, int]:
    """(command, device_id) of an 11-bit id."""
    return arbitration >> 2, arbitration & 0x3


def encode_period(position_ms: int, imu_ms: int = 0, temperature_ms: int = 0) -> bytes:
    return bytes((position_ms, imu_ms, temperature_ms))


def encode_positions(rad: np.ndarray) -> bytes:
    """One finger's 4 joint angles (rad) as a position frame (what the hand sends)."""
    counts = np.clip(np.round(np.asarray(rad) / RAD_PER_COUNT), -32768, 32767).astype("<i2")
    return counts.tobytes()


def decode_positions(data: bytes) -> np.ndarray:
    """A position frame -> 4 joint angles (rad)."""
    if len(data) != 8:
        raise ValueError(f"Allegro position frame has {len(data)} bytes, expected 8")
    return np.frombuffer(bytes(data), dtype="<i2").astype(float) * RAD_PER_COUNT


def torque_to_pwm(torque: np.ndarray, limit_nm: np.ndarray | float) -> np.ndarray:
    """Joint torques (N m) -> int16 PWM, clipped to `limit_nm` per joint and to +-PWM_MAX."""
    limited = np.clip(np.asarray(torque, dtype=float), -np.asarray(limit_nm), np.asarray(limit_nm))
    return np.clip(np.round(limited * PWM_PER_NM), -PWM_MAX, PWM_MAX).astype("<i2")


def encode_torques(pwm: np.ndarray) -> bytes:
    """One finger's 4 PWM values as a torque frame."""
    return np.asarray(pwm, dtype="<i2").tobytes()


def decode_torques(data: bytes) -> np.ndarray:
    """A torque frame -> 4 PWM values (what the hand receives)."""
    return np.frombuffer(bytes(data), dtype="<i2").astype(int)


@dataclasses.dataclass(frozen=True)
class HandInfo:
    hardware_version: int
    firmware_version: int
    left_hand: bool
    temperature_c: int
    status: int

    @property
    def servo_on(self) -> bool:
        return bool(self.status & STATUS_SERVO_ON)

    @property
    def faults(self) -> list[str]:
        names = {STATUS_JOINT_TEMPERATURE_FAULT: "joint over-temperature",
                 STATUS_JOINT_COMMUNICATION_FAULT: "joint communication",
                 STATUS_PALM_TEMPERATURE_FAULT: "palm over-temperature"}  # fmt: skip
        return [name for bit, name in names.items() if self.status & bit]


_INFO = struct.Struct("<hhbBB")


def encode_info(info: HandInfo) -> bytes:
    return _INFO.pack(info.hardware_version, info.firmware_version, int(info.left_hand), info.temperature_c,
                      info.status)  # fmt: skip


def decode_info(data: bytes) -> HandInfo:
    if len(data) != _INFO.size:
        raise ValueError(f"Allegro info frame has {len(data)} bytes, expected {_INFO.size}")
    hw, fw, left, temperature, status = _INFO.unpack(bytes(data))
    return HandInfo(hw, fw, bool(left), temperature, status)
