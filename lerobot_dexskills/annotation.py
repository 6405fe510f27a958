"""`dexskills annotate`: a copy of any LeRobot dataset with the policy's skill segmentation.

Works on every dataset holding the segmenter's inputs, the release layout's `observation.state`
and `observation.haptic_features` (the converted release, simulated recordings, a robot's own
recordings, which have no object pose even where the policy's skill bank reads one). The copy is made by LeRobot's own `add_features`
(data, episodes metadata, tasks and stats carried over) and gains:

- per frame `skill.predicted_index` (int64, 0-based paper index) and `skill.confidence`
  (float32, the smoothed probability of that skill); a ground-truth `skill.index` is kept
  as it is, never overwritten;
- the predicted segments as SARM-style subtask columns in `meta/episodes`: the standard
  `subtask_*` / `sparse_subtask_*` names when the dataset has none, else (a converted
  release carries its ground truth there) `predicted_subtask_*` / `predicted_sparse_subtask_*`;
- `annotations/timeline_<episode>.png` per episode, and a dataset card saying what was added.

Written atomically (`atomic_output`); the input dataset and the checkpoint are only read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.dataset_tools import add_features
from tqdm import tqdm

from conversions.card import SOURCE, card_kwargs, write_card
from conversions.lerobot_format import segments_of, write_subtask_columns
from lerobot_dexskills.atomic_output import atomic_output
from lerobot_dexskills.segmentation import EpisodePrediction, dataset_fps, segment_dataset

PREDICTED, CONFIDENCE = "skill.predicted_index", "skill.confidence"


@dataclass
class AnnotationResult:
    output: Path
    episodes: int
    frames: int
    subtask_prefix: str  # "" or "predicted_"


def _per_frame(preds: list[EpisodePrediction], root: Path) -> tuple[np.ndarray, np.ndarray]:
    """Predictions in the dataset's global frame order (its `index`), as `add_features` takes them."""
    order = pd.concat([pd.read_parquet(p, columns=["episode_index", "frame_index", "index"])
                       for p in sorted((root / "data").glob("*/*.parquet"))], ignore_index=True)  # fmt: skip
    by_episode = {p.episode_index: p for p in preds}
    skill = np.empty(len(order), dtype=np.int64)
    conf = np.empty(len(order), dtype=np.float32)
    for ep, rows in order.groupby("episode_index").groups.items():
        p = by_episode[int(ep)]
        frames = order.loc[rows, "frame_index"].to_numpy()
        skill[rows], conf[rows] = p.skill_pred[frames], p.confidence[frames]
    return skill, conf


def annotate_dataset(policy: str | Path, dataset: str | Path, output: str | Path, *, overwrite: bool = False) -> AnnotationResult:
    """Write `output`, a copy of the LeRobot dataset at `dataset` annotated by the policy at `policy`."""
    from lerobot_dexskills.evaluation.plots import plot_timeline

    dataset, output = Path(dataset), Path(output)
    with atomic_output(output, [dataset, Path(policy)], overwrite=overwrite, tool="dexskills annotate") as root:
        preds = segment_dataset(policy, dataset)
        source = LeRobotDataset(f"local/{dataset.name}", root=dataset)
        if PREDICTED in source.meta.features or CONFIDENCE in source.meta.features:
            raise ValueError(f"{dataset}: already holds {PREDICTED}/{CONFIDENCE}; annotate the dataset they came from")
        skill, conf = _per_frame(preds, dataset)
        names = {PREDICTED: ["predicted_skill_index"], CONFIDENCE: ["confidence"]}
        add_features(source, {
            PREDICTED: (skill, {"dtype": "int64", "shape": (1,), "names": names[PREDICTED]}),
            CONFIDENCE: (conf, {"dtype": "float32", "shape": (1,), "names": names[CONFIDENCE]}),
        }, output_dir=root, repo_id=source.repo_id)  # fmt: skip
        episodes = pd.concat([pd.read_parquet(p) for p in sorted((root / "meta" / "episodes").glob("*/*.parquet"))])
        prefix = "predicted_" if "subtask_names" in episodes.columns else ""
        fps = dataset_fps(dataset)
        write_subtask_columns(root, {p.episode_index: segments_of(p.skill_pred) for p in preds}, prefix=prefix, fps=fps)
        (root / "annotations").mkdir()
        for p in tqdm(preds, desc="timelines", disable=len(preds) < 5):
            plot_timeline(p.skill_true, p.skill_pred, root / "annotations" / f"timeline_{p.key}.png", title=p.key, fps=fps)
        annotated = LeRobotDataset(source.repo_id, root=root)
        body = (f"A copy of `{source.repo_id}` with the skill segmentation of the dexskills policy `{Path(policy).resolve()}`: "
                f"per frame `{PREDICTED}` (0-based paper skill index) and `{CONFIDENCE}` (smoothed probability), and the "
                f"predicted segments as `{prefix}subtask_*` / `{prefix}sparse_subtask_*` columns in `meta/episodes`"
                + (" (the `subtask_*` columns keep the dataset's ground truth)" if prefix else "")
                + ". Timelines per episode in `annotations/`.")
        provenance = f"Annotated with [lerobot-dexskills]({SOURCE}) from the LeRobot dataset at `{dataset.resolve()}`."
        layout = (f"As the source dataset (every dimension named in `meta/info.json`), plus `{PREDICTED}` and `{CONFIDENCE}` "
                  "per frame and the predicted subtask columns per episode.")
        write_card(annotated.meta, card_kwargs("DexSkills skill annotations", body, provenance=provenance, layout=layout))
    return AnnotationResult(output, len(preds), int(sum(len(p.skill_pred) for p in preds)), prefix)
