"""Write rebuilt episodes as LeRobot v3.0 datasets, with skill labels in three forms.

1. `skill.index` per frame (int64, 0-based paper index, -1 unlabelled): the column
   anyone can read back.
2. The frame's `task` string (a primitive frame's task is its skill's snake_case
   name; a long-horizon frame's is its recording's task description), because
   LeRobot's training pipeline keeps `task` and drops other non-observation columns.
3. SARM-style per-episode subtask columns in `meta/episodes` (`sparse_subtask_*` and
   the legacy unprefixed `subtask_*`, as `lerobot/data_processing/sarm_annotations`
   writes them), the LeRobot-native segment annotation that its tools read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from lerobot.datasets import LeRobotDataset

from lerobot_dexskills.lean_saves import lean_saves
from lerobot_dexskills.layout import ACTION_NAMES, FEATURE_NAMES, FPS, STATE_NAMES, versioned_features
from lerobot_dexskills.skills import SKILLS

ROBOT_TYPE = "ur5_allegro"
FEATURES = versioned_features({
    "observation.state": {"dtype": "float32", "shape": (len(STATE_NAMES),), "names": STATE_NAMES},
    "observation.haptic_features": {"dtype": "float32", "shape": (len(FEATURE_NAMES),), "names": FEATURE_NAMES},
    "action": {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": ACTION_NAMES},
    "skill.index": {"dtype": "int64", "shape": (1,), "names": ["skill_index"]},
    # The released sample whose newest frame this is (global row in file-number order for
    # primitives, the sample number for recordings); -1 for rebuilt edge frames.
    "release.sample_index": {"dtype": "int64", "shape": (1,), "names": ["sample_index"]},
})
_SUBTASK_FIELDS = ("subtask_names", "subtask_start_times", "subtask_end_times", "subtask_start_frames", "subtask_end_frames")


@dataclass
class EpisodeFrames:
    """What one episode contributes to a dataset, whatever its source."""

    state: np.ndarray  # [T, 27]
    features: np.ndarray  # [T, 83]
    action: np.ndarray  # [T, 9]
    skill_index: np.ndarray  # [T] int64
    sample_index: np.ndarray  # [T] int64
    tasks: list[str]  # per frame
    segments: list[tuple[str, int, int]]  # (skill name, start frame, end frame exclusive)


def segments_of(labels: np.ndarray) -> list[tuple[str, int, int]]:
    """Contiguous runs of one labelled skill (unlabelled frames split runs and are skipped)."""
    change = np.flatnonzero(np.diff(labels)) + 1
    starts, ends = np.r_[0, change], np.r_[change, len(labels)]
    return [(SKILLS[labels[s]].name, int(s), int(e)) for s, e in zip(starts, ends) if labels[s] >= 0]


def write_dataset(root: Path, repo_id: str, episodes: list[EpisodeFrames]) -> LeRobotDataset:
    """Create a dataset at `root` (which must not exist) holding `episodes`, finalised."""
    dataset = LeRobotDataset.create(
        repo_id=repo_id, fps=FPS, features=FEATURES, root=root, robot_type=ROBOT_TYPE, use_videos=False, video_backend="pyav"
    )
    with lean_saves(dataset):
        for ep in episodes:
            state, feats, action = (x.astype(np.float32) for x in (ep.state, ep.features, ep.action))
            for i in range(len(state)):
                dataset.add_frame({
                    "observation.state": state[i],
                    "observation.haptic_features": feats[i],
                    "action": action[i],
                    "skill.index": ep.skill_index[i : i + 1],
                    "release.sample_index": ep.sample_index[i : i + 1],
                    "task": ep.tasks[i],
                })
            dataset.save_episode()
    dataset.finalize()
    write_subtask_columns(root, {i: ep.segments for i, ep in enumerate(episodes)})
    return dataset


def write_subtask_columns(root: Path, segments: dict[int, list[tuple[str, int, int]]], *, prefix: str = "",
                          fps: float = FPS) -> None:
    """Add SARM-style subtask columns (`{prefix}sparse_subtask_*` and the legacy unprefixed
    `{prefix}subtask_*`) to every `meta/episodes/chunk-*/file-*.parquet`, from each
    episode's (skill name, start frame, end frame exclusive) segments keyed by episode index."""
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        df = pd.read_parquet(path)
        columns = {name: [] for name in _SUBTASK_FIELDS}
        for ep_index in df["episode_index"]:
            segs = segments.get(int(ep_index), [])
            columns["subtask_names"].append([s[0] for s in segs])
            columns["subtask_start_times"].append([s[1] / fps for s in segs])
            columns["subtask_end_times"].append([s[2] / fps for s in segs])
            columns["subtask_start_frames"].append([s[1] for s in segs])
            columns["subtask_end_frames"].append([s[2] for s in segs])
        for name, values in columns.items():
            df[f"{prefix}sparse_{name}"] = values
            df[f"{prefix}{name}"] = values
        df.to_parquet(path, engine="pyarrow", compression="snappy", index=False)
