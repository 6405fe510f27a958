"""`lerobot-record` (LeRobot's `record()`, in process) replaying a dataset's actions with
`dexskills_replay` on `ur5_allegro` with `backend=hardware`, driving the faked rig."""

import numpy as np
from lerobot.configs.dataset import DatasetRecordConfig
from lerobot.datasets import LeRobotDataset
from lerobot.scripts import lerobot_record
from lerobot.utils.feature_utils import hw_to_dataset_features

from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, OBSERVATION_KEYS
from lerobot_dexskills.teleoperators.dexskills_replay import DexSkillsReplayConfig
from tests.hardware.conftest import make_rig_robot


def test_lerobot_record_replays_on_the_rig(tmp_path, hand_limits, monkeypatch):
    source = LeRobotDataset.create("local/src", 20, root=tmp_path / "src", use_videos=False,
                                   features=hw_to_dataset_features(dict.fromkeys(ACTION_KEYS, float), "action"))  # fmt: skip
    up = np.zeros(len(ACTION_KEYS), dtype=np.float32)
    up[ACTION_KEYS.index("ee.delta.z")] = 0.004
    for _ in range(8):
        source.add_frame({"action": up, "task": "up"})
    source.save_episode()
    source.finalize()
    robot, rig = make_rig_robot(tmp_path / "cal", hand_limits)
    monkeypatch.setattr(lerobot_record, "make_robot_from_config", lambda cfg: robot)  # the rig's robot, not a new one
    try:
        cfg = lerobot_record.RecordConfig(
            robot=robot.config, play_sounds=False,
            teleop=DexSkillsReplayConfig(dataset_root=tmp_path / "src", calibration_dir=tmp_path / "cal"),
            dataset=DatasetRecordConfig(repo_id="local/rig_replay", single_task="up", root=tmp_path / "ds", fps=20,
                                        num_episodes=1, episode_time_s=0.6, reset_time_s=0, video=False,
                                        push_to_hub=False, no_stamp=True),
        )  # fmt: skip
        lerobot_record.record(cfg)
    finally:
        if robot.is_connected:
            robot.disconnect()
        rig.close()
    assert "servoStop" in rig.control.names()  # record() disconnected the robot: the arm stream ended
    dataset = LeRobotDataset("local/rig_replay", root=tmp_path / "ds")
    act = np.asarray(dataset.hf_dataset.with_format("numpy")["action"])
    state = np.asarray(dataset.hf_dataset.with_format("numpy")["observation.state"])
    assert dataset.meta.total_episodes == 1 and dataset.meta.robot_type == "ur5_allegro" and 4 <= len(act) <= 13
    n = min(8, len(act))
    np.testing.assert_allclose(act[:n], np.tile(up, (n, 1)))
    assert np.all(act[8:] == 0)
    z = OBSERVATION_KEYS.index("ee.pos.z")
    assert state[-1, z] > state[0, z] + 0.01  # the faked arm rose
