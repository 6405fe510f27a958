"""`dexskills record --teleop.*` (`record_teleop`) on the faked rig: a protective stop in the
second episode ends the recording with one clear error, a stopped arm, the hand's torque off,
and the first episode published intact, in the release layout that a policy trained in the
simulator segments."""

import time

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from lerobot_dexskills.recording import RecordingInterrupted
from lerobot_dexskills.robots.ur5_allegro.hardware.errors import HardwareFault
from lerobot_dexskills.segmentation import segment_dataset
from lerobot_dexskills.teleop_recording import record_teleop
from lerobot_dexskills.teleoperators.dexskills_replay import DexSkillsReplayConfig
from lerobot_dexskills.teleoperators.dexskills_replay.dexskills_replay import DexSkillsReplay
from tests.hardware.test_robot_on_fakes import assert_safe
from tests.test_rollout import train_tiny
from tests.test_teleop_recording import source_dataset


def test_a_protective_stop_keeps_the_completed_episodes(tmp_path, rig_robot):
    src = source_dataset(tmp_path / "src", frames=20, sideways_first=False)
    robot, rig = rig_robot

    class StopsTheArm(DexSkillsReplay):
        def get_action(self):
            if self.cursor == 14:  # the second episode's fifth step: the arm hits something
                rig.ur.send("protective_stop")
                time.sleep(0.05)
            return super().get_action()

    with pytest.raises(RecordingInterrupted, match="protective stop") as error:
        record_teleop(robot, StopsTheArm(DexSkillsReplayConfig(dataset_root=src)), tmp_path / "out", episodes=3,
                      episode_time_s=0.5, task="up", progress=False)  # fmt: skip
    assert isinstance(error.value.__cause__, HardwareFault) and "ur-recover" in str(error.value)
    assert "holds the 1 episodes" in str(error.value)
    assert not robot.is_connected
    assert_safe(rig)
    ds = LeRobotDataset("local/out", root=tmp_path / "out")
    assert ds.meta.total_episodes == 1 and ds.meta.total_frames == 10
    z = np.asarray(ds.hf_dataset.with_format("numpy")["observation.state"])[:, 26]
    assert z[-1] > z[0] + 0.01  # the faked arm rose during the kept episode
    assert "Interrupted" in (tmp_path / "out" / "README.md").read_text()
    # A policy trained in the simulator (its bank reads the object pose, which the rig does not
    # record) segments the rig's recording: the segmenter reads the state and haptic features only.
    ckpt = train_tiny(tmp_path / "train")
    assert "observation.environment_state" not in ds.meta.features
    (pred,) = segment_dataset(ckpt, tmp_path / "out")
    assert len(pred.skill_pred) == 10 and ((0 <= pred.skill_pred) & (pred.skill_pred < 20)).all()
    assert np.isfinite(pred.probs).all() and np.allclose(pred.probs.sum(-1), 1, atol=1e-5)
