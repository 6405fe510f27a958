"""The real LeRobot training loop on the converted release (a synthetic one in its layout where the
release is missing: `any_converted`), tiny budgets: fresh, fine-tune, resume;
checkpoints are LeRobot's; segment and evaluate write what they promise. (Reloaded outputs against
the trained policy's, and step / optimiser / weights continuing on resume: `test_policy_sim.py`.)"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest

from lerobot_dexskills.cli import main
from lerobot_dexskills.evaluation.metrics import METRIC_KEYS
from lerobot_dexskills.segmentation import load_policy

BIN = Path(sys.executable).parent
TINY = ["--policy.encoder_dims=[32,32]", "--policy.latent_dim=16", "--policy.label_decoder_dims=[16]", "--policy.skill_bank_hidden_dims=[16]"]


def train(cmd: str, output: Path, *extra: str, steps: int = 6) -> str:
    args = [str(BIN / cmd), *(["train"] if cmd == "dexskills" else []), f"--output_dir={output}", f"--steps={steps}", "--batch_size=32",
            "--num_workers=0", "--log_freq=2", f"--save_freq={steps}", "--wandb.enable=false", "--policy.push_to_hub=false", *extra]
    run = subprocess.run(args, capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"})
    assert run.returncode == 0, run.stderr[-3000:]
    return run.stdout + run.stderr


@pytest.fixture(scope="module")
def trained(any_converted, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("train") / "run"
    log = train("lerobot-train", out, "--policy.type=dexskills", "--policy.device=cpu", "--dataset.repo_id=local/dexskills_primitives",
                f"--dataset.root={any_converted.output / 'primitives'}", *TINY,
                "--policy.segmenter_update_every=1")  # every batch logs the segmenter's losses, which these tests read
    assert "classification_loss" in log and "skill_bank_loss" in log  # labels reached forward
    return out


def test_checkpoint_is_lerobots(trained, any_converted):
    ckpt = trained / "checkpoints" / "last" / "pretrained_model"
    for name in ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json", "train_config.json"):
        assert (ckpt / name).is_file(), name
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "dexskills" and config["output_features"]["action"]["shape"] == [9]
    policy, _ = load_policy(ckpt)
    assert policy.config.bank_keys == ("observation.state", "observation.haptic_features")
    assert int(policy.train_step) == 6 and policy.skill_duration_s.min() > 0.3 and (policy.skill_episodes > 0).all()
    from lerobot.datasets import LeRobotDatasetMetadata

    from lerobot_dexskills.policies.dexskills.modeling_dexskills import DexSkillsPolicy

    root = any_converted.output / "primitives"
    fabricated = DexSkillsPolicy(policy.config, dataset_meta=LeRobotDatasetMetadata("local/dexskills_primitives", root=root)).fabricated_index
    frames = pd.concat([pd.read_parquet(f) for f in sorted((root / "data").glob("*/*.parquet"))])
    edge = sum(int(pd.Series(v).iloc[0]) == -1 for v in frames["release.sample_index"])
    assert len(fabricated) == edge > 0  # the converter's rebuilt edge frames: left out of the bank's loss


def test_fine_tune_and_resume_from_a_checkpoint(trained, any_converted, tmp_path):
    ckpt = trained / "checkpoints" / "last" / "pretrained_model"
    log = train("dexskills", tmp_path / "finetune", f"--policy.path={ckpt}", "--dataset.repo_id=local/dexskills_primitives",
                f"--dataset.root={any_converted.output / 'primitives'}", steps=2)
    assert "classification_loss" in log
    resumed = train("lerobot-train", trained, "--resume=true", f"--config_path={ckpt / 'train_config.json'}", steps=8)
    assert "classification_loss" in resumed
    policy, _ = load_policy(trained / "checkpoints" / "last" / "pretrained_model")
    assert int(policy.train_step) == 8  # the stage counter survives checkpoints


def test_training_on_an_unlabelled_dataset_fails_clearly(any_converted, tmp_path):
    args = [str(BIN / "lerobot-train"), "--policy.type=dexskills", "--policy.device=cpu", "--dataset.repo_id=local/dexskills_long_horizon",
            f"--dataset.root={any_converted.output / 'long_horizon'}", f"--output_dir={tmp_path / 'x'}", "--steps=2", "--batch_size=8",
            "--num_workers=0", "--wandb.enable=false", "--policy.push_to_hub=false", *TINY]
    run = subprocess.run(args, capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert run.returncode != 0 and "each frame's task must be a skill name" in run.stderr


def test_segment_and_evaluate_write_predictions_pictures_and_metrics(trained, any_converted, tmp_path, capsys):
    ckpt = trained / "checkpoints" / "last" / "pretrained_model"
    lh = any_converted.output / "long_horizon"
    assert main(["segment", "--policy", str(ckpt), "--dataset", str(lh), "--episodes", "LH_4,LH_9", "--output", str(tmp_path / "seg")]) == 0
    df = pd.read_parquet(tmp_path / "seg" / "predictions.parquet")
    assert list(df.columns) == ["episode", "episode_index", "frame_index", "skill_true", "skill_pred", "prob"]
    assert set(df["episode"]) == {"LH_4", "LH_9"} and len(df) == sum(any_converted.recordings[k]["frames"] for k in ("LH_4", "LH_9"))
    assert len(df["prob"].iloc[0]) == 20 and abs(sum(df["prob"].iloc[0]) - 1) < 1e-4
    assert (df["skill_true"] >= -1).all() and df["skill_pred"].between(0, 19).all()
    for name in ("timeline_LH_4.png", "timeline_LH_9.png", "confusion_matrix.png", "tsne.png"):
        assert (tmp_path / "seg" / name).stat().st_size > 5000, name

    assert main(["evaluate", "--policy", str(ckpt), "--dataset", str(lh), "--output", str(tmp_path / "ev")]) == 0
    metrics = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    keys = set(METRIC_KEYS)
    assert set(metrics["pooled"]) == keys and set(metrics["per_episode"]) == set(any_converted.recordings)
    assert all(0 <= metrics["pooled"][k] <= 1 for k in keys - {"edit", "edit_all_frames"})
    assert all(0 <= metrics["pooled"][k] <= 100 for k in ("edit", "edit_all_frames"))

    (tmp_path / "empty").mkdir()
    assert main(["evaluate", "--policy", str(tmp_path / "empty"), "--dataset", str(lh), "--output", str(tmp_path / "ev2")]) == 2
    assert "no config.json" in capsys.readouterr().err


def test_a_checkpoint_of_another_config_is_refused_clearly(trained, tmp_path):
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy

    from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig
    from lerobot_dexskills.policies.dexskills.modeling_dexskills import DexSkillsPolicy

    act_cfg = ACTConfig(device="cpu", dim_model=16, n_heads=2, dim_feedforward=16, n_encoder_layers=1, n_decoder_layers=1, chunk_size=2, n_action_steps=1)
    act_cfg.input_features = {"observation.state": PolicyFeature(FeatureType.STATE, (27,)), "observation.environment_state": PolicyFeature(FeatureType.ENV, (83,))}
    act_cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (9,))}
    ACTPolicy(act_cfg).save_pretrained(tmp_path / "act")
    with pytest.raises(TypeError, match="another policy's checkpoint"):
        DexSkillsPolicy.from_pretrained(tmp_path / "act")

    ckpt = trained / "checkpoints" / "last" / "pretrained_model"
    other = DexSkillsConfig.from_pretrained(ckpt)
    other.latent_dim = 24
    with pytest.raises(ValueError, match="does not fit this dexskills config"):
        DexSkillsPolicy.from_pretrained(ckpt, config=other)


def test_policy_card_and_offline_push(trained, monkeypatch, capsys):
    from huggingface_hub import ModelCard

    ckpt = trained / "checkpoints" / "last" / "pretrained_model"
    policy, _ = load_policy(ckpt)
    monkeypatch.setattr(ModelCard, "validate", lambda self, *a, **k: None)  # the Hub's validator is online-only
    card = str(policy.generate_model_card("local/dexskills_primitives", "dexskills", None, None))
    assert "dexskills" in card and "## DexSkills" in card and "lift_with_grasp" in card
    monkeypatch.undo()
    before = sorted(p.name for p in ckpt.iterdir())
    assert main(["push-policy", "--path", str(ckpt), "--repo-id", "someone/dexskills"]) == 2
    err = capsys.readouterr().err
    assert "could not push the policy" in err and "HF_HUB_OFFLINE" in err and "local checkpoint is intact" in err
    assert sorted(p.name for p in ckpt.iterdir()) == before


def test_policy_push_is_one_commit_of_the_whole_checkpoint(trained, monkeypatch):
    """Online, the Hub gets one commit holding weights, configs, both processors and the card;
    a refused commit is one HubError and nothing else was committed."""
    import httpx
    from huggingface_hub import HfApi, ModelCard
    from huggingface_hub.errors import HfHubHTTPError

    from lerobot_dexskills.hub import HubError, push_policy

    ckpt = trained / "checkpoints" / "last" / "pretrained_model"
    commits = []

    def upload_folder(self, *, repo_id, folder_path, **kwargs):
        commits.append((repo_id, sorted(p.name for p in Path(folder_path).iterdir())))
        if repo_id == "someone/refused":
            raise HfHubHTTPError("403 Forbidden", response=httpx.Response(403, request=httpx.Request("POST", "https://huggingface.co")))

    monkeypatch.setattr(ModelCard, "validate", lambda self, *a, **k: None)
    monkeypatch.setattr(HfApi, "create_repo", lambda self, repo_id, **k: SimpleNamespace(repo_id=repo_id))
    monkeypatch.setattr(HfApi, "upload_folder", upload_folder)
    assert push_policy(ckpt, "someone/dexskills") == "https://huggingface.co/someone/dexskills"
    [(repo, files)] = commits
    assert repo == "someone/dexskills" and files == sorted([*(p.name for p in ckpt.iterdir()), "README.md"])
    assert {"model.safetensors", "config.json", "train_config.json", "policy_preprocessor.json", "policy_postprocessor.json"} <= set(files)
    with pytest.raises(HubError, match="403 Forbidden"):
        push_policy(ckpt, "someone/refused")
    assert len(commits) == 2


def test_reproduce_table_quick(any_converted, tmp_path):
    script = Path(__file__).resolve().parents[1] / "examples" / "reproduce_table.py"
    run = subprocess.run([sys.executable, str(script), "--primitives", str(any_converted.output / "primitives"),
                          "--long-horizon", str(any_converted.output / "long_horizon"), "--output", str(tmp_path),
                          "--methods", "feature_encoder,raw_haptic", "--quick"],
                         capture_output=True, text=True, timeout=900, env={**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"})
    assert run.returncode == 0, run.stderr[-3000:]
    for method in ("feature_encoder", "raw_haptic"):
        assert (tmp_path / method / "pretrained_model" / "model.safetensors").is_file()
        metrics = json.loads((tmp_path / method / "metrics.json").read_text())
        assert set(metrics["per_episode"]) == set(any_converted.recordings) and metrics["pooled_test_recordings"]
        assert len(pd.read_parquet(tmp_path / method / "predictions.parquet")) == sum(r["frames"] for r in any_converted.recordings.values())
    from lerobot_dexskills.evaluation.paper import TABLE_III

    table = (tmp_path / "table.md").read_text()
    measured = {m: json.loads((tmp_path / m / "metrics.json").read_text()) for m in ("feature_encoder", "raw_haptic")}
    row = next(line for line in table.splitlines() if line.startswith("| accuracy |"))
    assert "Feature Encoder + LD" in table and row == "| accuracy | " + " | ".join(  # paper / all / test, as measured
        f"{paper:.2f} / {m['pooled']['accuracy']:.2f} / {m['pooled_test_recordings']['accuracy']:.2f}"
        for paper, m in zip((TABLE_III[k][0] for k in measured), measured.values())) + " |"
