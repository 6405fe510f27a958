"""The `ur5_allegro` robot on its MuJoCo backend: features, safety, lifecycle errors."""

import logging

import numpy as np
import pytest
from lerobot.robots import make_robot_from_config
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, OBSERVATION_KEYS, UR5Allegro, UR5AllegroConfig
from lerobot_dexskills.robots.ur5_allegro.tactile import TACTILE_FLOOR, TactileFilter


@pytest.fixture
def robot(tmp_path):
    r = UR5Allegro(UR5AllegroConfig(id="test", calibration_dir=tmp_path))
    r.connect()
    yield r
    if r.is_connected:
        r.disconnect()


def test_registered_and_features(tmp_path):
    r = make_robot_from_config(UR5AllegroConfig(id="t", calibration_dir=tmp_path))
    assert r.name == "ur5_allegro"
    assert len(r.action_features) == 18 and list(r.action_features) == ACTION_KEYS
    assert set(r.observation_features) == set(OBSERVATION_KEYS) and len(OBSERVATION_KEYS) == 12 + 16 + 28 + 12 + 4 + 4


def test_sim_fallback_says_so(tmp_path, caplog):
    r = UR5Allegro(UR5AllegroConfig(id="t", calibration_dir=tmp_path))
    with caplog.at_level(logging.INFO):
        r.connect()
    assert "using the MuJoCo simulator" in caplog.text
    r.disconnect()


def test_lifecycle_errors(tmp_path):
    r = UR5Allegro(UR5AllegroConfig(id="t", calibration_dir=tmp_path))
    with pytest.raises(DeviceNotConnectedError, match="connect"):
        r.get_observation()
    with pytest.raises(DeviceNotConnectedError):
        r.send_action(dict.fromkeys(ACTION_KEYS, 0.0))
    r.connect()
    with pytest.raises(DeviceAlreadyConnectedError):
        r.connect()
    r.disconnect()


def test_config_validation(tmp_path):
    with pytest.raises(ValueError, match="backend"):
        UR5AllegroConfig(backend="gazebo")
    with pytest.raises(ValueError, match="ur5_host"):
        UR5AllegroConfig(backend="hardware")
    with pytest.raises(ValueError, match="max_ee_step_m"):
        UR5AllegroConfig(max_ee_step_m=float("nan"))
    with pytest.raises(ValueError, match="push_onset_n"):
        UR5AllegroConfig(push_onset_n=20.0, max_push_force_n=12.0)
    with pytest.raises(ValueError, match="push_compliance_m_per_n"):
        UR5AllegroConfig(push_compliance_m_per_n=0.0)
    with pytest.raises(ValueError, match="workspace_min"):
        UR5AllegroConfig(workspace_min=(1.0, 0.0, 0.0), workspace_max=(0.5, 1.0, 1.0))
    hardware = UR5AllegroConfig(ur5_host="192.168.1.10", allegro_can_channel="can0", calibration_dir=tmp_path)
    assert hardware.resolved_backend == "hardware" and UR5Allegro(hardware).backend.name == "hardware"


def test_action_moves_the_flange(robot):
    z0 = robot.get_observation()["ee.pos.z"]
    action = dict.fromkeys(ACTION_KEYS, 0.0)
    action["ee.delta.z"] = 0.01
    for _ in range(10):
        sent = robot.send_action(action)
    for _ in range(5):
        robot.send_action(dict.fromkeys(ACTION_KEYS, 0.0))
    assert sent["ee.delta.z"] == pytest.approx(0.01)
    assert robot.get_observation()["ee.pos.z"] - z0 == pytest.approx(0.1, abs=0.005)


def test_nan_action_is_refused_and_held(robot, caplog):
    before = robot.get_observation()
    action = dict.fromkeys(ACTION_KEYS, 0.0)
    action["ee.delta.x"] = float("nan")
    with caplog.at_level(logging.WARNING):
        sent = robot.send_action(action)
    assert "non-finite" in caplog.text
    assert all(v == 0.0 for v in sent.values())
    after = robot.get_observation()
    assert after["ee.pos.x"] == pytest.approx(before["ee.pos.x"], abs=1e-3)


