"""The Allegro v4 codec against frames recorded from a hand (candump of a v4 hand)."""

import numpy as np
import pytest

from lerobot_dexskills.robots.ur5_allegro.hardware import allegro_codec as codec

# (id, data) as candump printed them on a v4 hand.
RECORDED_POSITIONS = [(0x080, "CA FD BD FE 90 FF CE FF"), (0x084, "F9 FF CF FE 9A FF BE FF"),
                      (0x088, "18 00 D3 FE A7 FF D6 FF"), (0x08C, "34 0A EF FF AF 00 FC FF")]  # fmt: skip
RECORDED_INFO = (0x200, "02 04 06 04 00 3C 05")
RECORDED_TORQUE = (0x180, "02 00 CB 00 42 00 25 00")


def frame(hex_text: str) -> bytes:
    return bytes.fromhex(hex_text)


def test_ids():
    assert [codec.arbitration_id(codec.CMD_POSITION + f) for f in range(4)] == [i for i, _ in RECORDED_POSITIONS]
    assert codec.arbitration_id(codec.CMD_INFO) == RECORDED_INFO[0]
    assert codec.arbitration_id(codec.CMD_TORQUE) == RECORDED_TORQUE[0]
    assert codec.split_id(codec.arbitration_id(codec.CMD_TORQUE + 3, 2)) == (0x63, 2)


def test_recorded_positions_decode_and_round_trip():
    q = np.concatenate([codec.decode_positions(frame(d)) for _, d in RECORDED_POSITIONS])
    assert q[0] == pytest.approx(-566 * 333.3 / 65536 * np.pi / 180)  # 0xFDCA = -566 counts
    assert q[12] == pytest.approx(0x0A34 * codec.RAD_PER_COUNT)  # thumb base, positive
    for _, d in RECORDED_POSITIONS:
        assert codec.encode_positions(codec.decode_positions(frame(d))) == frame(d)
    with pytest.raises(ValueError, match="8"):
        codec.decode_positions(b"\x00" * 6)


def test_recorded_info():
    info = codec.decode_info(frame(RECORDED_INFO[1]))
    assert (info.hardware_version, info.firmware_version, info.left_hand) == (0x0402, 0x0406, False)
    assert info.temperature_c == 60 and info.servo_on and info.faults == []  # 0x05: servo on + throttle
    assert codec.encode_info(info) == frame(RECORDED_INFO[1])
    faulty = codec.HandInfo(1, 1, False, 80, codec.STATUS_JOINT_COMMUNICATION_FAULT | codec.STATUS_PALM_TEMPERATURE_FAULT)
    assert faulty.faults == ["joint communication", "palm over-temperature"]


def test_torques_clip_per_joint_and_to_pwm_range():
    pwm = codec.torque_to_pwm(np.array([0.1, -2.0, 0.5, 5.0]), np.array([1.0, 0.5, 0.2, 1.0]))
    assert pwm.tolist() == [120, -600, 240, 1200]
    assert codec.torque_to_pwm(np.array([3.0]), 10.0).tolist() == [codec.PWM_MAX]
    data = frame(RECORDED_TORQUE[1])
    assert codec.encode_torques(codec.decode_torques(data)) == data
    assert codec.decode_torques(data).tolist() == [2, 203, 66, 37]
    assert codec.encode_period(3) == bytes([3, 0, 0])
