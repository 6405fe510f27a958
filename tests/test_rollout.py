"""`dexskills rollout` on the sim backend: a policy trained by LeRobot's loop (tiny budget) acts
on the simulated robot in a task's scene, through the policy's own processors and the robot's
safety limits; a bank that reads the object pose is refused where no pose is measured."""

from pathlib import Path

import numpy as np
import pytest

from lerobot_dexskills.cli import main
from lerobot_dexskills.policies.dexskills.configuration_dexskills import HAPTIC_FEATURES, STATE
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, UR5Allegro, UR5AllegroConfig
from lerobot_dexskills.rollout import rollout
from tests.sim_dataset import make_sim_dataset
from tests.test_policy_sim import STEPS, TINY, checkpoint, flags, train_in_process

NO_POSE = f"--policy.skill_bank_keys=[{STATE},{HAPTIC_FEATURES}]"


def train_tiny(tmp: Path, *extra: str, action_dim: int = 18) -> Path:
    """A tiny checkpoint of the real training loop on a simulated reach/grasp dataset."""
    make_sim_dataset(tmp / "skills", action_dim=action_dim)
    with pytest.MonkeyPatch.context() as mp:
        train_in_process(["--policy.type=dexskills", *flags(tmp / "skills", tmp / "run", STEPS, *TINY, *extra)], mp)
    return checkpoint(tmp / "run", STEPS)


@pytest.fixture(scope="module")
def with_pose(tmp_path_factory) -> Path:
    return train_tiny(tmp_path_factory.mktemp("pose"))


def sim_robot(tmp_path: Path) -> UR5Allegro:
    return UR5Allegro(UR5AllegroConfig(backend="sim", id="t", calibration_dir=tmp_path / "cal"))


def test_the_policy_acts_in_a_simulated_scene(with_pose, tmp_path):
    robot = sim_robot(tmp_path)
    trace = rollout(robot, with_pose, steps=12, sim_task="reach", seed=3, progress=False)
    assert not robot.is_connected and len(trace) == 12
    assert trace[0].skill == "reach" and {s.skill for s in trace} <= {"reach"}  # the task's plan: reach alone
    action = np.array([s.action for s in trace])
    assert np.isfinite(action).all() and np.abs(action).sum() > 0
    ee = action[:, :3]
    assert np.linalg.norm(ee, axis=1).max() <= robot.config.max_ee_step_m + 1e-9  # through the robot's safety
    assert all(s.skills_done in (0, 1) for s in trace)


def test_a_bank_that_reads_the_pose_needs_a_scene(with_pose, tmp_path):
    robot = sim_robot(tmp_path)
    with pytest.raises(ValueError, match="observation.environment_state"):
        rollout(robot, with_pose, steps=2, plan="reach", progress=False)
    assert not robot.is_connected
    with pytest.raises(ValueError, match="unknown skill|not a skill|no skill"):
        rollout(robot, with_pose, steps=2, plan="reach,fly", sim_task="reach", progress=False)
    assert not robot.is_connected


def test_the_cli_writes_the_trace(with_pose, tmp_path, capsys):
    out = tmp_path / "trace.json"
    rc = main(["rollout", "--policy", str(with_pose), "--duration-s", "0.5", "--sim-task", "reach", "--seed", "1",
               "--robot.backend=sim", f"--robot.calibration_dir={tmp_path / 'cal'}", "--output", str(out)])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    import json

    trace = json.loads(out.read_text())
    assert len(trace) == 10 and len(trace[0]["action"]) == len(ACTION_KEYS)
    assert "skills executed: reach (10 steps)" in capsys.readouterr().out
    assert main(["rollout", "--policy", str(with_pose), "--duration-s", "0.5", "--teleop.type=dexskills_replay"]) == 2


def test_a_policy_with_another_action_size_is_refused(tmp_path):
    ckpt = train_tiny(tmp_path / "train", action_dim=9)  # the release's 9-d teleoperation command
    robot = sim_robot(tmp_path)
    with pytest.raises(ValueError, match="its action has 9 values; ur5_allegro takes 18"):
        rollout(robot, ckpt, steps=2, sim_task="reach", progress=False)
    assert not robot.is_connected
