"""Offline segmentation of whole recordings with a trained `dexskills` policy.

Frames are read straight from a LeRobot dataset's parquet files and windowed by index
arithmetic (edge frames repeated and flagged, as LeRobot's loader pads), normalised by the
checkpoint's own preprocessor, and scored by the policy's segmenter. The label columns are
read only to report `skill_true`: predictions never see them.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from lerobot.processor import PolicyProcessorPipeline
from lerobot.utils.constants import POLICY_PREPROCESSOR_DEFAULT_NAME
from lerobot_dexskills.atomic_output import output_files
from lerobot_dexskills.evaluation.semi_markov import DurationPrior, decode, grammar_transitions
from lerobot_dexskills.evaluation.smoothing import smooth_offline
from lerobot_dexskills.layout import check_feature_layout
from lerobot_dexskills.policies.dexskills.modeling_dexskills import DexSkillsPolicy
from lerobot_dexskills.skills import NUM_SKILLS

_KEY_RE = re.compile(r"^(LH_\d+):")


@dataclass
class EpisodePrediction:
    key: str  # LH_K for converted recordings, else episode_<index>
    episode_index: int  # the dataset's episode_index
    skill_true: np.ndarray  # [T] int64, -1 unlabelled
    probs: np.ndarray  # [T, 20] unsmoothed
    skill_pred: np.ndarray  # [T] int64, the paper's look-ahead smoothing
    confidence: np.ndarray  # [T] float, the smoothed probability of skill_pred
    label_features: np.ndarray  # [T, F] the label decoder's features before its last layer


def load_policy(path: str | Path, device: str = "cpu") -> tuple[DexSkillsPolicy, PolicyProcessorPipeline]:
    """A trained policy (eval mode) and its saved preprocessor, e.g. `OUT/checkpoints/last/pretrained_model`.

    Any checkpoint that does not load (truncated weights, a config of another policy type or
    with fields of the wrong type) is one `ValueError` naming the folder, as are non-finite
    weights or normaliser statistics, which would silently turn every prediction into skill 0.
    """
    path = Path(path)
    if not (path / "config.json").is_file():
        raise FileNotFoundError(f"{path}: no config.json; expected a saved dexskills policy (…/pretrained_model)")
    try:
        policy = DexSkillsPolicy.from_pretrained(path)
        preprocessor = PolicyProcessorPipeline.from_pretrained(
            path, config_filename=f"{POLICY_PREPROCESSOR_DEFAULT_NAME}.json", overrides={"device_processor": {"device": device}}
        )
    except Exception as exc:  # draccus, safetensors and torch fail in many ways on a bad checkpoint
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path}: not a loadable dexskills policy ({type(exc).__name__}: {reason})") from None
    policy.to(device).eval()
    for name, tensor in [*policy.state_dict().items(), *_processor_tensors(preprocessor)]:
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            raise ValueError(f"{path}: {name} holds NaN/Inf values; expected a finite trained checkpoint")
    return policy, preprocessor


def _processor_tensors(pipeline: PolicyProcessorPipeline) -> list[tuple[str, torch.Tensor]]:
    """The normaliser statistics (and any other tensor state) of a processor pipeline."""
    out = []
    for step in pipeline.steps:
        state = step.state_dict() if hasattr(step, "state_dict") else {}
        out += [(f"{type(step).__name__}.{k}", torch.as_tensor(v)) for k, v in state.items()]
    return out


def read_episodes(root: str | Path, keys: list[str], episodes: list[str] | None = None,
                  shapes: dict[str, tuple[int, ...]] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Frames of each episode of a local LeRobot dataset: {episode key: {column: [T, ...]}}, each
    column checked finite and of the per-frame shape in `shapes` (where given)."""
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
    out, seen = {}, {}
    for ep, frames in df.sort_values(["episode_index", "frame_index"]).groupby("episode_index", sort=True):
        m = _KEY_RE.match(task_of[frames["task_index"].iloc[0]])
        key = m.group(1) if m else f"episode_{ep}"
        if key in seen:
            raise ValueError(f"{root}: episodes {seen[key]} and {ep} both have the key {key}; expected one episode per key")
        seen[key] = ep
        if episodes is not None and key not in episodes:
            continue
        cols = {k: np.stack(frames[k].to_numpy()).astype(np.float32) for k in keys}
        for k, x in cols.items():
            if shapes and x.shape[1:] != shapes[k]:
                raise ValueError(f"{root}: column {k} has shape {list(x.shape[1:])} per frame; the policy expects {list(shapes[k])}")
            if not np.isfinite(x).all():
                frame, dim = map(int, np.argwhere(~np.isfinite(x))[0])
                raise ValueError(f"{root}: episode {key} column {k} holds NaN/Inf (first at frame {frame}, dim {dim}); "
                                 "expected finite values")
        cols["skill.index"] = frames["skill.index"].to_numpy() if "skill.index" in frames else np.full(len(frames), -1)
        cols["frame_index"] = frames["frame_index"].to_numpy()
        cols["episode_index"] = frames["episode_index"].to_numpy()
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
        for k in policy.config.segmenter_keys:
            w, pad = windowed(cols[k], offsets)
            batch[k], batch[f"{k}_is_pad"] = w[start : start + batch_size], pad[start : start + batch_size]
        p, f = policy.skill_probabilities(preprocessor(batch))
        probs.append(p.cpu().numpy())
        feats.append(f.cpu().numpy())
    probs_all = np.concatenate(probs)
    smoothed, confidence = offline_labels(policy, probs_all)
    return EpisodePrediction(key, int(cols["episode_index"][0]), cols["skill.index"].astype(np.int64), probs_all, smoothed,
                             confidence, np.concatenate(feats))


