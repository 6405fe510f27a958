"""Configuration of the `dexskills_expert` teleoperator (`--teleop.type=dexskills_expert`)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_dexskills.envs.tasks import make_task


@TeleoperatorConfig.register_subclass("dexskills_expert")
@dataclass(kw_only=True)
class DexSkillsExpertConfig(TeleoperatorConfig):
    """The scripted expert of a `dexskills_sim` task, acting on the simulated `ur5_allegro`."""

    # The `dexskills_sim` task whose expert acts (`reach`, `grasp`, ...).
    task: str = "reach"
    # Attempt k starts from the task's `reset(seed + k)`.
    seed: int = 0

    def __post_init__(self):
        make_task(self.task)  # a clear error naming the known tasks
        if self.seed < 0:
            raise ValueError(f"dexskills_expert seed must be >= 0, got {self.seed}")
