"""The UR5 driver: the real ur_rtde receive and Dashboard clients against the fake
controller process; the control interface is the recording fake."""

import time

import numpy as np
import pytest

from lerobot_dexskills.robots.ur5_allegro.hardware.arm_rtde import UR5Arm, servo_rate, ur_rtde_factories
from lerobot_dexskills.robots.ur5_allegro.hardware.errors import HardwareFault
from lerobot_dexskills.robots.ur5_allegro.hardware.fakes.control import FakeControlInterface
from lerobot_dexskills.robots.ur5_allegro.hardware.fakes.rig import FakeURController
from lerobot_dexskills.robots.ur5_allegro.hardware.recover import recover
from lerobot_dexskills.sim.scene import ARM_HOME


@pytest.fixture
def controller():
    ur = FakeURController(tuple(ARM_HOME), unlock_hold_s=0.3)
    yield ur
    ur.close()


def make_arm(ur, **kwargs):
    controls = []

    def control(host, hz):
        controls.append(FakeControlInterface(hz, ur.send, **kwargs))
        return controls[-1]

    arm = UR5Arm(ur.host, **(ur_rtde_factories() | {"control": control}), max_joint_speed=1.0)
    return arm, controls


def wait_for(condition, timeout=10.0):
    """Poll `condition` until true; the timeout guards against a hang, it is no speed check (a loaded
    machine starves the fakes' threads: 1 s failed beside a training run)."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.005)
    return condition()


def test_versions():
    assert servo_rate("URSoftware 5.11.1.108318 (Mar 13 2022)") == 500 and servo_rate("3.15.7.106331") == 125
    for old in ("URSoftware 3.2.18654", "1.8.16941"):
        with pytest.raises(HardwareFault, match="no RTDE interface"):
            servo_rate(old)


def test_old_controller_is_refused_before_rtde():
    ur = FakeURController(tuple(ARM_HOME), version="3.2.18654.0")
    try:
        arm, controls = make_arm(ur)
        with pytest.raises(HardwareFault, match=r"3\.2 has no RTDE"):
            arm.connect()
        assert controls == [] and not arm.is_connected
    finally:
        ur.close()


def test_servo_stream_follows_the_target_with_a_step_cap(controller):
    arm, controls = make_arm(controller)
    arm.connect()
    q0, _, t0 = arm.read()
    np.testing.assert_allclose(q0, ARM_HOME, atol=1e-9)
    target = q0 + np.array([0.2, 0, 0, 0, 0, -0.1])
    arm.set_target(target)
    assert wait_for(lambda: np.abs(arm.read()[0] - target).max() < 1e-3)
    control = controls[0]
    steps = np.abs(np.diff(np.array(control.servo_targets), axis=0)).max()
    assert steps <= 1.0 / 500 + 1e-12  # max_joint_speed / servo rate
    name, args = next(c for c in control.calls if c[0] == "servoJ")
    assert args[3] == pytest.approx(1 / 500) and args[4:] == (0.1, 300.0)
    assert ("setWatchdog", (10.0,)) in control.calls
    assert arm.read()[2] > t0  # the controller's timestamp advances
    arm.disconnect()
    assert control.names()[-3:] == ["servoStop", "stopScript", "disconnect"]
    assert control.watchdog_kicks == len(control.servo_targets)  # every servoJ kicked (counted once the stream stopped)


def test_protective_stop_mid_stream_stops_and_raises_until_recovered(controller):
    arm, controls = make_arm(controller, protective_stop_after=50)
    arm.connect()
    arm.set_target(np.array(ARM_HOME) + 0.3)
    assert wait_for(lambda: "servoStop" in controls[0].names())
    sent = len(controls[0].servo_targets)
    time.sleep(0.05)
    assert len(controls[0].servo_targets) == sent  # streaming ended
    with pytest.raises(HardwareFault, match="protective stop.*ur-recover"):
        arm.read()
    with pytest.raises(HardwareFault, match="protective stop"):
        arm.set_target(np.array(ARM_HOME))
    arm.disconnect()
    # Recovery is explicit: popup, unlock after the hold, script re-upload.
    recovery_control = FakeControlInterface(500, controller.send)
    done = recover(controller.host, ur_rtde_factories()["dashboard"], lambda host: recovery_control, hold_s=0.4)
    assert done[0] == "Safetystatus: PROTECTIVE_STOP" and "unlocked the protective stop" in done
    assert "close safety popup" in controller.dashboard_log() and "reuploadScript" in recovery_control.names()
    arm, _ = make_arm(controller)
    arm.connect()  # usable again
    arm.disconnect()


def test_recover_refuses_an_emergency_stop_and_an_early_unlock(controller):
    controller.send("emergency_stop")
    dashboard = ur_rtde_factories()["dashboard"]
    time.sleep(0.05)
    with pytest.raises(HardwareFault, match="release the emergency stop button"):
        recover(controller.host, dashboard, lambda host: None, hold_s=0.0)
    arm, controls = make_arm(controller)
    with pytest.raises(HardwareFault, match="emergency stop"):
        arm.connect()
    assert controls == []


def test_early_unlock_is_one_clear_error(controller):
    controller.send("protective_stop")
    time.sleep(0.05)
    with pytest.raises(HardwareFault, match="within 5 seconds"):
        recover(controller.host, ur_rtde_factories()["dashboard"], lambda host: None, hold_s=0.0)


def test_connection_lost_during_the_stream(controller):
    arm, controls = make_arm(controller)
    arm.connect()
    arm.set_target(np.array(ARM_HOME) + 0.2)
    time.sleep(0.05)
    controller.send("drop")
    controls[0].connected = False  # the control connection dies with it
    assert wait_for(lambda: "servoStop" in controls[0].names())
    with pytest.raises(HardwareFault, match="servo stream failed|connection lost"):
        arm.read()
    arm.disconnect()


def test_no_controller_is_one_clear_error():
    arm = UR5Arm("127.0.0.254", **ur_rtde_factories())
    with pytest.raises(HardwareFault, match="Dashboard server"):
        arm.connect()


def test_ur_recover_command_reports_one_error_line(controller, capsys):
    from lerobot_dexskills.cli import main

    controller.send("emergency_stop")
    time.sleep(0.05)
    assert main(["ur-recover", "--host", controller.host, "--hold-s", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "release the emergency stop button" in err[0]
