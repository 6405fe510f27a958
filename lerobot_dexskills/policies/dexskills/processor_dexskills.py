"""Pre/post-processing of the `dexskills` policy: LeRobot's default pipelines (rename, batch,
device, normalise / unnormalise) with one guard: a dim whose training standard deviation is
below `normalization_std_floor` (state dim 12 and haptic feature dims 12-14 in the release,
constant up to float noise) is only centred (its std is taken as 1), so other data's values
there pass through in their own units instead of being blown up by 1/std.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors
from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig


def guard_constant_dims(stats: dict[str, dict[str, Any]] | None, floor: float) -> dict[str, dict[str, Any]] | None:
    """A copy of `stats` whose `std` entries below `floor` are replaced by 1."""
    if stats is None:
        return None
    out = {}
    for key, s in stats.items():
        s = dict(s)
        if "std" in s:
            std = s["std"]
            if isinstance(std, torch.Tensor):
                s["std"] = torch.where(std < floor, torch.ones_like(std), std)
            else:
                std = np.asarray(std)
                s["std"] = np.where(std < floor, 1.0, std).astype(std.dtype)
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
    return make_default_pre_post_processors(config, guard_constant_dims(dataset_stats, config.normalization_std_floor))