def test_oversized_action_is_capped_and_workspace_clipped(robot, caplog):
    action = dict.fromkeys(ACTION_KEYS, 0.0)
    action["ee.delta.x"], action["finger0.delta.z"] = 5.0, -1.0
    with caplog.at_level(logging.WARNING):
        sent = robot.send_action(action)
    assert sent["ee.delta.x"] == pytest.approx(robot.config.max_ee_step_m)
    assert sent["finger0.delta.z"] == pytest.approx(-robot.config.max_fingertip_step_m)
    assert "capped" in caplog.text
    action["ee.delta.x"] = 0.0
    action["ee.delta.z"] = -0.02
    for _ in range(40):
        robot.send_action(action)
    assert robot.get_observation()["ee.pos.z"] >= robot.config.workspace_min[2] - 0.005
    with pytest.raises(KeyError, match="lacks"):
        robot.send_action({"ee.delta.x": 0.0})


def test_tactile_filter_scale_and_threshold():
    f = TactileFilter(fps=20, cutoff_hz=5.0, saturation_n=5.0, contact_threshold_n=0.2)
    norm, contact = f.update(np.zeros((4, 3)))
    assert np.all(norm == TACTILE_FLOOR) and not contact.any()
    forces = np.zeros((4, 3))
    forces[0] = (0, 0, 100.0)  # saturates
    forces[1] = (0, 0, 0.1)  # below the contact threshold
    for _ in range(30):
        norm, contact = f.update(forces)
    assert norm[0] == pytest.approx(1.0) and contact.tolist() == [1, 0, 0, 0]
    assert TACTILE_FLOOR < norm[1] < 0.05
    f.reset()
    forces[0] = (0, 0, 3.0)
    steady = TACTILE_FLOOR + (1 - TACTILE_FLOOR) * 3.0 / 5.0
    norm, _ = f.update(forces)
    assert TACTILE_FLOOR < norm[0] < steady - 0.05  # the low-pass filter lags a step input


@pytest.mark.parametrize("bad, error, expect", [
    (lambda a: [0.0] * 18, TypeError, "must be a dict"),
    (lambda a: {**a, "ee.delta.xx": 0.1}, KeyError, r"unknown key\(s\) \['ee.delta.xx'\]"),
    (lambda a: {**a, "ee.delta.x": True}, TypeError, r"action\['ee.delta.x'\] must be one number, got True"),
    (lambda a: {**a, "ee.delta.x": "0.01"}, TypeError, "must be one number"),
    (lambda a: {**a, "ee.delta.x": None}, TypeError, "must be one number"),
    (lambda a: {**a, "ee.delta.x": np.zeros(3)}, TypeError, "must be one number"),
], ids=["list", "misspelled_key", "bool", "string", "none", "array"])
def test_bad_action_values_are_clear_errors_and_move_nothing(robot, bad, error, expect):
    before = robot.get_observation()["ee.pos.x"]
    with pytest.raises(error, match=expect):
        robot.send_action(bad(dict.fromkeys(ACTION_KEYS, 0.0)))
    assert robot.get_observation()["ee.pos.x"] == pytest.approx(before, abs=1e-4)


def test_huge_action_is_capped_not_zeroed(robot):
    action = dict.fromkeys(ACTION_KEYS, 0.0)
    action["ee.delta.x"] = 1e200  # its norm would overflow to inf and the step become 0
    sent = robot.send_action(action)
    assert sent["ee.delta.x"] == pytest.approx(robot.config.max_ee_step_m)
    action["ee.delta.x"] = np.float32(0.001)  # numpy scalars are numbers
    assert robot.send_action(action)["ee.delta.x"] == pytest.approx(0.001)


@pytest.mark.parametrize("field, value", [("workspace_min", (float("nan"), -0.6, 0.0)), ("workspace_max", (1.0, 0.6, float("inf"))),
                                          ("max_ee_step_m", True)])
def test_non_finite_or_boolean_safety_limits_are_refused(field, value):
    with pytest.raises(ValueError, match=field.split("_")[0] if field.startswith("workspace") else field):
        UR5AllegroConfig(**{field: value})


def test_an_ik_jump_is_capped_per_step(robot, monkeypatch, caplog):
    """Near a singularity the damped IK can answer a small end-effector step with a large joint
    jump: the joint targets move at most the per-step caps."""
    before = robot._q_target.copy()
    jump = before + np.r_[np.full(6, 2.0), np.full(16, -1.0)]
    monkeypatch.setattr(robot.kinematics, "solve", lambda q, *a: jump)
    with caplog.at_level(logging.WARNING):
        robot.send_action(dict.fromkeys(ACTION_KEYS, 0.0))
    step = robot._q_target - before
    np.testing.assert_allclose(step[:6], robot.config.max_arm_joint_step_rad)
    np.testing.assert_allclose(step[6:], -robot.config.max_hand_joint_step_rad)
    assert "per-step cap" in caplog.text
