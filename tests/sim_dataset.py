"""Tiny LeRobot datasets shaped like simulated skill recordings (`dexskills record --tasks skills`).

Per frame: `observation.state` (27), `observation.haptic_features` (83), `observation.environment_state`
(object pose now and at the episode's start, 2 x 7, as `dexskills_sim` gives), `observation.skills_done` (1), `action` (18, or the release's 9),
`skill.index`, and the skill's snake_case name as `task`. Signals are random walks with a drift
per skill (so the segmenter has something to learn); the action is a fixed linear map per skill
of the end-effector-to-object offset plus noise (so the bank has something to learn). State dim
12 is constant, as in the release. `release_column` adds `release.sample_index`, -1 on the first
and last 3 frames of each episode, as the converter writes for rebuilt edge frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot.datasets import LeRobotDataset
from lerobot_dexskills.layout import FEATURE_DIM, FEATURE_NAMES, FPS, STATE_DIM, STATE_NAMES, versioned_features
from lerobot_dexskills.skills import skill

CONSTANT_STATE_DIM, CONSTANT_VALUE = 12, 1.49
EDGE_FRAMES = 3


def vector(dim: int, names: list[str] | None = None, dtype: str = "float32") -> dict:
    return {"dtype": dtype, "shape": (dim,), "names": names or [f"d{i}" for i in range(dim)]}


def make_sim_dataset(root: Path, *, skills=("reach", "grasp"), episodes_per_skill: int = 3, length: int = 24,
                     action_dim: int = 18, release_column: bool = False, seed: int = 0) -> LeRobotDataset:
    rng = np.random.default_rng(seed)
    features = versioned_features({
        "observation.state": vector(STATE_DIM, STATE_NAMES),
        "observation.haptic_features": vector(FEATURE_DIM, FEATURE_NAMES),
        "observation.environment_state": vector(14, [f"{w}_{c}" for w in ("now", "start") for c in ("x", "y", "z", "qx", "qy", "qz", "qw")]),
        "observation.skills_done": vector(1, ["skills_done"]),
        "action": vector(action_dim),
        "skill.index": vector(1, ["skill_index"], "int64"),
    })
    if release_column:
        features["release.sample_index"] = vector(1, ["sample_index"], "int64")
    ds = LeRobotDataset.create("local/dexskills_sim_tiny", FPS, features, root=root, robot_type="ur5_allegro", use_videos=False)
    maps = {name: rng.normal(0, 1, (action_dim, 6)) for name in skills}
    sample = 0
    for e in range(episodes_per_skill * len(skills)):
        name = skills[e % len(skills)]
        drift = 0.05 if e % len(skills) == 0 else -0.05
        n = length + int(rng.integers(-4, 5))
        walk = lambda dim, scale: np.cumsum(rng.normal(drift, scale, (n, dim)), axis=0)  # noqa: E731
        state, feats = walk(STATE_DIM, 0.02) + rng.normal(0, 1, STATE_DIM), walk(FEATURE_DIM, 0.02)
        state[:, CONSTANT_STATE_DIM] = CONSTANT_VALUE
        pose = np.concatenate([rng.uniform(-0.3, 0.3, 3), [0, 0, 0, 1.0]])
        obj = np.tile(np.concatenate([pose, pose]), (n, 1))
        offset = np.concatenate([obj[:, :3] - state[:, 24:27], state[:, 24:27]], axis=1)
        action = offset @ maps[name].T * 0.1 + rng.normal(0, 0.01, (n, action_dim))
        for t in range(n):
            frame = {
                "observation.state": state[t].astype(np.float32), "observation.haptic_features": feats[t].astype(np.float32),
                "observation.environment_state": obj[t].astype(np.float32),
                "observation.skills_done": np.array([float(t >= n - 3)], dtype=np.float32),
                "action": action[t].astype(np.float32), "skill.index": np.array([skill(name).index]), "task": name,
            }
            if release_column:
                edge = t < EDGE_FRAMES or t >= n - EDGE_FRAMES
                frame["release.sample_index"] = np.array([-1 if edge else sample])
                sample += not edge
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return ds