def dataset_fps(root: str | Path) -> int:
    """The frame rate a LeRobot dataset declares in `meta/info.json`."""
    info_path = Path(root) / "meta" / "info.json"
    try:
        fps = json.loads(info_path.read_text())["fps"]
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{info_path}: cannot read the dataset's fps ({type(exc).__name__}: {exc})") from None
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not fps > 0:
        raise ValueError(f"{info_path} [fps]: expected a positive frame rate, got {fps!r}")
    return int(fps) if float(fps).is_integer() else fps


def offline_labels(policy: DexSkillsPolicy, probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A whole recording's skill per frame and its confidence, by the policy's `offline_decoder`:
    the paper's look-ahead smoothing, or the semi-Markov decoder with duration priors from the
    demonstrations the policy was trained on (confidence: the mean probability of the decoded
    skill over its segment). Frame t reads the posterior at t + `decoder_lag_frames`."""
    cfg = policy.config
    probs = probs[np.minimum(np.arange(len(probs)) + cfg.decoder_lag_frames, len(probs) - 1)]
    if cfg.offline_decoder == "paper":
        return smooth_offline(probs, cfg.smoothing_window)
    frames = policy.skill_duration_s.cpu().numpy().astype(np.float64) * cfg.fps
    durations = DurationPrior(np.log(np.maximum(frames, 1.0)), np.full(len(frames), cfg.decoder_duration_log_std))
    taught = policy.skill_episodes.cpu().numpy().astype(np.float64)
    prior = np.maximum(taught, 0) * frames
    prior = prior / prior.sum() if prior.sum() > 0 else None
    labels = decode(probs, durations, class_prior=prior, prior_weight=cfg.decoder_prior_weight,
                    duration_weight=cfg.decoder_duration_weight, transitions=grammar_transitions(cfg.decoder_pre_bonus))
    change = np.flatnonzero(np.diff(labels)) + 1
    confidence = np.empty(len(labels))
    for s, e in zip(np.r_[0, change], np.r_[change, len(labels)]):
        confidence[s:e] = probs[s:e, labels[s]].mean()
    return labels, confidence


def segment_dataset(policy_path: str | Path, dataset_root: str | Path, episodes: list[str] | None = None,
                    decoder: str | None = None) -> list[EpisodePrediction]:
    """Predictions for every episode (or those keyed in `episodes`), after checking that the
    dataset's frame rate is the policy's (its windows and smoothing are in frames); `decoder`
    overrides the checkpoint's `offline_decoder`."""
    policy, preprocessor = load_policy(policy_path)
    if decoder is not None:
        policy.config = replace(policy.config, offline_decoder=decoder)
    return segment_with(policy, preprocessor, dataset_root, episodes, name=str(policy_path))


def segment_with(policy: DexSkillsPolicy, preprocessor: PolicyProcessorPipeline, dataset_root: str | Path,
                 episodes: list[str] | None = None, *, name: str = "the policy") -> list[EpisodePrediction]:
    """`segment_dataset` with a loaded policy and its preprocessor (`name` says which in errors)."""
    fps = dataset_fps(dataset_root)
    if fps != policy.config.fps:
        raise ValueError(f"{dataset_root}: recorded at {fps} fps, but the policy {name} was trained at "
                         f"{policy.config.fps} fps; resample the dataset or train at its rate")
    features = json.loads((Path(dataset_root) / "meta" / "info.json").read_text()).get("features", {})
    check_feature_layout(policy.config.feature_layout_version, features, f"the dataset {dataset_root}")
    keys = policy.config.segmenter_keys  # only what the segmenter reads: a robot's recording has no object pose
    shapes = {k: tuple(policy.config.input_features[k].shape) for k in keys}
    data = read_episodes(dataset_root, list(keys), episodes, shapes)
    preds = [predict_episode(policy, preprocessor, cols, key) for key, cols in data.items()]
    for p in preds:
        if not np.isfinite(p.probs).all():
            raise ValueError(f"{name}: the segmenter's probabilities for episode {p.key} are not finite")
    return preds


def predictions_frame(preds: list[EpisodePrediction]) -> pd.DataFrame:
    """One row per frame: episode (key), episode_index, frame_index, skill_true, skill_pred, prob (20 floats, unsmoothed)."""
    return pd.concat([
        pd.DataFrame({"episode": p.key, "episode_index": p.episode_index, "frame_index": np.arange(len(p.skill_true)),
                      "skill_true": p.skill_true, "skill_pred": p.skill_pred, "prob": list(p.probs.astype(np.float32))})
        for p in preds
    ], ignore_index=True)


MIN_PLAN_FRACTION = 0.5  # a predicted run shorter than this fraction of its skill's shortest demonstration is no plan step


def plan_min_frames(policy: DexSkillsPolicy) -> np.ndarray:
    """Per skill, the shortest predicted run that `plan_from_labels` keeps as a plan step (frames):
    `MIN_PLAN_FRACTION` of the skill's shortest demonstration, so a 0.3 s simulated touch and a 3 s
    human wipe are judged alike, and a skill whose starts differ tenfold (a 6-frame pre-grasp from
    the bottle's side start, 41 frames the median) keeps its quick ones. Chosen over half the median
    on the closed loop's development demonstrations (README, "One-shot imitation")."""
    return MIN_PLAN_FRACTION * policy.skill_shortest_s.cpu().numpy() * policy.config.fps


def plan_from_labels(labels: np.ndarray, min_frames: np.ndarray | float) -> list[int]:
    """The skill sequence of a segmented demonstration, as a plan: the runs of equal labels, with
    runs shorter than `min_frames` (one number, or per skill index: `plan_min_frames`) dropped (a
    flicker between two segments is not a skill the robot should execute) and neighbours that
    become equal merged. If every run is short, the longest is kept."""
    labels = np.asarray(labels)
    if labels.ndim != 1 or not len(labels):
        raise ValueError(f"labels must be a non-empty 1-D array, got shape {labels.shape}")
    change = np.flatnonzero(np.diff(labels)) + 1
    starts, ends = np.r_[0, change], np.r_[change, len(labels)]
    shortest = np.broadcast_to(np.asarray(min_frames, dtype=float), (NUM_SKILLS,))[labels[starts]]
    keep = (ends - starts) >= shortest
    if not keep.any():
        keep[int(np.argmax(ends - starts))] = True
    plan: list[int] = []
    for s in labels[starts[keep]]:
        if not plan or plan[-1] != int(s):
            plan.append(int(s))
    return plan


def write_segmentation(preds: list[EpisodePrediction], output: str | Path, *, fps: float) -> Path:
    """`predictions.parquet` plus a timeline per episode, the confusion matrix and a t-SNE.

    Everything is written into a staging folder first and each file then moved into
    `output` (kept with its other files, e.g. an `evaluate`'s metrics.json), so a failure
    midway leaves the previous files as they were."""
    from lerobot_dexskills.evaluation.plots import plot_confusion, plot_timeline, plot_tsne

    if not fps > 0:
        raise ValueError(f"fps must be positive for the timelines' time axis, got {fps}")
    with output_files(output) as stage:
        predictions_frame(preds).to_parquet(stage / "predictions.parquet", index=False)
        for p in preds:
            plot_timeline(p.skill_true, p.skill_pred, stage / f"timeline_{p.key}.png", title=p.key, fps=fps)
        labelled = [(p.skill_true[p.skill_true >= 0], p.skill_pred[p.skill_true >= 0], p.label_features[p.skill_true >= 0]) for p in preds]
        y_true = np.concatenate([t for t, _, _ in labelled])
        if len(y_true):
            plot_confusion(y_true, np.concatenate([q for _, q, _ in labelled]), stage / "confusion_matrix.png")
            plot_tsne(np.concatenate([f for _, _, f in labelled]), y_true, stage / "tsne.png", title="label-decoder features, coloured by ground truth")
    return Path(output) / "predictions.parquet"


def evaluate(preds: list[EpisodePrediction], output: str | Path) -> dict:
    """`metrics.json`: {"pooled": {...}, "per_episode": {key: {...}}} on labelled frames."""
    from lerobot_dexskills.evaluation.metrics import pooled_and_per_episode

    labelled = [p for p in preds if (p.skill_true >= 0).any()]
    if not labelled:
        raise ValueError("no labelled frames to evaluate: the dataset carries no ground truth (skill.index is -1 everywhere)")
    metrics = pooled_and_per_episode({p.key: (p.skill_true, p.skill_pred) for p in labelled})
    with output_files(output) as stage:
        (stage / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics
