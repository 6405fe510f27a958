"""`dexskills rollout` on the faked rig: a bank trained without the object pose acts through the
hardware backend in real time and leaves the arm stopped and the torque off; one that reads the
pose is refused before the rig moves."""

import numpy as np
import pytest

from lerobot_dexskills.rollout import rollout
from tests.hardware.test_robot_on_fakes import assert_safe
from tests.test_rollout import NO_POSE, train_tiny


def test_a_pose_free_bank_acts_on_the_rig(tmp_path, rig_robot):
    ckpt = train_tiny(tmp_path / "train", NO_POSE)
    robot, rig = rig_robot
    trace = rollout(robot, ckpt, steps=10, plan="reach,grasp", progress=False)
    assert len(trace) == 10 and trace[0].skill == "reach" and all(s.skills_done is None for s in trace)
    assert np.isfinite([s.action for s in trace]).all()
    assert rig.control.names().count("servoJ") > 10  # the servo thread streamed the targets
    assert not robot.is_connected
    assert_safe(rig)


def test_a_bank_that_reads_the_pose_is_refused_on_the_rig(tmp_path, rig_robot):
    ckpt = train_tiny(tmp_path / "train")
    robot, rig = rig_robot
    with pytest.raises(ValueError, match="does not measure"):
        rollout(robot, ckpt, steps=2, plan="reach", progress=False)
    assert not robot.is_connected and rig.control is None  # the arm's control interface was never opened
