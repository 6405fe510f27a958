"""Offline segmentation of whole recordings with a trained `dexskills` policy.

Frames are read straight from a LeRobot dataset's parquet files and windowed by index
arithmetic (edge frames repeated and flagged, as LeRobot's loader pads), normalised by the
checkpoint's own preprocessor, and scored by the policy's segmenter. The label columns are
read only to report `skill_true`: predictions never see them.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from lerobot.processor import PolicyProcessorPipeline
from lerobot.utils.constants import POLICY_PREPROCESSOR_DEFAULT_NAME
from lerobot_dexskills.evaluation.smoothing import smooth_offline
from lerobot_dexskills.policies.dexskills.modeling_dexskills import DexSkillsPolicy

_KEY_RE = re.compile(r"^(LH_\d+):")


@dataclass
class EpisodePrediction:
    key: str  # LH_K for converted recordings, else episode_<index>
    skill_true: np.ndarray  # [T] int64, -1 unlabelled
    probs: np.ndarray  # [T, 20] unsmoothed
    skill_pred: np.ndarray  # [T] int64, the paper's look-ahead smoothing
    label_features: np.ndarray  # [T, F] the label decoder's features before its last layer


def load_policy(path: str | Path, device: str = "cpu") -> tuple[DexSkillsPolicy, PolicyProcessorPipeline]:
    """A trained policy (eval mode) and its saved preprocessor, e.g. `OUT/checkpoints/last/pretrained_model`."""
    path = Path(path)
    if not (path / "config.json").is_file():
        raise FileNotFoundError(f"{path}: no config.json; expected a saved dexskills policy (…/pretrained_model)")
    policy = DexSkillsPolicy.from_pretrained(path)
    policy.to(device).eval()
    preprocessor = PolicyProcessorPipeline.from_pretrained(
        path, config_filename=f"{POLICY_PREPROCESSOR_DEFAULT_NAME}.json", overrides={"device_processor": {"device": device}}
    )
    return policy, preprocessor


def read_episodes(root: str | Path, keys: list[str], episodes: list[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Frames of each episode of a local LeRobot dataset: {episode key: {column: [T, ...]}}."""
    root = Path(root)
    files = sorted((root / "data").glob("*/*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root}: no data/*/*.parquet; expected a LeRobot v3.0 dataset folder")
    df = pd.concat([pd.read_parquet(p) for p in files], ignore_index=True)
    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    task_of = dict(zip(tasks["task_index"], tasks.index))
    missing = [k for k in keys if k not in df.columns]
    if missing:
        raise ValueError(f"{root}: dataset lacks column(s) {missing} the policy needs")
    out = {}
    for ep, frames in df.sort_values(["episode_index", "frame_index"]).groupby("episode_index", sort=True):
        m = _KEY_RE.match(task_of[frames["task_index"].iloc[0]])
        key = m.group(1) if m else f"episode_{ep}"
        if episodes is not None and key not in episodes:
            continue
        cols = {k: np.stack(frames[k].to_numpy()).astype(np.float32) for k in keys}
        cols["skill.index"] = frames["skill.index"].to_numpy() if "skill.index" in frames else np.full(len(frames), -1)
        cols["frame_index"] = frames["frame_index"].to_numpy()
        out[key] = cols
    if episodes is not None and (unknown := sorted(set(episodes) - set(out))):
        raise ValueError(f"{root}: no episode(s) {unknown}; available: {list(out)[:20]}")
    return out


def windowed(frames: np.ndarray, offsets: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
    """[T, D] -> [T, len(offsets), D] with indices clamped to the episode, and the padding mask."""
    t = np.arange(len(frames))[:, None] + np.asarray(offsets)[None]
    clamped = np.clip(t, 0, len(frames) - 1)
    return torch.from_numpy(frames[clamped]), torch.from_numpy((t != clamped))


def predict_episode(policy: DexSkillsPolicy, preprocessor: PolicyProcessorPipeline, cols: dict[str, np.ndarray],
                    key: str, batch_size: int = 4096) -> EpisodePrediction:
    offsets = policy.config.observation_delta_indices
    probs, feats = [], []
    n = len(cols["frame_index"])
    for start in range(0, n, batch_size):
        batch = {}
        for k in policy.config.input_features:
            w, pad = windowed(cols[k], offsets)
            batch[k], batch[f"{k}_is_pad"] = w[start : start + batch_size], pad[start : start + batch_size]
        p, f = policy.skill_probabilities(preprocessor(batch))
        probs.append(p.cpu().numpy())
        feats.append(f.cpu().numpy())
    probs_all = np.concatenate(probs)
    smoothed, _ = smooth_offline(probs_all, policy.config.smoothing_window)
    return EpisodePrediction(key, cols["skill.index"].astype(np.int64), probs_all, smoothed, np.concatenate(feats))


def segment_dataset(policy_path: str | Path, dataset_root: str | Path, episodes: list[str] | None = None) -> list[EpisodePrediction]:
    policy, preprocessor = load_policy(policy_path)
    data = read_episodes(dataset_root, list(policy.config.input_features), episodes)
    return [predict_episode(policy, preprocessor, cols, key) for key, cols in data.items()]


def predictions_frame(preds: list[EpisodePrediction]) -> pd.DataFrame:
    """One row per frame: episode, frame_index, skill_true, skill_pred, prob (20 floats, unsmoothed)."""
    return pd.concat([
        pd.DataFrame({"episode": p.key, "frame_index": np.arange(len(p.skill_true)), "skill_true": p.skill_true,
                      "skill_pred": p.skill_pred, "prob": list(p.probs.astype(np.float32))})
        for p in preds
    ], ignore_index=True)


def write_segmentation(preds: list[EpisodePrediction], output: str | Path, *, fps: int) -> Path:
    """`predictions.parquet` plus a timeline per episode, the confusion matrix and a t-SNE."""
    from lerobot_dexskills.evaluation.plots import plot_confusion, plot_timeline, plot_tsne

    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    predictions_frame(preds).to_parquet(output / "predictions.parquet", index=False)
    for p in preds:
        plot_timeline(p.skill_true, p.skill_pred, output / f"timeline_{p.key}.png", title=p.key, fps=fps)
    labelled = [(p.skill_true[p.skill_true >= 0], p.skill_pred[p.skill_true >= 0], p.label_features[p.skill_true >= 0]) for p in preds]
    y_true = np.concatenate([t for t, _, _ in labelled])
    if len(y_true):
        plot_confusion(y_true, np.concatenate([q for _, q, _ in labelled]), output / "confusion_matrix.png")
        plot_tsne(np.concatenate([f for _, _, f in labelled]), y_true, output / "tsne.png", title="label-decoder features, coloured by ground truth")
    return output / "predictions.parquet"


def evaluate(preds: list[EpisodePrediction], output: str | Path) -> dict:
    """`metrics.json`: {"pooled": {...}, "per_episode": {key: {...}}} on labelled frames."""
    from lerobot_dexskills.evaluation.metrics import pooled_and_per_episode

    labelled = [p for p in preds if (p.skill_true >= 0).any()]
    if not labelled:
        raise ValueError("no labelled frames to evaluate: the dataset carries no ground truth (skill.index is -1 everywhere)")
    metrics = pooled_and_per_episode({p.key: (p.skill_true, p.skill_pred) for p in labelled})
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    (output / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics
