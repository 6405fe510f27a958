"""Pre/post-processing of the `dexskills` policy: LeRobot's default pipelines (rename, batch,
device, normalise / unnormalise) with one guard: a dim whose normalisation scale (its std) is
below `normalization_std_floor` (state dim 12 and haptic feature dims 12-14 in the release,
constant up to float noise) is only centred (its std is taken as 1), so other data's values
there pass through in their own units instead of being blown up by 1/std. Actions get a floor
of their own that only catches dims that never moved (see `make_dexskills_pre_post_processors`).

The guard cannot live in the statistics: `lerobot-train --policy.path=...` (fine-tuning) rebuilds
LeRobot's `normalizer_processor` / `unnormalizer_processor` with the new dataset's raw stats, and
its overrides require those two steps by name. So the normalisers stay LeRobot's, the single
source of statistics on every load path, and two registered steps bracket each of them:
`ScaleFloorProbe` appends two probe rows (all 0, all 1) to every tensor it guards, and
`ScaleFloorStep` reads the normaliser's per-dim affine map off them, removes them, and re-maps
the dims whose scale is below the floor. Every LeRobot normalisation mode is affine per dim, so
this holds whatever the mode or the stats.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.lerobot_types import EnvTransition, TransitionKey
from lerobot.processor import (
    NormalizerProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStep,
    ProcessorStepRegistry,
    make_default_pre_post_processors,
)
from lerobot.utils.constants import ACTION
from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig

PROBE_ROWS = 2  # inputs 0 and 1: an affine map y = a x + b is then b = y(0), a = y(1) - y(0)


def _guarded(transition: EnvTransition, keys: list[str]) -> dict[tuple[TransitionKey, str], torch.Tensor]:
    """The transition's tensors named in `keys`: observation entries and the action."""
    out = {}
    for key in keys:
        if key == ACTION:
            value = transition.get(TransitionKey.ACTION)
        else:
            value = (transition.get(TransitionKey.OBSERVATION) or {}).get(key)
        if isinstance(value, torch.Tensor) and value.is_floating_point():
            out[(TransitionKey.ACTION if key == ACTION else TransitionKey.OBSERVATION, key)] = value
    return out


def _put(transition: EnvTransition, where: TransitionKey, key: str, value: torch.Tensor) -> None:
    if where == TransitionKey.ACTION:
        transition[TransitionKey.ACTION] = value
    else:
        transition[TransitionKey.OBSERVATION] = {**transition[TransitionKey.OBSERVATION], key: value}


@ProcessorStepRegistry.register(name="dexskills_scale_floor_probe")
@dataclass
class ScaleFloorProbe(ProcessorStep):
    """Appends rows of 0 and 1 to each guarded tensor (batch first); `ScaleFloorStep` removes them."""

    keys: list[str] = field(default_factory=list)
    _probes: dict = field(default_factory=dict, init=False, repr=False)  # by (shape, dtype, device): built once

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        out = transition.copy()
        for (where, key), x in _guarded(transition, self.keys).items():
            shape = (PROBE_ROWS, *x.shape[1:])
            probe = self._probes.get((shape, x.dtype, x.device))
            if probe is None:
                values = torch.tensor([0.0, 1.0], dtype=x.dtype, device=x.device).view(PROBE_ROWS, *[1] * (x.ndim - 1))
                probe = self._probes[(shape, x.dtype, x.device)] = values.expand(shape).contiguous()
            _put(out, where, key, torch.cat([x, probe]))
        return out

    def get_config(self) -> dict[str, Any]:
        return {"keys": list(self.keys)}

    def transform_features(self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]) -> dict:
        return features


@ProcessorStepRegistry.register(name="dexskills_scale_floor")
@dataclass
class ScaleFloorStep(ProcessorStep):
    """After a normaliser bracketed by a `ScaleFloorProbe`: dims whose raw-data scale is below
    `floor` are re-mapped as if their std were 1 (normalised = raw - mean), the others are left
    as they are."""

    keys: list[str] = field(default_factory=list)
    floor: float = 1e-2
    _maps: dict = field(default_factory=dict, init=False, repr=False)  # key -> (probe rows, divisor or None)

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        out = transition.copy()
        for (where, key), y in _guarded(transition, self.keys).items():
            y, probed = y[:-PROBE_ROWS], y[-PROBE_ROWS:]
            known = self._maps.get(key)
            if known is None or not torch.equal(known[0], probed):  # the first call, or the normaliser changed
                known = self._maps[key] = (probed.clone(), self._divisor(probed))
            if known[1] is not None:
                y = y / known[1]  # x - mean on the small-scale dims, unchanged elsewhere
            _put(out, where, key, y)
        return out

    def _divisor(self, probed: torch.Tensor) -> torch.Tensor | None:
        """What to divide the normalised values by: the normaliser's gain on dims whose raw scale
        is below the floor, 1 elsewhere; None when no dim is."""
        gain = probed[1] - probed[0]  # y = (x - mean) / std: 1 / std (+ eps) per dim
        small = gain.abs() > 1 / self.floor
        return torch.where(small, gain, torch.ones_like(gain)) if bool(small.any()) else None

    def get_config(self) -> dict[str, Any]:
        return {"keys": list(self.keys), "floor": self.floor}

    def transform_features(self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]) -> dict:
        return features


ACTION_STD_FLOOR = 1e-6  # actions: only dims that never moved (std 0) are merely centred


def _bracket(pipeline: PolicyProcessorPipeline, step_type: type, floors: dict[float, list[str]]) -> None:
    """Put one probe before the pipeline's `step_type` and a `ScaleFloorStep` per floor after it."""
    at = next(i for i, s in enumerate(pipeline.steps) if isinstance(s, step_type))
    keys = [k for group in floors.values() for k in group]
    pipeline.steps[at:at + 1] = [ScaleFloorProbe(keys), pipeline.steps[at],
                                 *(ScaleFloorStep(group, floor) for floor, group in floors.items())]


def make_dexskills_pre_post_processors(
    config: DexSkillsConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's default pipelines (standard step names, so train/eval overrides apply), the
    normaliser bracketed by the scale floor. Actions are z-scored however small their std, unless
    it is 0 (`ACTION_STD_FLOOR`): it is their scale (a simulated ΔEE moves a few millimetres per
    step, std ~0.005), the bank's output is unnormalised by the same std, and the observations'
    floor on them left the bank a target ~100x too small to learn (its skills never succeeded)."""
    pre, post = make_default_pre_post_processors(config, dataset_stats)
    _bracket(pre, NormalizerProcessorStep, {config.normalization_std_floor: list(config.input_features),
                                            ACTION_STD_FLOOR: list(config.output_features)})
    return pre, post
