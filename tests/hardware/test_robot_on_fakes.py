"""`ur5_allegro` with `backend=hardware` end to end on the faked rig: connect and
calibration, the shared safety path, recording in the release layout, and faults
mid-episode that leave a stopped arm, torque off, one clear error and the episodes
recorded so far intact."""

import dataclasses
import json
import logging
import time

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.datasets.pipeline_features import aggregate_pipeline_dataset_features, create_initial_features
from lerobot.utils.constants import ACTION, OBS_STR
from lerobot.utils.feature_utils import build_dataset_frame, combine_feature_dicts, hw_to_dataset_features

from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, make_release_observation_processor, release_dataset_features
from lerobot_dexskills.robots.ur5_allegro.hardware.errors import HardwareFault
from tests.hardware.conftest import TEST_HARDWARE, make_rig_robot

UP = dict.fromkeys(ACTION_KEYS, 0.0) | {"ee.delta.z": 0.005, "finger0.delta.z": -0.001}


def assert_safe(rig):
    """Arm stream ended (servoStop after the last servoJ) and hand torque off."""
    names = rig.control.names()
    assert "servoStop" in names and names.index("servoJ") < len(names) - names[::-1].index("servoStop")
    deadline = time.monotonic() + 1.0
    while (rig.hand.servo_on or np.any(rig.hand.pwm)) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not rig.hand.servo_on and not np.any(rig.hand.pwm)


def test_connect_calibrates_without_a_terminal_and_moves(rig_robot, caplog):
    robot, rig = rig_robot
    rig.tactile.forces[:] = (0.0, 0.0, 0.3)  # a zero offset the calibration removes
    with caplog.at_level(logging.INFO):
        robot.connect(calibrate=True)
    assert "using the hardware" in caplog.text and "no terminal to confirm" in caplog.text
    saved = json.loads(robot.calibration_fpath.read_text())
    np.testing.assert_allclose(saved["tactile"]["offsets"], [[0, 0, 0.3]] * 4, atol=1e-9)
    assert robot.is_calibrated
    obs = robot.get_observation()
    assert obs["finger0.force.z"] == pytest.approx(0.0, abs=1e-9)
    z0 = obs["ee.pos.z"]
    for _ in range(10):
        robot.send_action(UP)
        time.sleep(0.02)
    time.sleep(0.3)
    assert robot.get_observation()["ee.pos.z"] - z0 == pytest.approx(0.05, abs=0.005)
    sent = robot.send_action(UP | {"ee.delta.x": 5.0})  # capped by the robot's safety path, as in the sim
    assert np.hypot(sent["ee.delta.x"], sent["ee.delta.z"]) == pytest.approx(robot.config.max_ee_step_m)
    robot.disconnect()
    assert_safe(rig)


def test_recording_with_a_protective_stop_mid_episode(tmp_path, hand_limits):
    robot, rig = make_rig_robot(tmp_path / "cal", hand_limits, protective_stop_after=None)
    try:
        robot.connect(calibrate=True)
        pipeline = make_release_observation_processor()
        features = release_dataset_features(combine_feature_dicts(
            hw_to_dataset_features(robot.action_features, ACTION),
            aggregate_pipeline_dataset_features(pipeline, create_initial_features(observation=robot.observation_features)),
        ))  # fmt: skip
        dataset = LeRobotDataset.create("local/rig", 20, features, root=tmp_path / "ds", robot_type=robot.name,
                                        use_videos=False)  # fmt: skip

        def episode(frames: int) -> None:
            pipeline.reset()
            for i in range(frames):
                if i == 5 and dataset.meta.total_episodes == 1:
                    rig.ur.send("protective_stop")  # the second episode hits something
                    time.sleep(0.05)
                obs = pipeline(robot.get_observation())
                sent = robot.send_action(UP)
                dataset.add_frame(build_dataset_frame(dataset.features, obs, prefix=OBS_STR)
                                  | build_dataset_frame(dataset.features, sent, prefix=ACTION) | {"task": "reach"})  # fmt: skip
                time.sleep(0.01)
            dataset.save_episode()

        episode(10)
        with pytest.raises(HardwareFault, match="protective stop") as error:
            episode(10)
        assert "ur-recover" in str(error.value)
        with pytest.raises(HardwareFault, match="protective stop"):  # the same error, not a cascade
            robot.send_action(UP)
        dataset.clear_episode_buffer()
        dataset.finalize()
        assert_safe(rig)
    finally:
        robot.disconnect()
        rig.close()
    loaded = LeRobotDataset("local/rig", root=tmp_path / "ds")
    assert loaded.meta.total_episodes == 1 and loaded.meta.total_frames == 10
    assert loaded[9]["observation.state"].shape == (27,) and loaded[9]["observation.haptic_features"].shape == (83,)


