"""The whole release, converted once per session (`converted` fixture), read back with LeRobot."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from lerobot.datasets import LeRobotDataset

from conversions.release import load_ground_truth, load_primitive_samples, load_samples
from lerobot_dexskills.features import canonical_fingertip_quaternions
from lerobot_dexskills.layout import ACTION_NAMES, FEATURE_DIM, FEATURE_NAMES, STATE_NAMES
from lerobot_dexskills.skills import SKILLS, from_release_name, skill

EXPECTED_DEMOS = {s.name: 10 for s in SKILLS} | {
    "reach": 20, "pre_touch": 20, "touch": 20, "wipe_back": 20, "grasp": 20, "lift_with_grasp": 40, "wipe_forth": 9, "pre_grasp": 19,
}


def _frames(root: Path) -> pd.DataFrame:
    return pd.concat([pd.read_parquet(p) for p in sorted((root / "data").glob("*/*.parquet"))], ignore_index=True)


def test_counts_of_the_rebuild(converted):
    rep = converted.primitives
    assert dict(rep.demonstrations) == EXPECTED_DEMOS
    assert rep.windows == 17882 and rep.chains == 600
    assert rep.exact_duplicates + rep.state_duplicates == 562
    assert dict(rep.isolated_windows) == {"lift_with_grasp": 24}
    assert not rep.unpaired_chains
    # the two PreGrasp demonstrations that share states: one copy of each window exists only
    # from some point on, so each of its two chains holds one splice of another demonstration's features
    assert rep.feature_breaks == 2
    assert rep.max_pair_cost < 1.0
    assert "288 demonstrations" in converted.summary()


def test_rebuilt_episodes_reproduce_every_kept_window(converted, release):
    """Re-window the stored episodes and compare with the released samples (float32)."""
    samples = load_primitive_samples(release)
    df = _frames(converted.output / "primitives")
    state = np.stack(df["observation.state"].to_numpy())
    feats = np.stack(df["observation.haptic_features"].to_numpy())
    action = np.stack(df["action"].to_numpy())
    sample = df["release.sample_index"].to_numpy()
    rows = np.flatnonzero(sample >= 0)
    assert len(rows) == 17882 - 562 - 24
    assert (df["episode_index"].to_numpy()[rows - 4] == df["episode_index"].to_numpy()[rows]).all()
    assert (df["episode_index"].to_numpy()[rows + 2] == df["episode_index"].to_numpy()[rows]).all()

    def window(x, r):
        return np.concatenate([x[r], x[r - 2], x[r - 4]], axis=1)

    src = sample[rows]
    f32 = np.float32
    np.testing.assert_array_equal(window(state, rows), samples.state_input[src].astype(f32))
    np.testing.assert_array_equal(window(state, rows + 2), samples.state_output[src].astype(f32))
    # features too (with canonical fingertip quaternions), but for the windows whose older
    # frames cross a splice (2 per break)
    def canonical(windows):
        frames = canonical_fingertip_quaternions(windows.reshape(len(windows), 3, FEATURE_DIM))
        return frames.reshape(len(windows), -1).astype(f32)

    off_in = np.abs(window(feats, rows) - canonical(samples.feature_input[src])).max(axis=1) > 1e-6
    off_out = np.abs(window(feats, rows + 2) - canonical(samples.feature_output[src])).max(axis=1) > 1e-6
    assert off_in.sum() == off_out.sum() == 2 * converted.primitives.feature_breaks
    assert set(df["skill.index"].to_numpy()[rows[off_in]]) == {skill("pre_grasp").index}
    np.testing.assert_array_equal(action[rows], samples.action[src].astype(f32))
    labels = [from_release_name(samples.labels[i]).index for i in src]
    np.testing.assert_array_equal(df["skill.index"].to_numpy()[rows], labels)


def test_every_dimension_is_named_and_loads_offline(converted):
    for name in ("primitives", "long_horizon"):
        ds = LeRobotDataset(f"local/dexskills_{name}", root=converted.output / name)
        feats = ds.meta.features
        assert feats["observation.state"]["names"] == STATE_NAMES and len(STATE_NAMES) == 27
        assert feats["observation.haptic_features"]["names"] == FEATURE_NAMES and len(FEATURE_NAMES) == 83
        assert feats["action"]["names"] == ACTION_NAMES
        assert ds.meta.fps == 20 and ds.meta.info.codebase_version == "v3.0"
        item = ds[0]
        assert item["observation.state"].shape == (27,) and item["skill.index"].dtype.is_floating_point is False


def test_primitive_task_strings_are_skill_names_and_subtasks_annotated(converted):
    ds = LeRobotDataset("local/dexskills_primitives", root=converted.output / "primitives")
    assert set(ds.meta.tasks.index) == {s.name for s in SKILLS}
    eps = pd.concat([pd.read_parquet(p) for p in (converted.output / "primitives" / "meta" / "episodes").glob("*/*.parquet")])
    first = eps.sort_values("episode_index").iloc[0]
    assert list(first["subtask_names"]) == ["reach"] and list(first["sparse_subtask_names"]) == ["reach"]
    assert first["subtask_end_frames"][0] == first["length"]


def test_delta_timestamps_reproduce_released_windows(converted, release):
    samples = load_primitive_samples(release)
    ds = LeRobotDataset("local/dexskills_primitives", root=converted.output / "primitives",
                        delta_timestamps={"observation.state": [-0.2, -0.1, 0.0], "observation.haptic_features": [-0.2, -0.1, 0.0]})
    sample_index = np.asarray(ds.hf_dataset["release.sample_index"]).reshape(-1)
    for row in np.flatnonzero(sample_index >= 0)[::997]:
        item = ds[int(row)]
        src = sample_index[row]
        window = item["observation.state"].numpy()[::-1].reshape(-1)  # newest first, as released
        np.testing.assert_array_equal(window, samples.state_input[src].astype(np.float32))
        assert not item["observation.state_is_pad"].any()


def test_long_horizon_frames_labels_and_tasks(converted, release):
    gt = load_ground_truth(release)
    root = converted.output / "long_horizon"
    ds = LeRobotDataset("local/dexskills_long_horizon", root=root, delta_timestamps={"observation.state": [-0.2, -0.1, 0.0]})
    df = _frames(root)
    keys = list(converted.recordings)
    assert keys == sorted(keys, key=lambda k: int(k.split("_")[1]))
    assert {converted.recordings[k]["task"] for k in ("LH_1", "LH_4", "LH_20")} == {"A", "D", "T"}
    for ep, key in enumerate(keys):
        rec = load_samples(release / "LH_dataset" / f"data_{key.split('_')[1]}.pt", check_labels=False)
        frames = df[df["episode_index"] == ep]
        assert len(frames) == len(rec)
        np.testing.assert_array_equal(np.stack(frames["observation.state"].to_numpy()), rec.state_input[:, :27].astype(np.float32))
        expected = np.full(len(rec), -1)
        for iv in gt[key]:
            expected[int(iv.start_time * 20) : int(iv.end_time * 20)] = iv.skill.index
        np.testing.assert_array_equal(frames["skill.index"].to_numpy(), expected)
        task = ds.meta.tasks.index[frames["task_index"].iloc[0]]
        assert task.startswith(f"{key}: task {converted.recordings[key]['task']} ")
        row = int(frames["index"].iloc[10])
        np.testing.assert_array_equal(ds[row]["observation.state"].numpy()[::-1].reshape(-1), rec.state_input[10].astype(np.float32))
    assert converted.missing_recordings == []
    eps = pd.concat([pd.read_parquet(p) for p in (root / "meta" / "episodes").glob("*/*.parquet")]).sort_values("episode_index")
    assert [list(n) for n in eps["subtask_names"].iloc[:1]] == [[iv.skill.name for iv in gt["LH_1"]]]


def test_cards_carry_provenance_skills_layout_and_counts(converted):
    card = (converted.output / "primitives" / "README.md").read_text()
    assert "288" in card and "Wipe Forth" in card and "observation.haptic_features" in card and "github.com/ARQ-CRISP" in card
    card = (converted.output / "long_horizon" / "README.md").read_text()
    assert "| LH_1 | A |" in card and "LH_20" in card
    report = json.loads((converted.output / "primitives" / "meta" / "dexskills_conversion.json").read_text())
    assert report["primitives"]["isolated_windows"] == {"lift_with_grasp": 24}


@pytest.mark.parametrize("name", ["primitives", "long_horizon"])
def test_lerobot_dataset_viz_opens_both_datasets(converted, name, tmp_path):
    cmd = [str(Path(sys.executable).with_name("lerobot-dataset-viz")), "--repo-id", f"local/dexskills_{name}", "--root",
           str(converted.output / name), "--episode-index", "0", "--save", "1", "--output-dir", str(tmp_path), "--num-workers", "0"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    rrd = list(tmp_path.glob("*.rrd"))
    assert rrd and rrd[0].stat().st_size > 10_000
