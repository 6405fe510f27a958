"""Config of `dexskills_scripted_grasp`: the scripted grasp-and-lift reference controller
as a LeRobot policy, so `lerobot-eval` can load it from disk (`--policy.path=DIR`)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature
from lerobot.configs.policies import PreTrainedConfig
from lerobot.optim.optimizers import AdamConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_dexskills.layout import STATE_DIM


@PreTrainedConfig.register_subclass("dexskills_scripted_grasp")
@dataclass
class ScriptedGraspConfig(PreTrainedConfig):
    """No learnable parameters: the policy runs `envs.scripted.GraspController`."""

    # Step cap the controller plans with (m); match the robot's `max_ee_step_m`.
    max_ee_step_m: float = 0.02
    normalization_mapping: dict[str, NormalizationMode] = None  # type: ignore[assignment]

    def __post_init__(self):
        super().__post_init__()
        self.normalization_mapping = {"STATE": NormalizationMode.IDENTITY, "ACTION": NormalizationMode.IDENTITY}
        if not self.max_ee_step_m > 0:
            raise ValueError(f"max_ee_step_m must be positive, got {self.max_ee_step_m}")

    def validate_features(self) -> None:
        for key in (OBS_STATE, OBS_ENV_STATE):
            if key not in self.input_features:
                raise ValueError(f"dexskills_scripted_grasp needs the input feature {key!r} (dexskills_sim provides it)")
        if self.input_features[OBS_STATE].shape != (STATE_DIM,):
            raise ValueError(f"{OBS_STATE} must have shape ({STATE_DIM},), got {self.input_features[OBS_STATE].shape}")

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=0.0)  # nothing to train

    def get_scheduler_preset(self) -> None:
        return None


def default_features() -> tuple[dict[str, PolicyFeature], dict[str, PolicyFeature]]:
    """Input and output features of the policy on `dexskills_sim`."""
    from lerobot_dexskills.envs.dexskills_sim_env import ENV_STATE_DIM
    from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS

    inputs = {OBS_STATE: PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
              OBS_ENV_STATE: PolicyFeature(FeatureType.ENV, (ENV_STATE_DIM,))}  # fmt: skip
    return inputs, {ACTION: PolicyFeature(FeatureType.ACTION, (len(ACTION_KEYS),))}
