"""Pre/post-processing of the `dexskills` policy: LeRobot's default pipelines (rename, batch,
device, normalise / unnormalise) with one guard: each dim's standard deviation is floored at
`normalization_std_floor`, so dims that are constant in the training data (state dim 12,
haptic feature dims 12-14) map other data to finite values instead of blowing up by 1/eps.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors
from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig


def floor_std(stats: dict[str, dict[str, Any]] | None, floor: float) -> dict[str, dict[str, Any]] | None:
    """A copy of `stats` whose `std` entries are at least `floor`."""
    if stats is None:
        return None
    out = {}
    for key, s in stats.items():
        s = dict(s)
        if "std" in s:
            std = s["std"]
            s["std"] = torch.clamp(std, min=floor) if isinstance(std, torch.Tensor) else np.maximum(np.asarray(std), floor)
        out[key] = s
    return out


def make_dexskills_pre_post_processors(
    config: DexSkillsConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's standard step names (`rename_observations_processor`, `device_processor`,
    `normalizer_processor`, `unnormalizer_processor`), so train/eval overrides apply."""
    return make_default_pre_post_processors(config, floor_std(dataset_stats, config.normalization_std_floor))
