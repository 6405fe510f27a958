"""The Allegro driver: PD logic on a fake clock, then on python-can's virtual bus against
the simulated hand, with missing, late and out-of-range frames."""

import time

import can
import numpy as np
import pytest

from lerobot_dexskills.robots.ur5_allegro.hardware import allegro_codec as codec
from lerobot_dexskills.robots.ur5_allegro.hardware.allegro_can import AllegroHand
from lerobot_dexskills.robots.ur5_allegro.hardware.config import HardwareConfig
from lerobot_dexskills.robots.ur5_allegro.hardware.errors import HardwareFault
from lerobot_dexskills.robots.ur5_allegro.hardware.fakes.allegro_sim import SimulatedAllegroHand


class RecordingBus:
    def __init__(self):
        self.sent: list[can.Message] = []

    def send(self, msg):
        self.sent.append(msg)

    def torques(self) -> np.ndarray:
        frames = [m for m in self.sent if codec.CMD_TORQUE <= m.arbitration_id >> 2 < codec.CMD_TORQUE + 4]
        return np.concatenate([codec.decode_torques(m.data) for m in frames[-4:]])


def position_frame(finger: int, q: np.ndarray) -> can.Message:
    return can.Message(arbitration_id=codec.arbitration_id(codec.CMD_POSITION + finger),
                       data=codec.encode_positions(q), is_extended_id=False)  # fmt: skip


def offline_hand(hand_limits, clock):
    hand = AllegroHand(lambda: None, *hand_limits, kp=2.0, kd=0.1, torque_limit_nm=0.5, stale_s=0.01, clock=clock)
    hand.bus = RecordingBus()
    return hand


def test_pd_runs_once_per_complete_cycle_on_a_fake_clock(hand_limits):
    now = [0.0]
    hand = offline_hand(hand_limits, lambda: now[0])
    q = np.full(16, 0.3)
    for finger in range(3):
        hand.handle(position_frame(finger, q[4 * finger : 4 * finger + 4]))
    assert hand.bus.sent == [] and hand.cycles == 0  # no torque from a partial cycle
    hand.handle(position_frame(3, q[12:]))
    assert hand.cycles == 1 and np.all(hand.bus.torques() == 0)  # first cycle: hold where it is
    hand.set_target(q + 0.1)
    now[0] = 0.003
    moved = q + 0.003  # 1 rad/s
    for finger in range(4):
        hand.handle(position_frame(finger, moved[4 * finger : 4 * finger + 4]))
    q_read, dq, stamp = hand.read()
    np.testing.assert_allclose(q_read, moved, atol=codec.RAD_PER_COUNT)
    np.testing.assert_allclose(dq, 0.5, atol=0.01)  # half-way low-pass of the 1 rad/s difference
    expected = 2.0 * (q + 0.1 - q_read) - 0.1 * dq
    np.testing.assert_allclose(hand.bus.torques(), np.round(expected * 1200), atol=1)
    hand.set_target(q + 10)  # clipped to the limits, then to the torque limit
    now[0] = 0.006
    for finger in range(4):
        hand.handle(position_frame(finger, moved[4 * finger : 4 * finger + 4]))
    assert np.abs(hand.bus.torques()).max() == 600  # 0.5 N m


def test_missing_finger_frame_drops_the_cycle_then_goes_stale(hand_limits):
    now = [0.0]
    hand = offline_hand(hand_limits, lambda: now[0])
    q = np.clip(np.zeros(16), *hand_limits)
    for finger in range(4):
        hand.handle(position_frame(finger, q[4 * finger : 4 * finger + 4]))
    sent = len(hand.bus.sent)
    for finger in (0, 1, 3, 0, 1, 3):  # ring finger's frames missing
        now[0] += 0.001
        hand.handle(position_frame(finger, q[4 * finger : 4 * finger + 4]))
    assert len(hand.bus.sent) == sent and hand.incomplete_cycles >= 1  # no torque written
    now[0] = 0.02
    with pytest.raises(HardwareFault, match="ms old"):
        hand.read()
    assert np.all(hand.bus.torques() == 0) and hand.bus.sent[-1].arbitration_id >> 2 == codec.CMD_SYSTEM_OFF
    with pytest.raises(HardwareFault, match="ms old"):  # the same error until disconnect
        hand.set_target(q)


def test_out_of_range_reading_is_a_fault(hand_limits):
    hand = offline_hand(hand_limits, time.monotonic)
    q = np.zeros(4)
    q[2] = hand_limits[1][2] + 0.5
    hand.handle(position_frame(0, q))
    with pytest.raises(HardwareFault, match="joint 2 reads .* outside its limits"):
        hand.read()
    assert hand.bus.sent[-1].arbitration_id >> 2 == codec.CMD_SYSTEM_OFF


