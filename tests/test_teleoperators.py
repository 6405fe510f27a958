"""The plugin's teleoperators under LeRobot's own recorder: `lerobot-record` with the
scripted expert (a subprocess, so the CLI's plugin discovery finds `--teleop.type`) and
with the replay of that recording (in process), each read back as a LeRobot dataset."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from lerobot.configs.dataset import DatasetRecordConfig
from lerobot.datasets import LeRobotDataset
from lerobot.scripts.lerobot_record import RecordConfig, record
from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv
from lerobot_dexskills.envs.tasks import make_task
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, OBSERVATION_KEYS, UR5AllegroConfig
from lerobot_dexskills.teleoperators.dexskills_expert.dexskills_expert import DexSkillsExpert
from lerobot_dexskills.teleoperators.dexskills_replay import DexSkillsReplayConfig
from lerobot_dexskills.teleoperators.dexskills_replay.dexskills_replay import DexSkillsReplay

FPS = 20  # the robot's control rate: one send_action advances the simulator 1/20 s
REACH_STEPS = make_task("reach").episode_length


def load(root: Path) -> LeRobotDataset:
    return LeRobotDataset("local/loaded", root=root)


def actions(dataset: LeRobotDataset) -> np.ndarray:
    return np.asarray(dataset.hf_dataset.with_format("numpy")["action"], dtype=float)


def dataset_config(root: Path, episodes: int, seconds: float) -> DatasetRecordConfig:
    return DatasetRecordConfig(repo_id="local/teleop_test", single_task="reach", root=root, fps=FPS,
                               num_episodes=episodes, episode_time_s=seconds, reset_time_s=0, video=False,
                               push_to_hub=False, no_stamp=True)  # fmt: skip


@pytest.fixture(scope="module")
def expert_recording(tmp_path_factory) -> Path:
    """`lerobot-record` with the reach expert on the sim backend: 2 episodes of one attempt each."""
    tmp = tmp_path_factory.mktemp("expert")
    cmd = [str(Path(sys.executable).parent / "lerobot-record"), "--robot.type=ur5_allegro", "--robot.backend=sim",
           "--robot.id=t", f"--robot.calibration_dir={tmp / 'cal'}", "--teleop.type=dexskills_expert",
           "--teleop.task=reach", "--teleop.seed=3", f"--teleop.calibration_dir={tmp / 'cal'}",
           "--dataset.repo_id=local/expert", f"--dataset.root={tmp / 'ds'}", "--dataset.single_task=reach",
           f"--dataset.fps={FPS}", "--dataset.num_episodes=2", f"--dataset.episode_time_s={REACH_STEPS / FPS}",
           "--dataset.reset_time_s=0", "--dataset.video=false", "--dataset.push_to_hub=false", "--play_sounds=false"]  # fmt: skip
    env = os.environ | {"OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "attempt 1 of reach from reset(seed=3)" in run.stderr and "attempt 2 of reach" in run.stderr
    return tmp / "ds"


def test_lerobot_record_with_the_expert(expert_recording):
    dataset = load(expert_recording)
    assert dataset.meta.total_episodes == 2 and dataset.fps == FPS and dataset.meta.robot_type == "ur5_allegro"
    assert dataset.meta.features["action"]["names"] == ACTION_KEYS
    assert dataset.meta.features["observation.state"]["names"] == OBSERVATION_KEYS  # the robot's raw signals
    for e in range(2):  # a real-time loop on a shared machine may drop frames, never add them
        assert 3 <= dataset.meta.episodes[e]["length"] <= REACH_STEPS + 1
    act, state = actions(dataset), np.asarray(dataset.hf_dataset.with_format("numpy")["observation.state"])
    assert np.all(act[0] == 0)  # the step that reset the scene
    z = OBSERVATION_KEYS.index("ee.pos.z")
    first = dataset.meta.episodes[0]["length"]
    # The reach expert moves the flange down towards the pre-grasp pose, within the robot's step cap.
    assert np.abs(act).max() <= UR5AllegroConfig().max_ee_step_m + 1e-9 and act[1:first, 2].min() < -1e-3
    assert state[first - 1, z] < state[1, z] - 0.01


def test_lerobot_record_replays_the_expert_on_the_sim(expert_recording, tmp_path):
    source = actions(load(expert_recording))
    cfg = RecordConfig(robot=UR5AllegroConfig(id="t", backend="sim", calibration_dir=tmp_path / "cal"),
                       teleop=DexSkillsReplayConfig(dataset_root=expert_recording, calibration_dir=tmp_path / "cal"),
                       dataset=dataset_config(tmp_path / "ds", 1, 2 * REACH_STEPS / FPS), play_sounds=False)  # fmt: skip
    record(cfg)
    replayed = actions(load(tmp_path / "ds"))
    n = min(len(source), len(replayed))
    assert n >= 6
    np.testing.assert_allclose(replayed[:n], source[:n], atol=1e-6)  # float32 in the dataset
    assert np.all(replayed[len(source):] == 0)  # after the last frame it holds still


def test_replay_refuses_other_actions_and_missing_episodes(expert_recording, tmp_path):
    other = LeRobotDataset.create("local/other", FPS, root=tmp_path / "other", use_videos=False,
                                  features={"action": {"dtype": "float32", "shape": (2,), "names": ["a", "b"]}})  # fmt: skip
    other.add_frame({"action": np.zeros(2, dtype=np.float32), "task": "x"})
    other.save_episode()
    other.finalize()
    with pytest.raises(ValueError, match="not the ur5_allegro action"):
        DexSkillsReplay(DexSkillsReplayConfig(dataset_root=tmp_path / "other", calibration_dir=tmp_path)).connect()
    with pytest.raises(ValueError, match="needs --teleop.dataset_root"):
        DexSkillsReplayConfig()
    replay = DexSkillsReplay(DexSkillsReplayConfig(dataset_root=expert_recording, episodes=[1, 0], calibration_dir=tmp_path))
    replay.connect()
    lengths = [load(expert_recording).meta.episodes[e]["length"] for e in (1, 0)]
    assert len(replay.actions) == sum(lengths) and np.all(replay.actions[lengths[0]] == 0)  # episode 0 starts after 1


def test_expert_needs_the_sim_robot_and_a_known_task(tmp_path):
    assert TeleoperatorConfig.get_choice_class("dexskills_expert").__name__ == "DexSkillsExpertConfig"
    with pytest.raises(ValueError, match="unknown dexskills_sim task"):
        TeleoperatorConfig.get_choice_class("dexskills_expert")(task="juggle")
    expert = DexSkillsExpert(TeleoperatorConfig.get_choice_class("dexskills_expert")(calibration_dir=tmp_path))
    expert.connect()
    env = DexSkillsSimEnv("reach", render_mode=None)  # its own robot is private: the expert never drives it
    with pytest.raises(RuntimeError, match="exactly one connected ur5_allegro with the sim backend.*found 0"):
        expert.get_action()
    env.close()
    expert.disconnect()
