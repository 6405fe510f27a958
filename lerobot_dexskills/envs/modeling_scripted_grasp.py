"""`ScriptedGraspPolicy`: `envs.scripted.GraspController` behind LeRobot's policy API.

A reference controller, not a learned policy: it shows what succeeds on `grasp` and
`lift_with_grasp`, and lets tests run `lerobot-eval` end to end on a saved policy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.processor import DeviceProcessorStep, PolicyProcessorPipeline, RenameObservationsProcessorStep
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

from lerobot_dexskills.envs.configuration_scripted_grasp import ScriptedGraspConfig, default_features
from lerobot_dexskills.envs.scripted import GraspController


class ScriptedGraspPolicy(PreTrainedPolicy):
    """One `GraspController` per batch element, restarted by `reset()`."""

    config_class = ScriptedGraspConfig
    name = "dexskills_scripted_grasp"

    def __init__(self, config: ScriptedGraspConfig, **kwargs):
        super().__init__(config)
        self._anchor = torch.nn.Parameter(torch.zeros(1), requires_grad=False)  # so `.to()` / save work
        self._controllers: list[GraspController] = []

    def reset(self) -> None:
        self._controllers = []

    def get_optim_params(self) -> dict:
        return {}

    def forward(self, batch: dict[str, torch.Tensor]):
        raise NotImplementedError("dexskills_scripted_grasp is a scripted controller: there is nothing to train")

    def predict_action_chunk(self, batch: dict[str, torch.Tensor], **kwargs) -> torch.Tensor:
        return self.select_action(batch)[:, None]

    @torch.no_grad()
    def select_action(self, batch: dict[str, torch.Tensor], **kwargs) -> torch.Tensor:
        state = batch[OBS_STATE].cpu().numpy()
        objects = batch[OBS_ENV_STATE].cpu().numpy()
        while len(self._controllers) < len(state):
            self._controllers.append(GraspController(self.config.max_ee_step_m))
        actions = np.stack([c.act(s, o) for c, s, o in zip(self._controllers, state, objects, strict=False)])
        return torch.from_numpy(actions).float().to(batch[OBS_STATE].device)


def save_scripted_policy(path: str | Path) -> Path:
    """Write the policy with its (pass-through) processors where `--policy.path` can load it."""
    path = Path(path)
    config = ScriptedGraspConfig(device="cpu")
    config.input_features, config.output_features = default_features()
    ScriptedGraspPolicy(config).save_pretrained(path)
    PolicyProcessorPipeline(
        steps=[RenameObservationsProcessorStep(rename_map={}), DeviceProcessorStep(device="cpu")],
        name="policy_preprocessor",
    ).save_pretrained(path)
    PolicyProcessorPipeline(steps=[], name="policy_postprocessor").save_pretrained(path)
    return path
