"""The release's long-horizon recordings, in time order, with per-frame ground truth.

Recording K is `LH_dataset/data_K.pt`, keyed `LH_K` in the JSON (files are mapped by
the number in their name, never by listing order). Frame i is sample i (time i/20 s):
state and features are the newest frame of sample i's window, the action is sample
i's. The file's own `label` field is a placeholder and is ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from conversions.release import LONG_HORIZON_DIR, Interval, frame_labels, load_samples, numbered_files
from lerobot_dexskills.layout import FEATURE_DIM, STATE_DIM
from lerobot_dexskills.skills import LongHorizonTask, match_task


@dataclass
class Recording:
    key: str  # LH_K
    path: Path
    state: np.ndarray  # [T, 27]
    features: np.ndarray  # [T, 83]
    action: np.ndarray  # [T, 9]
    labels: np.ndarray  # [T] int64, -1 unlabelled
    intervals: list[Interval]  # empty when the JSON has no entry
    task: LongHorizonTask | None

    @property
    def number(self) -> int:
        return int(self.key.split("_")[1])

    @property
    def description(self) -> str:
        """The episode's `task` string: source key and matched Table II task."""
        return f"{self.key}: " + (self.task.description if self.task else "unknown task (no ground truth)")


def load_recordings(raw_dir: Path, ground_truth: dict[str, list[Interval]]) -> tuple[list[Recording], list[str]]:
    """Every recording of the release ordered by number, and the JSON keys whose file is missing."""
    files = numbered_files(raw_dir / LONG_HORIZON_DIR)
    recordings = []
    for number, path in files.items():
        key = f"LH_{number}"
        samples = load_samples(path, check_labels=False)
        intervals = ground_truth.get(key, [])
        labels = frame_labels(intervals, len(samples), path=raw_dir / "json_file/LH_final.json", key=key)
        sequence = [iv.skill.name for iv in intervals]
        recordings.append(Recording(
            key=key,
            path=path,
            state=samples.state_input[:, :STATE_DIM],
            features=samples.feature_input[:, :FEATURE_DIM],
            action=samples.action,
            labels=labels,
            intervals=intervals,
            task=match_task(key, sequence),
        ))
    present = {r.key for r in recordings}
    missing = sorted((k for k in ground_truth if k not in present), key=lambda k: int(k.split("_")[1]))
    return recordings, missing