@pytest.mark.parametrize("fault, message", [
    ("hand_frames_missing", "Allegro hand data is"),
    ("hand_out_of_range", "outside its limits"),
    ("tactile_drop", "Xela tactile websocket: stream ended"),
    ("tactile_stall", "no new frame"),
    ("arm_disconnect", "connection lost|servo stream failed"),
])  # fmt: skip
def test_faults_end_stopped_with_one_clear_error(tmp_path, hand_limits, fault, message):
    # Only the faulted device's staleness limit is the tight test one: the others are loose, since
    # ur_rtde's calls hold the GIL and can stall this process's readers for hundreds of ms (a tactile
    # frame 807 ms late after the arm dropped; hand data 299 ms old during the tactile stall).
    loose = 5.0
    hardware = dataclasses.replace(
        TEST_HARDWARE, allegro_stale_s=TEST_HARDWARE.allegro_stale_s if fault.startswith("hand") else loose,
        tactile_timeout_s=TEST_HARDWARE.tactile_timeout_s if fault.startswith("tactile") else loose)
    robot, rig = make_rig_robot(tmp_path, hand_limits, hardware)
    try:
        robot.connect(calibrate=True)
        robot.send_action(UP)
        if fault == "hand_frames_missing":
            rig.hand.drop_finger = 1
        elif fault == "hand_out_of_range":
            rig.hand.override = {3: 5.0}
        elif fault == "tactile_drop":
            rig.tactile.drop()
        elif fault == "tactile_stall":
            rig.tactile.paused = True
        else:
            rig.ur.send("drop")
            rig.control.connected = False
        time.sleep(0.4)
        deadline = time.monotonic() + 3 * TEST_HARDWARE.tactile_timeout_s  # a stall is a fault after the timeout
        with pytest.raises(HardwareFault, match=message):
            while time.monotonic() < deadline:
                robot.get_observation()
                robot.send_action(UP)
                time.sleep(0.02)
        assert_safe(rig)
        robot.disconnect()
        assert not robot.is_connected
    finally:
        if robot.is_connected:
            robot.disconnect()
        rig.close()


class _Device:
    """A driver stand-in whose data turns fresh after `stale_reads` looks (inf: never)."""

    def __init__(self, stale_reads: float, limit_s: float = 0.01):
        self.stale_s = self.timeout_s = limit_s
        self.stale_reads, self.looks, self.connected = stale_reads, 0, False

    def connect(self):
        self.connected = True

    def disconnect(self):
        self.connected = False

    def age(self) -> float:
        self.looks += 1
        return 0.5 if self.looks <= self.stale_reads else 0.001


def test_connect_waits_until_the_hand_and_touch_data_are_fresh():
    """ur_rtde's constructors hold the GIL while the arm connects, stalling the reader threads of
    the hand and the fingertips connected before it: `connect` returns once their data is fresh,
    or fails safely after FRESH_WAIT_S."""
    from lerobot_dexskills.robots.ur5_allegro.hardware.backend import HardwareBackend
    from lerobot_dexskills.robots.ur5_allegro.hardware.tactile_sources import TactileCalibration

    arm, hand, tactile = _Device(0), _Device(3), _Device(5)
    backend = HardwareBackend(arm, hand, tactile, TactileCalibration())
    backend.connect()
    assert arm.connected and hand.connected and tactile.connected and hand.looks >= 4 and tactile.looks >= 6
    arm, hand, tactile = _Device(0), _Device(float("inf")), _Device(0)
    backend = HardwareBackend(arm, hand, tactile, TactileCalibration())
    start = time.monotonic()
    with pytest.raises(HardwareFault, match="no fresh data 1 s after connecting: hand data 500 ms old"):
        backend.connect()
    assert time.monotonic() - start >= 1.0
    assert not (arm.connected or hand.connected or tactile.connected)  # all closed again: arm stopped, torque off
