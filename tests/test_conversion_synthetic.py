"""End-to-end conversion of a small synthetic release: any subset of recordings, missing files."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
from lerobot.datasets import LeRobotDataset

from conversions.convert import convert
from lerobot_dexskills.cli import main
from tests.release_factory import make_release


def test_synthetic_release_round_trip(tmp_path):
    raw = make_release(tmp_path / "raw", recordings={2: 45, 30: 50})
    gt = json.loads((raw / "json_file" / "LH_final.json").read_text())
    gt["LH_7"] = gt["LH_2"]  # ground truth whose recording file is missing
    del gt["LH_30"]  # a recording without ground truth
    (raw / "json_file" / "LH_final.json").write_text(json.dumps(gt))

    result = convert(raw, tmp_path / "out")
    assert dict(result.primitives.demonstrations) == {"reach": 2, "grasp": 2}
    assert result.primitives.max_pair_cost < 0.5
    assert result.missing_recordings == ["LH_7"]
    assert list(result.recordings) == ["LH_2", "LH_30"]
    assert result.recordings["LH_30"]["labelled_frames"] == 0
    assert "skipped" in result.summary() and "LH_7" in result.summary()

    prim = LeRobotDataset("local/dexskills_primitives", root=tmp_path / "out" / "primitives")
    assert prim.meta.total_episodes == 4 and prim.meta.total_frames == 4 * 40
    lh = LeRobotDataset("local/dexskills_long_horizon", root=tmp_path / "out" / "long_horizon")
    labels = np.asarray(lh.hf_dataset["skill.index"]).reshape(-1)
    episode = np.asarray(lh.hf_dataset["episode_index"]).reshape(-1)
    assert (labels[episode == 1] == -1).all()
    assert labels[episode == 0][0] == -1 and labels[episode == 0][2] == 0  # [0.1 s, ...) starts at frame 2
    assert "unknown task" in lh.meta.tasks.index[1] and lh.meta.tasks.index[0].startswith("LH_2: task B")


def test_cli_help_and_offline_push(tmp_path):
    exe = [sys.executable, "-m", "lerobot_dexskills.cli"]
    for sub in ("convert", "push", "pull"):
        help_text = subprocess.run([*exe, sub, "--help"], capture_output=True, text=True, check=True).stdout
        assert "--" in help_text and "usage: dexskills " + sub in help_text
    raw = make_release(tmp_path / "raw")
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    run = subprocess.run([*exe, "convert", "--raw-dir", str(raw), "--output", str(tmp_path / "out"), "--push-to-hub", "someone/dexskills"],
                         capture_output=True, text=True, env=env)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert "could not push" in run.stderr and "HF_HUB_OFFLINE" in run.stderr and "local dataset is intact" in run.stderr
    ds = LeRobotDataset("someone/dexskills_primitives", root=tmp_path / "out" / "primitives")
    assert ds.meta.total_episodes == 4

    assert main(["pull", "--repo-id", "someone/elsewhere", "--root", str(tmp_path / "pulled")]) == 2
