"""The device-free parts of the operator teleoperators: the keyboard / 6-DoF mapping to the
`ur5_allegro` action, and the Haption leader's error when its proprietary SDK is absent."""

import numpy as np
import pytest
from lerobot.teleoperators.config import TeleoperatorConfig
from scipy.spatial.transform import Rotation

from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS
from lerobot_dexskills.teleoperators.mapping import StepSizes, delta_action, keys_to_command, pose_delta
from lerobot_dexskills.teleoperators.haption_virtuose.haption_virtuose import HaptionVirtuose

STEPS = StepSizes(ee_m=0.005, ee_rad=0.05, fingertip_m=0.003)


def test_keys_map_to_the_robots_action_keys():
    action = delta_action(*keys_to_command(["W", "f", "u"]), STEPS)
    assert list(action) == ACTION_KEYS
    assert action["ee.delta.x"] == 0.005 and action["ee.delta.z"] == -0.005 and action["ee.delta.rz"] == 0.05
    assert all(v == 0 for k, v in action.items() if k not in ("ee.delta.x", "ee.delta.z", "ee.delta.rz"))
    assert all(v == 0 for v in delta_action(*keys_to_command(["w", "s"]), STEPS).values())  # opposite keys cancel


def test_grip_closes_the_selected_fingers_as_the_scripted_grasp_does():
    closing = delta_action(*keys_to_command(["c"]), STEPS)
    assert [closing[f"finger{i}.delta.z"] for i in range(4)] == [-0.003, -0.003, -0.003, 0.003]  # thumb opposes
    thumb_open = delta_action(*keys_to_command(["v", "4"]), STEPS)
    assert thumb_open["finger3.delta.z"] == -0.003 and thumb_open["finger0.delta.z"] == 0


def test_six_dof_commands_are_clipped_and_scaled():
    action = delta_action(np.array([3.0, 0, 0, 0, -2.0, 0]), 0.5, np.ones(4, bool), STEPS)
    assert action["ee.delta.x"] == 0.005 and action["ee.delta.ry"] == -0.05 and action["finger1.delta.z"] == -0.0015


def test_pose_delta_is_the_increment_the_robot_applies_on_the_left():
    a = np.array([0.1, 0.2, 0.3, *Rotation.from_euler("xyz", [0.2, -0.1, 0.4]).as_quat()])
    step = Rotation.from_rotvec([0.0, 0.05, -0.02])
    b = np.array([0.11, 0.2, 0.29, *(step * Rotation.from_quat(a[3:])).as_quat()])
    np.testing.assert_allclose(pose_delta(a, b), [0.01, 0, -0.01, 0, 0.05, -0.02], atol=1e-9)


def test_haption_says_the_sdk_is_missing(tmp_path):
    config = TeleoperatorConfig.get_choice_class("haption_virtuose")(calibration_dir=tmp_path,
                                                                       sdk_library=str(tmp_path / "libvirtuose.so"))
    leader = HaptionVirtuose(config)
    with pytest.raises(ImportError, match="cannot load the VirtuoseAPI library"):
        leader.connect()
    assert not leader.is_connected
    assert TeleoperatorConfig.get_choice_class("dexskills_keyboard").__name__ == "DexSkillsKeyboardConfig"


def test_haption_without_an_installed_sdk(tmp_path, monkeypatch):
    monkeypatch.setattr("ctypes.util.find_library", lambda name: None)
    leader = HaptionVirtuose(TeleoperatorConfig.get_choice_class("haption_virtuose")(calibration_dir=tmp_path))
    with pytest.raises(ImportError, match="none found by the loader; pass --teleop.sdk_library"):
        leader.connect()
