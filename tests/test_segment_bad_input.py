"""`segment` / `evaluate` on bad checkpoints and datasets: one clear line, exit 2, nothing written.

Runs on a synthetic release (no real data needed) with a policy trained for 2 steps by the
real `dexskills train` loop.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from safetensors.torch import load_file, save_file

from conversions.convert import convert
from lerobot_dexskills.cli import main
from tests.release_factory import make_release

TINY = ["--policy.encoder_dims=[32,32]", "--policy.latent_dim=16", "--policy.label_decoder_dims=[16]", "--policy.skill_bank_hidden_dims=[16]"]


@pytest.fixture(scope="module")
def setup(tmp_path_factory) -> tuple[Path, Path]:
    """(checkpoint, long-horizon dataset) from a synthetic release."""
    base = tmp_path_factory.mktemp("segbad")
    out = base / "converted"
    convert(make_release(base / "raw"), out)
    run = subprocess.run(
        [str(Path(sys.executable).parent / "dexskills"), "train", "--policy.type=dexskills", "--policy.device=cpu",
         "--policy.push_to_hub=false", "--dataset.repo_id=local/dexskills_primitives", f"--dataset.root={out / 'primitives'}",
         f"--output_dir={base / 'train'}", "--steps=2", "--batch_size=16", "--num_workers=0", "--save_freq=2",
         "--wandb.enable=false", *TINY],
        capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    return base / "train" / "checkpoints" / "last" / "pretrained_model", out / "long_horizon"


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _edit_json(path: Path, **changes) -> None:
    data = json.loads(path.read_text())
    data.update(changes)
    path.write_text(json.dumps(data))


def _break_checkpoint(ckpt: Path, case: str) -> str:
    """Apply one defect to a checkpoint copy; return text the error must contain."""
    weights = ckpt / "model.safetensors"
    if case == "truncated_weights":
        weights.write_bytes(weights.read_bytes()[:100])
        return "not a loadable dexskills policy"
    if case == "empty_weights":
        weights.write_bytes(b"")
        return "not a loadable dexskills policy"
    if case == "nan_weights":
        state = load_file(weights)
        name = next(k for k, v in state.items() if v.is_floating_point() and v.numel() > 1)
        state[name][0] = float("nan")
        save_file(state, weights)
        return f"{name} holds NaN/Inf values"
    if case == "nan_stats":
        stats = next(ckpt.glob("policy_preprocessor_step_*.safetensors"))
        state = load_file(stats)
        name = next(k for k in state if k.endswith("std") or k.endswith("mean"))
        state[name] = torch.full_like(state[name], float("nan"))
        save_file(state, stats)
        return "holds NaN/Inf values"
    field, value = {"wrong_type": ("latent_dim", "sixteen"), "dims_not_list": ("encoder_dims", 32), "other_type": ("type", "act"),
                    "unknown_field": ("no_such_field", 1), "negative_window": ("smoothing_window_s", -1.0)}[case]
    _edit_json(ckpt / "config.json", **{field: value})
    return "not a loadable dexskills policy"


CHECKPOINT_CASES = ["truncated_weights", "empty_weights", "nan_weights", "nan_stats", "wrong_type", "dims_not_list",
                    "other_type", "unknown_field", "negative_window"]


@pytest.mark.parametrize("command", ["segment", "evaluate"])
@pytest.mark.parametrize("case", CHECKPOINT_CASES)
def test_bad_checkpoint(case, command, setup, tmp_path, capsys):
    ckpt, lh = setup
    bad = _copy(ckpt, tmp_path / "ckpt")
    expect = _break_checkpoint(bad, case)
    out = tmp_path / "out"
    assert main([command, "--policy", str(bad), "--dataset", str(lh), "--output", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err and expect in err, err
    assert not out.exists()


def _nan_frame(ds: Path) -> str:
    path = next((ds / "data").glob("*/*.parquet"))
    df = pd.read_parquet(path)
    row = np.array(df.at[3, "observation.state"], dtype=np.float32)
    row[5] = np.nan
    df.at[3, "observation.state"] = row
    df.to_parquet(path, index=False)
    return "column observation.state holds NaN/Inf (first at frame 3, dim 5)"


def _fps(ds: Path) -> str:
    _edit_json(ds / "meta" / "info.json", fps=50)
    return "recorded at 50 fps, but the policy"


def _duplicate_key(ds: Path) -> str:
    tasks = pd.read_parquet(ds / "meta" / "tasks.parquet")
    tasks.index = [tasks.index[0]] * len(tasks)
    tasks.to_parquet(ds / "meta" / "tasks.parquet")
    return "both have the key LH_1"


@pytest.mark.parametrize("breaker", [_nan_frame, _fps, _duplicate_key], ids=["nan_frame", "fps", "duplicate_key"])
def test_bad_dataset(breaker, setup, tmp_path, capsys):
    ckpt, lh = setup
    ds = _copy(lh, tmp_path / "lh")
    expect = breaker(ds)
    out = tmp_path / "out"
    assert main(["segment", "--policy", str(ckpt), "--dataset", str(ds), "--output", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expect in err, err
    assert not out.exists()


def test_episode_list_spaces_output_overlap_and_shared_folder(setup, tmp_path, capsys):
    ckpt, lh = setup
    out = tmp_path / "seg"
    assert main(["segment", "--policy", str(ckpt), "--dataset", str(lh), "--episodes", "LH_1, LH_3", "--output", str(out)]) == 0
    assert set(pd.read_parquet(out / "predictions.parquet")["episode"]) == {"LH_1", "LH_3"}
    assert main(["evaluate", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(out)]) == 0
    assert {"predictions.parquet", "metrics.json", "timeline_LH_1.png"} <= {p.name for p in out.iterdir()}
    capsys.readouterr()

    assert main(["segment", "--policy", str(ckpt), "--dataset", str(lh), "--episodes", "LH_1,,LH_3", "--output", str(out)]) == 2
    assert "expected comma-separated episode keys" in capsys.readouterr().err
    before = sorted(p.name for p in lh.rglob("*"))
    for inside in (lh / "seg", ckpt / "seg"):
        assert main(["segment", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(inside)]) == 2
        assert "overlaps the input" in capsys.readouterr().err
    assert sorted(p.name for p in lh.rglob("*")) == before


def test_annotate_writes_a_loadable_copy_and_keeps_ground_truth(setup, tmp_path, capsys):
    from lerobot.datasets import LeRobotDataset

    from conversions.lerobot_format import segments_of
    from lerobot_dexskills.segmentation import segment_dataset

    ckpt, lh = setup
    before = {p: p.stat().st_mtime_ns for p in lh.rglob("*")}
    out = tmp_path / "annotated"
    assert main(["annotate", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(out)]) == 0
    assert {p: p.stat().st_mtime_ns for p in lh.rglob("*")} == before  # the input is only read
    ds = LeRobotDataset("local/dexskills_long_horizon", root=out)
    source = LeRobotDataset("local/dexskills_long_horizon", root=lh)
    assert ds.meta.total_frames == source.meta.total_frames and ds.meta.features["skill.predicted_index"]["dtype"] == "int64"
    frames = pd.concat([pd.read_parquet(p) for p in sorted((out / "data").glob("*/*.parquet"))])
    originals = pd.concat([pd.read_parquet(p) for p in sorted((lh / "data").glob("*/*.parquet"))])
    assert (frames["skill.index"].to_numpy() == originals["skill.index"].to_numpy()).all()  # ground truth untouched
    preds = {p.episode_index: p for p in segment_dataset(ckpt, lh)}
    for ep, rows in frames.groupby("episode_index"):
        assert (rows["skill.predicted_index"].to_numpy() == preds[ep].skill_pred).all()
        assert np.allclose(rows["skill.confidence"].to_numpy(), preds[ep].confidence, atol=1e-6)
    episodes = pd.concat([pd.read_parquet(p) for p in sorted((out / "meta" / "episodes").glob("*/*.parquet"))])
    assert list(episodes["subtask_names"].iloc[0]) == ["reach", "grasp"]  # the ground truth, kept
    first = preds[0]
    assert list(episodes["predicted_subtask_names"].iloc[0]) == [s[0] for s in segments_of(first.skill_pred)]
    assert sum(e - s for e, s in zip(episodes["predicted_subtask_end_frames"].iloc[0], episodes["predicted_subtask_start_frames"].iloc[0])) == len(first.skill_pred)
    assert (out / "annotations" / "timeline_LH_1.png").stat().st_size > 5000
    item = ds[0]
    assert item["skill.predicted_index"].dtype.is_floating_point is False
    capsys.readouterr()
    assert main(["annotate", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(out)]) == 2
    assert "output exists" in capsys.readouterr().err
    assert main(["annotate", "--policy", str(ckpt), "--dataset", str(out), "--output", str(tmp_path / "twice")]) == 2
    assert "already holds skill.predicted_index" in capsys.readouterr().err


def test_semi_markov_decoder_from_the_command_line(setup, tmp_path):
    from lerobot_dexskills.segmentation import segment_dataset

    ckpt, lh = setup
    assert main(["evaluate", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(tmp_path / "hsmm"), "--decoder", "semi_markov"]) == 0
    metrics = json.loads((tmp_path / "hsmm" / "metrics.json").read_text())
    assert 0 <= metrics["pooled"]["accuracy"] <= 1
    for p in segment_dataset(ckpt, lh, decoder="semi_markov"):
        runs = np.flatnonzero(np.diff(p.skill_pred)) + 1
        assert len(runs) < len(p.skill_pred) / 5  # whole segments, not frame-wise flicker
        assert ((0 <= p.confidence) & (p.confidence <= 1)).all()


def test_choose_decoder_writes_the_best_candidate_into_a_copy(setup, tmp_path, capsys):
    from lerobot_dexskills.decoder_choice import REPORT, candidates
    from lerobot_dexskills.segmentation import load_policy

    ckpt, lh = setup
    out = tmp_path / "chosen"
    before = (ckpt / "config.json").read_text()
    assert main(["choose-decoder", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(out)]) == 0
    assert (ckpt / "config.json").read_text() == before  # the input checkpoint is untouched
    report = json.loads((out / REPORT).read_text())
    table = report["candidates"]
    assert [row["candidate"] for row in table] == candidates()
    best = max(table, key=lambda row: row["score"])
    assert report["chosen"] == best["candidate"]
    assert all(row["score"] == pytest.approx((row["accuracy"] + row["mean_iou"]) / 2) for row in table)
    config = load_policy(out)[0].config
    assert {k: getattr(config, k) for k in report["chosen"]} == report["chosen"]
    # `evaluate` on the copy decodes with the chosen candidate: its scores are the table's
    assert main(["evaluate", "--policy", str(out), "--dataset", str(lh), "--output", str(tmp_path / "eval")]) == 0
    pooled = json.loads((tmp_path / "eval" / "metrics.json").read_text())["pooled"]
    assert pooled["accuracy"] == pytest.approx(best["accuracy"]) and pooled["mean_iou"] == pytest.approx(best["mean_iou"])
    capsys.readouterr()
    assert main(["choose-decoder", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["choose-decoder", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(ckpt / "inside")]) == 2
    assert "overlaps the input" in capsys.readouterr().err and not (ckpt / "inside").exists()


def test_choose_decoder_needs_ground_truth(setup):
    from lerobot_dexskills.decoder_choice import choose
    from lerobot_dexskills.segmentation import load_policy

    policy = load_policy(setup[0])[0]
    probs = {"a": np.full((5, 20), 0.05)}
    with pytest.raises(ValueError, match="no labelled frames"):
        choose(policy, probs, {"a": np.full(5, -1)})
