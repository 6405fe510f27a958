"""`dexskills record`: real simulator, real LeRobot datasets written and read back, short episodes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from lerobot_dexskills import recording
from lerobot_dexskills.cli import main
from lerobot_dexskills.layout import FEAT_EE_VEL, FEATURE_LAYOUT_VERSION
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS
from lerobot_dexskills.skills import skill


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """reach and grasp, 2 attempts each, through the CLI."""
    tmp = tmp_path_factory.mktemp("rec")
    rc = main(["record", "--tasks", "reach,grasp", "--episodes", "2", "--seed", "100", "--output", str(tmp / "out"),
               "--summary", str(tmp / "summary.json"), "--held-out-seeds", "0:100"])
    assert rc == 0
    return tmp


def test_dataset_frames_and_summary(recorded):
    summary = json.loads((recorded / "summary.json").read_text())
    assert summary == {"tasks": {"reach": {"attempts": 2, "successes": 2}, "grasp": {"attempts": 2, "successes": 2}}}
    ds = LeRobotDataset("local/dexskills_sim", root=recorded / "out")
    assert ds.meta.total_episodes == 4 and ds.meta.robot_type == "ur5_allegro"
    f = ds.meta.features
    assert f["action"]["names"] == ACTION_KEYS and f["observation.environment_state"]["shape"] == (14,)
    assert f["observation.haptic_features"]["feature_layout_version"] == FEATURE_LAYOUT_VERSION
    item = ds[0]
    assert item["observation.state"].shape == (27,) and item["observation.haptic_features"].shape == (83,)
    assert item["task"] == "reach" and int(item["skill.index"]) == skill("reach").index
    last = ds[ds.meta.episodes["dataset_to_index"][0] - 1]
    assert float(last["observation.skills_done"]) == 0  # frame t holds the observation before action t
    grasp = [ds[i] for i in range(ds.meta.episodes["dataset_from_index"][2], ds.meta.episodes["dataset_to_index"][2])]
    assert {g["task"] for g in grasp} == {"grasp"}
    actions = np.stack([g["action"].numpy() for g in grasp])
    assert np.abs(actions[:, :3]).max() <= 0.02 + 1e-6  # as sent: within the robot's cap
    card = (recorded / "out" / "README.md").read_text()
    assert "dexskills record" in card and "| `grasp` | 2 | 2 |" in card and "observation.environment_state" in card


def test_same_seed_same_demonstration(recorded, tmp_path):
    assert main(["record", "--tasks", "reach", "--episodes", "1", "--seed", "100", "--output", str(tmp_path / "again")]) == 0
    a = LeRobotDataset("local/dexskills_sim", root=recorded / "out")
    b = LeRobotDataset("local/dexskills_sim", root=tmp_path / "again")
    assert b.meta.total_frames == a.meta.episodes["length"][0]
    np.testing.assert_array_equal(b[3]["action"].numpy(), a[3]["action"].numpy())


def test_workers_record_the_same_dataset(recorded, tmp_path):
    """Two processes simulate the attempts, this one writes them: the dataset of one process."""
    assert main(["record", "--tasks", "reach,grasp", "--episodes", "2", "--seed", "100", "--output", str(tmp_path / "w2"),
                 "--workers", "2"]) == 0
    a = LeRobotDataset("local/dexskills_sim", root=recorded / "out")
    b = LeRobotDataset("local/dexskills_sim", root=tmp_path / "w2")
    assert b.meta.total_frames == a.meta.total_frames and list(b.meta.episodes["tasks"]) == list(a.meta.episodes["tasks"])
    for key in ("observation.state", "observation.haptic_features", "action", "skill.index", "observation.environment_state"):
        np.testing.assert_array_equal(np.stack(b.hf_dataset[key]), np.stack(a.hf_dataset[key]), err_msg=key)


def test_failed_attempts_are_counted_not_recorded(tmp_path, monkeypatch):
    real = recording.record_episode
    monkeypatch.setattr(recording, "record_episode", lambda env, task, seed, *a: None if seed == 1 else real(env, task, seed, *a))
    result = recording.record(["reach"], 3, 0, tmp_path / "out", progress=False)
    assert result.counts == {"reach": {"attempts": 3, "successes": 2}}
    assert LeRobotDataset("local/dexskills_sim", root=tmp_path / "out").meta.total_episodes == 2


@pytest.mark.parametrize("after", [0, 2])
def test_interrupt_keeps_completed_demonstrations_or_nothing(tmp_path, monkeypatch, capsys, after):
    """Ctrl-C during attempt `after`: the completed demonstrations are published, or nothing."""
    real, calls = recording.record_episode, []

    def interrupted(env, task, seed, *a):
        calls.append(seed)
        if len(calls) > after:
            raise KeyboardInterrupt
        return real(env, task, seed, *a)

    monkeypatch.setattr(recording, "record_episode", interrupted)
    out = tmp_path / "out"
    rc = main(["record", "--tasks", "reach", "--episodes", "5", "--seed", "0", "--output", str(out),
               "--summary", str(tmp_path / "s.json")])
    err = capsys.readouterr().err.strip().splitlines()[-1]  # after the progress bar
    assert rc == 130 and err.startswith("dexskills record: interrupted")
    if after == 0:
        assert "nothing was written" in err and not out.exists() and not (tmp_path / "s.json").exists()
        assert not list(tmp_path.glob(".out.*"))  # no staging left behind
    else:
        assert "holds the 2 demonstrations completed so far" in err
        assert LeRobotDataset("local/dexskills_sim", root=out).meta.total_episodes == 2
        assert json.loads((tmp_path / "s.json").read_text())["tasks"]["reach"] == {"attempts": 2, "successes": 2}
        assert "**Interrupted**" in (out / "README.md").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--tasks", "reach,juggle"], "unknown task(s) ['juggle']"),
        (["--tasks", "reach", "--held-out-seeds", "5:20"], "seeds 15:17 overlap the held-out seeds 5:20"),
        (["--tasks", "reach", "--held-out-seeds", "9:3"], "expected A < B"),
        (["--tasks", "reach", "--episodes", "0"], "--episodes must be >= 1"),
        (["--tasks", "reach", "--action-noise", "1.5"], "--action-noise is a fraction of the per-step caps in [0, 1), got 1.5"),
        (["--tasks", "reach", "--output", "EXISTING"], "exists"),
        (["--tasks", "reach", "--output", "INSIDE_PACKAGE"], "overlaps the input"),
    ],
)
def test_bad_input_is_one_line(tmp_path, capsys, args, message):
    import lerobot_dexskills

    base = {"--episodes": "2", "--seed": "10", "--output": str(tmp_path / "new")}
    args = [a.replace("EXISTING", str(tmp_path)).replace("INSIDE_PACKAGE", str(lerobot_dexskills.__path__[0] + "/out"))
            for a in args]
    for k, v in base.items():
        if k not in args:
            args += [k, v]
    if "5:20" in args:
        args[args.index("--seed") + 1] = "15"
    assert main(["record", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("dexskills record: error:") and message in err, err
    assert not (tmp_path / "new").exists()


def test_action_noise_spreads_the_start_and_labels_the_experts_own_action():
    """DART: the grasp's start (reach and pre_grasp run at reset) moves with the noise, the object's
    placement does not; each frame's action is the expert's own as the robot's safety would send it,
    while the robot executed it with the flange perturbed (the fingertips never are)."""
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

    env = DexSkillsSimEnv("grasp", render_mode=None, features_per_step=False)
    try:
        env.reset(seed=3)
        clean_flange, clean_object = env.flange_pos(), env.object_pose()
        env.reset(seed=3, options={"action_noise": 0.0})
        np.testing.assert_array_equal(env.flange_pos(), clean_flange)
        env.reset(seed=3, options={"action_noise": 0.05})
        assert 5e-4 < np.linalg.norm(env.flange_pos() - clean_flange) < 0.03
        np.testing.assert_allclose(env.object_pose(), clean_object, atol=1e-4)
        sent, step = [], env.step
        env.step = lambda a: (out := step(a), sent.append(out[4]["sent_action"]))[0]
        with recording.quiet_robot():
            frames = recording.record_episode(env, "grasp", 3, action_noise=0.05)
    finally:
        env.close()
    assert frames is not None  # the expert recovers
    labels, sent = np.stack([f["action"] for f in frames]), np.stack(sent)
    np.testing.assert_allclose(labels[:, 6:], sent[:, 6:], atol=1e-7)
    spread = (sent[:, :3] - labels[:, :3]).std()
    assert 0.5 * 0.05 * 0.02 < spread < 2 * 0.05 * 0.02, spread  # the noise: 5% of the 2 cm step cap
    with pytest.raises(ValueError, match="action_noise is a fraction"):
        DexSkillsSimEnv("reach", render_mode=None).reset(seed=0, options={"action_noise": -0.1})


def test_push_builds_the_recording_card_and_fails_cleanly_offline(recorded):
    from lerobot_dexskills.hub import HubError, push_dataset

    with pytest.raises(HubError, match="HF_HUB_OFFLINE"):
        push_dataset(recorded / "out", "someone/dexskills_sim")


def test_recorded_features_are_the_envs_per_step_features():
    """`record_episode` takes the haptic features of a whole episode at once from an env with
    `features_per_step=False`: the numbers the env gives per step, bit for bit, the first frames'
    velocities included (against the last samples of the experts run at reset)."""
    from lerobot_dexskills.envs.dexskills_sim_env import DexSkillsSimEnv

    deferred, online = (DexSkillsSimEnv("grasp", render_mode=None, features_per_step=flag) for flag in (False, True))
    try:
        with recording.quiet_robot():
            frames = recording.record_episode(deferred, "grasp", 4)
            obs, _ = online.reset(seed=4)
            expert, expected = online._task.expert(), []
            for _ in frames:
                expected.append(obs["haptic_features"])
                obs, *_ = online.step(expert.act(obs["agent_pos"], obs["environment_state"]))
        assert "haptic_features" not in deferred.reset(seed=4)[0]
        with pytest.raises(ValueError, match="features_per_step=False"):
            recording.record_episode(online, "grasp", 4)
    finally:
        deferred.close()
        online.close()
    np.testing.assert_array_equal(np.stack([f["observation.haptic_features"] for f in frames]), np.stack(expected))
    assert np.abs(expected[0][FEAT_EE_VEL]).max() > 0  # the first frame moves: its history is the reset's experts