def test_default_gains_and_limits_are_the_vendor_drivers(hand_limits):
    """The shipped PD is the vendor driver's, in its PWM units: kp 600 (1000 on the fingers' far
    and the thumb's first three joints) PWM per rad, per-joint PWM limits 375/675/450/285 (thumb
    525/405/270/270)."""
    h = HardwareConfig()
    hand = AllegroHand(lambda: None, *hand_limits, kp=h.allegro_kp, kd=h.allegro_kd,
                       torque_limit_nm=h.allegro_torque_limit_nm, clock=lambda: 0.0)  # fmt: skip
    hand.bus = RecordingBus()
    q = np.clip(np.full(16, 0.2), *hand_limits)

    def cycle():
        for finger in range(4):
            hand.handle(position_frame(finger, q[4 * finger : 4 * finger + 4]))

    cycle()
    hand.set_target(q + 0.1)  # at rest (dq 0): PWM = kp * 0.1 rad
    cycle()
    finger_kp, thumb_kp = [600, 600, 600, 1000], [1000, 1000, 1000, 600]
    np.testing.assert_allclose(hand.bus.torques(), 0.1 * np.array(finger_kp * 3 + thumb_kp), atol=1)
    hand.target = q + 2.0  # far off: every joint at its own limit
    cycle()
    np.testing.assert_array_equal(hand.bus.torques(), [375, 675, 450, 285] * 3 + [525, 405, 270, 270])


@pytest.mark.parametrize("field, value, message", [
    ("allegro_kp", (0.5,) * 15, "16 positive values"),
    ("allegro_kd", (0.01,) * 15 + (-0.01,), "16 positive values"),
    ("allegro_torque_limit_nm", (1.2,) * 16, "PWM range"),
])  # fmt: skip
def test_bad_gains_are_refused(field, value, message):
    with pytest.raises(ValueError, match=message):
        HardwareConfig(**{field: value})


@pytest.fixture
def bus_hand(hand_limits, request):
    channel = f"test-{request.node.name}"
    sim = SimulatedAllegroHand(channel, q0=np.clip(np.zeros(16), *hand_limits))
    h = HardwareConfig()  # the vendor's gains: they must hold the simulated hand's joints too
    hand = AllegroHand(lambda: can.Bus(channel=channel, interface="virtual"), *hand_limits, kp=h.allegro_kp,
                       kd=h.allegro_kd, torque_limit_nm=h.allegro_torque_limit_nm, stale_s=0.05)  # fmt: skip
    yield sim, hand
    hand.disconnect()
    sim.close()


def wait_for(condition, timeout=10.0):
    """Poll `condition` until true; the timeout guards against a hang, it is no speed check (a loaded
    machine starves the fakes' threads: 1 s failed beside a training run)."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.005)
    return condition()


def test_closed_loop_pd_on_the_virtual_bus(bus_hand, hand_limits):
    sim, hand = bus_hand
    hand.connect()
    assert hand.info.hardware_version == 0x0402 and sim.servo_on and sim.period_ms == 3
    target = np.clip(np.full(16, 0.4), *hand_limits)
    hand.set_target(target)
    assert wait_for(lambda: np.abs(hand.read()[0] - target).max() < 0.01)
    hand.disconnect()
    assert wait_for(lambda: not sim.servo_on and sim.period_ms == 0) and np.all(sim.pwm == 0)


@pytest.mark.parametrize("fault, message", [
    ("drop_finger", "ms old"), ("delay_s", "ms old"), ("stop_broadcast", "ms old"),
    ("override", "outside its limits"), ("status", "joint communication"),
])  # fmt: skip
def test_bus_faults_turn_the_torque_off(bus_hand, fault, message):
    sim, hand = bus_hand
    hand.connect()
    value = {"drop_finger": 2, "delay_s": 0.2, "stop_broadcast": True, "override": {5: 4.0},
             "status": codec.STATUS_JOINT_COMMUNICATION_FAULT}[fault]  # fmt: skip
    setattr(sim, fault, value)
    if fault == "status":
        hand._send(codec.CMD_INFO, remote=True)  # the driver polls info; here once
    with pytest.raises(HardwareFault, match=message):
        assert wait_for(lambda: hand.read() is None, timeout=10.0)
    assert wait_for(lambda: not sim.servo_on) and np.all(sim.pwm == 0)


def test_no_hand_on_the_bus_is_one_clear_error(hand_limits):
    hand = AllegroHand(lambda: can.Bus(channel="nobody-here", interface="virtual"), *hand_limits, kp=3.0, kd=0.1,
                       torque_limit_nm=0.7)  # fmt: skip
    with pytest.raises(HardwareFault, match="does not answer the info request"):
        hand.connect()
    assert not hand.is_connected
