"""`dexskills record --teleop.type=...` on the sim backend: a replayed dataset as the
teleoperator, recorded in the release layout with the robot's sent action, haptic feedback to
a teleoperator that asks for it, and the bad inputs of the command."""

from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset
from lerobot.utils.feature_utils import hw_to_dataset_features

from lerobot_dexskills.cli import main
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, UR5Allegro, UR5AllegroConfig
from lerobot_dexskills.skills import skill
from lerobot_dexskills.teleop_recording import record_teleop
from lerobot_dexskills.teleoperators.dexskills_replay import DexSkillsReplayConfig
from lerobot_dexskills.teleoperators.dexskills_replay.dexskills_replay import DexSkillsReplay

FORCE_KEYS = [f"finger{i}.force.{a}" for i in range(4) for a in "xyz"]
UP = np.zeros(len(ACTION_KEYS), dtype=np.float32)
UP[ACTION_KEYS.index("ee.delta.z")] = 0.004


class FeedbackReplay(DexSkillsReplay):
    """The replay, with a feedback channel for the fingertip forces (as the Virtuose glove has)."""

    def __init__(self, config):
        super().__init__(config)
        self.feedback: list[dict] = []

    @property
    def feedback_features(self) -> dict[str, type]:
        return dict.fromkeys(FORCE_KEYS, float)

    def send_feedback(self, feedback: dict) -> None:
        self.feedback.append(feedback)


def source_dataset(root: Path, frames: int = 16, sideways_first: bool = True) -> Path:
    """A dataset of ur5_allegro actions: up 4 mm a step, its first frame (`sideways_first`) 0.5 m
    sideways (over the robot's 2 cm cap)."""
    ds = LeRobotDataset.create("local/src", 20, root=root, use_videos=False,
                               features=hw_to_dataset_features(dict.fromkeys(ACTION_KEYS, float), "action"))  # fmt: skip
    for i in range(frames):
        action = UP.copy()
        if i == 0 and sideways_first:
            action[ACTION_KEYS.index("ee.delta.x")] = 0.5
        ds.add_frame({"action": action, "task": "up"})
    ds.save_episode()
    ds.finalize()
    return root


def sim_robot(tmp_path: Path) -> UR5Allegro:
    return UR5Allegro(UR5AllegroConfig(backend="sim", id="t", calibration_dir=tmp_path / "cal"))


def test_teleop_recording_in_the_release_layout_with_feedback(tmp_path):
    src = source_dataset(tmp_path / "src")
    robot, teleop = sim_robot(tmp_path), FeedbackReplay(DexSkillsReplayConfig(dataset_root=src))
    observed = []
    get_observation = robot.get_observation
    robot.get_observation = lambda: observed.append(get_observation()) or observed[-1]
    result = record_teleop(robot, teleop, tmp_path / "out", episodes=2, episode_time_s=0.4, task="lift it",
                           skill="reach", inputs=[src], progress=False)  # fmt: skip
    assert not robot.is_connected and not teleop.is_connected
    assert result.frames == 16 and not result.interrupted
    ds = LeRobotDataset("local/out", root=tmp_path / "out")
    cols = ds.hf_dataset.with_format("numpy")
    assert ds.meta.total_episodes == 2 and ds.meta.total_frames == 16 and ds.meta.robot_type == "ur5_allegro"
    assert ds[0]["observation.state"].shape == (27,) and ds[0]["observation.haptic_features"].shape == (83,)
    action = np.asarray(cols["action"])
    # what the robot sent: the 0.5 m step capped to the robot's 2 cm, the rest as replayed
    step = action[0, [ACTION_KEYS.index("ee.delta.x"), ACTION_KEYS.index("ee.delta.z")]]
    assert np.linalg.norm(step) == pytest.approx(robot.config.max_ee_step_m, rel=1e-4) and step[0] < 0.5
    np.testing.assert_allclose(action[1:16], np.tile(UP, (15, 1)), atol=1e-6)
    assert set(np.asarray(cols["skill.index"]).ravel()) == {skill("reach").index}
    assert ds[0]["task"] == ds[15]["task"] == "lift it"
    z = np.asarray(cols["observation.state"])[:, ds.meta.features["observation.state"]["names"].index("ee_pos_z")]
    assert z[7] > z[1] + 0.01  # the hand rose within the first episode
    # one feedback per frame, the forces of that frame's observation
    assert len(teleop.feedback) == 16 and len(observed) == 16
    for fb, obs in zip(teleop.feedback, observed, strict=True):
        assert fb == {k: obs[k] for k in FORCE_KEYS}
    assert "teleoperated episodes" in (tmp_path / "out" / "README.md").read_text()


def test_the_cli_records_from_a_teleoperator_and_refuses_bad_input(tmp_path, capsys):
    src = source_dataset(tmp_path / "src", frames=6)
    devices = ["--teleop.type=dexskills_replay", f"--teleop.dataset_root={src}", "--robot.type=ur5_allegro",
               "--robot.backend=sim", f"--robot.calibration_dir={tmp_path / 'cal'}"]  # fmt: skip
    rc = main(["record", *devices, "--single-task", "up", "--episodes", "1", "--episode-time-s", "0.3",
               "--output", str(tmp_path / "out")])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    assert LeRobotDataset("local/out", root=tmp_path / "out").meta.total_frames == 6
    capsys.readouterr()
    # the output inside the replayed dataset: refused before anything runs, the source untouched
    before = sorted(p.relative_to(src) for p in src.rglob("*"))
    assert main(["record", *devices, "--single-task", "up", "--episodes", "1", "--episode-time-s", "0.3",
                 "--output", str(src / "inside")]) == 2  # fmt: skip
    assert "overlap" in capsys.readouterr().err.lower()
    assert sorted(p.relative_to(src) for p in src.rglob("*")) == before
    assert main(["record", *devices, "--episodes", "1", "--episode-time-s", "0.3", "--output", str(tmp_path / "o2")]) == 2
    assert "--single-task" in capsys.readouterr().err
    assert main(["record", *devices, "--tasks", "reach", "--single-task", "up", "--episodes", "1",
                 "--episode-time-s", "0.3", "--output", str(tmp_path / "o3")]) == 2  # fmt: skip
    assert "not --tasks" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse: --teleop.* only belongs to record
        main(["segment", "--policy", "p", "--dataset", "d", "--output", "o", "--teleop.type=dexskills_replay"])
    assert not (tmp_path / "o2").exists() and not (tmp_path / "o3").exists()


def test_feedback_the_robot_cannot_give_is_refused(tmp_path):
    class WantsTorque(FeedbackReplay):
        @property
        def feedback_features(self) -> dict[str, type]:
            return {"finger0.torque": float}

    src = source_dataset(tmp_path / "src", frames=2)
    robot = sim_robot(tmp_path)
    with pytest.raises(Exception, match="finger0.torque"):
        record_teleop(robot, WantsTorque(DexSkillsReplayConfig(dataset_root=src)), tmp_path / "out", episodes=1,
                      episode_time_s=0.1, task="t", progress=False)  # fmt: skip
    assert not robot.is_connected and not (tmp_path / "out").exists()
