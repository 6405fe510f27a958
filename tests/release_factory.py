"""Build small synthetic releases in the authors' file layout, for fast and bad-input tests.

Raw signals are smooth (sums of slow sines), so the converter's chain pairing can
tell true even/odd chains apart exactly as on the real release.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from lerobot_dexskills.layout import FEATURE_DIM, STATE_DIM
from lerobot_dexskills.skills import SKILLS


def smooth_signal(rng: np.random.Generator, length: int, dim: int, start: int = 0) -> np.ndarray:
    t = np.arange(start, start + length)[:, None]
    amp, freq, phase = rng.uniform(0.5, 2, dim), rng.uniform(0.02, 0.06, dim), rng.uniform(0, 2 * np.pi, dim)
    return amp * np.sin(freq * t + phase) + rng.uniform(-3, 3, dim)


def windows(state: np.ndarray, feats: np.ndarray, action: np.ndarray, times: np.ndarray, offset: int) -> dict:
    """Release-style samples at raw indices `times` (+offset into arrays holding history)."""
    def win(x, t):
        return np.concatenate([x[t + offset], x[t + offset - 2], x[t + offset - 4]], axis=-1)
    return {
        "state_input": win(state, times), "state_output": win(state, times + 2),
        "feature_input": win(feats, times), "feature_output": win(feats, times + 2),
        "action": action[times + offset],
    }


def save_samples(path: Path, fields: dict, labels: list[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({**{k: torch.from_numpy(np.ascontiguousarray(v, dtype=np.float64)) for k, v in fields.items()}, "label": labels}, path)


def make_release(root: Path, *, skills=("reach", "grasp"), demos_per_skill: int = 2, demo_length: int = 40,
                 recordings: dict[int, int] | None = None, seed: int = 0) -> Path:
    """Write a release with `demos_per_skill` demonstrations per skill (shuffled windows, 2 files)
    and long-horizon recordings {K: length}, with ground truth for every recording."""
    rng = np.random.default_rng(seed)
    recordings = recordings or {1: 60, 3: 50}
    parts, labels = [], []
    for name in skills:
        skill = next(s for s in SKILLS if s.name == name)
        for _ in range(demos_per_skill):
            state, feats = smooth_signal(rng, demo_length, STATE_DIM), smooth_signal(rng, demo_length, FEATURE_DIM)
            action = np.round(smooth_signal(rng, demo_length, 9), 3)
            parts.append(windows(state, feats, action, np.arange(4, demo_length - 2), offset=0))
            labels += [skill.release_name] * (demo_length - 6)
    fields = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = rng.permutation(len(labels))
    fields, labels = {k: v[order] for k, v in fields.items()}, [labels[i] for i in order]
    half = len(labels) // 2
    save_samples(root / "dataset" / "data_0.pt", {k: v[:half] for k, v in fields.items()}, labels[:half])
    save_samples(root / "dataset" / "data_1.pt", {k: v[half:] for k, v in fields.items()}, labels[half:])

    ground_truth = {}
    for number, length in recordings.items():
        # 4 history samples before the recording and 2 after it, as the release's windows hold
        state, feats = smooth_signal(rng, length + 6, STATE_DIM, -4), smooth_signal(rng, length + 6, FEATURE_DIM, -4)
        action = smooth_signal(rng, length + 6, 9, -4)
        save_samples(root / "LH_dataset" / f"data_{number}.pt", windows(state, feats, action, np.arange(length), offset=4), ["Grasp"] * length)
        cut = length / 20 / 2
        ground_truth[f"LH_{number}"] = [
            {"start_time": 0.1, "end_time": round(cut, 2), "label": "Reach"},
            {"start_time": round(cut, 2), "end_time": round(length / 20 - 0.3, 2), "label": "Grasp"},
        ]
    (root / "json_file").mkdir(parents=True, exist_ok=True)
    (root / "json_file" / "LH_final.json").write_text(json.dumps(ground_truth, indent=1))
    return root
